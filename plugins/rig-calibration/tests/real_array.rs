//! Calibration of a simulated board like a real array's: sensors of two noise classes, the
//! chips' unknown common height, a constant field per sensor (hard iron plus the Earth's) in raw
//! readings, per-axis gains, a holder whose tool point is offset from the magnet in the magnet's
//! own frame, the moment tilted from the recorded axis, and the magnet's axis recorded per row
//! at three tilts.
//!
//! With the model right (a dipole truth), every injected parameter is recovered within 4 of its
//! reported sigmas, and the errors over sigmas of all P of them have an RMS within
//! 1 +- 3 / sqrt(2 P). The noise learned from the residuals recovers each sensor's white noise to
//! within what K rows determine.

use magtrack_core::{FieldModel, Geometry, MagnetState, NoiseModel, SensorPose};
use magtrack_dipole::Dipole;
use magtrack_rig_calibration::{
    calibrate_rig_with, CalibrationOptions, ParamGroup, PegMeasurement, RigCalibration,
};
use magtrack_tracker::state::axis_rotation;
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

const MM: f64 = 1e-3;
const UT: f64 = 1e-6;
const STRENGTH: f64 = 0.27;

/// What the simulated board truly is.
struct Board {
    nominal: Geometry,
    ids: Vec<String>,
    sigma: Vec<f64>,
    height: f64,
    fields: Vec<Vector3<f64>>,
    /// Per-axis factors applied to the readings (the inverse gains), mean 1.
    scales: Vec<Vector3<f64>>,
    /// Magnet centre minus tool point, magnet frame.
    offset: Vector3<f64>,
    /// The moment's direction in the magnet's frame (near +z).
    tilt: Vector3<f64>,
}

fn board(rng: &mut ChaCha8Rng) -> Board {
    let mut sensors = Vec::new();
    let mut sigma = Vec::new();
    for j in 0..4 {
        for i in 0..4 {
            sensors.push(SensorPose::at(
                Vector3::new(35.0 * i as f64, 35.0 * j as f64, 0.0) * MM,
            ));
            // Two classes, as on the real board: quiet and noisy chips interleaved.
            sigma.push(if (i + j) % 2 == 0 { 0.1 * UT } else { 0.4 * UT });
        }
    }
    let n = sensors.len();
    let earth = Vector3::new(20.0, 9.0, -42.0) * UT;
    let fields = (0..n)
        .map(|_| earth + Vector3::from_fn(|_, _| rng.random_range(-15.0..15.0) * UT))
        .collect();
    let mut scales: Vec<Vector3<f64>> = (0..n)
        .map(|_| Vector3::from_fn(|_, _| 1.0 + rng.random_range(-0.02..0.02)))
        .collect();
    // The calibration's gauge: the mean scale is 1 (the magnet's strength takes the rest).
    let mean = scales.iter().map(|s| s.sum()).sum::<f64>() / (3 * n) as f64;
    scales.iter_mut().for_each(|s| *s /= mean);
    Board {
        nominal: Geometry {
            sensors,
            moment: Vector3::z() * STRENGTH,
            magnet_offset: Vector3::zeros(),
            noise: sigma.iter().map(|&s| NoiseModel::white(s, 0.0)).collect(),
        },
        ids: (0..n).map(|i| format!("s{i}")).collect(),
        sigma,
        height: -7.0 * MM,
        fields,
        scales,
        offset: Vector3::new(0.5, -1.5, -8.0) * MM,
        tilt: Vector3::new(0.012, -0.008, 1.0).normalize(),
    }
}

/// Raw readings at tool points on a grid at 6-15 cm, each at one of three recorded axes.
fn rows(board: &Board, rng: &mut ChaCha8Rng, noise_scale: f64) -> Vec<PegMeasurement> {
    rows_in_ambient(board, rng, noise_scale, &|_, _| Vector3::zeros())
}

/// [`rows`] with the ambient field of row k changed by `ambient(k, p)` at a sensor at p (T),
/// which each sensor reads through its gain as it reads the magnet's field. Row k is recorded
/// at t = k s; the rows of each tilt follow one another (64 a tilt).
fn rows_in_ambient(
    board: &Board,
    rng: &mut ChaCha8Rng,
    noise_scale: f64,
    ambient: &dyn Fn(usize, &Vector3<f64>) -> Vector3<f64>,
) -> Vec<PegMeasurement> {
    let model = Dipole::with_moment(STRENGTH);
    let normal = Normal::new(0.0, 1.0).unwrap();
    let axes = [
        Vector3::new(0.02, -0.40, 0.92),
        Vector3::new(0.02, 0.11, 0.99),
        Vector3::new(0.0, -0.81, 0.59),
    ]
    .map(|a| a.normalize());
    let mut out = Vec::new();
    for (t, axis) in axes.iter().enumerate() {
        for z in [60.0, 90.0, 120.0, 150.0] {
            for yi in 0..4 {
                for xi in 0..4 {
                    let jitter = Vector3::from_fn(|_, _| rng.random_range(-2.0..2.0));
                    let tool = (Vector3::new(10.0 + 35.0 * xi as f64, 10.0 + 35.0 * yi as f64, z)
                        + jitter
                        + Vector3::new(5.0 * t as f64, 0.0, 0.0))
                        * MM;
                    let frame = axis_rotation(axis);
                    let k = out.len();
                    let state = MagnetState {
                        position: tool + frame * board.offset,
                        moment: frame * board.tilt * STRENGTH,
                    };
                    let readings = board
                        .nominal
                        .sensors
                        .iter()
                        .enumerate()
                        .map(|(i, s)| {
                            let at = s.position + Vector3::z() * board.height;
                            let field = model.field(&state, &at) + ambient(k, &at);
                            // corrected = diag(s) (b - f) = B  =>  b = B / s + f.
                            field.component_div(&board.scales[i])
                                + board.fields[i]
                                + Vector3::from_fn(|_, _| {
                                    noise_scale * board.sigma[i] * normal.sample(rng)
                                })
                        })
                        .collect();
                    out.push(PegMeasurement {
                        t_ns: Some(k as u64 * 1_000_000_000),
                        magnet_position: tool,
                        axis: Some(*axis),
                        readings,
                    });
                }
            }
        }
    }
    out
}

fn options(learn_noise: bool) -> CalibrationOptions {
    CalibrationOptions {
        groups: vec![
            ParamGroup::SensorField,
            ParamGroup::Strength,
            ParamGroup::MagnetOffset,
            ParamGroup::BoardHeight,
            ParamGroup::Direction,
            ParamGroup::Scale,
        ],
        learn_noise,
        saturation: None,
        ..CalibrationOptions::default()
    }
}

/// (error, sigma) of every estimated parameter against the truth.
fn deviations(c: &RigCalibration, board: &Board) -> Vec<(String, f64, f64)> {
    let mut out = vec![(
        "strength".to_string(),
        c.strength - STRENGTH,
        c.strength_sigma,
    )];
    // The direction's two free components (the nominal axis is +z, so x and y).
    for a in 0..2 {
        out.push((
            format!("direction {a}"),
            c.direction[a] - board.tilt[a],
            c.direction_sigma[a],
        ));
    }
    for a in 0..3 {
        out.push((
            format!("magnet offset {a}"),
            c.magnet_offset[a] - board.offset[a],
            c.magnet_offset_sigma[a],
        ));
    }
    // One height, the same in every sensor's offset.
    out.push((
        "board height".into(),
        c.sensors[0].position_offset[2] - board.height,
        c.sensors[0].position_offset_sigma[2],
    ));
    for (i, s) in c.sensors.iter().enumerate() {
        for a in 0..3 {
            out.push((
                format!("{} field {a}", s.id),
                s.field[a] - board.fields[i][a],
                s.field_sigma[a],
            ));
            // The last scale follows from the others (the gauge): not a parameter of its own.
            if !(i + 1 == c.sensors.len() && a == 2) {
                out.push((
                    format!("{} scale {a}", s.id),
                    s.scale[a] - board.scales[i][a],
                    s.scale_sigma[a],
                ));
            }
        }
    }
    out
}

/// Every parameter of `c` within 4 of its sigmas of `board`'s truth, the RMS of error / sigma
/// over all P of them within 1 +- 3 / sqrt(2 P), and the fit's chi-square that of its degrees of
/// freedom (within 4 of its standard deviations).
fn recovered_within_sigmas(c: &RigCalibration, board: &Board) {
    let deviations = deviations(c, board);
    let p = deviations.len();
    for (name, error, sigma) in &deviations {
        assert!(
            error.abs() <= 4.0 * sigma,
            "{name}: error {error:e}, sigma {sigma:e}"
        );
    }
    let rms = (deviations
        .iter()
        .map(|(_, e, s)| (e / s).powi(2))
        .sum::<f64>()
        / p as f64)
        .sqrt();
    // Each (error / sigma)^2 is chi-square(1): their mean has sd sqrt(2 / P), its root half that;
    // 3 of those, rounded up to 3 / sqrt(2 P).
    let band = 3.0 / (2.0 * p as f64).sqrt();
    assert!(
        (rms - 1.0).abs() <= band,
        "RMS error / sigma {rms:.3} over {p} parameters"
    );
    let z = (c.cost - c.dof as f64) / (2.0 * c.dof as f64).sqrt();
    assert!(z.abs() < 4.0, "chi-square {} for {} dof", c.cost, c.dof);
}

#[test]
fn every_injected_parameter_is_recovered_within_its_reported_sigma() {
    let mut rng = ChaCha8Rng::seed_from_u64(41);
    let board = board(&mut rng);
    let data = rows(&board, &mut rng, 1.0);
    let c = calibrate_rig_with(
        &Dipole::with_moment(STRENGTH),
        &board.nominal,
        &board.ids,
        &board.sigma,
        &data,
        &options(false),
    )
    .unwrap();
    assert!(c.converged, "{}", c.table());
    assert!(c.warnings.is_empty(), "{:?}", c.warnings);
    recovered_within_sigmas(&c, &board);
    // The board's height and the magnet's offset along z are told apart (the axes turn it).
    assert!(c.sensors[0].position_offset_sigma[2] < 0.1 * MM);
}

/// The ambient field wanders from row to row (a slow drift and a jump between tilts, a few
/// hundred nT): with `row_field` every parameter is still recovered within its sigmas, the
/// constant fields holding the rows' mean ambient field, and the rows' fields are found; without
/// it the fit's chi-square refuses the model.
#[test]
fn an_ambient_field_that_changes_between_rows_is_fitted_per_row() {
    let mut rng = ChaCha8Rng::seed_from_u64(43);
    let mut board = board(&mut rng);
    let ambient = |k: usize| {
        let t = k as f64 / 64.0;
        Vector3::new(
            200.0 * (t * 2.1).sin(),
            150.0 * (t * 1.3).cos(),
            80.0 * t - 100.0,
        ) * 1e-9
    };
    let data = rows_in_ambient(&board, &mut rng, 1.0, &|k, _| ambient(k));
    let mut with_rows = options(false);
    with_rows.groups.push(ParamGroup::RowField);
    let model = Dipole::with_moment(STRENGTH);
    let c = calibrate_rig_with(
        &model,
        &board.nominal,
        &board.ids,
        &board.sigma,
        &data,
        &with_rows,
    )
    .unwrap();
    assert!(c.converged, "{}", c.table());
    assert!(c.warnings.is_empty(), "{:?}", c.warnings);
    // The gauge: the constant fields hold the rows' mean ambient field, read through the gains.
    let fields: Vec<Vector3<f64>> = (0..data.len()).map(ambient).collect();
    let mean = fields.iter().sum::<Vector3<f64>>() / data.len() as f64;
    for (f, s) in board.fields.iter_mut().zip(&board.scales) {
        *f += mean.component_div(s);
    }
    recovered_within_sigmas(&c, &board);
    // The rows' fields about their mean: each row's field is a weighted mean of 16 readings per
    // axis, known to s^2 = 1 / sum(1 / sigma_i^2), so the RMS^2 found is the truth's plus s^2,
    // to within 4 standard errors over K rows (sqrt((2 truth s)^2 / K + 2 s^4 / K)).
    let s2 = 1.0 / board.sigma.iter().map(|s| s.powi(-2)).sum::<f64>();
    let k = fields.len() as f64;
    let row = c.row_field.as_ref().expect("the rows' fields are reported");
    for a in 0..3 {
        let truth2 = fields.iter().map(|g| (g[a] - mean[a]).powi(2)).sum::<f64>() / k;
        let error = 4.0 * ((4.0 * truth2 * s2 + 2.0 * s2 * s2) / k).sqrt();
        assert!(
            (row.rms[a].powi(2) - truth2 - s2).abs() <= error,
            "axis {a}: rows' field RMS {:e} against {:e} and {:e} of noise",
            row.rms[a],
            truth2.sqrt(),
            s2.sqrt()
        );
    }
    // Without the rows' fields the same rows do not fit.
    let c = calibrate_rig_with(
        &model,
        &board.nominal,
        &board.ids,
        &board.sigma,
        &data,
        &options(false),
    )
    .unwrap();
    let z = (c.cost - c.dof as f64) / (2.0 * c.dof as f64).sqrt();
    assert!(z > 10.0, "chi-square {} for {} dof", c.cost, c.dof);
}

/// The ambient field's gradient over the board changes between the three sweeps of the rows
/// (one per tilt; 5-13 nT/cm about their mean, and a uniform field that wanders from row to
/// row): with the sweeps told apart by time, each sweep's gradient is found within 4 of its
/// sigmas and the RMS of error / sigma over all 15 coefficients is within 1 +- 3 / sqrt(2 P),
/// while every other parameter is still recovered within its sigmas; a reading is corrected by
/// the gradient of the sweep its time falls in.
#[test]
fn an_ambient_gradient_that_changes_between_sweeps_is_fitted_per_sweep() {
    let mut rng = ChaCha8Rng::seed_from_u64(44);
    let board = board(&mut rng);
    let per_cm = 1e-7; // T/m in nT/cm
    let first = [10.0, -5.0, 7.5, -10.0, 5.0].map(|v| v * per_cm);
    let second = [-5.0, 12.5, -2.5, 5.0, 7.5].map(|v| v * per_cm);
    // About their mean: the constant fields per sensor hold the mean (the sweeps have 64 rows
    // each and every row weighs a sensor alike).
    let third: [f64; 5] = std::array::from_fn(|j| -first[j] - second[j]);
    let truth = [first, second, third];
    let centre = Vector3::new(52.5, 52.5, -7.0) * MM;
    let ambient = |k: usize, at: &Vector3<f64>| {
        let sweep = k / 64;
        magtrack_rig_calibration::sweeps::gradient(&truth[sweep]) * (at - centre)
            + Vector3::new(
                150.0 * (k as f64 * 0.1).sin(),
                -90.0,
                40.0 * (k as f64 / 64.0),
            ) * 1e-9
    };
    let data = rows_in_ambient(&board, &mut rng, 1.0, &ambient);
    let mut sweeps = options(false);
    sweeps.groups.push(ParamGroup::RowField);
    sweeps.sweeps = vec![64_000_000_000, 128_000_000_000];
    let model = Dipole::with_moment(STRENGTH);
    let c = calibrate_rig_with(
        &model,
        &board.nominal,
        &board.ids,
        &board.sigma,
        &data,
        &sweeps,
    )
    .unwrap();
    assert!(c.converged, "{}", c.table());
    assert_eq!(c.sweeps.len(), 3);
    let mut squares = 0.0;
    for (s, (found, truth)) in c.sweeps.iter().zip(&truth).enumerate() {
        assert_eq!(found.rows, 64);
        for j in 0..5 {
            let z = (found.gradient[j] - truth[j]) / found.gradient_sigma[j];
            assert!(
                z.abs() <= 4.0,
                "sweep {s} coefficient {j}: {:.3} nT/cm against {:.3} +- {:.3}",
                found.gradient[j] / per_cm,
                truth[j] / per_cm,
                found.gradient_sigma[j] / per_cm
            );
            squares += z * z;
        }
    }
    let rms = (squares / 15.0).sqrt();
    let band = 3.0 / 30f64.sqrt();
    assert!((rms - 1.0).abs() <= band, "RMS of error / sigma {rms:.3}");
    // The gradients are far from zero for their sigmas: the test sees them.
    let seen: f64 = c
        .sweeps
        .iter()
        .flat_map(|s| s.gradient.iter().zip(&s.gradient_sigma))
        .map(|(g, e)| (g / e).powi(2))
        .sum();
    assert!(
        seen > 200.0,
        "the gradients' chi-square against none: {seen:.1}"
    );
    // The rows' mean ambient field went into the constant fields, as with the rows' fields alone.
    let mut board = board;
    let mean = (0..data.len())
        .map(|k| ambient(k, &centre))
        .sum::<Vector3<f64>>()
        / data.len() as f64;
    for (f, s) in board.fields.iter_mut().zip(&board.scales) {
        *f += mean.component_div(s);
    }
    recovered_within_sigmas(&c, &board);
    // A reading is corrected by its sweep's gradient: the field the sweep adds at a sensor,
    // through its scale, is the gradient's field there less a uniform part (which the tracked
    // background takes), to within what the gradient's sigmas allow.
    for (s, truth) in truth.iter().enumerate() {
        let sweep = c.sweep_at(s as u64 * 64_000_000_000 + 5).unwrap();
        assert_eq!(sweep.from_ns, s as u64 * 64_000_000_000);
        let found: Vec<Vector3<f64>> = sweep
            .fields
            .iter()
            .zip(&c.sensors)
            .map(|(f, cal)| Vector3::from(*f).component_mul(&Vector3::from(cal.scale)))
            .collect();
        let expected: Vec<Vector3<f64>> = board
            .nominal
            .sensors
            .iter()
            .map(|p| magtrack_rig_calibration::sweeps::gradient(truth) * (p.position - centre))
            .collect();
        let uniform = |v: &[Vector3<f64>]| v.iter().sum::<Vector3<f64>>() / v.len() as f64;
        let (uf, ue) = (uniform(&found), uniform(&expected));
        let sigma = sweep.gradient_sigma.iter().cloned().fold(0.0, f64::max) * 0.11;
        for (f, e) in found.iter().zip(&expected) {
            assert!(
                ((f - uf) - (e - ue)).norm() <= 4.0 * 3f64.sqrt() * sigma,
                "sweep {s}: the field it adds {:?} against {:?}",
                f - uf,
                e - ue
            );
        }
    }
}

#[test]
fn the_noise_learned_from_the_residuals_is_each_sensors_own() {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let board = board(&mut rng);
    // The datasheet says a third of the truth: the calibration must find the truth.
    let data = rows(&board, &mut rng, 1.0);
    let stated: Vec<f64> = board.sigma.iter().map(|s| s / 3.0).collect();
    let c = calibrate_rig_with(
        &Dipole::with_moment(STRENGTH),
        &board.nominal,
        &board.ids,
        &stated,
        &data,
        &options(true),
    )
    .unwrap();
    assert!(c.converged, "{}", c.table());
    let rows = data.len() as f64;
    // One sigma from K rows is known to 1 / sqrt(2 K) (8 % for 192 rows); 4 of those.
    let tolerance = 4.0 / (2.0 * rows).sqrt();
    for (s, sigma) in c.sensors.iter().zip(&board.sigma) {
        let learned = s.learned_white.unwrap();
        for (a, w) in learned.iter().enumerate() {
            assert!(
                (w / sigma - 1.0).abs() <= tolerance,
                "{} axis {a}: learned {w:e}, true {sigma:e}",
                s.id
            );
        }
    }
    // No model error was injected: the relative term stays near zero (below the 0.1 % that a
    // 0.4 uT sensor at 60 mm, where the field is about 100 uT, would barely notice).
    let relative = c.learned_relative.unwrap();
    assert!(relative < 1e-3, "relative model error {relative}");
    let reduced = c.reduced_chi_square();
    assert!((reduced - 1.0).abs() < 0.05, "reduced chi-square {reduced}");
    // Used as the rig's noise, each sensor keeps its own class.
    let noise = c.learned_noise().unwrap();
    assert!(noise[1].white > 2.0 * noise[0].white);
}

#[test]
fn the_noise_tracking_sees_leaves_out_the_recorded_poses_own_error() {
    let mut rng = ChaCha8Rng::seed_from_u64(43);
    let board = board(&mut rng);
    let truth = rows(&board, &mut rng, 1.0);
    // The poses as an optical tracker records them: each point 0.5 mm off per axis, each axis
    // turned by 0.5 deg per tangent direction.
    let (point_error, axis_error) = (0.5 * MM, 0.5f64.to_radians());
    let normal = Normal::new(0.0, 1.0).unwrap();
    let recorded: Vec<PegMeasurement> = truth
        .iter()
        .map(|r| {
            let axis = r.axis.unwrap();
            let chart = magtrack_tracker::state::DirectionChart::at(&axis);
            PegMeasurement {
                t_ns: r.t_ns,
                magnet_position: r.magnet_position
                    + Vector3::from_fn(|_, _| point_error * normal.sample(&mut rng)),
                axis: Some(chart.direction(
                    axis_error * normal.sample(&mut rng),
                    axis_error * normal.sample(&mut rng),
                )),
                readings: r.readings.clone(),
            }
        })
        .collect();
    // The datasheet says a third of the truth, as above.
    let stated: Vec<f64> = board.sigma.iter().map(|s| s / 3.0).collect();
    let c = calibrate_rig_with(
        &Dipole::with_moment(STRENGTH),
        &board.nominal,
        &board.ids,
        &stated,
        &recorded,
        &options(true),
    )
    .unwrap();
    assert!(c.converged, "{}", c.table());
    let fit = c
        .pose_fit
        .clone()
        .expect("the poses are fitted when the noise is learned");
    assert_eq!(fit.failed, 0);
    let k = recorded.len() as f64;
    // At the recorded poses their error shows as a model error relative to the field (0.5 mm at
    // 6 cm changes the field by about 2.5 %); with the poses fitted it is gone (no model error
    // was injected), and each sensor's white noise is its own, as without pose errors.
    let recorded = c.learned_relative.unwrap();
    assert!(
        recorded > 5e-3,
        "at the recorded poses: relative {recorded}"
    );
    assert!(
        fit.fitted_relative < 1e-3,
        "at the fitted poses: relative {}",
        fit.fitted_relative
    );
    let tolerance = 4.0 / (2.0 * k).sqrt();
    let off = |w: [f64; 3], sigma: f64| w.iter().any(|w| (w / sigma - 1.0).abs() > tolerance);
    assert!(
        c.sensors
            .iter()
            .zip(&board.sigma)
            .any(|(s, sigma)| off(s.learned_white.unwrap(), *sigma)),
        "at the recorded poses, every white noise came out right: the test shows nothing"
    );
    for (s, sigma) in c.sensors.iter().zip(&board.sigma) {
        for (a, w) in s.fitted_white.unwrap().iter().enumerate() {
            assert!(
                (w / sigma - 1.0).abs() <= tolerance,
                "{} axis {a}: learned {w:e}, true {sigma:e}",
                s.id
            );
        }
    }
    // The fits moved the points by the recorded error and their own noise: per axis,
    // moved^2 = error^2 + sigma^2, a mean over K rows of a chi-square(1) times that, known to
    // sqrt(2 / K) of itself; 4 of those, carried to the error's square root.
    for a in 0..3 {
        let moved2 = fit.point_moved[a].powi(2);
        let estimate2 = fit.recorded_point_error[a].powi(2);
        let band = 4.0 * (2.0 / k).sqrt() * moved2;
        assert!(
            (estimate2 - point_error.powi(2)).abs() <= band,
            "axis {a}: recorded points off by {:.3} mm, injected {:.3} mm (moved {:.3} mm, sigma {:.3} mm)",
            fit.recorded_point_error[a] / MM,
            point_error / MM,
            fit.point_moved[a] / MM,
            fit.point_sigma[a] / MM
        );
    }
    // The axes: two tangent components of 0.5 deg each, an angle^2 of mean 2 x (0.5 deg)^2 plus
    // the fit's own, a mean over K rows of two chi-square(1) terms: known to sqrt(1 / K) of
    // itself.
    let turned2 = fit.axis_turned.powi(2);
    assert!(
        (fit.recorded_axis_error.powi(2) - 2.0 * axis_error.powi(2)).abs()
            <= 4.0 * (1.0 / k).sqrt() * turned2,
        "recorded axes off by {:.3} deg, injected {:.3} deg (turned {:.3}, sigma {:.3})",
        fit.recorded_axis_error.to_degrees(),
        (2f64.sqrt() * axis_error).to_degrees(),
        fit.axis_turned.to_degrees(),
        fit.axis_sigma.to_degrees()
    );
}

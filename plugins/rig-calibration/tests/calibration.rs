//! Rig calibration against its own small peg-board simulation: a 10 x 10 grid of magnet
//! positions (x, y in [-10, 10] cm) in one or two layers above two sensors 4 cm apart, a dipole of
//! 1.04 A m^2, errors of the seed study's Table 1 magnitudes and 1 mG noise.
//!
//! The simulation works from physical truth (true sensor poses, true magnet centre and moment,
//! true gains), independent of the library's parameterisation. What is compared, in the gauge the
//! library reports (e_mag = 0, mean scale factor = 1):
//! * sensor offsets: recovered e_i against the true e_i - e_mag;
//! * sensor rotations: the angle of Rcorr_est^T Rcorr_true;
//! * magnet direction: the angle between recovered and true H;
//! * scales: recovered s_ij against s_ij / mean(s) of the truth (s = the factor that corrects a
//!   reading, 1 / gain);
//! * strength: recovered m against m / mean(s) of the truth.

use magtrack_core::{Calibrator, FieldModel, Geometry, MagnetState, Problem, SensorPose};
use magtrack_dipole::Dipole;
use magtrack_gauss_newton::GaussNewton;
use magtrack_rig_calibration::{
    calibrate_rig, calibrate_rig_with, calibrate_rig_with_noise, calibrate_rig_with_solver,
    seed_solver, CalibrationOptions, ParamGroup, PegMeasurement, ReadingNoise, RigCalibration,
    RigCalibrationError, RigParams, RigProblem, ScaleGauge, Schedule, SensorParams, PAPER_ORDER,
};
use nalgebra::{Matrix3, Rotation3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::time::Instant;

const MM: f64 = 1e-3;
const CM: f64 = 1e-2;
const NOISE: f64 = 1e-7; // 1 mG

fn deg(v: f64) -> f64 {
    v.to_radians()
}

fn euler_deg(roll: f64, pitch: f64, yaw: f64) -> Matrix3<f64> {
    Rotation3::from_euler_angles(deg(roll), deg(pitch), deg(yaw)).into_inner()
}

fn rotation_angle_deg(r: &Matrix3<f64>) -> f64 {
    Rotation3::from_matrix_unchecked(*r).angle().to_degrees()
}

#[derive(Debug, Clone)]
struct TrueSensor {
    offset: Vector3<f64>,
    /// Rcorr: true sensor-to-rig rotation = R0 * this.
    rotation: Matrix3<f64>,
    /// The factor that corrects a reading (the sensor's gain is 1 / this).
    scale: Vector3<f64>,
}

#[derive(Debug, Clone)]
struct Truth {
    strength: f64,
    direction: Vector3<f64>,
    magnet_offset: Vector3<f64>,
    sensors: Vec<TrueSensor>,
}

fn ids() -> Vec<String> {
    vec!["one".to_string(), "two".to_string()]
}

/// Two sensors 4 cm apart on the x axis; the second is mounted turned by 90 deg about z.
fn nominal(strength: f64) -> Geometry {
    Geometry {
        sensors: vec![
            SensorPose {
                position: Vector3::new(-2.0 * CM, 0.0, 0.0),
                rotation: Matrix3::identity(),
            },
            SensorPose {
                position: Vector3::new(2.0 * CM, 0.0, 0.0),
                rotation: euler_deg(0.0, 0.0, 90.0),
            },
        ],
        moment: Vector3::new(0.0, 0.0, strength),
        magnet_offset: Vector3::zeros(),
        noise: vec![magtrack_core::NoiseModel::white(NOISE, 0.0); 2],
    }
}

/// The seed study's Table 1 (magnet position error made visible: 0.2, -0.1, 0.15 mm, to exercise
/// the gauge), with every error multiplied by `f`.
fn table1_truth(f: f64) -> Truth {
    let sensor = |offset: [f64; 3], euler: [f64; 3], scale: [f64; 3]| TrueSensor {
        offset: Vector3::from(offset) * (MM * f),
        rotation: euler_deg(euler[0] * f, euler[1] * f, euler[2] * f),
        scale: Vector3::from(scale).map(|s| 1.0 + (s - 1.0) * f),
    };
    Truth {
        strength: 1.04,
        direction: euler_deg(-1.5 * f, -0.17 * f, 0.008 * f) * Vector3::z(),
        magnet_offset: Vector3::new(0.2, -0.1, 0.15) * (MM * f),
        sensors: vec![
            sensor([-0.47, -0.08, 0.56], [-0.08, 0.33, -0.07], [1.0, 1.0, 1.02]),
            sensor([-0.32, -0.30, 0.61], [-0.03, 0.34, -0.07], [1.0, 1.0, 1.02]),
        ],
    }
}

/// A 10 x 10 grid over x, y in [-10, 10] cm at each height.
fn grid(heights: &[f64]) -> Vec<Vector3<f64>> {
    let mut points = Vec::new();
    for &z in heights {
        for i in 0..10 {
            for j in 0..10 {
                let x = -0.1 + 0.2 * i as f64 / 9.0;
                let y = -0.1 + 0.2 * j as f64 / 9.0;
                points.push(Vector3::new(x, y, z));
            }
        }
    }
    points
}

fn two_layers() -> Vec<Vector3<f64>> {
    grid(&[8.0 * CM, 14.0 * CM])
}

/// Readings b = diag(1 / s) R_true^T B + noise, R_true = R0 Rcorr, B = `field(magnet centre,
/// true sensor position)`.
fn simulate_field(
    truth: &Truth,
    nominal: &Geometry,
    positions: &[Vector3<f64>],
    noise: f64,
    seed: u64,
    field: impl Fn(&Vector3<f64>, &Vector3<f64>) -> Vector3<f64>,
) -> Vec<PegMeasurement> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let normal = Normal::new(0.0, 1.0).unwrap();
    positions
        .iter()
        .map(|p| {
            let centre = p + truth.magnet_offset;
            let readings = nominal
                .sensors
                .iter()
                .zip(&truth.sensors)
                .map(|(pose, t)| {
                    let truly =
                        SensorPose::new(pose.position + t.offset, pose.rotation * t.rotation);
                    let sensor_frame = truly.to_sensor(&field(&centre, &truly.position));
                    Vector3::from_fn(|a, _| {
                        sensor_frame[a] / t.scale[a] + noise * normal.sample(&mut rng)
                    })
                })
                .collect();
            PegMeasurement {
                t_ns: None,
                axis: None,
                magnet_position: *p,
                readings,
            }
        })
        .collect()
}

/// [`simulate_field`] of the dipole of the truth's moment.
fn simulate(
    truth: &Truth,
    nominal: &Geometry,
    positions: &[Vector3<f64>],
    noise: f64,
    seed: u64,
) -> Vec<PegMeasurement> {
    let model = Dipole::with_moment(truth.strength);
    let moment = truth.direction * truth.strength;
    simulate_field(truth, nominal, positions, noise, seed, |centre, point| {
        let state = MagnetState {
            position: *centre,
            moment,
        };
        model.field(&state, point)
    })
}

/// As [`simulate`], but the magnet is the seed study's cylinder (diameter 19.05 mm, height
/// 3.175 mm, magnetised along its axis H), its field the sum of 96 equal dipoles spread over its
/// volume (equal-area rings, two layers): the model error a real peg board has.
fn simulate_cylinder(
    truth: &Truth,
    nominal: &Geometry,
    positions: &[Vector3<f64>],
    noise: f64,
    seed: u64,
) -> Vec<PegMeasurement> {
    let (radius, height) = (0.01905 / 2.0, 0.003175);
    let h = truth.direction;
    let u = h.cross(&Vector3::x()).normalize();
    let v = h.cross(&u);
    let mut offsets = Vec::new();
    let (rings, spokes, layers) = (4, 12, 2);
    for ring in 0..rings {
        let r = radius * ((ring as f64 + 0.5) / rings as f64).sqrt();
        for spoke in 0..spokes {
            let phi =
                2.0 * std::f64::consts::PI * (spoke as f64 + 0.5 * ring as f64) / spokes as f64;
            for layer in 0..layers {
                let z = height * ((layer as f64 + 0.5) / layers as f64 - 0.5);
                offsets.push(u * (r * phi.cos()) + v * (r * phi.sin()) + h * z);
            }
        }
    }
    let part = truth.direction * (truth.strength / offsets.len() as f64);
    simulate_field(truth, nominal, positions, noise, seed, |centre, point| {
        offsets
            .iter()
            .map(|o| magtrack_dipole::dipole_field(&part, &(point - centre - o)))
            .sum()
    })
}

/// Largest recovery errors in the reported gauge (see the file comment).
#[derive(Debug, Clone, Copy)]
struct Errors {
    offset_mm: f64,
    rotation_deg: f64,
    direction_deg: f64,
    scale: f64,
    strength: f64,
}

impl Errors {
    fn within(&self, offset_mm: f64, angle_deg: f64, scale: f64, strength: f64) -> bool {
        self.offset_mm <= offset_mm
            && self.rotation_deg <= angle_deg
            && self.direction_deg <= angle_deg
            && self.scale <= scale
            && self.strength <= strength
    }

    /// The task's tolerances: 0.1 mm, 0.2 deg, 0.2 %, 0.5 %.
    const TOLERANCES: [f64; 5] = [0.1, 0.2, 0.2, 2e-3, 5e-3];

    fn acceptable(&self) -> bool {
        let [offset, rotation, _, scale, strength] = Self::TOLERANCES;
        self.within(offset, rotation, scale, strength)
    }

    /// Offset (mm), rotation and direction (deg), scale and relative strength, in the order of
    /// [`Errors::TOLERANCES`].
    fn values(&self) -> [f64; 5] {
        [
            self.offset_mm,
            self.rotation_deg,
            self.direction_deg,
            self.scale,
            self.strength,
        ]
    }
}

/// The largest reported 1-sigma of each quantity of [`Errors::values`] (a rotation's angle
/// counts the sigma of its largest Euler angle).
fn largest_sigma(c: &RigCalibration) -> [f64; 5] {
    let max = |values: &mut dyn Iterator<Item = f64>| values.fold(0.0, f64::max);
    [
        max(&mut c.sensors.iter().flat_map(|s| s.position_offset_sigma)) / MM,
        max(&mut c.sensors.iter().flat_map(|s| s.euler_deg_sigma)),
        max(&mut c.direction_euler_deg_sigma.into_iter()),
        max(&mut c.sensors.iter().flat_map(|s| s.scale_sigma)),
        c.strength_sigma / c.strength,
    ]
}

fn recovery_errors(c: &RigCalibration, truth: &Truth) -> Errors {
    let mean_scale =
        truth.sensors.iter().map(|s| s.scale.sum()).sum::<f64>() / (3 * truth.sensors.len()) as f64;
    let mut e = Errors {
        offset_mm: 0.0,
        rotation_deg: 0.0,
        direction_deg: 0.0,
        scale: 0.0,
        strength: (c.strength - truth.strength / mean_scale).abs() / (truth.strength / mean_scale),
    };
    let h = Vector3::from(c.direction);
    e.direction_deg = h.angle(&truth.direction).to_degrees();
    for (s, t) in c.sensors.iter().zip(&truth.sensors) {
        let expected = t.offset - truth.magnet_offset;
        e.offset_mm = e
            .offset_mm
            .max((Vector3::from(s.position_offset) - expected).amax() / MM);
        e.rotation_deg = e.rotation_deg.max(rotation_angle_deg(
            &(s.rotation_matrix().transpose() * t.rotation),
        ));
        for a in 0..3 {
            let expected = t.scale[a] / mean_scale;
            e.scale = e.scale.max((s.scale[a] - expected).abs() / expected);
        }
    }
    e
}

fn options(schedule: Schedule) -> CalibrationOptions {
    CalibrationOptions {
        schedule,
        ..CalibrationOptions::default()
    }
}

// ---------------------------------------------------------------------------------------------
// Jacobian

/// A point well away from zero errors, so every term of the Jacobian (J_r included) matters.
fn random_point(sensors: usize) -> RigParams {
    RigParams {
        strength: 1.1,
        direction: [0.02, -0.03],
        magnet_offset: Vector3::new(1.0, -2.0, 0.5) * MM,
        sensors: (0..sensors)
            .map(|i| {
                let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
                SensorParams {
                    offset: Vector3::new(0.7, -1.2, 0.4) * (MM * sign),
                    rotation: Vector3::new(0.05, -0.1, 0.2) * sign,
                    scale: Vector3::new(0.97, 1.03, 1.01),
                    field: Vector3::new(20.0, -9.0, 42.0) * (1e-6 * sign),
                }
            })
            .collect(),
    }
}

fn check_jacobian(problem: &mut RigProblem, x: &[f64], steps: &[f64]) {
    let (m, n) = (problem.num_residuals(), problem.num_params());
    let mut r = vec![0.0; m];
    let mut jac = vec![0.0; m * n];
    assert!(problem.evaluate(x, &mut r, Some(&mut jac)));
    let mut r_plain = vec![0.0; m];
    assert!(problem.evaluate(x, &mut r_plain, None));
    for (a, b) in r.iter().zip(&r_plain) {
        assert!(
            (a - b).abs() <= 1e-12 * a.abs().max(1.0),
            "residuals with and without the Jacobian"
        );
    }
    let (mut plus, mut minus) = (vec![0.0; m], vec![0.0; m]);
    for j in 0..n {
        let h = steps[j];
        let mut xp = x.to_vec();
        let mut xm = x.to_vec();
        xp[j] += h;
        xm[j] -= h;
        assert!(problem.evaluate(&xp, &mut plus, None));
        assert!(problem.evaluate(&xm, &mut minus, None));
        let numeric: Vec<f64> = (0..m).map(|i| (plus[i] - minus[i]) / (2.0 * h)).collect();
        let analytic: Vec<f64> = (0..m).map(|i| jac[i * n + j]).collect();
        let norm = numeric.iter().map(|v| v * v).sum::<f64>().sqrt();
        let diff = numeric
            .iter()
            .zip(&analytic)
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
            .sqrt();
        assert!(norm > 0.0, "column {j} is zero");
        assert!(
            diff <= 1e-6 * norm,
            "column {j}: |analytic - central difference| = {diff:e}, |column| = {norm:e}"
        );
    }
}

#[test]
fn jacobian_matches_central_differences() {
    let geometry = nominal(1.04);
    let truth = table1_truth(3.0);
    let data = simulate(&truth, &geometry, &grid(&[8.0 * CM]), NOISE, 1);
    let model = Dipole::with_moment(1.04);
    let sigma = [NOISE, 2.0 * NOISE];
    let mut problem = RigProblem::new(&model, &geometry, &sigma, &data);

    // Every parameter free, at a point far from zero errors: the full parameter vector.
    let point = random_point(2).to_vec();
    let steps: Vec<f64> = (0..point.len())
        .map(|j| match j {
            0 => 1e-6,                       // m, A m^2
            3..=5 => 1e-7,                   // e_mag, m
            1..=2 => 1e-6,                   // direction
            j if (j - 6) % 12 < 3 => 1e-7,   // e_i, m
            j if (j - 6) % 12 >= 9 => 1e-10, // f_i, T
            _ => 1e-6,                       // angles, direction, scales
        })
        .collect();
    problem.set_base(&vec![0.0; point.len()]);
    problem.set_free(&ParamGroup::ALL, None);
    check_jacobian(&mut problem, &point, &steps);

    // With the magnet's axis recorded per row, turned differently in each, the offset and the
    // moment turn with it (the magnet's frame of each row), and the board's common height is one
    // column.
    let turned: Vec<PegMeasurement> = data
        .iter()
        .enumerate()
        .map(|(k, m)| PegMeasurement {
            axis: Some(
                Vector3::new(0.3 * (k as f64).sin(), -0.4 + 0.05 * k as f64, 1.0).normalize(),
            ),
            ..m.clone()
        })
        .collect();
    let mut turning = RigProblem::new(&model, &geometry, &sigma, &turned);
    turning.set_base(&vec![0.0; point.len()]);
    turning.set_free(&ParamGroup::ALL, None);
    check_jacobian(&mut turning, &point, &steps);
    turning.set_base(&point);
    turning.set_free(
        &[
            ParamGroup::SensorField,
            ParamGroup::MagnetOffset,
            ParamGroup::BoardHeight,
        ],
        Some(ScaleGauge::MeanScale),
    );
    // The offset (no gauge: the axes turn it), six fields and one height, in that order.
    assert_eq!(turning.num_params(), 3 + 6 + 1);
    let mut steps_turning = vec![1e-7; 3];
    steps_turning.extend([1e-10; 6]);
    steps_turning.push(1e-7);
    check_jacobian(&mut turning, &vec![0.0; 10], &steps_turning);

    // With an error common to a sensor's positions (the background's) the whitening mixes the
    // rows of one sensor: r = (I - gamma 1 1^T / K) r_independent per sensor and rig axis.
    let noise = [
        ReadingNoise {
            position: NOISE,
            background: 0.7 * NOISE,
        },
        ReadingNoise {
            position: 2.0 * NOISE,
            background: 0.3 * NOISE,
        },
    ];
    let mut correlated = RigProblem::with_noise(&model, &geometry, &noise, &data);
    correlated.set_base(&vec![0.0; point.len()]);
    correlated.set_free(&PAPER_ORDER, None);
    check_jacobian(&mut correlated, &point, &steps);
    let mut independent = RigProblem::new(&model, &geometry, &[NOISE, 2.0 * NOISE], &data);
    independent.set_base(&vec![0.0; point.len()]);
    independent.set_free(&PAPER_ORDER, None);
    let m = correlated.num_residuals();
    let (mut r, mut r0) = (vec![0.0; m], vec![0.0; m]);
    assert!(correlated.evaluate(&point, &mut r, None));
    assert!(independent.evaluate(&point, &mut r0, None));
    let positions = data.len();
    for (i, n) in noise.iter().enumerate() {
        let (_, gamma) = n.whitening(positions);
        assert!(gamma > 0.1, "{gamma}");
        for c in 0..3 {
            let row = |k: usize| correlated.residual_index(k, i) + c;
            let mean = (0..positions).map(|k| r0[row(k)]).sum::<f64>() / positions as f64;
            for k in 0..positions {
                let expected = r0[row(k)] - gamma * mean;
                assert!((r[row(k)] - expected).abs() <= 1e-9 * expected.abs().max(1.0));
            }
        }
    }

    // The gauge-fixed map (e_mag held, last scale eliminated) around the same point.
    problem.set_base(&point);
    problem.set_free(&PAPER_ORDER, Some(ScaleGauge::MeanScale));
    let n = problem.num_params();
    assert_eq!(
        n,
        point.len() - 4 - 6,
        "every parameter but e_mag, one scale and the fields"
    );
    let steps_y = vec![1e-7; n];
    check_jacobian(&mut problem, &vec![0.0; n], &steps_y);

    // One group at a time (each stage's problem).
    for group in PAPER_ORDER {
        problem.set_free(&[group], None);
        let n = problem.num_params();
        let h = if matches!(group, ParamGroup::MagnetOffset | ParamGroup::SensorOffset) {
            1e-7
        } else {
            1e-6
        };
        check_jacobian(&mut problem, &vec![0.0; n], &vec![h; n]);
    }
}

#[test]
fn right_jacobian_matches_differences_of_the_rotation() {
    let v = Vector3::new(0.3, -1.1, 0.7);
    for w in [
        Vector3::new(1e-9, -2e-9, 1e-9),
        Vector3::new(2e-5, 1e-5, -3e-5),
        Vector3::new(0.01, -0.02, 0.03),
        Vector3::new(0.8, -0.4, 1.2),
    ] {
        let analytic = -magtrack_rig_calibration::exp_rotation(&w)
            * Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
            * magtrack_rig_calibration::right_jacobian(&w);
        let h = 1e-6;
        for j in 0..3 {
            let mut wp = w;
            let mut wm = w;
            wp[j] += h;
            wm[j] -= h;
            let numeric = (magtrack_rig_calibration::exp_rotation(&wp) * v
                - magtrack_rig_calibration::exp_rotation(&wm) * v)
                / (2.0 * h);
            let diff = (numeric - analytic.column(j)).norm();
            assert!(diff <= 1e-8 * v.norm(), "w = {w:?}, column {j}: {diff:e}");
        }
    }
}

/// The calibration of `data` on the two-sensor `geometry` with the test's noise.
fn calibrate(
    model: &Dipole,
    geometry: &Geometry,
    data: &[PegMeasurement],
    options: &CalibrationOptions,
) -> RigCalibration {
    calibrate_rig_with(model, geometry, &ids(), &[NOISE; 2], data, options).unwrap()
}

// ---------------------------------------------------------------------------------------------
// Recovery

#[test]
fn noise_free_data_recovers_the_injected_errors() {
    let geometry = nominal(1.04);
    let truth = table1_truth(1.0);
    let data = simulate(&truth, &geometry, &two_layers(), 0.0, 1);
    let model = Dipole::with_moment(1.04);
    for schedule in [Schedule::Staged, Schedule::Joint] {
        let c = calibrate(&model, &geometry, &data, &options(schedule));
        let e = recovery_errors(&c, &truth);
        println!("noise-free, {schedule:?}: {e:?}, cost {:e}", c.cost);
        assert!(c.converged, "{}", c.table());
        assert!(c.warnings.is_empty(), "{}", c.table());
        assert!(e.within(1e-6, 1e-6, 1e-9, 1e-9), "{e:?}\n{}", c.table());
        assert!(c.cost < 1e-12, "{}", c.table());
        assert_eq!(c.magnet_offset, [0.0; 3]);
    }
}

#[test]
fn noisy_data_recovers_the_table1_errors_within_tolerance() {
    let geometry = nominal(1.04);
    let truth = table1_truth(1.0);
    let model = Dipole::with_moment(1.04);
    for (label, positions) in [
        ("one layer (8 cm)", grid(&[8.0 * CM])),
        ("two layers (8, 14 cm)", two_layers()),
    ] {
        let mut worst: Option<Errors> = None;
        for seed in 1..=5 {
            let data = simulate(&truth, &geometry, &positions, NOISE, seed);
            let start = Instant::now();
            let c = calibrate_rig(&model, &geometry, &ids(), &[NOISE; 2], &data).unwrap();
            let elapsed = start.elapsed();
            let e = recovery_errors(&c, &truth);
            if seed == 1 {
                println!(
                    "{label}: {:.1} ms\n{}",
                    elapsed.as_secs_f64() * 1e3,
                    c.table()
                );
            }
            println!("{label}, seed {seed}: {e:?}");
            assert!(c.converged && c.warnings.is_empty(), "{}", c.table());
            assert!(e.acceptable(), "{label}, seed {seed}: {e:?}\n{}", c.table());
            // The reduced chi-square of a correct noise model: 1 with standard deviation
            // sqrt(2 / dof); 4 of them over 10 calibrations.
            let sd = (2.0 / c.dof as f64).sqrt();
            assert!(
                (c.reduced_chi_square() - 1.0).abs() < 4.0 * sd,
                "{}",
                c.table()
            );
            // Errors are consistent with the reported 1-sigma (5 sigma, every sensor offset).
            for (s, t) in c.sensors.iter().zip(&truth.sensors) {
                let expected = t.offset - truth.magnet_offset;
                for a in 0..3 {
                    let err = (s.position_offset[a] - expected[a]).abs();
                    assert!(err < 5.0 * s.position_offset_sigma[a], "{}", c.table());
                }
            }
            worst = Some(match worst {
                None => e,
                Some(w) => Errors {
                    offset_mm: w.offset_mm.max(e.offset_mm),
                    rotation_deg: w.rotation_deg.max(e.rotation_deg),
                    direction_deg: w.direction_deg.max(e.direction_deg),
                    scale: w.scale.max(e.scale),
                    strength: w.strength.max(e.strength),
                },
            });
        }
        println!("{label}, worst of 5 seeds: {:?}", worst.unwrap());
    }
}

#[test]
fn a_single_sensor_rig_is_calibrated_too() {
    let mut geometry = nominal(1.04);
    geometry.sensors.truncate(1);
    let mut truth = table1_truth(1.0);
    truth.sensors.truncate(1);
    let data = simulate(&truth, &geometry, &two_layers(), 0.0, 1);
    let model = Dipole::with_moment(1.04);
    let c = calibrate_rig(&model, &geometry, &ids()[..1], &[NOISE], &data).unwrap();
    let e = recovery_errors(&c, &truth);
    assert_eq!(c.parameters, 6 + 9 - 4);
    assert!(c.converged && c.warnings.is_empty(), "{}", c.table());
    assert!(e.within(1e-6, 1e-6, 1e-9, 1e-9), "{e:?}\n{}", c.table());
}

#[test]
fn nominal_strength_gauge_reports_absolute_scales() {
    let geometry = nominal(1.04);
    let truth = table1_truth(1.0);
    let data = simulate(&truth, &geometry, &two_layers(), 0.0, 1);
    let model = Dipole::with_moment(1.04);
    let c = calibrate(
        &model,
        &geometry,
        &data,
        &CalibrationOptions {
            scale_gauge: ScaleGauge::NominalStrength,
            ..CalibrationOptions::default()
        },
    );
    // The nominal strength is the true one here, so the scales are the true ones.
    assert_eq!(c.strength, 1.04);
    assert_eq!(c.strength_sigma, 0.0);
    for (s, t) in c.sensors.iter().zip(&truth.sensors) {
        for a in 0..3 {
            assert!((s.scale[a] - t.scale[a]).abs() < 1e-9, "{}", c.table());
        }
    }
}

/// Does the seed study's staged schedule converge where one joint solve from zero errors does
/// not? Table 1 errors scaled up, wrong nominal strengths, large mount rotations. The claims of
/// docs/calibration.md, held here: over these 25 cases no case where the staged schedule
/// converges and the joint solve does not, and one the other way (sensor two rolled 90 deg).
///
/// A case converges when the calibration says so and recovers every quantity within
/// [`Errors::TOLERANCES`]. So that the verdicts do not hang on the noise draw, every recovered
/// quantity of every case must be more than 5 sigma away from its tolerance (the sigma of the
/// Table 1 case, each case's data having the same noise and positions).
#[test]
fn staged_against_joint_from_zero() {
    let geometry_for = |strength: f64| nominal(strength);
    let positions = two_layers();
    let model = Dipole::with_moment(1.04);
    let mut cases: Vec<(String, Truth, f64)> = Vec::new();
    for f in [1.0, 3.0, 10.0, 20.0, 40.0] {
        cases.push((format!("Table 1 x {f}"), table1_truth(f), 1.04));
    }
    for nominal_strength in [0.52, 2.08, 0.104, 10.4] {
        cases.push((
            format!("Table 1, nominal m = {nominal_strength}"),
            table1_truth(1.0),
            nominal_strength,
        ));
    }
    for (roll, pitch, yaw) in [
        (0.0, 0.0, 30.0),
        (0.0, 0.0, 90.0),
        (20.0, -20.0, 20.0),
        (0.0, 0.0, 180.0),
        (90.0, 0.0, 0.0),
    ] {
        let mut t = table1_truth(1.0);
        t.sensors[1].rotation = euler_deg(roll, pitch, yaw) * t.sensors[1].rotation;
        cases.push((
            format!("sensor two mounted off by ({roll}, {pitch}, {yaw}) deg"),
            t,
            1.04,
        ));
    }
    for tilt in [20.0, 45.0, 70.0] {
        let mut t = table1_truth(1.0);
        t.direction = euler_deg(tilt, 0.0, 0.0) * Vector3::z();
        cases.push((format!("magnet direction off by {tilt} deg"), t, 1.04));
    }
    for offset in [5.0, 10.0] {
        let mut t = table1_truth(1.0);
        t.magnet_offset = Vector3::new(offset, -offset, offset) * MM;
        cases.push((format!("magnet offset {offset} mm per axis"), t, 1.04));
    }
    for offset in [10.0, 25.4] {
        let mut t = table1_truth(1.0);
        for s in &mut t.sensors {
            s.offset += Vector3::new(offset, offset, 0.0) * MM;
        }
        cases.push((format!("sensor board {offset} mm off in x and y"), t, 1.04));
    }
    for scale in [[1.0, 0.5, 1.0], [1.0, 2.0, 1.0], [1.0, -1.0, 1.0]] {
        let mut t = table1_truth(1.0);
        t.sensors[0].scale = Vector3::from(scale);
        cases.push((format!("sensor one scale {scale:?}"), t, 1.04));
    }
    {
        let mut t = table1_truth(10.0);
        t.sensors[1].rotation = euler_deg(0.0, 0.0, 30.0) * t.sensors[1].rotation;
        cases.push((
            "Table 1 x 10, sensor two yaw +30 deg, nominal m = 0.52".into(),
            t,
            0.52,
        ));
    }
    assert_eq!(cases.len(), 25, "docs/calibration.md counts the cases");
    let noise_sigma = {
        let data = simulate(&cases[0].1, &geometry_for(1.04), &positions, NOISE, 7);
        let c = calibrate_rig(&model, &geometry_for(1.04), &ids(), &[NOISE; 2], &data).unwrap();
        largest_sigma(&c)
    };
    println!("1-sigma (mm, deg, deg, 1, 1): {noise_sigma:?}");
    println!("case | staged: ok, cost, iterations | joint: ok, cost, iterations");
    let mut staged_only = Vec::new();
    let mut joint_only = Vec::new();
    for (label, truth, strength) in &cases {
        let geometry = geometry_for(*strength);
        let data = simulate(truth, &geometry, &positions, NOISE, 7);
        let mut outcome = Vec::new();
        for schedule in [Schedule::Staged, Schedule::Joint] {
            let c = calibrate(&model, &geometry, &data, &options(schedule));
            let e = recovery_errors(&c, truth);
            let iterations: u32 = c.stages.iter().map(|s| s.iterations).sum();
            let ok = e.acceptable() && c.converged;
            for ((value, tolerance), sigma) in
                e.values().iter().zip(Errors::TOLERANCES).zip(noise_sigma)
            {
                assert!(
                    (value - tolerance).abs() > 5.0 * sigma,
                    "{label}, {schedule:?}: error {value:e} within 5 sigma ({sigma:e}) of the \
                     tolerance {tolerance:e}: the verdict depends on the noise draw"
                );
            }
            // A failed calibration is never silent.
            assert!(
                ok || !c.warnings.is_empty(),
                "{label}, {schedule:?}: wrong without a warning\n{}",
                c.table()
            );
            outcome.push((ok, c.cost, iterations, e, c.termination.clone()));
        }
        println!(
            "{label} | {} {:.1} {} {} | {} {:.1} {} {}",
            outcome[0].0,
            outcome[0].1,
            outcome[0].2,
            outcome[0].4,
            outcome[1].0,
            outcome[1].1,
            outcome[1].2,
            outcome[1].4
        );
        if !outcome[0].0 || !outcome[1].0 {
            println!(
                "    staged {:?}\n    joint  {:?}",
                outcome[0].3, outcome[1].3
            );
        }
        if outcome[0].0 && !outcome[1].0 {
            staged_only.push(label.clone());
        }
        if !outcome[0].0 && outcome[1].0 {
            joint_only.push(label.clone());
        }
        if label == "Table 1 x 1" {
            assert!(
                outcome[0].0 && outcome[1].0,
                "both schedules at Table 1 magnitudes"
            );
        }
    }
    // Model error as on a real peg board: the data from the seed magnet's finite cylinder
    // (19.05 mm x 3.175 mm, dipoles spread over its volume), the fit with the point dipole.
    for f in [1.0, 10.0] {
        let truth = table1_truth(f);
        let geometry = geometry_for(1.04);
        let mut data = simulate(&truth, &geometry, &positions, 0.0, 7);
        let cylinder = simulate_cylinder(&truth, &geometry, &positions, NOISE, 7);
        data.clone_from(&cylinder);
        let mut costs = Vec::new();
        for schedule in [Schedule::Staged, Schedule::Joint] {
            let c = calibrate(&model, &geometry, &data, &options(schedule));
            let e = recovery_errors(&c, &truth);
            println!(
                "cylinder data, Table 1 x {f}, {schedule:?}: cost {:.1}, {} warning(s), {e:?}",
                c.cost,
                c.warnings.len()
            );
            assert!(!c.warnings.is_empty(), "a model misfit is reported");
            costs.push(c.cost);
        }
        if (costs[0] - costs[1]).abs() > 1e-6 * costs[0] {
            println!("    the two schedules end in different minima");
        }
    }
    println!("staged converges, joint does not: {staged_only:?}");
    println!("joint converges, staged does not: {joint_only:?}");
    assert!(staged_only.is_empty(), "{staged_only:?}");
    assert_eq!(joint_only, ["sensor two mounted off by (90, 0, 0) deg"]);
}

// ---------------------------------------------------------------------------------------------
// The solver

/// The largest difference between two calibrations' values, relative to the first's 1-sigma.
fn gap_in_sigma(a: &RigCalibration, b: &RigCalibration) -> f64 {
    let mut gap = (a.strength - b.strength).abs() / a.strength_sigma;
    for (s, t) in a.sensors.iter().zip(&b.sensors) {
        for k in 0..3 {
            gap = gap
                .max(
                    (s.position_offset[k] - t.position_offset[k]).abs()
                        / s.position_offset_sigma[k],
                )
                .max((s.scale[k] - t.scale[k]).abs() / s.scale_sigma[k]);
        }
    }
    gap
}

#[test]
fn the_default_solver_is_the_seed_studys_levenberg_marquardt() {
    let (geometry, data) = table1_data(&two_layers(), NOISE);
    let model = Dipole::with_moment(1.04);
    let default = calibrate_rig(&model, &geometry, &ids(), &[NOISE; 2], &data).unwrap();
    let noise = [ReadingNoise::independent(NOISE); 2];
    let options = CalibrationOptions::default();
    let solver = seed_solver(options.max_iterations);
    assert_eq!(solver.lambda0, 0.01);
    let chosen =
        calibrate_rig_with_solver(&model, &geometry, &ids(), &noise, &data, &options, &solver)
            .unwrap();
    assert_eq!(default.to_toml().unwrap(), chosen.to_toml().unwrap());
    // The solver given is the one used: one iteration per solve cannot reach the minimum.
    let short = calibrate_rig_with_solver(
        &model,
        &geometry,
        &ids(),
        &noise,
        &data,
        &options,
        &seed_solver(1),
    )
    .unwrap();
    assert!(!short.converged, "{}", short.table());
    assert!(
        short.stages.iter().skip(1).all(|s| s.iterations <= 1),
        "{}",
        short.table()
    );
    assert!(
        short
            .warnings
            .iter()
            .any(|w| w.contains("the joint solve ended with")),
        "{:?}",
        short.warnings
    );
}

#[test]
fn gauss_newton_calibrates_from_the_staged_starts_too() {
    let geometry = nominal(1.04);
    let truth = table1_truth(1.0);
    let model = Dipole::with_moment(1.04);
    let noise = [ReadingNoise::independent(NOISE); 2];
    let gauss_newton = GaussNewton::default();
    // Noise-free: the injected errors, to the same tolerances as Levenberg-Marquardt's.
    let data = simulate(&truth, &geometry, &two_layers(), 0.0, 1);
    let c = calibrate_rig_with_solver(
        &model,
        &geometry,
        &ids(),
        &noise,
        &data,
        &options(Schedule::Staged),
        &gauss_newton,
    )
    .unwrap();
    let e = recovery_errors(&c, &truth);
    println!(
        "noise-free, Gauss-Newton: {e:?}, cost {:e}\n{}",
        c.cost,
        c.table()
    );
    assert!(c.converged && c.warnings.is_empty(), "{}", c.table());
    assert!(e.within(1e-6, 1e-6, 1e-9, 1e-9), "{e:?}\n{}", c.table());
    assert!(c.cost < 1e-12, "{}", c.table());
    // Noisy: within the Table 1 tolerances, and at Levenberg-Marquardt's minimum.
    for seed in 1..=3 {
        let data = simulate(&truth, &geometry, &two_layers(), NOISE, seed);
        let gn = calibrate_rig_with_solver(
            &model,
            &geometry,
            &ids(),
            &noise,
            &data,
            &CalibrationOptions::default(),
            &gauss_newton,
        )
        .unwrap();
        let lm = calibrate_rig(&model, &geometry, &ids(), &[NOISE; 2], &data).unwrap();
        let e = recovery_errors(&gn, &truth);
        println!("seed {seed}, Gauss-Newton: {e:?}");
        assert!(gn.converged && gn.warnings.is_empty(), "{}", gn.table());
        assert!(e.acceptable(), "seed {seed}: {e:?}\n{}", gn.table());
        let gap = gap_in_sigma(&lm, &gn);
        assert!(
            gap < 1e-3,
            "seed {seed}: {gap} sigma from LM\n{}\n{}",
            lm.table(),
            gn.table()
        );
        assert!(
            (gn.cost - lm.cost).abs() <= 1e-6 * lm.cost,
            "{} vs {}",
            gn.cost,
            lm.cost
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Degenerate input and identifiability

fn table1_data(positions: &[Vector3<f64>], noise: f64) -> (Geometry, Vec<PegMeasurement>) {
    let geometry = nominal(1.04);
    let data = simulate(&table1_truth(1.0), &geometry, positions, noise, 3);
    (geometry, data)
}

#[test]
fn too_few_positions_is_an_error() {
    let (geometry, data) = table1_data(&grid(&[8.0 * CM])[..3], NOISE);
    let model = Dipole::with_moment(1.04);
    let err = calibrate_rig(&model, &geometry, &ids(), &[NOISE; 2], &data).unwrap_err();
    assert!(
        matches!(
            err,
            RigCalibrationError::TooFewMeasurements {
                residuals: 18,
                parameters: 20,
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("18 residuals"), "{err}");
}

#[test]
fn collinear_positions_name_the_undetermined_rotation() {
    let line: Vec<Vector3<f64>> = (0..40)
        .map(|i| Vector3::new(-0.1 + 0.2 * i as f64 / 39.0, 0.03, 8.0 * CM))
        .collect();
    let (geometry, data) = table1_data(&line, NOISE);
    let model = Dipole::with_moment(1.04);
    let c = calibrate_rig(&model, &geometry, &ids(), &[NOISE; 2], &data).unwrap();
    println!("{}", c.table());
    let all = c.warnings.join("\n");
    assert!(all.contains("lie on one line"), "{all}");
    assert!(all.contains("not determined by the data"), "{all}");
    assert!(all.contains("rotation"), "{all}");
    assert!(all.contains("poorly determined"), "{all}");
    // The undetermined parameters carry an infinite 1-sigma, never a confident wrong value.
    assert!(c
        .sensors
        .iter()
        .any(|s| s.rotation_vector_sigma.iter().any(|v| v.is_infinite())));
}

#[test]
fn without_the_gauge_the_analysis_names_the_gauge_freedoms() {
    let (geometry, data) = table1_data(&two_layers(), 0.0);
    let model = Dipole::with_moment(1.04);
    let c = calibrate(
        &model,
        &geometry,
        &data,
        &CalibrationOptions {
            apply_gauge: false,
            ..CalibrationOptions::default()
        },
    );
    println!("{}", c.table());
    let null: Vec<&String> = c
        .warnings
        .iter()
        .filter(|w| w.contains("not determined by the data"))
        .collect();
    // Three translations (e_mag with every e_i) and the common scale (m with every s_i).
    assert_eq!(null.len(), 4, "{:#?}", c.warnings);
    let joined = null
        .iter()
        .map(|s| s.as_str())
        .collect::<Vec<_>>()
        .join("\n");
    for name in [
        "magnet offset",
        "sensor one offset",
        "sensor two offset",
        "magnet strength m",
        "sensor one scale",
        "sensor two scale",
    ] {
        assert!(joined.contains(name), "{name} missing in\n{joined}");
    }
    assert!(!joined.contains("rotation"), "{joined}");
    assert!(c.magnet_offset_sigma.iter().all(|s| s.is_infinite()));
    assert!(c.strength_sigma.is_infinite());
}

#[test]
fn a_nan_or_saturated_reading_names_position_and_sensor() {
    let (geometry, mut data) = table1_data(&two_layers(), NOISE);
    let model = Dipole::with_moment(1.04);
    let good = data[7].readings[1];
    data[7].readings[1].y = f64::NAN;
    let err = calibrate_rig(&model, &geometry, &ids(), &[NOISE; 2], &data).unwrap_err();
    assert!(
        matches!(&err, RigCalibrationError::NonFinite { position: 7, sensor, .. } if sensor == "two"),
        "{err}"
    );
    assert!(
        err.to_string().contains("position 7, sensor \"two\""),
        "{err}"
    );

    data[7].readings[1] = good;
    data[3].readings[0].z = 6e-4;
    let err = calibrate_rig(&model, &geometry, &ids(), &[NOISE; 2], &data).unwrap_err();
    assert!(
        matches!(&err, RigCalibrationError::Saturated { position: 3, sensor, axis: 2, .. } if sensor == "one"),
        "{err}"
    );
    println!("{err}");

    // Shapes and sigma.
    let err = calibrate_rig(&model, &geometry, &ids(), &[NOISE], &data).unwrap_err();
    assert!(matches!(err, RigCalibrationError::Shape { .. }), "{err}");
    data[3].readings[0].z = 0.0;
    let err = calibrate_rig(&model, &geometry, &ids(), &[NOISE, 0.0], &data).unwrap_err();
    assert!(matches!(err, RigCalibrationError::Sigma { .. }), "{err}");
    let noise = [
        ReadingNoise::independent(NOISE),
        ReadingNoise {
            position: NOISE,
            background: -NOISE,
        },
    ];
    let err = calibrate_rig_with_noise(
        &model,
        &geometry,
        &ids(),
        &noise,
        &data,
        &CalibrationOptions::default(),
    )
    .unwrap_err();
    assert!(
        matches!(&err, RigCalibrationError::BackgroundSigma { sensor, .. } if sensor == "two"),
        "{err}"
    );
    data[5].readings.pop();
    let err = calibrate_rig(&model, &geometry, &ids(), &[NOISE; 2], &data).unwrap_err();
    assert!(err.to_string().contains("readings of position 5"), "{err}");
}

#[test]
fn a_wrong_noise_model_is_reported_as_misfit() {
    let (geometry, data) = table1_data(&two_layers(), 10.0 * NOISE);
    let model = Dipole::with_moment(1.04);
    let c = calibrate_rig(&model, &geometry, &ids(), &[NOISE; 2], &data).unwrap();
    assert!(
        c.warnings
            .iter()
            .any(|w| w.contains("worse than the noise model")),
        "{}",
        c.table()
    );
}

// ---------------------------------------------------------------------------------------------
// The file and the calibrator

fn temp_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "magtrack-rig-calibration-{name}-{}",
        std::process::id()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[derive(serde::Deserialize)]
struct Stages {
    calibration: Vec<Box<dyn Calibrator>>,
}

#[test]
fn file_round_trip_and_calibrator_apply_the_calibration() {
    let geometry = nominal(1.04);
    let truth = table1_truth(1.0);
    let data = simulate(&truth, &geometry, &two_layers(), 0.0, 1);
    let model = Dipole::with_moment(1.04);
    let c = calibrate_rig(&model, &geometry, &ids(), &[NOISE; 2], &data).unwrap();
    let dir = temp_dir("roundtrip");
    let path = dir.join("rig-cal.toml");
    c.write_file(&path).unwrap();
    let back = RigCalibration::read_file(&path).unwrap();
    assert_eq!(back, c);
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.starts_with("# magtrack rig calibration"), "{text}");
    println!("{}", text.lines().take(80).collect::<Vec<_>>().join("\n"));

    let table = c.table();
    println!("{table}");
    for needle in [
        "position error x, y, z [mm]",
        "Euler angles roll, pitch, yaw [deg]",
        "scale factor x, y, z",
        "sensor one",
        "sensor two",
        "0, 0, 0 (gauge)",
        "±",
    ] {
        assert!(table.contains(needle), "{needle} in\n{table}");
    }

    // The calibrator, as a rig file's [[calibration]] would give it.
    let mut stages: Stages =
        toml::from_str("[[calibration]]\ntype = \"rig\"\nfile = \"rig-cal.toml\"\n").unwrap();
    let stage = &mut stages.calibration[0];
    assert!(stage.describe().contains("not loaded"));
    stage.prepare(&ids(), &dir).unwrap();
    assert!(
        stage.describe().contains("rig-cal.toml"),
        "{}",
        stage.describe()
    );
    let mut adjusted = geometry.clone();
    stage.adjust(&mut adjusted);
    for (i, s) in c.sensors.iter().enumerate() {
        assert_eq!(
            adjusted.sensors[i].position,
            geometry.sensors[i].position + Vector3::from(s.position_offset)
        );
        assert_eq!(
            adjusted.sensors[i].rotation,
            geometry.sensors[i].rotation * s.rotation_matrix()
        );
    }
    assert_eq!(adjusted.moment, c.moment());
    assert_eq!(adjusted.magnet_offset, Vector3::from(c.magnet_offset));

    // End to end: with the adjusted geometry and corrected readings the tracker's model
    // (R^T B at the sensor, magnet at mount + offset) reproduces every reading.
    let mut worst: f64 = 0.0;
    for m in &data {
        let state = MagnetState {
            position: m.magnet_position + adjusted.magnet_offset,
            moment: adjusted.moment,
        };
        for (i, pose) in adjusted.sensors.iter().enumerate() {
            let mut reading = m.readings[i];
            stage.correct(i, &mut reading);
            let predicted = pose.to_sensor(&model.field(&state, &pose.position));
            worst = worst.max((predicted - reading).norm() / reading.norm());
        }
    }
    assert!(worst < 1e-9, "relative misfit after calibration {worst:e}");

    // Unknown keys, unknown and missing sensors, a missing file.
    let err = toml::from_str::<Stages>(
        "[[calibration]]\ntype = \"rig\"\nfile = \"rig-cal.toml\"\nextra = 1\n",
    )
    .err()
    .unwrap();
    assert!(err.to_string().contains("extra"), "{err}");
    let mut stage = magtrack_rig_calibration::RigCalibrationStage::new("rig-cal.toml");
    let err = stage
        .prepare(&["one".to_string(), "three".to_string()], &dir)
        .unwrap_err();
    assert_eq!(err.key, "file");
    assert_eq!(err.value, "\"two\"");
    assert!(err.message.contains("not a sensor of this rig"), "{err:?}");
    let err = stage
        .prepare(
            &["one".to_string(), "two".to_string(), "three".to_string()],
            &dir,
        )
        .unwrap_err();
    assert_eq!(err.value, "\"three\"");
    let mut missing = magtrack_rig_calibration::RigCalibrationStage::new("nope.toml");
    let err = missing.prepare(&ids(), &dir).unwrap_err();
    assert_eq!(err.key, "file");
    assert!(err.value.contains("nope.toml"), "{err:?}");

    // A file whose rotation is not a rotation is refused.
    let mut bad = c.clone();
    bad.sensors[0].rotation[0][0] = 2.0;
    bad.write_file(&dir.join("broken.toml")).unwrap();
    let err = RigCalibration::read_file(&dir.join("broken.toml")).unwrap_err();
    assert!(err.to_string().contains("not a proper rotation"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_calibration_that_did_not_converge_is_refused() {
    let geometry = nominal(1.04);
    let data = simulate(&table1_truth(1.0), &geometry, &two_layers(), 0.0, 1);
    let model = Dipole::with_moment(1.04);
    let mut c = calibrate_rig(&model, &geometry, &ids(), &[NOISE; 2], &data).unwrap();
    c.converged = false;
    c.termination = "max_iterations".into();
    c.strength_sigma = f64::INFINITY;
    let dir = temp_dir("unconverged");
    let path = dir.join("rig-cal.toml");
    c.write_file(&path).unwrap();
    let err = RigCalibration::read_file(&path).unwrap_err().to_string();
    for needle in ["rig-cal.toml", "`converged` = false", "max_iterations"] {
        assert!(err.contains(needle), "{needle} in {err}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_calibrator_is_in_the_catalog() {
    let found = magtrack_core::catalog::plugins()
        .into_iter()
        .any(|p| p.kind == magtrack_core::PluginKind::Calibrator && p.name == "rig");
    assert!(found);
}

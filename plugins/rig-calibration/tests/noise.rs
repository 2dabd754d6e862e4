//! The noise model of peg-board readings, and whether the calibration's chi-square and 1-sigma
//! are honest on the data the simulator emits.
//!
//! * A Monte Carlo of averaged quantised readings against [`quantised_mean_variance`].
//! * The whitening of a common (background) error against the covariance it inverts.
//! * Peg-board data from `magtrack_sim::calibration_data::pegboard` (the seed study's procedure:
//!   10 s of background, 4 s per position at 125 Hz, 10 x 10 positions in two layers) for a rig
//!   with the study's Table 1 errors, 1 mG white noise and 3 mG resolution: over many seeds the
//!   reduced chi-square lies in its statistical band around 1 and the standardised errors
//!   (estimate - truth) / 1-sigma have mean square 1 within theirs. The same checks reject the
//!   old noise model (the sensor's sigma over sqrt(samples), all independent).

use magtrack_core::{Geometry, NoiseModel, Rig};
use magtrack_rig_calibration::noise::{quantisation_floor, quantised_mean_variance};
use magtrack_rig_calibration::{
    calibrate_rig_with_noise, CalibrationOptions, PegMeasurement, ReadingNoise, RigCalibration,
};
use magtrack_sim::calibration_data::pegboard;
use magtrack_sim::ErrorModel;
use nalgebra::{DMatrix, Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::path::Path;

const MG: f64 = 1e-7;

/// Mean and standard error of the mean of `values`.
fn mean_and_error(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, (var / n).sqrt())
}

/// Squared errors of the mean of `n` quantised readings of constants with a uniformly
/// distributed sub-step part, `trials` of them.
fn squared_errors(white: f64, q: f64, n: usize, trials: usize, rng: &mut ChaCha8Rng) -> Vec<f64> {
    (0..trials)
        .map(|_| {
            let x = q * (1234.0 + rng.random::<f64>());
            let sum: f64 = (0..n)
                .map(|_| {
                    let e: f64 = rng.sample(StandardNormal);
                    ((x + white * e) / q).round() * q
                })
                .sum();
            (sum / n as f64 - x).powi(2)
        })
        .collect()
}

#[test]
fn averaged_quantised_readings_match_the_noise_model() {
    let q = 3.0 * MG;
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for ratio in [0.0, 0.05, 0.1, 0.2, 1.0 / 3.0, 0.5, 1.0] {
        let white = ratio * q;
        for n in [1, 20, 500] {
            let trials = if n == 500 { 3000 } else { 20000 };
            let (mse, se) = mean_and_error(&squared_errors(white, q, n, trials, &mut rng));
            let model = quantised_mean_variance(white, q, n);
            // The estimate's own standard error, from the sample: 4.5 sigma over 21 cases.
            assert!(
                (mse - model).abs() < 4.5 * se,
                "r = {ratio:.3}, n = {n}: Monte Carlo {:.4e} ± {:.1e} mG^2, model {:.4e}",
                mse / MG / MG,
                se / MG / MG,
                model / MG / MG
            );
            // Negative control: quantisation as independent noise of variance q^2 / 12, which
            // averaging would shrink as 1 / n, is wrong wherever the noise does not dither.
            let naive = (white * white + q * q / 12.0) / n as f64;
            if n == 500 && ratio <= 1.0 / 3.0 {
                assert!(
                    (mse - naive) > 10.0 * se,
                    "r = {ratio:.3}: the naive model {naive:e} should be rejected ({mse:e})"
                );
            }
            println!(
                "r = {ratio:.3}, n = {n:3}: rms of the mean {:.4} mG (model {:.4}, naive {:.4})",
                mse.sqrt() / MG,
                model.sqrt() / MG,
                naive.sqrt() / MG
            );
        }
    }
    // The closed form below r = 0.1 joins the series above it, and the limits hold.
    let below = quantisation_floor(0.1 - 1e-12);
    let above = quantisation_floor(0.1 + 1e-12);
    assert!((below - above).abs() < 1e-9, "{below} {above}");
    assert_eq!(quantisation_floor(0.0), 1.0);
    let dithered = 6.0 / std::f64::consts::PI.powi(2) * (-4.0 * std::f64::consts::PI.powi(2)).exp();
    assert!((quantisation_floor(1.0) / dithered - 1.0).abs() < 1e-12);
    assert_eq!(quantised_mean_variance(2.0 * MG, 0.0, 4), MG * MG);
}

#[test]
fn the_whitening_inverts_the_common_error_covariance() {
    let noise = ReadingNoise {
        position: 0.1 * MG,
        background: 0.08 * MG,
    };
    for rows in [1, 2, 7, 200] {
        let (w, gamma) = noise.whitening(rows);
        let ones = DMatrix::from_element(rows, rows, 1.0);
        let c = DMatrix::identity(rows, rows) * noise.position.powi(2)
            + &ones * noise.background.powi(2);
        let whiten = (DMatrix::identity(rows, rows) - &ones * (gamma / rows as f64)) * w;
        let identity = &whiten * c * whiten.transpose();
        assert!(
            (identity - DMatrix::identity(rows, rows)).amax() < 1e-12,
            "{rows} rows"
        );
    }
    assert_eq!(ReadingNoise::independent(MG).whitening(50), (1.0 / MG, 0.0));
}

// ---------------------------------------------------------------------------------------------
// Peg-board data from the simulator

/// The seed study's two sensors 4 cm apart with its Table 1 errors (sensor scale as the gain of
/// the z axis), a bias the background subtraction removes, an Earth-like background, 1 mG white
/// noise and 3 mG resolution.
const RIG: &str = r#"
name = "table-1"

[[magnets]]
position = ["0 cm", "0 cm", "20 cm"]
direction = [0, 0, 1]
[magnets.model]
type = "dipole"
remanence = "1.45 T"
diameter = "0.75 in"
height = "0.125 in"

[[sensors]]
id = "one"
position = ["-2 cm", "0 cm", "0 cm"]
noise = { white = "1 mG", resolution = "3 mG" }
driver = { type = "simulated", scale = [1.0, 1.0, 1.02], bias = ["20 mG", "-10 mG", "5 mG"], position_error = ["-0.47 mm", "-0.08 mm", "0.56 mm"], rotation_error = ["-0.08 deg", "0.33 deg", "-0.07 deg"] }

[[sensors]]
id = "two"
position = ["2 cm", "0 cm", "0 cm"]
noise = { white = "1 mG", resolution = "3 mG" }
driver = { type = "simulated", scale = [1.0, 1.0, 1.02], bias = ["-15 mG", "8 mG", "12 mG"], position_error = ["-0.32 mm", "-0.30 mm", "0.61 mm"], rotation_error = ["-0.03 deg", "0.34 deg", "-0.07 deg"] }

[solver]
type = "levenberg-marquardt"

[simulation]
magnet_position_error = ["0.003 mm", "0 mm", "0.003 mm"]
magnet_rotation_error = ["-1.5 deg", "-0.17 deg", "0.008 deg"]
background_field = ["150 mG", "-40 mG", "-526 mG"]

[tracking.volume]
min = ["-15 cm", "-15 cm", "5 cm"]
max = ["15 cm", "15 cm", "35 cm"]
"#;

fn rig() -> Rig {
    // The rig's plugins are linked only when referenced.
    let _ = std::hint::black_box(magtrack_dipole::dipole_field as fn(_, _) -> _);
    let _ = std::hint::black_box(magtrack_simulated::Simulated::default());
    Rig::parse(RIG, Path::new("table-1.toml")).unwrap()
}

/// One seed's data: the rows and the samples in each position's and the background's mean.
///
/// With 1 mG of white noise on a 3 mG step, most of a mean's quantisation error is fixed by
/// where in the step the field falls, the same in every seed of one rig: over seeds of one rig
/// it is a bias, not spread. What makes it an error of unknown sign is that nobody knows the
/// field to a fraction of a step, so each seed draws the background field anew (the rig's plus
/// up to 5 mG per axis), which moves every reading's place in the step.
fn peg_data(rig: &Rig, errors: &ErrorModel, seed: u64) -> (Vec<PegMeasurement>, usize, usize) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_add(1000));
    let mut errors = errors.clone();
    errors.background += Vector3::from_fn(|_, _| 5.0 * MG * (2.0 * rng.random::<f64>() - 1.0));
    let rows = pegboard(rig, &errors, 10, 2, 10.0, 4.0, seed);
    let counts = (rows[0].position_samples, rows[0].background_samples);
    let pegs = rows
        .into_iter()
        .map(|r| PegMeasurement {
            t_ns: None,
            axis: None,
            magnet_position: r.magnet_position,
            readings: r.fields,
        })
        .collect();
    (pegs, counts.0, counts.1)
}

/// (estimate - truth) / 1-sigma of every determined parameter, in the reported gauge (e_mag = 0,
/// mean scale = 1; the sensor's correcting scale is 1 / its gain): per sensor offset (3),
/// rotation vector (3) and scale (3), then the strength and the direction's x and y.
fn standardised_errors(c: &RigCalibration, rig: &Rig, errors: &ErrorModel) -> Vec<f64> {
    let corrections: Vec<Vector3<f64>> = errors
        .sensors
        .iter()
        .map(|s| s.scale.map(|g| 1.0 / g))
        .collect();
    let mean_scale =
        corrections.iter().map(|s| s.sum()).sum::<f64>() / (3 * corrections.len()) as f64;
    let mut z = Vec::new();
    for ((s, truth), correction) in c.sensors.iter().zip(&errors.sensors).zip(&corrections) {
        let offset = truth.position_offset - errors.magnet_position;
        let rotation = Rotation3::from_matrix_unchecked(truth.rotation_offset).scaled_axis();
        for a in 0..3 {
            z.push((s.position_offset[a] - offset[a]) / s.position_offset_sigma[a]);
            z.push((s.rotation_vector[a] - rotation[a]) / s.rotation_vector_sigma[a]);
            z.push((s.scale[a] - correction[a] / mean_scale) / s.scale_sigma[a]);
        }
    }
    z.push((c.strength - rig.magnets[0].strength / mean_scale) / c.strength_sigma);
    let direction = errors.magnet_rotation * rig.magnets[0].direction;
    for a in 0..2 {
        z.push((c.direction[a] - direction[a]) / c.direction_sigma[a]);
    }
    z
}

/// What the calibrations of many seeds say about a noise model.
struct Honesty {
    /// Per seed: chi-square / dof.
    reduced: Vec<f64>,
    dof: usize,
    /// Per seed: the mean of the squared standardised errors.
    mean_square: Vec<f64>,
    parameters: usize,
}

impl Honesty {
    /// The mean square of the standardised errors and its standard error (see
    /// [`Honesty::sigma_problem`]).
    fn mean_square_and_error(&self) -> (f64, f64) {
        let (mean, se) = mean_and_error(&self.mean_square);
        let floor = (2.0 / (self.mean_square.len() * self.parameters) as f64).sqrt();
        (mean, se.max(floor))
    }

    /// Every seed's reduced chi-square within 4 of its standard deviations sqrt(2 / dof) of 1,
    /// and their mean within 4 of its own, sqrt(2 / (dof seeds)).
    fn chi_square_problem(&self) -> Option<String> {
        let sd = (2.0 / self.dof as f64).sqrt();
        let seeds = self.reduced.len() as f64;
        let mean = self.reduced.iter().sum::<f64>() / seeds;
        if let Some((seed, r)) = self
            .reduced
            .iter()
            .enumerate()
            .find(|(_, r)| (*r - 1.0).abs() > 4.0 * sd)
        {
            return Some(format!(
                "seed {seed}: reduced chi-square {r:.3}, outside 1 ± 4 x {sd:.3}"
            ));
        }
        let sd_mean = sd / seeds.sqrt();
        if (mean - 1.0).abs() > 4.0 * sd_mean {
            return Some(format!(
                "mean reduced chi-square {mean:.4}, outside 1 ± 4 x {sd_mean:.4}"
            ));
        }
        None
    }

    /// The mean square of the standardised errors over seeds and parameters within 4 standard
    /// errors of 1. The errors of one seed are correlated, so the standard error comes from the
    /// spread of the seeds' mean squares (independent between seeds), and is never taken below
    /// the value for independent errors, sqrt(2 / (seeds parameters)).
    fn sigma_problem(&self) -> Option<String> {
        let (mean, se) = self.mean_square_and_error();
        ((mean - 1.0).abs() > 4.0 * se).then(|| {
            format!(
                "mean square of (estimate - truth) / sigma {mean:.3} (RMS {:.3}), outside \
                 1 ± 4 x {se:.3}",
                mean.sqrt()
            )
        })
    }
}

fn assess(
    rig: &Rig,
    errors: &ErrorModel,
    seeds: u64,
    noise_of: &dyn Fn(&NoiseModel, usize, usize) -> ReadingNoise,
) -> Honesty {
    let nominal = Geometry::of_rig(rig);
    let ids: Vec<String> = rig.sensors.iter().map(|s| s.id.clone()).collect();
    let mut honesty = Honesty {
        reduced: Vec::new(),
        dof: 0,
        mean_square: Vec::new(),
        parameters: 0,
    };
    for seed in 1..=seeds {
        let (pegs, n_position, n_background) = peg_data(rig, errors, seed);
        let noise: Vec<ReadingNoise> = rig
            .sensors
            .iter()
            .map(|s| noise_of(&s.noise, n_position, n_background))
            .collect();
        let c = calibrate_rig_with_noise(
            rig.magnets[0].model.as_ref(),
            &nominal,
            &ids,
            &noise,
            &pegs,
            &CalibrationOptions::default(),
        )
        .unwrap();
        assert!(c.converged, "{}", c.table());
        if seed == 1 {
            println!("{}", c.table());
        }
        let z = standardised_errors(&c, rig, errors);
        honesty.dof = c.dof;
        honesty.parameters = z.len();
        honesty.reduced.push(c.reduced_chi_square());
        honesty
            .mean_square
            .push(z.iter().map(|v| v * v).sum::<f64>() / z.len() as f64);
    }
    honesty
}

#[test]
fn chi_square_and_one_sigma_are_honest_on_simulated_pegboard_data() {
    let rig = rig();
    let errors = ErrorModel::from_rig(&rig);
    let seeds = 30;
    let honest = assess(&rig, &errors, seeds, &ReadingNoise::averaged);
    let (chi, _) = mean_and_error(&honest.reduced);
    let (ms, se) = honest.mean_square_and_error();
    let chi_band = 4.0 * (2.0 / (honest.dof as f64 * seeds as f64)).sqrt();
    println!(
        "noise model: mean reduced chi-square {chi:.4} (band 1 ± {chi_band:.4}, dof {}), RMS \
         standardised error {:.3} (band {:.3} to {:.3}) over {seeds} seeds x {} parameters",
        honest.dof,
        ms.sqrt(),
        (1.0 - 4.0 * se).max(0.0).sqrt(),
        (1.0 + 4.0 * se).sqrt(),
        honest.parameters
    );
    assert_eq!(honest.chi_square_problem(), None);
    assert_eq!(honest.sigma_problem(), None);

    // The old model: the sensor's sigma (quantisation as noise of variance q^2 / 12) over the
    // square root of the position's samples, every reading independent, the background ignored.
    let old = assess(&rig, &errors, seeds, &|noise, n, _| {
        ReadingNoise::independent(noise.sigma() / (n as f64).sqrt())
    });
    let (chi, _) = mean_and_error(&old.reduced);
    let (ms, _) = mean_and_error(&old.mean_square);
    println!(
        "old model: mean reduced chi-square {chi:.4}, RMS standardised error {:.3}",
        ms.sqrt()
    );
    assert!(old.chi_square_problem().is_some());
    assert!(old.sigma_problem().is_some());

    // Both parts of the new model, but the background's error taken as independent from row to
    // row: the chi-square looks fine or better (the fit absorbs part of a common offset), the
    // 1-sigma are too small, since a common error does not average down over the positions.
    let independent = assess(&rig, &errors, seeds, &|noise, n, n_background| {
        ReadingNoise::independent(ReadingNoise::averaged(noise, n, n_background).total())
    });
    let (chi, _) = mean_and_error(&independent.reduced);
    let (ms, _) = mean_and_error(&independent.mean_square);
    println!(
        "background as independent noise: mean reduced chi-square {chi:.4}, RMS standardised \
         error {:.3}",
        ms.sqrt()
    );
    assert!(independent.sigma_problem().is_some());
}

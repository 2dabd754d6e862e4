//! The noise analysis against closed forms and a simulated recording with known white noise,
//! quantisation and random-walk drift; tolerances from the estimators' own statistics.

use magtrack_core::sensor::NoiseModel;
use magtrack_core::{Calibrator, Geometry, SensorPose};
use magtrack_noise::allan_deviation::{octave_factors, overlapping_allan_deviation};
use magtrack_noise::analysis::analyse_axis;
use magtrack_noise::quantisation::Step;
use magtrack_noise::{analyse_sensor, NoiseFile, NoiseStage, MIN_SAMPLES};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Standard deviations a statistic may stray from its expectation: a false failure at 4 sd is
/// 6e-5 per check (and the seeds are fixed, so a pass is reproducible).
const Z: f64 = 4.0;

fn normal(rng: &mut ChaCha8Rng, sigma: f64, n: usize) -> Vec<f64> {
    let d = Normal::new(0.0, sigma).unwrap();
    (0..n).map(|_| d.sample(rng)).collect()
}

fn cumulative(steps: &[f64]) -> Vec<f64> {
    steps
        .iter()
        .scan(0.0, |sum, s| {
            *sum += s;
            Some(*sum)
        })
        .collect()
}

/// Mean of the Allan variance over `trials` realisations at each octave averaging factor, and
/// its standard error from the realisations' spread.
fn mean_allan_variance(
    trials: usize,
    mut realisation: impl FnMut() -> Vec<f64>,
) -> Vec<(usize, f64, f64)> {
    let mut per_factor: Vec<Vec<f64>> = Vec::new();
    for _ in 0..trials {
        let curve = overlapping_allan_deviation(&realisation(), 1.0);
        per_factor.resize(curve.len(), Vec::new());
        for (k, p) in curve.iter().enumerate() {
            per_factor[k].push(p.deviation * p.deviation);
        }
    }
    per_factor
        .iter()
        .enumerate()
        .map(|(k, v)| {
            let n = v.len() as f64;
            let mean = v.iter().sum::<f64>() / n;
            let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
            (1 << k, mean, (var / n).sqrt())
        })
        .collect()
}

#[test]
fn white_noise_allan_variance_is_sigma_squared_over_the_samples_averaged() {
    let sigma = 1e-7;
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let rows = mean_allan_variance(200, || normal(&mut rng, sigma, 4096));
    assert_eq!(rows.len(), octave_factors(4096).len());
    for (m, mean, se) in rows {
        let expected = sigma * sigma / m as f64;
        assert!(
            (mean - expected).abs() <= Z * se,
            "m = {m}: {mean:e} against {expected:e} (standard error {se:e})"
        );
        // The check has teeth: the standard error is a few % of the value, not tens.
        assert!(se < 0.1 * expected, "m = {m}: standard error {se:e}");
    }
}

#[test]
fn random_walk_allan_variance_grows_as_tau_over_three() {
    // y_k the sum of k steps of sd s: consecutive means over m differ by sum_j c_j e_j with
    // c_j = j up to m and 2m - j after, so sigma^2(m) = s^2 (2 m^2 + 1) / (6 m) -> s^2 m / 3.
    let s = 1e-9;
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let rows = mean_allan_variance(400, || cumulative(&normal(&mut rng, s, 4096)));
    for (m, mean, se) in rows {
        let m_f = m as f64;
        let expected = s * s * (2.0 * m_f * m_f + 1.0) / (6.0 * m_f);
        assert!(
            (mean - expected).abs() <= Z * se,
            "m = {m}: {mean:e} against {expected:e} (standard error {se:e})"
        );
        assert!(se < 0.15 * expected, "m = {m}: standard error {se:e}");
    }
}

/// A recording at rest: an Earth-like offset, white noise `sigma`, a random walk of step `walk`
/// per sample, read through a quantiser of step `q`. Returns the readings and their errors
/// against the offset plus walk (what the tracker's per-sample sigma should describe).
fn recording(
    rng: &mut ChaCha8Rng,
    n: usize,
    sigma: f64,
    walk: f64,
    q: f64,
) -> (Vec<f64>, Vec<f64>) {
    let drift = cumulative(&normal(rng, walk, n));
    let white = normal(rng, sigma, n);
    let offset = 4.2e-5 + 0.37 * q;
    let mut readings = Vec::with_capacity(n);
    let mut errors = Vec::with_capacity(n);
    for k in 0..n {
        let slow = offset + drift[k];
        // Through decimal text, as a CSV carries it.
        let read: f64 = format!("{:e}", q * ((slow + white[k]) / q).round())
            .parse()
            .unwrap();
        readings.push(read);
        errors.push(read - slow);
    }
    (readings, errors)
}

#[test]
fn recovers_white_noise_step_and_drift_of_a_simulated_recording() {
    // 40 000 samples at 125 Hz (5 min 20 s); white noise equal to the step, where quantisation
    // acts as independent uniform noise of q^2 / 12; the random walk crosses the white noise
    // near m = 100 samples.
    let (n, interval, q, sigma): (usize, f64, f64, f64) = (40_000, 0.008, 1e-7, 1e-7);
    let m_cross = 100.0;
    let measured_sigma = (sigma * sigma + q * q / 12.0).sqrt();
    let walk = 3f64.sqrt() * measured_sigma / m_cross;
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let (readings, _) = recording(&mut rng, n, sigma, walk, q);
    let axis = analyse_axis(&readings, interval);

    let Step::Lattice(step) = axis.step else {
        panic!("no step found: {:?}", axis.step)
    };
    assert!((step - q).abs() <= 1e-9 * q, "step {step:e}");

    // First differences over sqrt(2): relative sd sqrt(3 / (4 N)) (the differences are MA(1)
    // with correlation -1/2: var of the mean square is 12 sigma^4 / N about 2 sigma^2). The walk
    // adds walk^2 / 2 to sigma^2(tau0).
    let relative_sd = (3.0 / (4.0 * n as f64)).sqrt();
    let expected = (measured_sigma.powi(2) + walk * walk / 2.0).sqrt();
    assert!(
        (axis.measured / expected - 1.0).abs() <= Z * relative_sd,
        "measured {:e} against {expected:e}",
        axis.measured
    );
    // White with the step's share out: its relative error is the measured one times
    // measured^2 / white^2 (1.08 here); leaving q^2 / 12 in would be 4 % high.
    let white_sd = relative_sd * expected.powi(2) / sigma.powi(2);
    assert!(
        (axis.white / sigma - 1.0).abs() <= Z * white_sd,
        "white {:e} against {sigma:e} (bound {:.2} %)",
        axis.white,
        100.0 * Z * white_sd
    );
    // ... by more than twice the bound: an estimate as far off as the bound allows could not
    // pass with the share left in.
    assert!(measured_sigma / sigma - 1.0 > 2.0 * Z * white_sd);

    // The white part of the curve: sigma(m) = sigma(tau0) / sqrt(m), each point known to
    // 1 / sqrt(2 edf), edf = (3 (N - 1) / (2 m) - 2 (N - 2) / N) 4 m^2 / (4 m^2 + 5) (overlapping,
    // white FM: Howe, Allan and Barnes 1981). Only m <= 8, where the walk adds under 0.3 %.
    for point in axis.allan.iter().take_while(|p| p.averaged <= 8) {
        let m = point.averaged as f64;
        let nf = n as f64;
        let edf = (3.0 * (nf - 1.0) / (2.0 * m) - 2.0 * (nf - 2.0) / nf) * 4.0 * m * m
            / (4.0 * m * m + 5.0);
        let model =
            (measured_sigma.powi(2) / m + walk * walk * (2.0 * m * m + 1.0) / (6.0 * m)).sqrt();
        assert!(
            (point.deviation / model - 1.0).abs() <= Z / (2.0 * edf).sqrt(),
            "m = {m}: {:e} against {model:e}",
            point.deviation
        );
        assert_eq!(point.tau, m * interval);
    }
    // Past the crossing the walk's +1/2 slope shows: the model's deviation at m >= 1024 is 2.3
    // to 4.5 times its minimum (near m* = sqrt(3) sigma / walk = m_cross). A walk's long-tau
    // estimates have about one degree of freedom each, so the largest of them is checked
    // against twice the minimum, and the minimum's place to a factor 4.
    let rise = axis
        .allan
        .iter()
        .filter(|p| p.averaged >= 1024)
        .map(|p| p.deviation)
        .fold(0.0, f64::max);
    assert!(
        rise > 2.0 * axis.bias_instability.deviation,
        "{:?}",
        axis.allan
    );
    let m_min = axis.bias_instability.averaged as f64;
    assert!(
        (m_cross / 4.0..=m_cross * 4.0).contains(&m_min),
        "minimum at m = {m_min}"
    );
}

#[test]
fn below_the_step_the_noise_model_still_gives_the_readings_error_sigma() {
    // The seed's PhidgetSpatial class: about 1 mG white under a 3 mG step. The split into white
    // and q^2 / 12 is no longer exact, but the model's sigma is the measured one by construction,
    // and that is the readings' actual error sigma.
    let (n, q, sigma): (usize, f64, f64) = (40_000, 3e-7, 1e-7);
    let mut rng = ChaCha8Rng::seed_from_u64(14);
    let (readings, errors) = recording(&mut rng, n, sigma, 1e-11, q);
    let axis = analyse_axis(&readings, 0.008);
    assert_eq!(axis.step.size(), {
        let Step::Lattice(step) = axis.step else {
            panic!("{:?}", axis.step)
        };
        assert!((step - q).abs() <= 1e-9 * q);
        step
    });
    let model = NoiseModel::white(axis.white, axis.step.size());
    assert!((model.sigma() / axis.measured - 1.0).abs() < 1e-12 || axis.white == 0.0);
    let mean = errors.iter().sum::<f64>() / n as f64;
    let truth = (errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
    let relative_sd = (3.0 / (4.0 * n as f64)).sqrt();
    assert!(
        (model.sigma() / truth - 1.0).abs() <= Z * relative_sd,
        "model sigma {:e} against the readings' error sigma {truth:e}",
        model.sigma()
    );
}

#[test]
fn readings_that_are_not_quantised_show_no_step() {
    let mut rng = ChaCha8Rng::seed_from_u64(15);
    let readings: Vec<f64> = normal(&mut rng, 1e-7, 5000)
        .iter()
        .map(|w| 4.2e-5 + w)
        .collect();
    let axis = analyse_axis(&readings, 0.01);
    assert_eq!(axis.step, Step::NoneSeen);
    assert_eq!(axis.white, axis.measured);
}

fn sensor_samples(rng: &mut ChaCha8Rng, n: usize, sigma: [f64; 3]) -> (Vec<u64>, Vec<[f64; 3]>) {
    let t: Vec<u64> = (0..n as u64).map(|k| k * 8_000_000).collect();
    let axes: Vec<Vec<f64>> = sigma.iter().map(|s| normal(rng, *s, n)).collect();
    let b = (0..n)
        .map(|k| [2e-5 + axes[0][k], -1e-5 + axes[1][k], 4e-5 + axes[2][k]])
        .collect();
    (t, b)
}

#[test]
fn a_sensor_needs_enough_samples_and_changing_axes() {
    let mut rng = ChaCha8Rng::seed_from_u64(16);
    let (t, b) = sensor_samples(&mut rng, MIN_SAMPLES - 1, [1e-7; 3]);
    let error = analyse_sensor("s0", &t, &b).unwrap_err();
    assert!(
        error.contains("\"s0\"") && error.contains(&format!("{}", MIN_SAMPLES - 1)),
        "{error}"
    );
    let (t, mut b) = sensor_samples(&mut rng, MIN_SAMPLES, [1e-7; 3]);
    for r in &mut b {
        r[1] = -1e-5;
    }
    let error = analyse_sensor("s0", &t, &b).unwrap_err();
    assert!(error.contains("axis y"), "{error}");
}

#[test]
fn times_out_of_order_or_not_one_a_reading_are_refused_by_name() {
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let (mut t, b) = sensor_samples(&mut rng, MIN_SAMPLES, [1e-7; 3]);
    let error = analyse_sensor("s0", &t[1..], &b).unwrap_err();
    assert!(
        error.contains("\"s0\"") && error.contains(&format!("{} times", t.len() - 1)),
        "{error}"
    );
    // A sample that goes back in time, and one at the same time as the one before it.
    for back in [t[9] - 1, t[9]] {
        t[10] = back;
        let error = analyse_sensor("s0", &t, &b).unwrap_err();
        assert!(
            error.contains("sample 10") && error.contains("time order"),
            "{error}"
        );
    }
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("magtrack-noise-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn the_stage_sets_each_sensors_noise_from_the_file_and_keeps_the_model_error() {
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let (t, b) = sensor_samples(&mut rng, 4000, [1e-7, 3e-7, 2e-7]);
    let measured = analyse_sensor("s1", &t, &b).unwrap();
    assert_eq!(measured.interval, 0.008);
    assert_eq!(measured.gaps, 0);
    let dir = temp_dir("stage");
    let file = NoiseFile {
        sensors: vec![measured.clone()],
    };
    file.write(&dir.join("noise.toml")).unwrap();
    assert_eq!(NoiseFile::read(&dir.join("noise.toml")).unwrap(), file);

    let mut stage = NoiseStage::new("noise.toml");
    stage.prepare(&["s1".into()], &dir).unwrap();
    let rig_noise = NoiseModel {
        white: 1e-6,
        resolution: 3e-7,
        relative: 0.02,
        relative_at: 1.0,
        relative_power: 1.0,
    };
    let mut geometry = Geometry {
        sensors: vec![SensorPose::from_euler(
            nalgebra::Vector3::zeros(),
            0.0,
            0.0,
            0.0,
        )],
        moment: nalgebra::Vector3::z(),
        magnet_offset: nalgebra::Vector3::zeros(),
        noise: vec![rig_noise],
    };
    stage.instance().adjust(&mut geometry);
    let applied = geometry.noise[0];
    // The largest axis (y, 3e-7 T) and no step (the readings are not quantised).
    assert_eq!(applied.white, measured.white[1]);
    assert!((applied.white / 3e-7 - 1.0).abs() < Z * (3.0 / (4.0 * 4000.0f64)).sqrt());
    assert_eq!(applied.resolution, 0.0);
    assert_eq!(applied.relative, 0.02);

    // A rig sensor the file lacks, and a file sensor the rig lacks, are refused by name.
    let mut missing = NoiseStage::new("noise.toml");
    let error = missing
        .prepare(&["s1".into(), "s2".into()], &dir)
        .unwrap_err();
    assert!(error.message.contains("\"s2\""), "{error:?}");
    let error = missing.prepare(&["s0".into()], &dir).unwrap_err();
    assert!(error.message.contains("\"s1\""), "{error:?}");
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_noise_file_with_a_bad_value_is_refused_with_its_key() {
    let mut rng = ChaCha8Rng::seed_from_u64(18);
    let (t, b) = sensor_samples(&mut rng, 2000, [1e-7; 3]);
    let mut measured = analyse_sensor("s1", &t, &b).unwrap();
    let dir = temp_dir("bad");
    let path = dir.join("noise.toml");
    measured.white[2] = -1e-7;
    NoiseFile {
        sensors: vec![measured.clone()],
    }
    .write(&path)
    .unwrap();
    let error = NoiseFile::read(&path).unwrap_err().to_string();
    for needle in ["noise.toml", "sensors[0].white", "-1e-7"] {
        assert!(error.contains(needle), "{needle} in {error}");
    }
    measured.white = [0.0; 3];
    NoiseFile {
        sensors: vec![measured],
    }
    .write(&path)
    .unwrap();
    let error = NoiseFile::read(&path).unwrap_err().to_string();
    assert!(error.contains("infinite weight"), "{error}");
    std::fs::remove_dir_all(dir).ok();
}

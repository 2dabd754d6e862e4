use super::fit::{fit_with_diagnostics, Method, MIN_SAMPLES};
use super::refine::{pack, residual};
use super::*;
use nalgebra::{Quaternion, Rotation3, SymmetricEigen, UnitQuaternion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, StandardNormal};

/// The background field the sensor is rotated in: 0.55 G, in the room frame.
fn earth() -> Vector3<f64> {
    Vector3::new(2.0e-5, -0.5e-5, 5.1e-5).normalize() * 5.5e-5
}

/// A known hard-iron bias: 0.12, -0.08, 0.2 G.
fn bias() -> Vector3<f64> {
    Vector3::new(1.2e-5, -0.8e-5, 2.0e-5)
}

/// A symmetric soft-iron distortion.
fn symmetric_distortion() -> Matrix3<f64> {
    Matrix3::new(1.05, 0.03, -0.02, 0.03, 0.95, 0.04, -0.02, 0.04, 1.02)
}

/// Per-axis gains (1.08, 0.93, 1.02) on non-orthogonal sensor axes (y tilted 2 deg towards x, z
/// tilted 1.5 deg towards x and 3 deg towards y): row k of T is gain_k times axis k, lower
/// triangular.
fn general_distortion() -> Matrix3<f64> {
    let (a, b, c) = (2f64.to_radians(), 1.5f64.to_radians(), 3f64.to_radians());
    let axes = Matrix3::new(
        1.0,
        0.0,
        0.0,
        a.sin(),
        a.cos(),
        0.0,
        b.sin(),
        c.sin(),
        (1.0 - b.sin().powi(2) - c.sin().powi(2)).sqrt(),
    );
    Matrix3::from_diagonal(&Vector3::new(1.08, 0.93, 1.02)) * axes
}

/// Uniformly distributed rotations (normalised Gaussian quaternions).
fn rotations(n: usize, rng: &mut ChaCha8Rng) -> Vec<Rotation3<f64>> {
    (0..n)
        .map(|_| {
            let q: [f64; 4] = std::array::from_fn(|_| StandardNormal.sample(rng));
            UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]))
                .to_rotation_matrix()
        })
        .collect()
}

/// Readings `T R^T B + b + noise` of a sensor in `n` random orientations R.
fn readings(
    distortion: &Matrix3<f64>,
    bias: &Vector3<f64>,
    noise: f64,
    n: usize,
    seed: u64,
) -> Vec<Vector3<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let white = Normal::new(0.0, noise.max(f64::MIN_POSITIVE)).unwrap();
    rotations(n, &mut rng)
        .into_iter()
        .map(|r| {
            let n = Vector3::from_fn(|_, _| {
                if noise > 0.0 {
                    white.sample(&mut rng)
                } else {
                    0.0
                }
            });
            distortion * (r.transpose() * earth()) + bias + n
        })
        .collect()
}

/// Readings of field directions within `half_angle` of one direction (a cap of the sphere).
fn cap(half_angle: f64, noise: f64, n: usize, seed: u64) -> Vec<Vector3<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let white = Normal::new(0.0, noise.max(f64::MIN_POSITIVE)).unwrap();
    let tilt = Rotation3::from_euler_angles(0.4, -0.3, 0.2);
    (0..n)
        .map(|_| {
            let z = 1.0 - rng.random::<f64>() * (1.0 - half_angle.cos());
            let phi = rng.random::<f64>() * std::f64::consts::TAU;
            let s = (1.0 - z * z).sqrt();
            let direction = tilt * Vector3::new(s * phi.cos(), s * phi.sin(), z);
            let n = Vector3::from_fn(|_, _| {
                if noise > 0.0 {
                    white.sample(&mut rng)
                } else {
                    0.0
                }
            });
            general_distortion() * direction * earth().norm() + bias() + n
        })
        .collect()
}

fn sqrtm(m: &Matrix3<f64>) -> Matrix3<f64> {
    let e = SymmetricEigen::new(*m);
    e.eigenvectors
        * Matrix3::from_diagonal(&e.eigenvalues.map(f64::sqrt))
        * e.eigenvectors.transpose()
}

/// What a fit of `T`-distorted data must give: the symmetric root of T^-T T^-1.
fn expected_matrix(distortion: &Matrix3<f64>) -> Matrix3<f64> {
    let inv = distortion.try_inverse().unwrap();
    sqrtm(&(inv.transpose() * inv))
}

/// The largest distance of a corrected magnitude from F, relative to F.
fn worst_magnitude(fit: &EllipsoidFit, samples: &[Vector3<f64>]) -> f64 {
    let f = fit.expected_magnitude;
    samples
        .iter()
        .map(|s| (fit.correct(s).norm() - f).abs() / f)
        .fold(0.0, f64::max)
}

#[test]
fn recovers_a_symmetric_distortion_exactly_without_noise() {
    let t = symmetric_distortion();
    let samples = readings(&t, &bias(), 0.0, 300, 1);
    let f = earth().norm();
    let fit = fit_ellipsoid(&samples, f).unwrap();
    let matrix_error =
        (fit.matrix - t.try_inverse().unwrap()).norm() / t.try_inverse().unwrap().norm();
    let bias_error = (fit.bias - bias()).norm() / f;
    let sphere = worst_magnitude(&fit, &samples);
    println!(
        "symmetric, noise-free: |A - T^-1|/|T^-1| = {matrix_error:.2e}, |b - b0|/F = \
         {bias_error:.2e}, max ||v| - F|/F = {sphere:.2e}, condition {:.2}",
        fit.condition
    );
    assert!(matrix_error < 1e-9 && bias_error < 1e-9 && sphere < 1e-9);
    assert!(fit.residual_after < 1e-9 * f);
    assert!(fit.residual_before > 1e-6, "{}", fit.residual_before);
    assert!(fit.warnings.is_empty(), "{:?}", fit.warnings);
    assert!(
        fit.condition > 2.0 && fit.condition < 4.0,
        "{}",
        fit.condition
    );
    assert_eq!(fit.samples, 300);
}

#[test]
fn recovers_a_general_distortion_up_to_a_rotation_without_noise() {
    // Lower-triangular (gains and non-orthogonal axes) and an arbitrary matrix: A^T A, the bias
    // and the corrected magnitudes are exact; A itself is the symmetric root.
    let arbitrary =
        Rotation3::from_euler_angles(0.3, -0.2, 0.5).into_inner() * general_distortion();
    for (name, t) in [
        ("lower-triangular", general_distortion()),
        ("arbitrary", arbitrary),
    ] {
        let samples = readings(&t, &bias(), 0.0, 300, 2);
        let f = earth().norm();
        let fit = fit_ellipsoid(&samples, f).unwrap();
        let inv = t.try_inverse().unwrap();
        let gram = inv.transpose() * inv;
        let gram_error = (fit.matrix.transpose() * fit.matrix - gram).norm() / gram.norm();
        let root_error = (fit.matrix - expected_matrix(&t)).norm() / expected_matrix(&t).norm();
        let symmetry = (fit.matrix - fit.matrix.transpose()).norm();
        let bias_error = (fit.bias - bias()).norm() / f;
        let sphere = worst_magnitude(&fit, &samples);
        // The corrected vectors are the true ones turned by one fixed rotation Q = A T.
        let q = fit.matrix * t;
        let orthogonality = (q.transpose() * q - Matrix3::identity()).norm();
        println!(
            "{name}, noise-free: |A^T A - T^-T T^-1| rel {gram_error:.2e}, |A - sqrtm| rel \
             {root_error:.2e}, |b - b0|/F = {bias_error:.2e}, max ||v| - F|/F = {sphere:.2e}, \
             |Q^T Q - I| = {orthogonality:.2e}"
        );
        assert!(gram_error < 1e-9 && root_error < 1e-9 && bias_error < 1e-9 && sphere < 1e-9);
        assert!(symmetry < 1e-12 && orthogonality < 1e-9);
    }
}

#[test]
fn noisy_rotation_data_recover_gains_and_bias_to_the_noise() {
    // 1 mG white noise per axis (sigma), 500 orientations spread evenly, fixed seed.
    //
    // Expected error, from the Fisher information of the maximum-likelihood fit: with the
    // residuals' Jacobian rows [-u, u_k^2, 2 u_k u_l] (fit::normal_matrix; e the bias in units of
    // F, S the symmetric relative gain error) and u uniform on the sphere, E[u u^T] = I/3,
    // E[u_k^4] = 1/5, E[u_k^2 u_l^2] = 1/15 and the odd moments vanish, so J^T J / n is
    // block-diagonal: I/3 for e, (2I + 11^T)/15 for S_kk, 4I/15 for S_kl. Its inverse scaled by
    // (sigma / F)^2 / n, with sigma / (F sqrt(n)) = 1e-7 / (5.5e-5 sqrt(500)) = 8.1e-5, gives
    // standard errors sqrt(3) 8.1e-5 = 1.4e-4 (bias / F), sqrt(6) 8.1e-5 = 2.0e-4 (A_kk) and
    // sqrt(15/4) 8.1e-5 = 1.6e-4 (A_kl), A being within 8 % of I. A Monte Carlo over 400 seeds
    // (monte_carlo_of_the_noisy_recovery) measures 1.41e-4, 1.99e-4, 1.61e-4 for both
    // distortions. The limits are 4 sigma of the larger: 8e-4 for A, 5.6e-4 for b / F (the worst
    // of 400 seeds reached 3.6 sigma).
    //
    // The RMS residual |A (raw - b)| - F is the noise along the field, A n projected on u, minus
    // 9 degrees of freedom: sigma sqrt(|T^-1|_F^2 / 3 (n - 9) / n), with a relative spread of
    // 1 / sqrt(2 n) = 3.2 % (measured 3.1 %); the limit is 4 times that.
    let f = earth().norm();
    let n = 500;
    for (name, t) in [
        ("symmetric", symmetric_distortion()),
        ("general", general_distortion()),
    ] {
        let samples = readings(&t, &bias(), 1e-7, n, 3);
        let fit = fit_ellipsoid(&samples, f).unwrap();
        let expected = expected_matrix(&t);
        let gain_error = (fit.matrix - expected).abs().max();
        let bias_error = (fit.bias - bias()).abs().max() / f;
        let predicted = 1e-7
            * (t.try_inverse().unwrap().norm_squared() / 3.0 * (n - 9) as f64 / n as f64).sqrt();
        println!(
            "{name}, 1 mG noise, {n} samples: max |A - A0| = {gain_error:.2e}, max |b - b0| / F = \
             {bias_error:.2e}, residual before {:.3e} T, after {:.3e} T (predicted {predicted:.3e} \
             T), condition {:.2}",
            fit.residual_before, fit.residual_after, fit.condition
        );
        assert!(gain_error < 8e-4 && bias_error < 5.6e-4);
        let spread = 1.0 / (2.0 * n as f64).sqrt();
        assert!(
            (fit.residual_after / predicted - 1.0).abs() < 4.0 * spread,
            "{} against {predicted}",
            fit.residual_after
        );
        assert!(fit.warnings.is_empty(), "{:?}", fit.warnings);
    }
}

#[test]
fn correct_maps_the_distorted_samples_onto_the_sphere() {
    let f = earth().norm();
    let samples = readings(&general_distortion(), &bias(), 0.0, 200, 4);
    let fit = fit_ellipsoid(&samples, f).unwrap();
    for s in &samples {
        assert!((fit.correct(s).norm() - f).abs() < 1e-9 * f);
    }
    // New readings of the same sensor, not used in the fit, land on it too.
    let fresh = readings(&general_distortion(), &bias(), 0.0, 50, 5);
    assert!(worst_magnitude(&fit, &fresh) < 1e-9);
    // Before, they were not.
    assert!(fresh.iter().any(|s| (s.norm() - f).abs() > 0.05 * f));
}

#[test]
fn refuses_too_few_samples_and_names_the_minimum() {
    let samples = readings(&general_distortion(), &bias(), 0.0, MIN_SAMPLES - 1, 6);
    let error = fit_ellipsoid(&samples, 5.5e-5).unwrap_err();
    assert_eq!(
        error,
        FitError::TooFewSamples {
            found: 9,
            needed: 10
        }
    );
    assert!(error.to_string().contains("at least 10"), "{error}");
    assert!(fit_ellipsoid(&[], 5.5e-5).is_err());
    // Just enough works (noise-free), with a warning about the count.
    let samples = readings(&general_distortion(), &bias(), 0.0, 12, 6);
    let fit = fit_ellipsoid(&samples, 5.5e-5).unwrap();
    assert!(
        fit.warnings.iter().any(|w| w.contains("only 12 samples")),
        "{:?}",
        fit.warnings
    );
}

#[test]
fn refuses_non_finite_samples_naming_the_index() {
    let mut samples = readings(&general_distortion(), &bias(), 0.0, 100, 7);
    samples[17].y = f64::NAN;
    let error = fit_ellipsoid(&samples, 5.5e-5).unwrap_err();
    assert!(
        matches!(error, FitError::NotFinite { index: 17, .. }),
        "{error:?}"
    );
    assert!(error.to_string().contains("sample 17"), "{error}");
    samples[17].y = 0.0;
    samples[42].z = f64::INFINITY;
    assert!(matches!(
        fit_ellipsoid(&samples, 5.5e-5),
        Err(FitError::NotFinite { index: 42, .. })
    ));
    for bad in [0.0, -1.0, f64::NAN] {
        assert!(matches!(
            fit_ellipsoid(&samples[..10], bad),
            Err(FitError::BadMagnitude { .. })
        ));
    }
}

#[test]
fn refuses_saturated_readings() {
    let mut samples = readings(&general_distortion(), &bias(), 0.0, 100, 8);
    let options = FitOptions {
        saturation: Some(1e-4),
    };
    assert!(fit_ellipsoid_with(&samples, 5.5e-5, &options).is_ok());
    samples[5].x = -1e-4;
    let error = fit_ellipsoid_with(&samples, 5.5e-5, &options).unwrap_err();
    assert!(
        matches!(
            error,
            FitError::Saturated {
                index: 5,
                axis: 'x',
                ..
            }
        ),
        "{error:?}"
    );
    assert!(error.to_string().contains("range limit"), "{error}");
    assert!(check_saturation(&samples, 2e-4).is_ok());
    assert!(matches!(
        check_saturation(&samples, 0.0),
        Err(FitError::BadSaturationLimit { .. })
    ));
}

#[test]
fn refuses_an_axis_that_does_not_vary() {
    // Rotating about the sensor's z axis only: z reads the same throughout.
    let f = earth().norm();
    let samples: Vec<Vector3<f64>> = (0..100)
        .map(|k| {
            let angle = k as f64 * 0.0628;
            Rotation3::from_axis_angle(&Vector3::z_axis(), angle) * Vector3::new(4e-5, 0.0, 3.77e-5)
                + bias()
        })
        .collect();
    let error = fit_ellipsoid(&samples, f).unwrap_err();
    assert!(
        matches!(error, FitError::AxisConstant { axis: 'z', .. }),
        "{error:?}"
    );
    assert!(
        error.to_string().contains("axis z does not vary"),
        "{error}"
    );
    // The message gives the axis's span and the widest's, not one sample's reading.
    let FitError::AxisConstant {
        low, span, widest, ..
    } = error
    else {
        unreachable!()
    };
    let z = samples.iter().map(|s| s.z);
    assert_eq!(low, z.clone().fold(f64::INFINITY, f64::min));
    assert_eq!(span, z.fold(f64::NEG_INFINITY, f64::max) - low);
    assert!(
        span <= 1e-9 * widest && widest > 7e-5,
        "{span:e} {widest:e}"
    );
}

#[test]
fn refuses_readings_on_one_plane() {
    // Rotation about one tilted axis: the readings trace a circle on a plane.
    let axis = nalgebra::Unit::new_normalize(Vector3::new(0.3, -0.5, 0.8));
    let plane: Vec<Vector3<f64>> = (0..200)
        .map(|k| {
            let r = Rotation3::from_axis_angle(&axis, k as f64 * 0.031);
            general_distortion() * (r * earth()) + bias()
        })
        .collect();
    let error = fit_ellipsoid(&plane, earth().norm()).unwrap_err();
    assert!(matches!(error, FitError::OnePlane { .. }), "{error:?}");
    assert!(error.to_string().contains("one plane"), "{error}");
    // With 1 mG noise the plane is no longer exact; the fit still refuses it.
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let white = Normal::new(0.0, 1e-7).unwrap();
    let noisy: Vec<Vector3<f64>> = plane
        .iter()
        .map(|s| s + Vector3::from_fn(|_, _| white.sample(&mut rng)))
        .collect();
    let result = fit_with_diagnostics(
        &noisy,
        earth().norm(),
        &FitOptions::default(),
        Method::Geometric,
    );
    if let Ok((_, d)) = &result {
        println!("noisy plane: {d:?}");
    }
    let error = result.unwrap_err();
    println!("noisy plane: {error}");
    assert!(
        matches!(
            error,
            FitError::Degenerate { .. } | FitError::OnePlane { .. } | FitError::NotEllipsoid { .. }
        ),
        "{error:?}"
    );
}

#[test]
fn coverage_of_orientations_is_judged() {
    let f = earth().norm();
    let expected = expected_matrix(&general_distortion());
    let fit_cap = |half_angle: f64, noise: f64| {
        let samples = cap(half_angle.to_radians(), noise, 500, 10);
        let result = fit_with_diagnostics(&samples, f, &FitOptions::default(), Method::Geometric);
        match &result {
            Ok((fit, d)) => println!(
                "cap {half_angle} deg, noise {noise:e}: condition {:.3e}, weakest std {:.2e}, \
                 max |A - A0| {:.2e}, |b - b0|/F {:.2e}, warnings {:?}",
                fit.condition,
                d.weakest_std,
                (fit.matrix - expected).abs().max(),
                (fit.bias - bias()).norm() / f,
                fit.warnings
            ),
            Err(e) => println!("cap {half_angle} deg, noise {noise:e}: {e}"),
        }
        result.map(|(fit, _)| fit)
    };
    // A hemisphere is enough: with 1 mG noise, within 0.2 %, no warning.
    let hemisphere = fit_cap(90.0, 1e-7).unwrap();
    assert!(hemisphere.warnings.is_empty(), "{:?}", hemisphere.warnings);
    assert!((hemisphere.matrix - expected).abs().max() < 2e-3);
    assert!(hemisphere.condition > 100.0 && hemisphere.condition < 1000.0);
    // A 60 degree cap: a warning naming what is weak.
    let cap60 = fit_cap(60.0, 1e-7).unwrap();
    assert!(
        cap60
            .warnings
            .iter()
            .any(|w| w.contains("weak coverage") && w.contains("gain")),
        "{:?}",
        cap60.warnings
    );
    // A 40 degree cap is exact without noise, with a warning; with 1 mG noise it is refused
    // (the fit's error there is 15-20 %).
    let exact = fit_cap(40.0, 0.0).unwrap();
    assert!((exact.matrix - expected).abs().max() < 1e-9);
    assert!(exact.warnings.iter().any(|w| w.contains("weak coverage")));
    for (half_angle, noise) in [(40.0, 1e-7), (20.0, 1e-7), (5.0, 0.0)] {
        let error = fit_cap(half_angle, noise).unwrap_err();
        assert!(matches!(error, FitError::Degenerate { .. }), "{error:?}");
        assert!(error.to_string().contains("undetermined: "), "{error}");
    }
}

#[test]
fn recovers_an_ellipsoid_flatter_than_the_k4_constraint_allows() {
    // Two long axes and one short, ratio 2.5 or more (4J - I^2 < 0): the k = 4 fit cannot
    // represent it (its residual is 10 % of F); the unconstrained algebraic fit replaces it, with
    // a warning.
    let f = earth().norm();
    for t in [
        Matrix3::from_diagonal(&Vector3::new(2.5, 2.5, 1.0)),
        Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 0.3)) * general_distortion(),
    ] {
        for noise in [0.0, 1e-7] {
            let samples = readings(&t, &bias(), noise, 500, 11);
            let fit = fit_ellipsoid(&samples, f).unwrap();
            let gain_error =
                (fit.matrix - expected_matrix(&t)).abs().max() / expected_matrix(&t).abs().max();
            let bias_error = (fit.bias - bias()).norm() / f;
            println!(
                "flat ellipsoid, noise {noise:e}: relative A error {gain_error:.2e}, bias error \
                 {bias_error:.2e} F, residual {:.2e} F",
                fit.residual_after / f
            );
            assert!(
                fit.warnings
                    .iter()
                    .any(|w| w.contains("unconstrained algebraic fit")),
                "{:?}",
                fit.warnings
            );
            let tolerance = if noise == 0.0 { 1e-9 } else { 1e-2 };
            assert!(gain_error < tolerance && bias_error < tolerance);
        }
    }
}

#[test]
#[ignore = "tuning table: cargo test --release -p magtrack-ellipsoid tuning -- --ignored --nocapture"]
fn tuning_table_for_partial_coverage() {
    // Actual error of the algebraic and of the refined fit against the linearised standard error
    // the fit reports, over caps of the sphere, 1 mG noise, 500 samples, 10 seeds each.
    let f = earth().norm();
    let expected = expected_matrix(&general_distortion());
    let error = |(b, a): (Vector3<f64>, Matrix3<f64>)| {
        (a - expected).abs().max().max((b - bias()).abs().max() / f)
    };
    for half_angle in [90.0, 75.0, 60.0, 50.0, 40.0, 30.0] {
        let mut rows = Vec::new();
        for seed in 0..10 {
            let samples = cap(f64::to_radians(half_angle), 1e-7, 500, 100 + seed);
            rows.push(
                match fit_with_diagnostics(&samples, f, &FitOptions::default(), Method::Geometric) {
                    Ok((fit, d)) => {
                        let refined = error((fit.bias, fit.matrix));
                        let algebraic = error(d.algebraic);
                        format!(
                            "cond {:.0e} std {:.1e} algebraic {:.1e} ({:.1}x) refined {:.1e} \
                             ({:.1}x, {} it)",
                            fit.condition,
                            d.weakest_std,
                            algebraic,
                            algebraic / d.weakest_std,
                            refined,
                            refined / d.weakest_std,
                            d.iterations
                        )
                    }
                    Err(_) => "refused".to_string(),
                },
            );
        }
        println!("cap {half_angle} deg:\n  {}", rows.join("\n  "));
    }
}

/// A temporary folder, removed at the end.
struct Folder(PathBuf);

impl Folder {
    fn new(name: &str) -> Folder {
        let path =
            std::env::temp_dir().join(format!("magtrack-ellipsoid-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&path).unwrap();
        Folder(path)
    }
}

impl Drop for Folder {
    fn drop(&mut self) {
        std::fs::remove_dir_all(&self.0).ok();
    }
}

fn two_fits() -> Vec<(String, EllipsoidFit)> {
    let f = earth().norm();
    let a = fit_ellipsoid(&readings(&general_distortion(), &bias(), 1e-7, 300, 12), f).unwrap();
    let b = fit_ellipsoid(
        &readings(&symmetric_distortion(), &-bias(), 1e-7, 300, 13),
        f,
    )
    .unwrap();
    vec![("a".to_string(), a), ("b".to_string(), b)]
}

#[test]
fn the_file_round_trips_and_refuses_what_it_cannot_use() {
    let folder = Folder::new("file");
    let path = folder.0.join("cal.toml");
    let fits = two_fits();
    write_file(&path, &fits).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    println!("{text}");
    assert!(text.starts_with("# Hard- and soft-iron calibration per sensor"));
    assert!(
        text.contains("[[sensors]]") && text.contains("expected_magnitude"),
        "{text}"
    );
    let read = read_file(&path).unwrap();
    let written: Vec<StoredCalibration> = fits
        .iter()
        .map(|(id, fit)| StoredCalibration::of(id, fit))
        .collect();
    assert_eq!(read, written);
    assert_eq!(read[0].correction(), (fits[0].1.bias, fits[0].1.matrix));

    let bad = |body: &str| {
        std::fs::write(&path, body).unwrap();
        read_file(&path).unwrap_err().to_string()
    };
    let entry = |extra: &str, matrix: &str| {
        format!(
            "[[sensors]]\nid = \"a\"\nbias = [0, 0, 0]\nmatrix = {matrix}\n\
             expected_magnitude = 5.5e-5\nresidual_before = 0\nresidual_after = 0\n\
             condition = 2.5\nsamples = 100\n{extra}"
        )
    };
    let identity = "[[1, 0, 0], [0, 1, 0], [0, 0, 1]]";
    let unknown = bad(&entry("colour = 1\n", identity));
    assert!(
        unknown.contains("unknown field") && unknown.contains("colour"),
        "{unknown}"
    );
    let singular = bad(&entry("", "[[1, 0, 0], [0, 1, 0], [0, 0, 0]]"));
    assert!(singular.contains("singular"), "{singular}");
    let twice = bad(&format!("{}{}", entry("", identity), entry("", identity)));
    assert!(twice.contains("appears twice"), "{twice}");
    let missing = bad("[[sensors]]\nid = \"a\"\n");
    assert!(missing.contains("missing field"), "{missing}");
    assert!(bad("sensors = []\n").contains("no sensor"));
    assert!(read_file(&folder.0.join("absent.toml")).is_err());
}

#[test]
fn a_file_with_only_id_bias_and_matrix_is_a_correction() {
    // As a vendor tool (or MATLAB's magcal, matrix = A^T) gives it: no diagnostics.
    let folder = Folder::new("vendor");
    let path = folder.0.join("vendor.toml");
    std::fs::write(
        &path,
        "[[sensors]]\nid = \"a\"\nbias = [1.2e-5, -8e-6, 2e-5]\n\
         matrix = [[0.93, -0.02, 0.01], [-0.02, 1.07, 0.03], [0.01, 0.03, 0.98]]\n\n\
         [[sensors]]\nid = \"b\"\nbias = [0, 0, 0]\nmatrix = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n\
         expected_magnitude = 5.5e-5\n",
    )
    .unwrap();
    let read = read_file(&path).unwrap();
    assert_eq!(read.len(), 2);
    assert_eq!(read[0].id, "a");
    assert_eq!(read[0].expected_magnitude, None);
    assert_eq!(read[0].samples, None);
    assert_eq!(read[1].expected_magnitude, Some(5.5e-5));
    let (b, a) = read[0].correction();
    assert_eq!(b, Vector3::new(1.2e-5, -8e-6, 2e-5));
    assert_eq!(a[(1, 2)], 0.03);

    // The stage applies it.
    let mut stage = Ellipsoid::new("vendor.toml");
    stage
        .prepare(&["a".to_string(), "b".to_string()], &folder.0)
        .unwrap();
    let raw = Vector3::new(3e-5, -2e-5, 4e-5);
    let mut field = raw;
    stage.correct(0, &mut field);
    assert_eq!(field, a * (raw - b));
    // Written again by this crate (a fit has every diagnostic), the optional keys come back.
    let refit = &two_fits()[0].1;
    write_file(&path, &[("a".to_string(), refit.clone())]).unwrap();
    assert_eq!(read_file(&path).unwrap()[0].samples, Some(refit.samples));
}

#[test]
fn a_malformed_file_names_the_file_key_and_value() {
    let folder = Folder::new("malformed");
    let path = folder.0.join("bad-cal.toml");
    let bad = |body: &str| {
        std::fs::write(&path, body).unwrap();
        let error = read_file(&path).unwrap_err().to_string();
        println!("{error}");
        assert!(error.contains("bad-cal.toml"), "{error}");
        error
    };
    let good =
        "[[sensors]]\nid = \"a\"\nbias = [0, 0, 0]\nmatrix = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n\n";
    let text = bad(&format!(
        "{good}[[sensors]]\nid = \"b\"\nbias = [0, \"x\", 0]\nmatrix = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n"
    ));
    assert!(
        text.contains("sensors[1].bias") && text.contains("\"x\"") && text.contains("line 8"),
        "{text}"
    );
    let short = bad(&format!(
        "{good}[[sensors]]\nid = \"b\"\nbias = [0, 0, 0]\nmatrix = [[1, 0, 0], [0, 1]]\n"
    ));
    assert!(
        short.contains("sensors[1].matrix") && short.contains("length 2"),
        "{short}"
    );
    let nan = bad(
        "[[sensors]]\nid = \"a\"\nbias = [0, nan, 0]\nmatrix = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n",
    );
    assert!(
        nan.contains("sensors[0].bias[1]") && nan.contains("NaN"),
        "{nan}"
    );
    let negative = bad(&format!("{good}[[sensors]]\nid = \"b\"\nbias = [0, 0, 0]\nmatrix = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\nexpected_magnitude = -5.5e-5\n"));
    assert!(
        negative.contains("sensors[1].expected_magnitude") && negative.contains("-0.000055"),
        "{negative}"
    );
    let missing = bad("[[sensors]]\nid = \"a\"\nbias = [0, 0, 0]\n");
    assert!(missing.contains("missing field `matrix`"), "{missing}");
}

#[test]
fn the_calibrator_loads_a_file_and_corrects_readings() {
    let folder = Folder::new("stage");
    let fits = two_fits();
    write_file(&folder.0.join("cal.toml"), &fits).unwrap();
    let ids: Vec<String> = ["a", "b", "c"].map(String::from).to_vec();

    // As a rig file names it.
    let mut stage: Box<dyn Calibrator> =
        toml::from_str("type = \"ellipsoid\"\nfile = \"cal.toml\"").unwrap();
    stage.prepare(&ids, &folder.0).unwrap();
    let stage = stage.instance();
    let described = stage.describe();
    assert!(
        described.contains("ellipsoid (hard/soft iron) from cal.toml for sensors a, b"),
        "{described}"
    );
    assert!(described.contains("uncorrected: c"), "{described}");

    let raw = general_distortion() * Vector3::new(3e-5, -2e-5, 4e-5) + bias();
    let mut field = raw;
    stage.correct(0, &mut field);
    assert_eq!(field, fits[0].1.correct(&raw));
    let mut field = raw;
    stage.correct(1, &mut field);
    assert_eq!(field, fits[1].1.correct(&raw));
    // Sensor c is not in the file: untouched.
    let mut field = raw;
    stage.correct(2, &mut field);
    assert_eq!(field, raw);
    // On the sphere after correction (to the noise of the fit).
    let mut field = general_distortion() * earth() + bias();
    stage.correct(0, &mut field);
    assert!((field.norm() - earth().norm()).abs() < 1e-3 * earth().norm());

    // A sensor id of the file that the rig does not have.
    let mut stage = Ellipsoid::new("cal.toml");
    let error = stage.prepare(&["a".to_string()], &folder.0).unwrap_err();
    assert_eq!(error.key, "file");
    assert!(
        error.message.contains("\"b\"") && error.message.contains("not in the rig"),
        "{error:?}"
    );
    // A file that is not there.
    let mut stage = Ellipsoid::new("absent.toml");
    let error = stage.prepare(&ids, &folder.0).unwrap_err();
    assert_eq!(error.key, "file");
    assert!(error.value.contains("absent.toml"), "{error:?}");
    // Unknown keys of the stage.
    assert!(
        toml::from_str::<Box<dyn Calibrator>>("type = \"ellipsoid\"\nfile = \"x\"\nfiles = 1")
            .is_err()
    );
    // It is in the catalog with its key.
    let info = magtrack_core::catalog::plugins()
        .into_iter()
        .find(|p| p.kind == PluginKind::Calibrator && p.name == "ellipsoid")
        .unwrap();
    assert_eq!(info.keys.len(), 1);
    assert_eq!(info.keys[0].name, "file");
}

#[test]
fn the_k4_fit_turns_with_the_sensor_frame() {
    // Li & Griffiths' constraint 4J - I^2 is built from invariants of M (its trace and the sum of
    // its principal minors), so the algebraic fit of readings in a turned sensor frame, R raw, is
    // the fit turned: R b and R A R^T. Where the constraint matters (noisy readings covering only
    // a cap, soft iron with off-diagonal terms), a constraint that is not invariant, such as one
    // weighting the cross terms f, g, h of the 2yz, 2xz, 2xy columns by -1 instead of -4, breaks
    // this by far more than rounding.
    let f = earth().norm();
    let turn = Rotation3::from_euler_angles(0.7, -1.1, 2.3).into_inner();
    for (half_angle, noise, n, seed) in [(60.0, 1e-7, 500, 20), (40.0, 2e-8, 1000, 21)] {
        let samples = cap(f64::to_radians(half_angle), noise, n, seed);
        let turned: Vec<Vector3<f64>> = samples.iter().map(|s| turn * s).collect();
        let options = FitOptions::default();
        let fit = fit_ellipsoid_algebraic(&samples, f, &options).unwrap();
        let fit_turned = fit_ellipsoid_algebraic(&turned, f, &options).unwrap();
        for fit in [&fit, &fit_turned] {
            assert!(
                !fit.warnings.iter().any(|w| w.contains("unconstrained")),
                "{:?}",
                fit.warnings
            );
        }
        let matrix_error =
            (fit_turned.matrix - turn * fit.matrix * turn.transpose()).norm() / fit.matrix.norm();
        let bias_error = (fit_turned.bias - turn * fit.bias).norm() / f;
        println!(
            "cap {half_angle} deg, noise {noise:e}, {n} samples: turned fit against fit turned: \
             matrix {matrix_error:.1e}, bias {bias_error:.1e} F (fit error {:.1e})",
            (fit.matrix - expected_matrix(&general_distortion()))
                .abs()
                .max()
        );
        // Rounding, amplified by the cap's conditioning: 1e-14 measured.
        assert!(matrix_error < 1e-11 && bias_error < 1e-11);
    }
}

#[test]
fn refinement_jacobian_matches_finite_differences() {
    // At random calibrations and readings off the ellipsoid (so that the residual, and with it
    // the derivative of the weight, is not zero): central differences, step 1e-6, agree to their
    // truncation and rounding error (~1e-11).
    let mut rng = ChaCha8Rng::seed_from_u64(30);
    let mut unit = || rng.random::<f64>() * 2.0 - 1.0;
    for _ in 0..20 {
        let bias = Vector3::new(unit(), unit(), unit()) * 0.3;
        let m = Matrix3::new(
            unit(),
            unit(),
            unit(),
            unit(),
            unit(),
            unit(),
            unit(),
            unit(),
            unit(),
        );
        let matrix = Matrix3::identity() + (m + m.transpose()) * 0.1;
        let p = pack(&bias, &matrix, 1.0);
        let direction = Vector3::new(unit(), unit(), unit()).normalize();
        let x = matrix.try_inverse().unwrap() * direction * (1.0 + 0.05 * unit()) + bias;
        let (_, gradient) = residual(&p, &x);
        for k in 0..9 {
            let h = 1e-6;
            let mut up = p;
            up[k] += h;
            let mut down = p;
            down[k] -= h;
            let difference = (residual(&up, &x).0 - residual(&down, &x).0) / (2.0 * h);
            assert!(
                (gradient[k] - difference).abs() < 1e-8,
                "parameter {k}: analytic {} against difference {difference}",
                gradient[k]
            );
        }
    }
}

#[test]
fn refinement_beats_the_algebraic_fit_on_a_cap() {
    // Readings within 60 degrees of one direction, 1 mG noise, 5000 samples, 10 seeds. The
    // algebraic fit's error there is mostly bias (the k = 4 fit leans towards a sphere): over 20
    // other seeds its RMS error is 1.47e-2 with 500 samples and 1.43e-2 with 5000. The refined
    // (maximum-likelihood) fit's error is statistical, about the linearised standard error: 3.9e-3
    // against 3.1e-3 over those 20 seeds, better than the algebraic fit in 20 of 20; here
    // 3.06e-3 against 3.12e-3 and 1.15e-2 algebraic, 10 of 10. An RMS over 10 seeds scatters by
    // ~25 %: the limits leave room for that, and no more than a factor 2 for the refined error
    // against its standard error.
    let f = earth().norm();
    let expected = expected_matrix(&general_distortion());
    let error = |(b, a): (Vector3<f64>, Matrix3<f64>)| {
        ((a - expected).norm_squared() + ((b - bias()) / f).norm_squared()).sqrt()
    };
    let (mut algebraic, mut refined, mut std, mut better) = (0.0, 0.0, 0.0, 0);
    let seeds = 10;
    for seed in 0..seeds {
        let samples = cap(60f64.to_radians(), 1e-7, 5000, 200 + seed);
        let (fit, d) =
            fit_with_diagnostics(&samples, f, &FitOptions::default(), Method::Geometric).unwrap();
        let (e_algebraic, e_refined) = (error(d.algebraic), error((fit.bias, fit.matrix)));
        println!(
            "seed {seed}: error algebraic {e_algebraic:.2e}, refined {e_refined:.2e} ({} \
             iterations), linearised std {:.2e}",
            d.iterations, d.weakest_std
        );
        algebraic += e_algebraic.powi(2);
        refined += e_refined.powi(2);
        std += d.weakest_std.powi(2);
        better += usize::from(e_refined < e_algebraic);
    }
    let rms = |sum: f64| (sum / seeds as f64).sqrt();
    let (algebraic, refined, std) = (rms(algebraic), rms(refined), rms(std));
    println!(
        "cap 60 deg, 1 mG, 5000 samples: RMS error algebraic {algebraic:.2e}, refined \
         {refined:.2e}, linearised std {std:.2e}; refined better in {better} of {seeds}"
    );
    assert!(
        refined < 0.5 * algebraic,
        "{refined:e} against {algebraic:e}"
    );
    assert!(refined < 2.0 * std, "{refined:e} against std {std:e}");
    assert!(better >= 8, "{better}");
}

#[test]
#[ignore = "Monte Carlo: cargo test --release -p magtrack-ellipsoid monte_carlo -- --ignored --nocapture"]
fn monte_carlo_of_the_noisy_recovery() {
    // The spread of the errors the noisy-recovery test measures, over 400 seeds, against the
    // Fisher-information prediction in that test's comment.
    let f = earth().norm();
    for (name, t) in [
        ("symmetric", symmetric_distortion()),
        ("general", general_distortion()),
    ] {
        let expected = expected_matrix(&t);
        let seeds = 400;
        let (mut gain, mut cross, mut offset, mut residual, mut worst) =
            (0.0, 0.0, 0.0, 0.0, 0.0f64);
        let predicted =
            1e-7 * ((t.try_inverse().unwrap().norm_squared() / 3.0) * (491.0 / 500.0)).sqrt();
        for seed in 0..seeds {
            let samples = readings(&t, &bias(), 1e-7, 500, 1000 + seed);
            let fit = fit_ellipsoid(&samples, f).unwrap();
            let e = fit.matrix - expected;
            gain += (0..3).map(|k| e[(k, k)].powi(2)).sum::<f64>() / 3.0;
            cross += (e[(1, 2)].powi(2) + e[(0, 2)].powi(2) + e[(0, 1)].powi(2)) / 3.0;
            offset += ((fit.bias - bias()) / f).norm_squared() / 3.0;
            residual += (fit.residual_after / predicted - 1.0).powi(2);
            worst = worst
                .max(e.abs().max() / 2e-4)
                .max((fit.bias - bias()).abs().max() / f / 1.4e-4);
        }
        let rms = |sum: f64| (sum / seeds as f64).sqrt();
        println!(
            "{name}: std of A_kk {:.2e}, A_kl {:.2e}, b_k / F {:.2e}; relative std of the \
             residual against its prediction {:.2e}; worst error over seeds {worst:.1} sigma",
            rms(gain),
            rms(cross),
            rms(offset),
            rms(residual)
        );
    }
}

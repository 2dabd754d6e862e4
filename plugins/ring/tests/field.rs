//! The ring against the on-axis closed form, the solid cylinder as the hole closes, and its
//! Jacobian against central differences; config keys and validation.

use magtrack_core::field::central_difference_jacobian;
use magtrack_core::{FieldJacobian, FieldModel, MagnetState, MU0};
use magtrack_cylinder::Cylinder;
use magtrack_fixtures::random::{near_or_far, random_unit};
use magtrack_ring::Ring;
use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};

/// (outer diameter, inner diameter, height): a common ring, a thin-walled one, a thick tube.
const SHAPES: [(f64, f64, f64); 3] = [
    (0.01, 0.005, 0.003),
    (0.02, 0.018, 0.002),
    (0.01, 0.002, 0.02),
];

#[test]
fn on_axis_matches_the_closed_form() {
    // B_z on the axis: J/2 [f_o(z + h/2) - f_o(z - h/2) - f_i(z + h/2) + f_i(z - h/2)],
    // f(s) = s / sqrt(s^2 + R^2), with J from the ring's volume when the moment is given.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    for (od, id, h) in SHAPES {
        let model = Ring::with_moment(0.3, od, id, h);
        let j = MU0 * 0.3 / model.volume();
        let f = |s: f64, r: f64| s / (s * s + r * r).sqrt();
        for _ in 0..20 {
            let u = random_unit(&mut rng);
            let magnet = MagnetState {
                position: Vector3::new(0.01, -0.02, 0.03),
                moment: u * 0.3,
            };
            for z in [
                0.0,
                0.3 * h,
                -0.49 * h,
                0.5001 * h,
                -0.7 * h,
                2.0 * h,
                -0.05,
                0.3,
            ] {
                let b = model.field(&magnet, &(magnet.position + u * z));
                let (zp, zm) = (z + h / 2.0, z - h / 2.0);
                let expected = j / 2.0
                    * (f(zp, od / 2.0) - f(zm, od / 2.0) - f(zp, id / 2.0) + f(zm, id / 2.0));
                let along = b.dot(&u);
                assert!(
                    (along - expected).abs() <= 1e-9 * expected.abs(),
                    "{od} {id} {h} at z {z}: {along:e} vs {expected:e}"
                );
                assert!((b - u * along).norm() <= 1e-9 * expected.abs());
            }
        }
    }
}

#[test]
fn remanence_and_moment_agree() {
    let ring = Ring::with_remanence(1.3, 0.01, 0.004, 0.005);
    let m = ring.moment();
    assert!((m - 1.3 * ring.volume() / MU0).abs() < 1e-12 * m);
    let by_moment = Ring::with_moment(m, 0.01, 0.004, 0.005);
    let magnet = MagnetState {
        position: Vector3::zeros(),
        moment: Vector3::new(0.0, 0.0, m),
    };
    // Inside the material the field of a ring of polarisation J: checked via the axis of the
    // wall's mid-radius point against the outer and inner cylinders of the same J.
    let point = Vector3::new(0.0035, 0.0, 0.001);
    let j = 1.3;
    let outer = Cylinder::with_remanence(j, 0.01, 0.005);
    let inner = Cylinder::with_remanence(j, 0.004, 0.005);
    let state = |c: &Cylinder| MagnetState {
        position: Vector3::zeros(),
        moment: Vector3::new(0.0, 0.0, c.moment()),
    };
    let expected = outer.field(&state(&outer), &point) - inner.field(&state(&inner), &point);
    for model in [&ring, &by_moment] {
        let b = model.field(&magnet, &point);
        assert!(
            (b - expected).norm() <= 1e-12 * expected.norm(),
            "{b} vs {expected}"
        );
    }
}

#[test]
fn closing_the_hole_gives_the_cylinder() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
    let (od, h) = (0.01905, 0.003175);
    let cylinder = Cylinder::with_moment(1.04, od, h);
    let mut previous = f64::INFINITY;
    for id in [1e-3 * od, 1e-4 * od, 1e-6 * od] {
        let ring = Ring::with_moment(1.04, od, id, h);
        let mut worst: f64 = 0.0;
        for _ in 0..200 {
            let magnet = MagnetState {
                position: Vector3::from_fn(|_, _| rng.random_range(-0.1..0.1)),
                moment: random_unit(&mut rng) * 1.04,
            };
            let point = magnet.position + random_unit(&mut rng) * rng.random_range(0.015..0.4);
            let (ours, jo) = ring.field_and_jacobian(&magnet, &point);
            let (theirs, jc) = cylinder.field_and_jacobian(&magnet, &point);
            let relative = (ours - theirs).norm() / theirs.norm();
            let dp = (jo.d_position - jc.d_position).norm() / jc.d_position.norm();
            let dm = (jo.d_moment - jc.d_moment).norm() / jc.d_moment.norm();
            worst = worst.max(relative).max(dp).max(dm);
        }
        // The hole's share of the field goes as (Di / Do)^2 at these distances.
        let bound = 4.0 * (id / od).powi(2) + 1e-12;
        assert!(worst <= bound, "Di/Do {}: {worst:e} > {bound:e}", id / od);
        assert!(worst <= previous);
        previous = worst;
    }
}

/// Fourth-order central differences (steps 1e-4 relative to the distance and the moment): their
/// truncation is 1e-16 relative and their error is the field's rounding over the step (1e4 times
/// it), so they hold the analytic Jacobian tighter than the core's second-order reference. (With
/// steps of 1e-3, away from the surfaces, the two agree to 1e-10.)
fn fourth_order(model: &Ring, magnet: &MagnetState, point: &Vector3<f64>) -> FieldJacobian {
    let hp = 1e-4 * (point - magnet.position).norm();
    let hm = 1e-4 * magnet.moment.norm();
    let mut jac = FieldJacobian {
        d_position: Matrix3::zeros(),
        d_moment: Matrix3::zeros(),
    };
    for j in 0..3 {
        let at = |dp: f64, dm: f64| {
            let mut s = *magnet;
            s.position[j] += dp;
            s.moment[j] += dm;
            model.field(&s, point)
        };
        let d = |f: &dyn Fn(f64) -> Vector3<f64>, h: f64| {
            ((f(h) - f(-h)) * 8.0 - (f(2.0 * h) - f(-2.0 * h))) / (12.0 * h)
        };
        jac.d_position.set_column(j, &d(&|t| at(t, 0.0), hp));
        jac.d_moment.set_column(j, &d(&|t| at(0.0, t), hm));
    }
    jac
}

/// Distance from `point` to the ring's surfaces (faces, mantles) in its frame.
fn to_surface(model: &Ring, magnet: &MagnetState, point: &Vector3<f64>) -> f64 {
    let u = magnet.moment.normalize();
    let d = point - magnet.position;
    let z = d.dot(&u);
    let rho = (d - u * z).norm();
    let (ro, ri, half) = (
        model.outer_diameter.si / 2.0,
        model.inner_diameter.si / 2.0,
        model.height.si / 2.0,
    );
    let in_span = |lo: f64, hi: f64, x: f64| x >= lo && x <= hi;
    let mut best = f64::INFINITY;
    for r in [ro, ri] {
        // Distance to the mantle segment rho = r, |z| <= half.
        let dz = (z.abs() - half).max(0.0);
        best = best.min(((rho - r).powi(2) + dz * dz).sqrt());
    }
    for face in [half, -half] {
        // Distance to the annular face z = face, ri <= rho <= ro.
        let dr = if in_span(ri, ro, rho) {
            0.0
        } else {
            (rho - ro).max(ri - rho)
        };
        best = best.min(((z - face).powi(2) + dr * dr).sqrt());
    }
    best
}

#[test]
fn analytic_jacobian_matches_central_differences() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    let (mut worst_core, mut worst_fourth): (f64, f64) = (0.0, 0.0);
    let mut checked = 0;
    for (od, id, h) in SHAPES {
        let model = Ring::with_moment(1.0, od, id, h);
        for i in 0..400 {
            // Near (in the hole and the material too) and far (to 40 cm); every tenth point on
            // the axis.
            let (magnet, point, distance) = near_or_far(&mut rng, i, od);
            // The differences must not step across a surface (B jumps on the mantles).
            if to_surface(&model, &magnet, &point) < 5e-3 * distance {
                continue;
            }
            checked += 1;
            let (b, analytic) = model.field_and_jacobian(&magnet, &point);
            let (b_fd, numeric) = central_difference_jacobian(&model, &magnet, &point);
            assert_eq!(b, b_fd);
            let fourth = fourth_order(&model, &magnet, &point);
            // Floors where a block nearly vanishes (the gradient at the centre of a long tube).
            let floor_p = 1e-11 * b.norm() / distance;
            let floor_m = 1e-11 * b.norm() / magnet.moment.norm();
            let (ep, em) = (
                (analytic.d_position - fourth.d_position).norm()
                    / (fourth.d_position.norm() + floor_p / 1e-8),
                (analytic.d_moment - fourth.d_moment).norm()
                    / (fourth.d_moment.norm() + floor_m / 1e-8),
            );
            // The field's rounding over the step (1e-11 relative, more where the ends' and the two
            // cylinders' terms cancel: by (distance / Ri)^2 and s_o + s_i).
            let (so, si) = model.scalings();
            let limit = 1e-7 + 1e-13 / 1e-4 * (2.0 * distance / id).powi(2) * (so + si);
            worst_fourth = worst_fourth.max(ep.max(em) / limit);
            assert!(
                ep < limit && em < limit,
                "{od} {id} {h} at {distance}: {ep:e} {em:e} against fourth-order differences"
            );
            // The core's reference (second order, step 1e-6): the same rounding over a step 100
            // times smaller.
            let core = ((analytic.d_position - numeric.d_position).norm()
                / numeric.d_position.norm())
            .max((analytic.d_moment - numeric.d_moment).norm() / numeric.d_moment.norm());
            let core_limit = 1e-6 + 1e-13 / 1e-6 * (2.0 * distance / id).powi(2) * (so + si);
            worst_core = worst_core.max(core / core_limit);
            assert!(
                core < core_limit,
                "{od} {id} {h} at {distance}: {core:e} against the core's"
            );
            // dB/dr is symmetric and trace-free off the surfaces.
            let g = -analytic.d_position;
            assert!((g - g.transpose()).norm() < 1e-10 * g.norm());
            assert!(g.trace().abs() < 1e-9 * g.norm());
        }
    }
    assert!(checked > 1000, "{checked}");
    eprintln!(
        "{checked} points; worst difference to fourth-order differences {worst_fourth:.3} of the limit, \
         to the core's central differences {worst_core:.3} of its limit"
    );
}

#[test]
fn config_and_validation() {
    let model: Box<dyn FieldModel> = toml::from_str(
        "type = \"ring\"\nremanence = \"1.3 T\"\nouter_diameter = \"10 mm\"\ninner_diameter = \"5 mm\"\nheight = \"3 mm\"",
    )
    .unwrap();
    model.validate().unwrap();
    let volume = std::f64::consts::PI * (0.005f64.powi(2) - 0.0025f64.powi(2)) * 0.003;
    assert!(
        (model.moment() - 1.3 * volume / MU0).abs() < 1e-12,
        "{}",
        model.moment()
    );
    let geometry = model.geometry().unwrap();
    assert_eq!(geometry["shape"], "ring");
    assert!((geometry["volume"].as_f64().unwrap() - volume).abs() < 1e-18);

    let error = |text: &str| {
        let model: Box<dyn FieldModel> = toml::from_str(text).unwrap();
        model.validate().unwrap_err()
    };
    let e = error("type = \"ring\"\nmoment = 0.1\nouter_diameter = \"5 mm\"\ninner_diameter = \"5 mm\"\nheight = \"1 mm\"");
    assert_eq!(e.key, "inner_diameter");
    assert!(
        e.message.contains("less than outer_diameter"),
        "{}",
        e.message
    );
    let e = error("type = \"ring\"\nmoment = 0.1\nouter_diameter = \"5 mm\"\ninner_diameter = \"6 mm\"\nheight = \"1 mm\"");
    assert_eq!(e.key, "inner_diameter");
    for (key, text) in [
        ("outer_diameter", "moment = 0.1\nouter_diameter = \"-5 mm\"\ninner_diameter = \"1 mm\"\nheight = \"1 mm\""),
        ("inner_diameter", "moment = 0.1\nouter_diameter = \"5 mm\"\ninner_diameter = 0\nheight = \"1 mm\""),
        ("height", "moment = 0.1\nouter_diameter = \"5 mm\"\ninner_diameter = \"1 mm\"\nheight = 0"),
        ("moment", "moment = -0.1\nouter_diameter = \"5 mm\"\ninner_diameter = \"1 mm\"\nheight = \"1 mm\""),
        ("remanence", "remanence = \"-1 T\"\nouter_diameter = \"5 mm\"\ninner_diameter = \"1 mm\"\nheight = \"1 mm\""),
        ("moment", "moment = 0.1\nremanence = \"1 T\"\nouter_diameter = \"5 mm\"\ninner_diameter = \"1 mm\"\nheight = \"1 mm\""),
        ("moment", "outer_diameter = \"5 mm\"\ninner_diameter = \"1 mm\"\nheight = \"1 mm\""),
    ] {
        let e = error(&format!("type = \"ring\"\n{text}"));
        assert_eq!(e.key, key, "{text}: {e:?}");
    }
    // A missing key and a unit of the wrong dimension are refused when parsing, naming the key.
    let missing = toml::from_str::<Box<dyn FieldModel>>(
        "type = \"ring\"\nmoment = 0.1\nouter_diameter = \"5 mm\"\nheight = \"1 mm\"",
    )
    .unwrap_err();
    assert!(missing.to_string().contains("inner_diameter"), "{missing}");
    let wrong = toml::from_str::<Box<dyn FieldModel>>(
        "type = \"ring\"\nmoment = 0.1\nouter_diameter = \"5 T\"\ninner_diameter = \"1 mm\"\nheight = \"1 mm\"",
    )
    .unwrap_err();
    assert!(wrong.to_string().contains("length"), "{wrong}");
}

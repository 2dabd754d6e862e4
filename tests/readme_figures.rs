//! Every simulation figure the README and the `docs/` pages state (the simulate report, the
//! estimators, what was tested), held to what the code computes.
//!
//! The tests read the pages' tables and sentences themselves, so a figure changed on a page
//! without the code, or the code without the page, fails here. They run the library calls
//! `magtrack simulate` makes (`load_rig`, `ErrorModel::from_rig` or `default_sweep`, `simulate`,
//! `Report::for_noise`, `print_table`).
//!
//! Two kinds of check, kept apart:
//! - Pins. A seeded simulation is deterministic, so a figure is pinned to its last printed digit:
//!   the value the code computes, rounded to as many decimals as the page prints, must read the
//!   same. That says the page is what the command prints, not that the figure is right.
//! - Physics. Where the readings carry random noise, the RMS error must lie within the statistical
//!   band of the Cramér-Rao bound (`within_band_of_the_bound`); exact data must obey closed forms
//!   (a mount offset shifts every pose rigidly; a dipole's bound scales as the fourth power of the
//!   distance). Without random noise (resolution only) the bound column is the resolution's noise
//!   equivalent, no bound, and nothing statistical is claimed about it.

mod common;

use magtrack::commands::print_table;
use magtrack_core::{Rig, SensorReading, Solver};
use magtrack_fixtures::readme::{docs, table, text as readme};
use magtrack_sim::report::Bound;
use magtrack_sim::{compare, default_sweep, simulate, ErrorModel, PointResult, Report};
use magtrack_tracker::pose_problem::{MagnetTerm, PoseProblem};
use magtrack_tracker::{position_crlb, Tracker};
use nalgebra::Vector3;
use std::collections::HashSet;

/// Standard deviations of the RMS estimate allowed between an RMS error and its bound.
const SIGMAS: f64 = 4.0;
/// One milligauss, T.
const MILLIGAUSS: f64 = 1e-7;

/// Whether `printed` (a number, as a page prints it) is `value` rounded to as many decimals.
fn pinned(printed: &str, value: f64) -> bool {
    let decimals = printed.split_once('.').map_or(0, |(_, d)| d.len());
    printed.parse::<f64>().is_ok() && format!("{value:.decimals$}") == printed
}

/// The number in front of `unit` in a cell such as "4.76 mm res-equiv" or "73.6 %".
fn number_before<'a>(cell: &'a str, unit: &str) -> &'a str {
    cell.split_once(&format!(" {unit}"))
        .unwrap_or_else(|| panic!("no {unit:?} in {cell:?}"))
        .0
}

fn load(config: &str) -> Rig {
    magtrack::load_rig(Some(&common::root().join("configs").join(config))).unwrap()
}

/// What `magtrack simulate` computes for `rig`: its points and report.
fn simulate_rig(rig: &Rig) -> (Vec<PointResult>, Report) {
    let errors = ErrorModel::from_rig(rig);
    let points = simulate(rig, &errors, &|| {}).unwrap();
    let report = Report::for_noise(&points, &errors.noise);
    (points, report)
}

/// What `magtrack simulate --sweep` computes: every case's name, points and report.
fn sweep(rig: &Rig) -> Vec<(String, Vec<PointResult>, Report)> {
    default_sweep(rig)
        .into_iter()
        .map(|case| {
            let points = simulate(rig, &case.errors, &|| {}).unwrap();
            let report = Report::for_noise(&points, &case.errors.noise);
            (case.name, points, report)
        })
        .collect()
}

/// Whether the RMS error of `points` (readings with random noise) is their Cramér-Rao bound to
/// within `SIGMAS` standard deviations of the RMS estimate; returns the ratio and the tolerance.
///
/// For an efficient tracker, pose i's squared error |e_i|^2 has mean trace C_i = c_i^2 (C_i its
/// bound, c_i the `crlb` column) and variance 2 trace(C_i^2) <= 2 c_i^4 (equality when one
/// direction carries all of it). White noise is drawn afresh every frame, so the errors of
/// different poses are independent and the mean square over n poses has relative standard
/// deviation at most sqrt(2 sum c_i^4) / sum c_i^2; the RMS has half of it. This upper bound makes
/// the band wider, not narrower. A bias of the fit (a nonlinear regime) or a bound that misstates
/// the noise (quantisation counted as variance q^2 / 12 beside the white noise) would put the RMS
/// outside it.
fn within_band_of_the_bound(points: &[&PointResult]) -> (bool, f64, f64) {
    let mean_square = |f: &dyn Fn(&PointResult) -> f64| points.iter().map(|p| f(p)).sum::<f64>();
    let error = mean_square(&|p| p.error * p.error);
    let bound = mean_square(&|p| p.crlb * p.crlb);
    let fourth = mean_square(&|p| p.crlb.powi(4));
    let sd = (fourth / 2.0).sqrt() / bound;
    let ratio = (error / bound).sqrt();
    ((ratio - 1.0).abs() < SIGMAS * sd, ratio, SIGMAS * sd)
}

fn in_bin(points: &[PointResult], lower: f64, upper: Option<f64>) -> Vec<&PointResult> {
    points
        .iter()
        .filter(|p| p.distance >= lower && upper.is_none_or(|u| p.distance < u))
        .collect()
}

/// The fenced block after `intro`, without its fences.
fn block_after<'a>(readme: &'a str, intro: &str) -> &'a str {
    let start = readme
        .find(intro)
        .unwrap_or_else(|| panic!("{intro:?} not in the README"));
    let open = start + readme[start..].find("```text\n").unwrap() + "```text\n".len();
    let close = open + readme[open..].find("```").unwrap();
    &readme[open..close]
}

#[test]
fn the_default_report_block_is_what_simulate_prints() {
    let readme = readme();
    let block = block_after(
        &readme,
        "What the embedded default (`magtrack simulate`) prints",
    );
    let (_, report) = simulate_rig(&magtrack::load_rig(None).unwrap());
    let mut printed = Vec::new();
    print_table(&mut printed, &report).unwrap();
    assert_eq!(
        block,
        String::from_utf8(printed).unwrap(),
        "README's default report block differs from what `magtrack simulate` prints"
    );
}

#[test]
fn every_trial_tracks_its_own_poses_and_the_seed_reproduces_them() {
    let rig = magtrack::load_rig(None).unwrap();
    let (points, _) = simulate_rig(&rig);
    assert_eq!(
        points.len(),
        magtrack_sim::simulation(&rig).trials * magtrack_sim::simulation(&rig).trajectory.points
    );
    let truths: HashSet<[u64; 3]> = points
        .iter()
        .map(|p| p.truth.map(f64::to_bits).into())
        .collect();
    assert_eq!(truths.len(), points.len(), "trials repeat poses");
    let (again, _) = simulate_rig(&rig);
    // Compared as printed: a pose's covariance holds NaN for states not estimated.
    assert!(
        format!("{points:?}") == format!("{again:?}"),
        "one seed, one result"
    );
    let mut other = magtrack::load_rig(None).unwrap();
    other.section_mut::<magtrack_sim::SimulationConfig>().seed += 1000;
    let (moved, _) = simulate_rig(&other);
    assert!(points.iter().zip(&moved).all(|(a, b)| a.truth != b.truth));
}

/// The sensors' noise a rigs-table cell names: "3 mG resolution" or "3 mG resolution + 1 mG white".
fn noise_of(cell: &str) -> (f64, f64) {
    let mut resolution = 0.0;
    let mut white = 0.0;
    for part in cell.split(" + ") {
        let (value, kind) = part
            .split_once(" mG ")
            .unwrap_or_else(|| panic!("{cell:?}"));
        let value: f64 = value.parse().unwrap();
        match kind {
            "resolution" => resolution = value * MILLIGAUSS,
            "white" => white = value * MILLIGAUSS,
            _ => panic!("unknown noise {part:?}"),
        }
    }
    (resolution, white)
}

#[test]
fn the_rigs_table_is_what_simulate_prints_for_each_config() {
    let readme = readme();
    let rows = table(&readme, "| rig | sensors | noise |");
    assert!(rows.len() >= 4, "{rows:?}");
    for row in &rows[1..] {
        let name = row[0].split('`').nth(1).unwrap();
        let rig = load(&format!("{name}.toml"));
        let (_, report) = simulate_rig(&rig);
        let total = &report.total;
        assert_eq!(row[1], rig.sensors.len().to_string(), "{name}: sensors");
        let (resolution, white) = noise_of(&row[2]);
        for s in &rig.sensors {
            assert!(
                (s.noise.resolution - resolution).abs() < 1e-12
                    && (s.noise.white - white).abs() < 1e-12,
                "{name}: noise {:?} vs README {:?}",
                s.noise,
                row[2]
            );
        }
        assert!(
            pinned(number_before(&row[3], "mm"), total.rms_error * 1e3),
            "{name}: RMS {} mm vs README {:?}",
            total.rms_error * 1e3,
            row[3]
        );
        let kind = row[4].rsplit(' ').next().unwrap();
        let want = match report.bound {
            Bound::CramerRao => "CRLB",
            Bound::ResolutionEquivalent => "res-equiv",
        };
        assert_eq!(kind, want, "{name}: the bound column's kind");
        assert!(
            pinned(number_before(&row[4], "mm"), total.crlb * 1e3),
            "{name}: bound {} mm vs README {:?}",
            total.crlb * 1e3,
            row[4]
        );
        assert!(
            pinned(number_before(&row[5], "%"), total.under_goal * 100.0),
            "{name}: under 5 mm {} % vs README {:?}",
            total.under_goal * 100.0,
            row[5]
        );
        // The turning rig's sentence: "over all poses A deg against a bound of B deg".
        if let Some(bound) = total.angle_crlb {
            let flat = readme.split_whitespace().collect::<Vec<_>>().join(" ");
            let intro = "over all poses ";
            let rest = &flat[flat.find(intro).expect("the angle sentence") + intro.len()..];
            let (angle, rest) = rest.split_once(" deg against a bound of ").unwrap();
            let bound_printed = rest.split_once(" deg").unwrap().0;
            let degrees = |v: f64| v.to_degrees();
            let rms = total.rms_angle_error.unwrap();
            assert!(
                pinned(angle, degrees(rms)) && pinned(bound_printed, degrees(bound)),
                "{name}: angle {} deg, bound {} deg vs README {angle} / {bound_printed}",
                degrees(rms),
                degrees(bound)
            );
        }
    }
}

#[test]
fn rigs_with_white_noise_track_at_their_cramer_rao_bound() {
    let mut checked = 0;
    for config in [
        "seed-one-sensor.toml",
        "seed-two-sensors.toml",
        "cube-eight-sensors.toml",
    ] {
        let rig = load(config);
        let (points, report) = simulate_rig(&rig);
        if report.bound != Bound::CramerRao {
            continue;
        }
        let all: Vec<&PointResult> = points.iter().collect();
        let (ok, ratio, tolerance) = within_band_of_the_bound(&all);
        eprintln!("{config}: RMS / CRLB {ratio:.4}, allowed 1 +- {tolerance:.4}");
        assert!(ok, "{config}: RMS / CRLB {ratio}, allowed 1 +- {tolerance}");
        checked += 1;
    }
    assert!(checked > 0, "no rig with white noise left to check");
}

#[test]
fn the_sweep_table_is_what_simulate_sweep_prints() {
    let page = docs("simulate-report.md");
    let rows = table(&page, "| case | 5-10 cm |");
    let results = sweep(&magtrack::load_rig(None).unwrap());
    assert_eq!(
        rows.len() - 1,
        results.len(),
        "one docs/simulate-report.md row per sweep case"
    );
    let header = &rows[0];
    for row in &rows[1..] {
        let (_, _, report) = results
            .iter()
            .find(|(name, _, _)| *name == row[0])
            .unwrap_or_else(|| {
                panic!(
                    "docs/simulate-report.md case {:?} is not in the sweep",
                    row[0]
                )
            });
        for (label, cell) in header[1..].iter().zip(&row[1..]) {
            let bin = report
                .bins
                .iter()
                .find(|b| b.label == *label)
                .unwrap_or_else(|| panic!("no bin {label}"));
            assert!(
                pinned(cell, bin.rms_error * 1e3),
                "{}, {label}: RMS {} mm vs docs/simulate-report.md {cell}",
                row[0],
                bin.rms_error * 1e3
            );
        }
    }
}

#[test]
fn sweep_physics_white_noise_at_the_bound_offsets_rigid_systematics_near_noise_far() {
    let rig = magtrack::load_rig(None).unwrap();
    let results = sweep(&rig);
    let case = |name: &str| {
        results
            .iter()
            .find(|(n, _, _)| n.starts_with(name))
            .unwrap_or_else(|| panic!("no sweep case {name}"))
    };
    // White noise: in every bin, the RMS error is the CRLB within its statistical band.
    let (_, points, report) = case("white noise");
    assert_eq!(report.bound, Bound::CramerRao);
    for bin in &report.bins {
        let (ok, ratio, tolerance) =
            within_band_of_the_bound(&in_bin(points, bin.lower, bin.upper));
        eprintln!(
            "white noise, {}: RMS / CRLB {ratio:.4}, allowed 1 +- {tolerance:.4}",
            bin.label
        );
        assert!(
            ok,
            "white noise, {}: RMS / CRLB {ratio}, allowed 1 +- {tolerance}",
            bin.label
        );
    }
    // A sensor or magnet mount offset of 1 mm, exact data otherwise: the field depends only on
    // the magnet's position relative to the sensor, so every pose is off by exactly 1 mm (to the
    // solver's convergence, far below 1 um).
    for name in ["sensor position 1 mm", "magnet position 1 mm"] {
        let (_, points, _) = case(name);
        let worst = points
            .iter()
            .map(|p| (p.error - 1e-3).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-6, "{name}: an error is {worst} m off 1 mm");
    }
    // docs/simulate-report.md: systematic errors (scale, rotations) dominate near the sensor,
    // noise and bias far from it.
    let rms = |name: &str, bin: usize| case(name).2.bins[bin].rms_error;
    let systematic = ["scale", "sensor rotation", "magnet rotation"];
    let random_or_bias = ["white noise", "bias"];
    let last = case("bias").2.bins.len() - 1;
    for s in systematic {
        for r in random_or_bias {
            assert!(rms(s, 0) > rms(r, 0), "nearest bin: {s} vs {r}");
            assert!(rms(s, last) < rms(r, last), "farthest bin: {s} vs {r}");
        }
    }
}

#[test]
fn one_sensor_crosses_five_millimetres_past_25_cm_and_its_bound_grows_as_r_to_the_fourth() {
    let rig = magtrack::load_rig(None).unwrap();
    let (points, report) = simulate_rig(&rig);
    // "crosses 5 mm past 25 cm": every bin closer than 25 cm is under 5 mm RMS, the last above.
    let (last, closer) = report.bins.split_last().unwrap();
    assert_eq!(last.lower, 0.25);
    assert!(closer.iter().all(|b| b.rms_error < 5e-3), "{closer:?}");
    assert!(last.rms_error > 5e-3, "{last:?}");
    // The bound of one dipole seen by one sensor: J = dB/dp scales as r^-4 along a ray from the
    // sensor, so sqrt(trace(CRLB)) scales as r^4 exactly.
    let geometry = Tracker::uncalibrated(&rig).sensors().to_vec();
    let sensor = rig.sensors[0].pose.position;
    let bound = |p: Vector3<f64>| {
        position_crlb(
            rig.magnets[0].model.as_ref(),
            &rig.magnets[0].state_at(p),
            &geometry,
        )
        .unwrap()
        .trace()
        .sqrt()
    };
    for p in points.iter().step_by(997) {
        let scaled = sensor + 1.2 * (p.truth - sensor);
        let ratio = bound(scaled) / bound(p.truth);
        assert!(
            (ratio / 1.2f64.powi(4) - 1.0).abs() < 1e-9,
            "at {}: {ratio}",
            p.truth
        );
    }
}

/// docs/testing.md's sentence on Gauss-Newton from a poor start: "GN runs off to about 1eN m
/// and reports `status`, while LM converges to the truth". The data are exact, so the run is
/// deterministic; the page states the distance to its order of magnitude.
#[test]
fn the_gauss_newton_sentence_holds() {
    let page = docs("testing.md");
    let intro = "from a poor start\n  GN runs off to about ";
    let start = page
        .find(intro)
        .unwrap_or_else(|| panic!("{intro:?} not in docs/testing.md"))
        + intro.len();
    let rest = &page[start..];
    let exponent: i32 = rest[rest.find("1e").unwrap() + 2..rest.find(" m").unwrap()]
        .parse()
        .unwrap();
    let status = rest.split('`').nth(1).unwrap();

    // The readings are the nominal model's: exact (the config's injected errors play no part).
    let rig = load("seed-two-sensors.toml");
    let truth = Vector3::new(0.0, 0.0, 0.15);
    let start = Vector3::new(0.12, 0.1, 0.02);
    let state = rig.magnets[0].state_at(truth);
    let readings: Vec<SensorReading> = rig
        .sensors
        .iter()
        .enumerate()
        .map(|(k, s)| {
            SensorReading::new(
                k,
                s.pose
                    .to_sensor(&rig.magnets[0].model.field(&state, &s.pose.position)),
            )
        })
        .collect();
    let geometry = Tracker::uncalibrated(&rig).sensors().to_vec();
    let solve = |solver: &dyn Solver| {
        let magnet = [MagnetTerm::at_moment(
            rig.magnets[0].model.as_ref(),
            &(rig.magnets[0].direction * rig.magnets[0].strength),
        )];
        let mut problem = PoseProblem::position(&magnet, &geometry, &readings);
        let mut x = [start.x, start.y, start.z];
        let report = solver
            .instance(3, 3 * readings.len())
            .solve(&mut problem, &mut x);
        (Vector3::from(x), report.termination)
    };
    let (x_gn, gn) = solve(&magtrack_gauss_newton::GaussNewton::default());
    let (x_lm, lm) = solve(&magtrack_lm::LevenbergMarquardt::default());
    let magnitude = x_gn.norm().log10().round() as i32;
    assert_eq!(
        magnitude,
        exponent,
        "GN stopped {} m out; docs/testing.md says about 1e{exponent} m",
        x_gn.norm()
    );
    assert_eq!(gn.as_str(), status, "GN's termination");
    assert!(
        lm.is_success() && (x_lm - truth).norm() < 1e-6,
        "LM: {lm:?} at {x_lm}"
    );
}

/// The estimator tables: what `simulate --estimator` computes for each rig (the third with the
/// `[estimator]` docs/estimators.md names appended), pinned cell by cell.
#[test]
fn the_estimator_tables_are_what_simulate_compares() {
    let page = docs("estimators.md");
    let stiff = "\n[estimator]\ntype = \"ekf\"\nprocess_noise.position = \"1 cm/s^1.5\"\n";
    assert!(page.contains("`process_noise.position = \"1 cm/s^1.5\"`"));
    for (header, config, extra) in [
        ("| seed-two-sensors |", "seed-two-sensors.toml", ""),
        ("| cube-eight-sensors |", "cube-eight-sensors.toml", ""),
        (
            "| seed-two-sensors, stiff |",
            "seed-two-sensors.toml",
            stiff,
        ),
    ] {
        let path = common::root().join("configs").join(config);
        let text = std::fs::read_to_string(&path).unwrap() + extra;
        magtrack::plugins::link();
        let rig = Rig::parse(&text, &path).unwrap();
        let rows = table(&page, header);
        let names: Vec<&str> = rows[1..].iter().map(|r| r[0].as_str()).collect();
        assert_eq!(names, ["frame-by-frame", "ekf", "ukf"], "{header}");
        let results = compare(&rig, &ErrorModel::from_rig(&rig), &names, &|| {}).unwrap();
        let labels: Vec<String> = results[0]
            .report
            .bins
            .iter()
            .map(|b| b.label.clone())
            .chain(["all".to_string(), "lag ms".to_string(), "gated".to_string()])
            .collect();
        assert_eq!(rows[0][1..], labels[..], "{header}");
        for (row, result) in rows[1..].iter().zip(&results) {
            let values = result
                .report
                .bins
                .iter()
                .chain([&result.report.total])
                .map(|b| b.rms_error * 1e3)
                .chain([result.lag * 1e3, result.gated * 100.0]);
            for (cell, value) in row[1..].iter().zip(values) {
                let printed = cell.trim_end_matches(" %");
                assert!(
                    pinned(printed, value),
                    "{header} {}: {cell} vs {value}",
                    row[0]
                );
            }
        }
    }
}

/// docs/estimators.md's `[estimator]` block is a valid section, and its values are the defaults.
#[test]
fn the_documented_estimator_block_parses_to_the_defaults() {
    let page = docs("estimators.md");
    let start = page.find("```toml\n[estimator]\ntype = \"ekf\"").unwrap() + "```toml\n".len();
    let block = &page[start..start + page[start..].find("```").unwrap()];
    let path = common::root().join("configs/seed-two-sensors.toml");
    let text = std::fs::read_to_string(&path).unwrap() + "\n" + block;
    magtrack::plugins::link();
    let rig = Rig::parse(&text, &path).unwrap();
    let config = magtrack_tracker::estimator_config(&rig, None).unwrap();
    let defaults =
        magtrack_tracker::estimator_config(&load("seed-two-sensors.toml"), Some("ekf")).unwrap();
    assert_eq!(config.typetag_name(), "ekf");
    let (written, default) = (
        serde_json::to_value(&config).unwrap(),
        serde_json::to_value(&defaults).unwrap(),
    );
    // The block writes gate_p out; the default takes it from the rig's gate (1e-6 too).
    assert_eq!(written["gate_p"], 1e-6);
    for key in [
        "motion",
        "reacquire_after",
        "initialise",
        "initial_velocity",
        "process_noise",
    ] {
        let (a, b) = (&written[key], &default[key]);
        assert!(
            a == b || key == "process_noise" && close(a, b),
            "{key}: {a} vs {b}"
        );
    }
}

/// Whether two JSON objects of numbers (or null for a default) agree to 1e-12 relative.
fn close(a: &serde_json::Value, b: &serde_json::Value) -> bool {
    let defaults = magtrack_kalman::ProcessNoise::default();
    let position = magtrack_kalman::MotionModel::ConstantVelocity;
    let value = |v: &serde_json::Value, key: &str| -> f64 {
        match (v[key].as_f64(), key) {
            (Some(x), _) => x,
            (None, "position") => defaults.position(position),
            _ => f64::NAN,
        }
    };
    ["position", "direction", "strength", "background"]
        .iter()
        .all(|k| {
            let (x, y) = (value(a, k), value(b, k));
            (x - y).abs() <= 1e-12 * x.abs().max(y.abs())
        })
}

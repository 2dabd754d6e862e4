//! `magtrack simulate`: the seed study's simulation on any rig, or its Figure 4 sweep.

use crate::error::{CliError, InputError, Result};
use crate::output::output_dir;
use crate::plot;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use magtrack_core::{Invalid, Pose, Rig};
use magtrack_sim::calibration_data::RawSample;
use magtrack_sim::{
    compare, default_sweep, simulate, simulate_recording_first, simulation, Comparison, ErrorModel,
    PointResult, Report, SimulationConfig,
};
use std::io::{IsTerminal, Write};
use std::path::Path;
use std::time::Instant;

// One parameter per command-line option of `simulate`.
#[allow(clippy::too_many_arguments)]
pub fn run(
    config: Option<&Path>,
    out: Option<&Path>,
    trials: Option<usize>,
    seed: Option<u64>,
    sweep: bool,
    emit_calibration_data: Option<&Path>,
    write_samples: Option<&Path>,
    truth_model: Option<&str>,
    estimators: &[String],
) -> Result<()> {
    crate::paths::refuse_output_over_input(write_samples, &[("--config", config)])?;
    let mut rig = crate::load_rig(config)?;
    crate::warn_about(&rig);
    if let Some(text) = truth_model {
        rig.section_mut::<SimulationConfig>().truth_model = Some(parse_truth_model(text)?);
    }
    if let Some(model) = &simulation(&rig).truth_model {
        println!(
            "readings from the {} model, tracked with the {} model",
            model.typetag_name(),
            rig.magnets[0].model.typetag_name()
        );
    }
    if let Some(trials) = trials {
        if trials == 0 {
            return Err(InputError::Value {
                file: "--trials".into(),
                invalid: Invalid::new("trials", 0, "must be at least 1"),
            }
            .into());
        }
        rig.section_mut::<SimulationConfig>().trials = trials;
    }
    if let Some(seed) = seed {
        rig.section_mut::<SimulationConfig>().seed = seed;
    }
    check_size(&rig, trials.is_some())?;
    let dir = output_dir(out, if sweep { "sweep" } else { "simulate" }, &rig.name)?;
    let estimator = magtrack_tracker::estimator_config(&rig, None)?;
    println!(
        "rig {} ({}): {} sensor{}, {} trials x {} poses, seed {}, solver {}, estimator {}",
        rig.name,
        rig.source.display(),
        rig.sensors.len(),
        if rig.sensors.len() == 1 { "" } else { "s" },
        simulation(&rig).trials,
        simulation(&rig).trajectory.points,
        simulation(&rig).seed,
        rig.solver.typetag_name(),
        estimator.typetag_name(),
    );
    if let Some(data_dir) = emit_calibration_data {
        super::calibrate::emit_data(&rig, data_dir)?;
    }
    if sweep {
        run_sweep(&rig, &dir)
    } else if !estimators.is_empty() {
        run_comparison(&rig, &dir, estimators)
    } else {
        run_single(&rig, &dir, write_samples)
    }
}

/// The most poses one run simulates: every pose is held for the report, so more would not fit in
/// a workstation's memory (about a kilobyte each).
pub const MAX_POSES: usize = 5_000_000;

/// Refuses trials x points beyond [`MAX_POSES`] before anything is allocated.
fn check_size(rig: &Rig, from_flag: bool) -> Result<()> {
    let simulation = simulation(rig);
    let (trials, points) = (simulation.trials, simulation.trajectory.points);
    let poses = trials.saturating_mul(points);
    if poses <= MAX_POSES {
        return Ok(());
    }
    let (file, key) = if from_flag {
        ("--trials".into(), "trials")
    } else {
        (rig.source.clone(), "simulation.trials")
    };
    let bytes = poses.saturating_mul(std::mem::size_of::<PointResult>()) as f64;
    Err(InputError::Value {
        file,
        invalid: Invalid::new(
            key,
            trials,
            format!(
                "{trials} trials x {points} poses would hold {:.3e} GB of results in memory; at most {MAX_POSES} poses per run (at most {} trials of this path)",
                bytes / 1e9,
                MAX_POSES / points.max(1)
            ),
        ),
    }
    .into())
}

fn progress(total: u64, label: &str) -> ProgressBar {
    let bar = ProgressBar::with_draw_target(
        Some(total),
        if std::io::stderr().is_terminal() {
            ProgressDrawTarget::stderr()
        } else {
            ProgressDrawTarget::hidden()
        },
    );
    if let Ok(style) =
        ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} trials ({elapsed})")
    {
        bar.set_style(style);
    }
    bar.set_message(label.to_string());
    bar
}

fn run_single(rig: &Rig, dir: &Path, write_samples: Option<&Path>) -> Result<()> {
    let start = Instant::now();
    let bar = progress(simulation(rig).trials as u64, "simulating");
    for stage in &rig.calibration {
        println!("calibration: {}", stage.describe());
    }
    let errors = ErrorModel::from_rig(rig);
    let points = match write_samples {
        None => simulate(rig, &errors, &|| bar.inc(1))?,
        Some(path) => {
            let (points, samples) = simulate_recording_first(rig, &errors, &|| bar.inc(1))?;
            write_raw_samples(rig, path, &samples)?;
            points
        }
    };
    bar.finish_and_clear();
    let seconds = start.elapsed().as_secs_f64();
    let report = Report::for_noise(&points, &errors.noise);
    print_table(&mut std::io::stdout(), &report).map_err(CliError::runtime)?;
    let lag = magtrack_sim::compare::mean_lag(&points);
    let gated = points
        .iter()
        .filter(|p| p.pose.status == magtrack_core::Termination::Gated)
        .count();
    println!(
        "lag of the estimate behind the truth {:.1} ms; {gated} frames gated ({:.2} %)",
        lag * 1e3,
        100.0 * gated as f64 / points.len().max(1) as f64
    );

    let points_csv = dir.join("points.csv");
    let ids: Vec<String> = rig.magnets.iter().map(|m| m.id.clone()).collect();
    write_points(&points_csv, &points, &ids)?;
    let svg = dir.join("error_vs_distance.svg");
    plot::error_vs_distance(&svg, &rig.name, &points, &report)?;
    let estimates_axis = rig
        .tracking
        .estimate
        .contains(&magtrack_core::rig::EstimatedState::Direction);
    let axis = (estimates_axis || simulation(rig).trajectory.swing.si != 0.0).then(|| {
        let rms = |f: &dyn Fn(&magtrack_sim::PointResult) -> f64| {
            (points.iter().map(|p| f(p).powi(2)).sum::<f64>() / points.len() as f64).sqrt()
        };
        let (error, bound) = (
            rms(&|p| p.angle_error),
            rms(&|p| p.angle_crlb.unwrap_or(f64::NAN)),
        );
        println!(
            "axis: RMS angle error {:.3} deg, bound {:.3} deg{}",
            error.to_degrees(),
            bound.to_degrees(),
            if estimates_axis {
                ""
            } else {
                " (not estimated: held at the nominal axis)"
            }
        );
        serde_json::json!({ "rms_angle_error_rad": error, "angle_bound_rad": bound })
    });
    let strength = rig.magnets[0]
        .estimate
        .contains(&magtrack_core::rig::EstimatedState::Strength)
        .then(|| {
            let rms = |f: &dyn Fn(&magtrack_sim::PointResult) -> f64| {
                (points.iter().map(|p| f(p).powi(2)).sum::<f64>() / points.len() as f64).sqrt()
            };
            let (error, bound) = (
                rms(&|p| p.pose.strength - p.true_strength),
                rms(&|p| p.strength_crlb.unwrap_or(f64::NAN)),
            );
            println!(
                "strength: RMS error {:.4} A m^2 ({:.2} %), bound {:.4} A m^2",
                error,
                100.0 * error / rig.magnets[0].strength,
                bound
            );
            serde_json::json!({ "rms_strength_error": error, "strength_bound": bound })
        });
    let acquired = points.iter().filter(|p| p.pose.acquired);
    let recovered = acquired.clone().filter(|p| p.status().is_success()).count();
    let acquisition = serde_json::json!({ "frames": acquired.count(), "recovered": recovered });
    println!(
        "acquisition (the warm-started solve refused by the gate, the tracked volume searched): {} frames, {} recovered",
        acquisition["frames"], acquisition["recovered"]
    );
    let summary = serde_json::json!({
        "rig": rig.to_json(),
        "trials": simulation(rig).trials,
        "seed": simulation(rig).seed,
        "poses": points.len(),
        "wall_seconds": seconds,
        "goal_m": magtrack_sim::report::GOAL,
        "bound": report.bound,
        "bins": report.bins,
        "total": report.total,
        "acquisition": acquisition,
        "lag_s": lag,
        "gated": gated,
        "axis": axis,
        "strength": strength,
        "files": {
            "points": "points.csv",
            "plot": "error_vs_distance.svg",
            "plot_png": "error_vs_distance.png",
        },
    });
    write_json(&dir.join("summary.json"), &summary)?;
    println!(
        "{} poses in {seconds:.2} s; wrote {}/summary.json, points.csv, error_vs_distance.svg, error_vs_distance.png",
        points.len(),
        dir.display()
    );
    Ok(())
}

/// The first trial's raw readings as a samples CSV (`t,sensor,bx,by,bz`: decimal seconds, the
/// sensor's id, T in the sensor frame, shortest round-trip decimals), the format `track` and
/// `calibrate background` read; says how long the magnet is away at its start.
fn write_raw_samples(rig: &Rig, path: &Path, samples: &[RawSample]) -> Result<()> {
    let fail = |e: &dyn std::fmt::Display| CliError::runtime(format!("{}: {e}", path.display()));
    let mut w = csv::Writer::from_path(path).map_err(|e| fail(&e))?;
    w.write_record(["t", "sensor", "bx", "by", "bz"])
        .map_err(|e| fail(&e))?;
    for (t_ns, k, b) in samples {
        w.write_record([
            magtrack_core::time::format_seconds(*t_ns),
            rig.sensors[*k].id.clone(),
            format!("{:?}", b.x),
            format!("{:?}", b.y),
            format!("{:?}", b.z),
        ])
        .map_err(|e| fail(&e))?;
    }
    w.flush().map_err(|e| fail(&e))?;
    let frames = samples.len() / rig.sensors.len().max(1);
    let away = frames.saturating_sub(simulation(rig).trajectory.points);
    println!(
        "samples: {} ({} samples of trial 0, {frames} frames at {} Hz: the magnet away for the first {away} frames ({:.1} s), then the trajectory)",
        path.display(),
        samples.len(),
        simulation(rig).rate.si,
        away as f64 / simulation(rig).rate.si
    );
    Ok(())
}

fn run_sweep(rig: &Rig, dir: &Path) -> Result<()> {
    let cases = default_sweep(rig);
    let bar = progress((cases.len() * simulation(rig).trials) as u64, "sweep");
    let start = Instant::now();
    let mut results = Vec::new();
    for case in &cases {
        let points = simulate(rig, &case.errors, &|| bar.inc(1))?;
        results.push((
            case.name.clone(),
            Report::for_noise(&points, &case.errors.noise),
        ));
    }
    bar.finish_and_clear();
    let seconds = start.elapsed().as_secs_f64();

    let mut table = csv::Writer::from_path(dir.join("sweep.csv")).map_err(CliError::runtime)?;
    table
        .write_record([
            "case",
            "distance",
            "poses",
            "rms_error_mm",
            "bound_mm",
            "bound",
            "under_5mm",
            "failed",
            "refused",
        ])
        .map_err(CliError::runtime)?;
    let mut stdout = std::io::stdout();
    for (name, report) in &results {
        writeln!(stdout, "\n{name}").map_err(CliError::runtime)?;
        print_table(&mut stdout, report).map_err(CliError::runtime)?;
        for bin in &report.bins {
            table
                .write_record([
                    name.clone(),
                    bin.label.clone(),
                    bin.poses.to_string(),
                    format!("{:.4}", bin.rms_error * 1e3),
                    format!("{:.4}", bin.crlb * 1e3),
                    bin.bound.key().to_string(),
                    format!("{:.4}", bin.under_goal),
                    bin.failed.to_string(),
                    format!("{:.4}", bin.refused),
                ])
                .map_err(CliError::runtime)?;
        }
    }
    table.flush().map_err(CliError::runtime)?;
    plot::sweep(&dir.join("sweep.svg"), &rig.name, &results)?;
    let summary = serde_json::json!({
        "rig": rig.to_json(),
        "wall_seconds": seconds,
        "cases": results.iter().map(|(name, report)| serde_json::json!({
            "name": name, "bound": report.bound, "bins": report.bins, "total": report.total,
        })).collect::<Vec<_>>(),
    });
    write_json(&dir.join("sweep.json"), &summary)?;
    println!(
        "\n{} cases in {seconds:.2} s; wrote {}/sweep.csv, sweep.json, sweep.svg, sweep.png",
        results.len(),
        dir.display()
    );
    Ok(())
}

/// Each estimator on the same trajectory and readings, side by side.
fn run_comparison(rig: &Rig, dir: &Path, estimators: &[String]) -> Result<()> {
    let start = Instant::now();
    let names: Vec<&str> = estimators.iter().map(String::as_str).collect();
    let bar = progress((names.len() * simulation(rig).trials) as u64, "comparing");
    let errors = ErrorModel::from_rig(rig);
    let results = compare(rig, &errors, &names, &|| bar.inc(1))?;
    bar.finish_and_clear();
    let seconds = start.elapsed().as_secs_f64();
    print_comparison(&mut std::io::stdout(), &results).map_err(CliError::runtime)?;
    let summary = serde_json::json!({
        "rig": rig.to_json(),
        "trials": simulation(rig).trials,
        "seed": simulation(rig).seed,
        "wall_seconds": seconds,
        "estimators": results,
    });
    write_json(&dir.join("comparison.json"), &summary)?;
    let ids: Vec<String> = rig.magnets.iter().map(|m| m.id.clone()).collect();
    for result in &results {
        write_points(
            &dir.join(format!("points-{}.csv", result.estimator)),
            &result.points,
            &ids,
        )?;
    }
    println!(
        "{} estimators in {seconds:.2} s; wrote {}/comparison.json and points-<estimator>.csv",
        results.len(),
        dir.display()
    );
    Ok(())
}

/// RMS error (mm) per distance bin, then over all poses, the lag (ms) and the frames gated, one
/// row per estimator.
pub fn print_comparison(out: &mut dyn Write, results: &[Comparison]) -> std::io::Result<()> {
    let Some(first) = results.first() else {
        return Ok(());
    };
    write!(out, "{:<16}", "RMS error mm")?;
    for bin in first.report.bins.iter().chain([&first.report.total]) {
        write!(out, " {:>9}", bin.label)?;
    }
    writeln!(out, " {:>8} {:>8}", "lag ms", "gated")?;
    for result in results {
        write!(out, "{:<16}", result.estimator)?;
        for bin in result.report.bins.iter().chain([&result.report.total]) {
            write!(out, " {:>9.3}", bin.rms_error * 1e3)?;
        }
        writeln!(
            out,
            " {:>8.1} {:>7.2}%",
            result.lag * 1e3,
            result.gated * 100.0
        )?;
    }
    Ok(())
}

/// The per-distance table, in millimetres. With calibration, the uncalibrated tracker's RMS error
/// on the same readings stands beside the calibrated one. The bound column is headed by what it
/// is: "CRLB" with random noise, "res-equiv" (the resolution as noise) without. The error columns
/// are over the poses reported good, "refused" the share that were not; a column with no pose
/// to take it over prints "-".
pub fn print_table(out: &mut dyn Write, report: &Report) -> std::io::Result<()> {
    let before = report.total.rms_error_uncalibrated.is_some();
    // With the axis or the strength estimated, their errors and bounds follow, per bin.
    let (axis, strength) = (
        report.total.angle_crlb.is_some(),
        report.total.strength_crlb.is_some(),
    );
    write!(
        out,
        "{:<10} {:>7} {:>12}",
        "distance", "poses", "RMS err mm"
    )?;
    if before {
        write!(out, " {:>12}", "uncal. mm")?;
    }
    write!(
        out,
        " {:>12} {:>8} {:>8}",
        report.bound.column(),
        "<5 mm",
        "refused"
    )?;
    if axis {
        write!(out, " {:>10} {:>10}", "angle deg", "bound deg")?;
    }
    if strength {
        write!(out, " {:>10} {:>10}", "moment %", "bound %")?;
    }
    writeln!(out)?;
    // A value to three decimals, or "-" where there was nothing to take it over.
    let cell = |v: Option<f64>, scale: f64, width: usize| match v {
        Some(v) if !v.is_nan() => format!("{:>width$.3}", v * scale),
        _ => format!("{:>width$}", "-"),
    };
    let percent = |v: f64| {
        if v.is_nan() {
            format!("{:>8}", "-")
        } else {
            format!("{:>7.1}%", v * 100.0)
        }
    };
    let degrees = 180.0 / std::f64::consts::PI;
    for bin in report.bins.iter().chain(std::iter::once(&report.total)) {
        write!(
            out,
            "{:<10} {:>7} {}",
            bin.label,
            bin.poses,
            cell(Some(bin.rms_error), 1e3, 12)
        )?;
        if before {
            write!(out, " {}", cell(bin.rms_error_uncalibrated, 1e3, 12))?;
        }
        write!(
            out,
            " {} {} {}",
            cell(Some(bin.crlb), 1e3, 12),
            percent(bin.under_goal),
            percent(bin.refused)
        )?;
        if axis {
            write!(
                out,
                " {} {}",
                cell(bin.rms_angle_error, degrees, 10),
                cell(bin.angle_crlb, degrees, 10)
            )?;
        }
        if strength {
            write!(
                out,
                " {} {}",
                cell(bin.rms_strength_error, 100.0 / report.strength, 10),
                cell(bin.strength_crlb, 100.0 / report.strength, 10)
            )?;
        }
        writeln!(out)?;
    }
    Ok(())
}

/// A field model given on the command line as a TOML inline table, checked as the rig's are.
fn parse_truth_model(text: &str) -> Result<std::sync::Arc<dyn magtrack_core::FieldModel>> {
    #[derive(serde::Deserialize)]
    struct Wrapper {
        truth_model: Box<dyn magtrack_core::FieldModel>,
    }
    let bad = |message: String| -> crate::error::CliError {
        InputError::Value {
            file: "--truth-model".into(),
            invalid: Invalid::new("truth_model", text, message),
        }
        .into()
    };
    let wrapper: Wrapper = toml::from_str(&format!("truth_model = {text}"))
        .map_err(|e| bad(e.message().to_string()))?;
    wrapper
        .truth_model
        .validate()
        .map_err(|e| bad(format!("{}: {}", e.key, e.message)))?;
    let moment = wrapper.truth_model.moment();
    if !(moment.is_finite() && moment > 0.0) {
        return Err(bad("the model's moment must be positive and finite".into()));
    }
    Ok(std::sync::Arc::from(wrapper.truth_model))
}

/// Every simulated pose, SI units: the truth and the errors against it, then the tracked pose
/// in the poses CSV's columns.
pub fn write_points(path: &Path, points: &[PointResult], magnets: &[String]) -> Result<()> {
    let mut w = csv::Writer::from_path(path)
        .map_err(|e| CliError::runtime(format!("{}: {e}", path.display())))?;
    let truth = [
        "trial",
        "index",
        "true_x",
        "true_y",
        "true_z",
        "true_hx",
        "true_hy",
        "true_hz",
        "true_moment",
        "error",
        "distance",
        "crlb",
        "angle_error",
        "angle_crlb",
        "moment_crlb",
        "uncalibrated_error",
        "acquired",
    ];
    w.write_record(truth.iter().chain(&Pose::CSV_COLUMNS))
        .map_err(CliError::runtime)?;
    for p in points {
        let e = |v: f64| format!("{v:e}");
        let maybe = |v: Option<f64>| v.map(e).unwrap_or_default();
        let truth = [
            p.trial.to_string(),
            p.index.to_string(),
            e(p.truth.x),
            e(p.truth.y),
            e(p.truth.z),
            e(p.true_axis.x),
            e(p.true_axis.y),
            e(p.true_axis.z),
            e(p.true_strength),
            e(p.error),
            e(p.distance),
            e(p.crlb),
            e(p.angle_error),
            maybe(p.angle_crlb),
            maybe(p.strength_crlb),
            maybe(p.uncalibrated_error),
            p.pose.acquired.to_string(),
        ];
        w.write_record(
            truth
                .iter()
                .chain(&p.pose.csv_record(&magnets[p.pose.magnet])),
        )
        .map_err(CliError::runtime)?;
    }
    w.flush().map_err(CliError::runtime)
}

pub(super) fn write_json(path: &Path, value: &serde_json::Value) -> Result<()> {
    let text = serde_json::to_string_pretty(value).map_err(CliError::runtime)?;
    std::fs::write(path, text + "\n").map_err(|e| InputError::io(path, e).into())
}

#[cfg(test)]
mod tests {
    use super::*;
    use magtrack_core::{Pose, Termination};
    use magtrack_sim::PointResult;
    use nalgebra::Vector3;

    #[test]
    fn a_bin_with_no_good_pose_prints_dashes_and_its_refused_share() {
        let point = |status| PointResult {
            trial: 0,
            index: 0,
            truth: Vector3::zeros(),
            true_axis: Vector3::z(),
            true_strength: 1.0,
            pose: Pose::unsolved(0, 0, status),
            error: 4e-4,
            distance: 0.07,
            crlb: 4e-4,
            uncalibrated_error: None,
            angle_error: 0.0,
            angle_crlb: None,
            strength_crlb: None,
        };
        let mut points = vec![point(Termination::Rejected); 3];
        points.push(PointResult {
            distance: 0.12,
            ..point(Termination::ConvergedStep)
        });
        let mut out = Vec::new();
        print_table(&mut out, &Report::from_points(&points)).unwrap();
        let text = String::from_utf8(out).unwrap();
        let row = |label: &str| {
            let line = text.lines().find(|l| l.starts_with(label)).unwrap();
            line.split_whitespace()
                .map(str::to_string)
                .collect::<Vec<_>>()
        };
        assert_eq!(
            row("5-10 cm")[2..],
            ["3", "-", "-", "-", "100.0%"],
            "{text}"
        );
        assert_eq!(
            row("10-15 cm")[2..],
            ["1", "0.400", "0.400", "100.0%", "0.0%"]
        );
        assert_eq!(row("all")[1..], ["4", "0.400", "0.400", "100.0%", "75.0%"]);
        assert!(!text.contains("NaN"), "{text}");
    }
}

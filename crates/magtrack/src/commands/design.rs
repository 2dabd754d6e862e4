//! `magtrack design`: where the rig can track its first magnet to a target, by the Cramér-Rao
//! bound over a grid of its workspace.

use super::calibrate::argument;
use crate::error::{CliError, InputError, Result};
use crate::output::output_dir;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use magtrack_core::units::Dimension;
use magtrack_core::{Invalid, Rig};
use magtrack_design::optimize::{rounded, search, Mount, Objective, SearchOptions, Space};
use magtrack_design::validate::{PointCheck, ValidateOptions};
use magtrack_design::{
    map_with_residuals, mapped_layout, BoundMap, MapOptions, Percentiles, Residuals, Summary,
};
use nalgebra::Vector3;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// How many of the worst points the summary lists.
const WORST: usize = 10;

/// A flux density as a rig file writes it: mG, to six decimals, trailing zeros dropped.
fn milligauss(tesla: f64) -> String {
    let text = format!("{:.6}", tesla * 1e7);
    let text = text.trim_end_matches('0').trim_end_matches('.');
    format!("{text} mG")
}

/// A quantity option that must not be negative.
fn non_negative(flag: &str, text: &str, dimension: Dimension) -> Result<f64> {
    let value = argument(flag, text, dimension)?;
    if value >= 0.0 {
        Ok(value)
    } else {
        Err(bad(flag, text, "must not be negative"))
    }
}

/// A calibration residual: not negative, and at most `max` (SI, named `max_text`), beyond which
/// it is no residual of a calibration and its square would overflow the noise it is folded into.
fn residual(flag: &str, text: &str, dimension: Dimension, max: f64, max_text: &str) -> Result<f64> {
    let value = argument(flag, text, dimension)?;
    if !(value >= 0.0) {
        Err(bad(flag, text, "must not be negative"))
    } else if !(value <= max) {
        Err(bad(flag, text, &format!("must be at most {max_text}")))
    } else {
        Ok(value)
    }
}

/// `magtrack design`'s options.
#[derive(Debug, clap::Args)]
pub struct DesignArgs {
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output folder (default: a fresh folder under the current directory).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Position target: a point is covered when sqrt(trace) of its position bound is at most
    /// this.
    #[arg(long, default_value = "5 mm")]
    pub target: String,
    /// Angle target, when the rig estimates the magnet's direction.
    #[arg(long, default_value = "2 deg")]
    pub angle_target: String,
    /// Grid spacing: the workspace is cut into cells of at most this size, one point each.
    #[arg(long, default_value = "1 cm")]
    pub grid: String,
    /// Directions spread over the sphere the bound's worst case is taken over (with the
    /// nominal one), when the direction is estimated.
    #[arg(long, default_value_t = 26)]
    pub directions: usize,
    /// Calibration residual: each sensor's mount offset left after calibration (1 sigma), folded
    /// into its noise by the field's gradient at each point.
    #[arg(long, default_value = "0 mm")]
    pub mount_position_sigma: String,
    /// Calibration residual: each sensor's mount rotation left after calibration (1 sigma).
    #[arg(long, default_value = "0 deg")]
    pub mount_rotation_sigma: String,
    /// Calibration residual: each sensor axis's relative scale left after calibration (1 sigma,
    /// e.g. 0.002).
    #[arg(long, default_value_t = 0.0)]
    pub scale_sigma: f64,
    /// Search the sensors' places on a mounting (--mount) for the largest covered fraction of
    /// --sensors sensors, and write the best rig (rig.toml) and its map.
    #[arg(long)]
    pub optimize: bool,
    /// How many sensors to place, or `auto`: the fewest (up to --max-sensors) that cover the
    /// whole workspace on the full grid.
    #[arg(long, requires = "optimize")]
    pub sensors: Option<String>,
    /// Where the sensors go: plane (under the workspace), ring (around it), frame (the edges of a
    /// box around it), box (the faces of that box).
    #[arg(long, requires = "optimize")]
    pub mount: Option<String>,
    /// The mounting's distance from the workspace.
    #[arg(long, default_value = "5 cm")]
    pub clearance: String,
    /// The search's random seed (the same seed, the same rig).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Points of the grid (drawn with --seed) the search scores layouts on.
    #[arg(long, default_value_t = 1000)]
    pub search_points: usize,
    /// Directions of the search's worst case (with the nominal one).
    #[arg(long, default_value_t = 12)]
    pub search_directions: usize,
    /// Random layouts tried beside the regular one before the climbs.
    #[arg(long, default_value_t = 32)]
    pub restarts: usize,
    /// Climbs: from the regular layout and from the best of the random ones.
    #[arg(long, default_value_t = 4)]
    pub climbs: usize,
    /// The most layouts the search scores per sensor count.
    #[arg(long, default_value_t = 4000)]
    pub evaluations: usize,
    /// The placed sensors' white noise, 1 sigma per axis (default: the config's first sensor's).
    #[arg(long, requires = "optimize")]
    pub white: Option<String>,
    /// The placed sensors' resolution (default: the config's first sensor's).
    #[arg(long, requires = "optimize")]
    pub resolution: Option<String>,
    /// The written rig's name (default: the config's name, the mount and the count).
    #[arg(long, requires = "optimize")]
    pub name: Option<String>,
    /// Run the real tracker (cold starts, every error source the rig configures) at grid points
    /// where the bound is under --validate-limit, and report where its RMS error departs from
    /// the bound by more than 15 %, and why when it can tell (validation.json).
    #[arg(long, conflicts_with = "optimize")]
    pub validate: bool,
    /// Points the validation draws (with --seed).
    #[arg(long, default_value_t = 20)]
    pub points: usize,
    /// Trials per validated point.
    #[arg(long, default_value_t = 200)]
    pub trials: usize,
    /// Only points whose bound is under this are validated.
    #[arg(long, default_value = "5 mm")]
    pub validate_limit: String,
    /// With --sensors auto: the most sensors tried.
    #[arg(long, default_value_t = 16)]
    pub max_sensors: usize,
}

/// Where the written rig's positions are rounded to, m.
const QUANTUM: f64 = 1e-4;

pub fn run(args: &DesignArgs) -> Result<()> {
    let rig = crate::load_rig(args.config.as_deref())?;
    let target = positive("target", &args.target, Dimension::Length)?;
    let angle_target = positive("angle-target", &args.angle_target, Dimension::Angle)?;
    let spacing = positive("grid", &args.grid, Dimension::Length)?;
    let options = MapOptions {
        spacing,
        directions: at_least_one("directions", args.directions)?,
    };
    let residuals = Residuals {
        mount_position: residual(
            "mount-position-sigma",
            &args.mount_position_sigma,
            Dimension::Length,
            1.0,
            "1 m",
        )?,
        mount_rotation: residual(
            "mount-rotation-sigma",
            &args.mount_rotation_sigma,
            Dimension::Angle,
            std::f64::consts::PI,
            "180 deg",
        )?,
        scale: if args.scale_sigma >= 0.0 && args.scale_sigma <= 1.0 {
            args.scale_sigma
        } else {
            return Err(bad(
                "scale-sigma",
                args.scale_sigma,
                "must be a number from 0 to 1",
            ));
        },
    };
    if args.optimize {
        return optimize(args, &rig, &options, &residuals, target, angle_target);
    }
    let started = Instant::now();
    let tracker = magtrack_tracker::Tracker::new(&rig);
    let bound = map_with_residuals(&rig, tracker.sensors(), &options, &residuals)
        .map_err(|invalid| map_error(&rig, invalid))?;
    let elapsed = started.elapsed().as_secs_f64();
    let summary = bound.summary(target, angle_target, WORST);
    let dir = output_dir(args.out.as_deref(), "design", &rig.name)?;
    write_map(
        &dir,
        &rig,
        &bound,
        &summary,
        &residuals,
        serde_json::Value::Null,
    )?;
    report(&rig.name, &states(&bound), &summary, elapsed);
    describe_residuals(&residuals);
    if rig.magnets.len() > 1 {
        println!(
            "note: the map is of the first magnet ({}) alone; the other {} are not in its problem",
            rig.magnets[0].id,
            rig.magnets.len() - 1
        );
    }
    if args.validate {
        validate(args, &rig, &dir, spacing)?;
    }
    println!("wrote {}", dir.display());
    Ok(())
}

/// `--validate`: the tracker's Monte-Carlo RMS against the bound at sampled points.
fn validate(args: &DesignArgs, rig: &Rig, dir: &Path, spacing: f64) -> Result<()> {
    let options = ValidateOptions {
        spacing,
        points: at_least_one("points", args.points)?,
        trials: args.trials,
        bound_limit: positive("validate-limit", &args.validate_limit, Dimension::Length)?,
        tolerance: 0.15,
        seed: args.seed,
    };
    if options.trials < 2 {
        return Err(bad("trials", options.trials, "must be at least 2"));
    }
    let started = Instant::now();
    let checks =
        magtrack_design::validate::validate(rig, &options).map_err(|i| map_error(rig, i))?;
    let departing: Vec<&PointCheck> = checks.iter().filter(|c| c.departs).collect();
    println!(
        "validation: {} points with a bound under {:.2} mm (nominal axis), {} cold-start trials each, in {:.1} s: {} depart from the bound by more than {:.0} %",
        checks.len(),
        options.bound_limit * 1e3,
        options.trials,
        started.elapsed().as_secs_f64(),
        departing.len(),
        options.tolerance * 100.0
    );
    if let (Some(lo), Some(hi)) = (
        checks.iter().map(|c| c.ratio).reduce(f64::min),
        checks.iter().map(|c| c.ratio).reduce(f64::max),
    ) {
        println!("RMS / bound: {lo:.3} to {hi:.3}");
    }
    for c in &departing {
        let why: Vec<&str> = c.reasons.iter().map(|r| r.describe()).collect();
        println!(
            "  ({:.1}, {:.1}, {:.1}) cm: bound {:.3} mm, RMS {:.3} mm ({:+.0} %), mean error {:.3} mm, {} of {} trials far off: {}",
            c.position[0] * 1e2,
            c.position[1] * 1e2,
            c.position[2] * 1e2,
            c.bound * 1e3,
            c.rms * 1e3,
            (c.ratio - 1.0) * 100.0,
            c.mean_error * 1e3,
            c.far,
            c.trials,
            if why.is_empty() {
                "no reason found".to_string()
            } else {
                why.join("; ")
            }
        );
    }
    let json = serde_json::json!({
        "rig": rig.name,
        "bound_limit": options.bound_limit,
        "tolerance": options.tolerance,
        "trials": options.trials,
        "seed": options.seed,
        "units": "m",
        "points": checks,
    });
    let text = serde_json::to_string_pretty(&json).map_err(CliError::runtime)?;
    let path = dir.join("validation.json");
    std::fs::write(&path, text + "\n").map_err(|e| InputError::io(&path, e).into())
}

fn map_error(rig: &Rig, invalid: Invalid) -> CliError {
    let file = match invalid.key.as_str() {
        "grid" => "--grid".into(),
        "directions" => "--directions".into(),
        _ => rig.source.clone(),
    };
    CliError::from(InputError::Value { file, invalid })
}

fn at_least_one(flag: &str, n: usize) -> Result<usize> {
    if n == 0 {
        return Err(InputError::Value {
            file: format!("--{flag}").into(),
            invalid: Invalid::new(flag, 0, "must be at least 1"),
        }
        .into());
    }
    Ok(n)
}

fn bad(flag: &str, value: impl std::fmt::Display, message: impl Into<String>) -> CliError {
    InputError::Value {
        file: format!("--{flag}").into(),
        invalid: Invalid::new(flag, value, message),
    }
    .into()
}

/// summary.json, grid.csv and the slice plots of one map; `extra` joins summary.json as
/// "optimize" when not null.
fn write_map(
    dir: &Path,
    rig: &Rig,
    bound: &BoundMap,
    summary: &Summary,
    residuals: &Residuals,
    extra: serde_json::Value,
) -> Result<()> {
    write_grid(&dir.join("grid.csv"), bound)?;
    plot_slice(&dir.join("slice.svg"), rig, bound, summary.target)?;
    let mut json = serde_json::json!({
        "rig": rig.name,
        "magnet": rig.magnets[0].id,
        "estimated": states(bound),
        "units": "m, rad; null where the bound is singular (the states are not determined)",
        "summary": summary,
        "calibration_residuals": residuals,
    });
    if !extra.is_null() {
        json["optimize"] = extra;
    }
    let text = serde_json::to_string_pretty(&json).map_err(CliError::runtime)?;
    let path = dir.join("summary.json");
    std::fs::write(&path, text + "\n").map_err(|e| InputError::io(&path, e))?;
    Ok(())
}

/// A progress bar on stderr when it is a terminal and not under CI, else hidden.
fn progress(total: u64) -> ProgressBar {
    let visible = std::io::stderr().is_terminal() && std::env::var_os("CI").is_none();
    let bar = ProgressBar::with_draw_target(
        Some(total),
        if visible {
            ProgressDrawTarget::stderr()
        } else {
            ProgressDrawTarget::hidden()
        },
    );
    if let Ok(style) =
        ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} layouts ({elapsed})")
    {
        bar.set_style(style);
    }
    bar
}

/// `--optimize`: the search, the best rig written and loaded back, its map on the full grid.
fn optimize(
    args: &DesignArgs,
    rig: &Rig,
    options: &MapOptions,
    residuals: &Residuals,
    target: f64,
    angle_target: f64,
) -> Result<()> {
    let mount_name = args.mount.as_deref().ok_or_else(|| {
        bad(
            "mount",
            "(none)",
            "--optimize needs --mount plane|ring|frame|box",
        )
    })?;
    let mount = Mount::from_name(mount_name).ok_or_else(|| {
        bad(
            "mount",
            mount_name,
            "must be one of plane, ring, frame, box",
        )
    })?;
    let sensors_text = args
        .sensors
        .as_deref()
        .ok_or_else(|| bad("sensors", "(none)", "--optimize needs --sensors N or auto"))?;
    let counts: Vec<usize> = if sensors_text == "auto" {
        (1..=at_least_one("max-sensors", args.max_sensors)?).collect()
    } else {
        match sensors_text.parse::<usize>() {
            Ok(n) if n >= 1 => vec![n],
            _ => {
                return Err(bad(
                    "sensors",
                    sensors_text,
                    "must be a count of at least 1 or auto",
                ))
            }
        }
    };
    let clearance = argument("clearance", &args.clearance, Dimension::Length)?;
    if clearance.is_nan() || clearance < 0.0 {
        return Err(bad("clearance", &args.clearance, "must not be negative"));
    }
    let search_options = MapOptions {
        spacing: options.spacing,
        directions: at_least_one("search-directions", args.search_directions)?,
    };
    let sample = at_least_one("search-points", args.search_points)?;
    let objective =
        Objective::new(rig, &search_options, sample, args.seed, target).map_err(|invalid| {
            let file = match invalid.key.as_str() {
                "grid" => "--grid".into(),
                "directions" => "--search-directions".into(),
                _ => rig.source.clone(),
            };
            CliError::from(InputError::Value { file, invalid })
        })?;
    let mut objective = objective;
    objective.residuals = *residuals;
    let mut noise = rig.sensors[0].noise;
    let mut noise_table = None;
    if args.white.is_some() || args.resolution.is_some() {
        if let Some(w) = &args.white {
            noise.white = non_negative("white", w, Dimension::FluxDensity)?;
        }
        if let Some(r) = &args.resolution {
            noise.resolution = non_negative("resolution", r, Dimension::FluxDensity)?;
        }
        if noise.sigma() <= 0.0 {
            return Err(bad(
                "white",
                "0",
                "the placed sensors need some noise (white or resolution)",
            ));
        }
        objective.weight = 1.0 / noise.sigma();
        noise_table = Some(format!(
            "{{ white = \"{}\", resolution = \"{}\" }}",
            milligauss(noise.white),
            milligauss(noise.resolution)
        ));
    }
    let space = Space::of_rig(rig, clearance);
    let search_settings = SearchOptions {
        mount,
        clearance,
        restarts: args.restarts,
        climbs: at_least_one("climbs", args.climbs)?,
        evaluations: at_least_one("evaluations", args.evaluations)?,
        min_step: 1.0 / 512.0,
        seed: args.seed,
    };
    let command = command_line(args, mount, sensors_text);
    println!(
        "searching {} for {} sensor(s) on a {} {} mm from the workspace: {} search points, worst of {} directions",
        rig.name,
        sensors_text,
        mount.name(),
        clearance * 1e3,
        objective.points(),
        if mapped_layout(rig).map_err(|i| map_error(rig, i))?.magnet(0).direction {
            search_options.directions + 1
        } else {
            1
        },
    );
    let started = Instant::now();
    let mut chosen = None;
    for &n in &counts {
        let bar = progress(search_settings.evaluations as u64);
        bar.set_message(format!("{n} sensors"));
        let found = search(&objective, space, n, &search_settings, &mut |p| {
            bar.set_position(p.evaluations as u64);
            bar.set_message(format!(
                "{n} sensors: {:.1} % covered, step {:.4}",
                p.best.covered * 100.0,
                p.step
            ));
        });
        bar.finish_and_clear();
        let full_map = |positions: &[Vector3<f64>]| {
            map_with_residuals(rig, &objective.sensors(positions), options, residuals)
                .map_err(|i| map_error(rig, i))
        };
        let best_positions = rounded(&found.best.positions, QUANTUM);
        let best_map = full_map(&best_positions)?;
        let covered = best_map.covered_fraction(target);
        let regular_positions = rounded(&found.regular.positions, QUANTUM);
        let regular_map = full_map(&regular_positions)?;
        let regular = regular_map.covered_fraction(target);
        println!(
            "{n} sensors: the search's points {:.1} % (regular layout) -> {:.1} % (best, {} layouts); the full grid {:.1} % -> {:.1} %",
            found.regular.score.covered * 100.0,
            found.best.score.covered * 100.0,
            found.evaluations,
            regular * 100.0,
            covered * 100.0
        );
        // The search scores a sample: where its best covers less of the full grid than the
        // regular layout, the regular layout is the better rig.
        let keep_regular = regular > covered;
        if keep_regular {
            println!("{n} sensors: the regular layout kept (it covers more of the full grid)");
        }
        let (positions, full) = if keep_regular {
            (regular_positions, regular_map)
        } else {
            (best_positions, best_map)
        };
        let whole = full.covered_fraction(target) >= 1.0;
        chosen = Some((n, found, positions, full, regular, keep_regular));
        if whole {
            break;
        }
    }
    let Some((n, found, positions, full, regular, keep_regular)) = chosen else {
        return Err(CliError::runtime("no sensor count searched"));
    };
    if sensors_text == "auto" && full.covered_fraction(target) < 1.0 {
        println!(
            "no layout of up to {} sensors covers the whole workspace; writing the best of {n}",
            args.max_sensors
        );
    }
    let elapsed = started.elapsed().as_secs_f64();
    let dir = output_dir(args.out.as_deref(), "design", &rig.name)?;
    let summary = full.summary(target, angle_target, WORST);
    let how = format!(
        "Found by `{command}` from {} (magnet, workspace, solver and tracking copied from it, and the \
         sensor noise unless --white or --resolution is given): \
         a pattern search over each sensor's place on the mount (scored on {} points of the grid, {} layouts) \
         climbing from a regular layout and the best of {} random ones (seed {}). On the {} point grid: {:.1} % of the workspace \
         within {} mm (the regular layout: {:.1} %{}). Orientations are not \
         searched: {}",
        rig.source.display(),
        objective.points(),
        found.evaluations,
        search_settings.restarts,
        args.seed,
        full.points.len(),
        summary.covered_fraction * 100.0,
        target * 1e3,
        regular * 100.0,
        if keep_regular {
            ", kept: the search's best covered less"
        } else {
            ""
        },
        // A scale residual's variance is per sensor axis: the only one that sees the turn.
        if residuals.scale > 0.0 {
            "with a scale residual the bound depends on them, and they are left unrotated."
        } else {
            "for sensors with the same noise on all three axes the bound does not depend on them."
        },
    );
    let name = args
        .name
        .clone()
        .unwrap_or_else(|| format!("{}-{}-{n}", rig.name, mount.name()));
    let text = rig_toml(
        rig,
        args.config.as_deref(),
        &name,
        &how,
        &positions,
        noise_table.as_deref(),
    )?;
    let path = dir.join("rig.toml");
    std::fs::write(&path, text).map_err(|e| InputError::io(&path, e))?;
    // The file is what the search found: it loads, and its map is the one reported.
    let written = crate::load_rig(Some(&path))?;
    let check = map_with_residuals(
        &written,
        magtrack_tracker::Tracker::new(&written).sensors(),
        options,
        residuals,
    )
    .map_err(|i| map_error(&written, i))?;
    let same = check.points.iter().zip(&full.points).all(|(a, b)| {
        let close = |x: f64, y: f64| x == y || (x - y).abs() <= 1e-9 * x.abs().max(y.abs());
        close(a.sigma_position, b.sigma_position)
            && close(
                a.sigma_direction.unwrap_or(0.0),
                b.sigma_direction.unwrap_or(0.0),
            )
    });
    if !same || check.points.len() != full.points.len() {
        return Err(CliError::runtime(format!(
            "{}: the written rig's map differs from the one found",
            path.display()
        )));
    }
    let extra = serde_json::json!({
        "command": command,
        "mount": mount.name(),
        "sensors": n,
        "clearance": clearance,
        "seed": args.seed,
        "search_points": objective.points(),
        "evaluations": found.evaluations,
        "regular_search_covered_fraction": found.regular.score.covered,
        "regular_covered_fraction": regular,
        "regular_kept": keep_regular,
        "best_search_covered_fraction": found.best.score.covered,
        "positions": positions.iter().map(|p| [p.x, p.y, p.z]).collect::<Vec<_>>(),
        "seconds": elapsed,
    });
    write_map(&dir, &written, &check, &summary, residuals, extra)?;
    report(&written.name, &states(&check), &summary, elapsed);
    describe_residuals(residuals);
    println!("wrote {} (the best rig: {})", dir.display(), path.display());
    Ok(())
}

/// The command that reproduces a search (what the written rig's comment quotes).
fn command_line(args: &DesignArgs, mount: Mount, sensors: &str) -> String {
    let mut c = String::from("magtrack design --optimize");
    if let Some(config) = &args.config {
        c += &format!(" --config {}", config.display());
    }
    c += &format!(
        " --sensors {sensors} --mount {} --clearance '{}' --target '{}' --grid '{}' --directions {} \
         --search-points {} --search-directions {} --restarts {} --climbs {} --evaluations {} --seed {}",
        mount.name(),
        args.clearance,
        args.target,
        args.grid,
        args.directions,
        args.search_points,
        args.search_directions,
        args.restarts,
        args.climbs,
        args.evaluations,
        args.seed
    );
    if sensors == "auto" {
        c += &format!(" --max-sensors {}", args.max_sensors);
    }
    if let Some(w) = &args.white {
        c += &format!(" --white '{w}'");
    }
    if let Some(r) = &args.resolution {
        c += &format!(" --resolution '{r}'");
    }
    if let Some(n) = &args.name {
        c += &format!(" --name {n}");
    }
    if args.mount_position_sigma != "0 mm" {
        c += &format!(" --mount-position-sigma '{}'", args.mount_position_sigma);
    }
    if args.mount_rotation_sigma != "0 deg" {
        c += &format!(" --mount-rotation-sigma '{}'", args.mount_rotation_sigma);
    }
    if args.scale_sigma != 0.0 {
        c += &format!(" --scale-sigma {}", args.scale_sigma);
    }
    c
}

/// The rig file of the found layout: the base file's tables without its sensors and calibration
/// (both belong to the old sensors), the new name, and one sensor per position copying the base
/// file's first sensor (noise, range, driver), unrotated; `how` as the leading comment.
fn rig_toml(
    rig: &Rig,
    config: Option<&Path>,
    name: &str,
    how: &str,
    positions: &[Vector3<f64>],
    noise: Option<&str>,
) -> Result<String> {
    let text = match config {
        Some(path) => std::fs::read_to_string(path).map_err(|e| InputError::io(path, e))?,
        None => crate::DEFAULT_RIG.to_string(),
    };
    let mut table: toml::Table = toml::from_str(&text)
        .map_err(|e| CliError::runtime(format!("{}: {e}", rig.source.display())))?;
    let template = table
        .get("sensors")
        .and_then(|s| s.as_array())
        .and_then(|a| a.first())
        .and_then(|s| s.as_table())
        .cloned()
        .ok_or_else(|| {
            CliError::runtime(format!("{}: no [[sensors]] to copy", rig.source.display()))
        })?;
    table.remove("sensors");
    table.remove("calibration");
    table.insert("name".into(), toml::Value::String(name.into()));
    let mut out = String::new();
    for line in wrap(how, 98) {
        out += &format!("# {line}\n");
    }
    out += "\n";
    out += &toml::to_string(&table).map_err(CliError::runtime)?;
    for (k, p) in positions.iter().enumerate() {
        out += &format!(
            "\n[[sensors]]\nid = \"s{}\"\nposition = [\"{:.1} mm\", \"{:.1} mm\", \"{:.1} mm\"]\n",
            k + 1,
            p.x * 1e3,
            p.y * 1e3,
            p.z * 1e3
        );
        for (key, value) in &template {
            match (key.as_str(), noise) {
                ("id" | "position" | "rotation", _) => continue,
                ("noise", Some(noise)) => out += &format!("noise = {noise}\n"),
                _ => out += &format!("{key} = {value}\n"),
            }
        }
    }
    Ok(out)
}

fn describe_residuals(r: &Residuals) {
    if !r.is_zero() {
        println!(
            "calibration residuals in the noise: mount offset {:.3} mm, mount rotation {:.3} deg, scale {:.4} (1 sigma)",
            r.mount_position * 1e3,
            r.mount_rotation.to_degrees(),
            r.scale
        );
    }
}

/// `text` in lines of at most `width` characters (words kept whole).
fn wrap(text: &str, width: usize) -> Vec<String> {
    let mut lines = vec![String::new()];
    for word in text.split_whitespace() {
        let line = lines.last_mut().expect("one line at least");
        if !line.is_empty() && line.len() + 1 + word.len() > width {
            lines.push(word.to_string());
        } else {
            if !line.is_empty() {
                line.push(' ');
            }
            line.push_str(word);
        }
    }
    lines
}

/// A quantity option that must be positive.
fn positive(flag: &str, text: &str, dimension: Dimension) -> Result<f64> {
    let value = argument(flag, text, dimension)?;
    if value > 0.0 && value.is_finite() {
        Ok(value)
    } else {
        Err(InputError::Value {
            file: format!("--{flag}").into(),
            invalid: Invalid::new(flag, text, "must be positive"),
        }
        .into())
    }
}

fn states(bound: &BoundMap) -> Vec<&'static str> {
    let layout = bound.layout;
    let mut states = vec!["position"];
    if layout.magnet(0).direction {
        states.push("direction");
    }
    if layout.magnet(0).strength {
        states.push("strength");
    }
    if layout.background {
        states.push("background");
    }
    states
}

/// The middle z layer of the map as a heat map with its colour bar and the rig's sensors (SVG,
/// PNG beside it).
fn plot_slice(path: &Path, rig: &Rig, bound: &BoundMap, target: f64) -> Result<()> {
    let [nx, ny, nz] = bound.counts;
    let layer = &bound.points[(nz / 2) * nx * ny..(nz / 2 + 1) * nx * ny];
    let cells: Vec<([f64; 2], f64)> = layer
        .iter()
        .map(|p| ([p.position[0], p.position[1]], p.sigma_position))
        .collect();
    let sensors: Vec<crate::plot::SensorMark> = rig
        .sensors
        .iter()
        .map(|s| crate::plot::SensorMark {
            id: &s.id,
            position: s.pose.position.into(),
        })
        .collect();
    let z = layer[0].position[2];
    crate::plot::bound_slice(
        path,
        &format!(
            "{}: position sigma (CRLB) at z = {:.1} cm",
            rig.name,
            z * 1e2
        ),
        &cells,
        [bound.steps[0], bound.steps[1]],
        target,
        &sensors,
    )
}

fn write_grid(path: &Path, bound: &BoundMap) -> Result<()> {
    let file = std::fs::File::create(path).map_err(|e| InputError::io(path, e))?;
    let mut w = std::io::BufWriter::new(file);
    let direction = bound.direction_estimated();
    let io = |e| CliError::from(InputError::io(path, e));
    if direction {
        writeln!(w, "x,y,z,sigma_position,sigma_direction").map_err(io)?;
    } else {
        writeln!(w, "x,y,z,sigma_position").map_err(io)?;
    }
    for p in &bound.points {
        let [x, y, z] = p.position;
        write!(w, "{x:e},{y:e},{z:e},{:e}", p.sigma_position).map_err(io)?;
        if let Some(d) = p.sigma_direction {
            write!(w, ",{d:e}").map_err(io)?;
        }
        writeln!(w).map_err(io)?;
    }
    w.flush().map_err(io)
}

fn millimetres(p: &Percentiles) -> String {
    format!(
        "median {:.2} mm, 90 % {:.2} mm, 99 % {:.2} mm, max {:.2} mm",
        p.p50 * 1e3,
        p.p90 * 1e3,
        p.p99 * 1e3,
        p.max * 1e3
    )
}

fn report(rig: &str, states: &[&str], s: &Summary, seconds: f64) {
    println!(
        "rig {rig}: Cramér-Rao bound of {} over {} x {} x {} = {} points ({:.1} x {:.1} x {:.1} mm cells){} in {seconds:.2} s",
        states.join(" + "),
        s.counts[0],
        s.counts[1],
        s.counts[2],
        s.points,
        s.steps[0] * 1e3,
        s.steps[1] * 1e3,
        s.steps[2] * 1e3,
        if s.direction_estimated {
            format!(", worst of {} magnet directions, refined", s.directions)
        } else {
            String::new()
        },
    );
    println!(
        "position sigma <= {:.2} mm: {:.1} % of the workspace",
        s.target * 1e3,
        s.covered_fraction * 100.0
    );
    if let (Some(t), Some(f)) = (s.angle_target, s.angle_covered_fraction) {
        println!(
            "direction sigma <= {:.2} deg: {:.1} % of the workspace",
            t.to_degrees(),
            f * 100.0
        );
    }
    println!("position sigma: {}", millimetres(&s.sigma_position));
    if let Some(d) = &s.sigma_direction {
        println!(
            "direction sigma: median {:.3} deg, 90 % {:.3} deg, 99 % {:.3} deg, max {:.3} deg",
            d.p50.to_degrees(),
            d.p90.to_degrees(),
            d.p99.to_degrees(),
            d.max.to_degrees()
        );
    }
    if s.singular > 0 {
        println!("singular (not determined): {} points", s.singular);
    }
    if let Some(w) = s.worst.first() {
        println!(
            "worst point: ({:.1}, {:.1}, {:.1}) cm, position sigma {:.2} mm",
            w.position[0] * 1e2,
            w.position[1] * 1e2,
            w.position[2] * 1e2,
            w.sigma_position * 1e3
        );
    }
}

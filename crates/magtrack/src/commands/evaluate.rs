//! `magtrack evaluate`: the poses `magtrack track` wrote against ground truth (`t,x,y,z`, with
//! `hx,hy,hz` and `magnet` optional), matched by exact time and magnet, per bin of height or
//! distance (the figures: `crate::evaluation`). A file with a bad row is refused as a whole:
//! figures over part of the frames would be taken for figures over all of them.

use crate::csv_io::{finite, seconds_ns, Table};
use crate::error::{CliError, InputError, Result};
use crate::evaluation::{
    evaluate, mean_z, millimetres, BinBy, BinStats, Class, Evaluation, Options, Tracked, Truth,
    DEFAULT_STEP, MAX_DEFAULT_BINS,
};
use magtrack_core::units::{parse_quantity, Dimension};
use magtrack_core::{Invalid, Rig, Termination};
use nalgebra::Vector3;
use std::collections::HashSet;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The command line of `evaluate`.
#[derive(Debug, clap::Args)]
pub struct EvaluateArgs {
    /// The rig the poses were tracked on (its sensors place the bins, its magnets name them).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Poses CSV, as `magtrack track` writes it.
    #[arg(long)]
    pub poses: PathBuf,
    /// Truth CSV: t,x,y,z (s, m, rig frame), optionally hx,hy,hz (the unit axis) and magnet
    /// (its id; required when the rig has more than one).
    #[arg(long)]
    pub truth: PathBuf,
    /// Folder for summary.json and the plot error.svg / error.png (else the table only).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Bin by `height` (truth z minus the sensors' mean z) or `distance` (to the nearest sensor).
    #[arg(long, value_enum, default_value = "height")]
    pub bin: BinArg,
    /// Bin edges with units, increasing, e.g. "60mm,90mm,120mm" (default: every 30 mm over the
    /// truth's range, wider bins when it would take more than 20).
    #[arg(long, value_name = "EDGES", allow_hyphen_values = true)]
    pub bins: Option<String>,
    /// The truth's own 1-sigma per axis, added in quadrature to the reported sigmas.
    #[arg(long, default_value = "0 mm", allow_hyphen_values = true)]
    pub truth_sigma: String,
    /// Count a converged pose wrong when its 3-D error exceeds this many of its 3-D sigma (the
    /// truth's added) and --wrong-distance.
    #[arg(long, default_value_t = 5.0, allow_hyphen_values = true)]
    pub wrong_sigmas: f64,
    /// Count a converged pose wrong only when its 3-D error also exceeds this distance.
    #[arg(long, default_value = "3 mm", allow_hyphen_values = true)]
    pub wrong_distance: String,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum BinArg {
    Height,
    Distance,
}

/// A bad command-line value, named by its flag (exit 2).
fn bad_flag(flag: &str, text: impl std::fmt::Display, message: impl Into<String>) -> CliError {
    InputError::Value {
        file: format!("--{flag}").into(),
        invalid: Invalid::new(flag, text, message),
    }
    .into()
}

/// A length given on the command line, at least zero.
fn length(flag: &str, text: &str) -> Result<f64> {
    let value =
        parse_quantity(text, Dimension::Length).map_err(|e| bad_flag(flag, text, e.to_string()))?;
    if value < 0.0 {
        return Err(bad_flag(flag, text, "must not be negative"));
    }
    Ok(value)
}

fn options(args: &EvaluateArgs) -> Result<Options> {
    let edges = match &args.bins {
        None => None,
        Some(text) => {
            let edges = text
                .split(',')
                .map(|edge| {
                    parse_quantity(edge, Dimension::Length)
                        .map_err(|e| bad_flag("bins", text, e.to_string()))
                })
                .collect::<Result<Vec<f64>>>()?;
            crate::evaluation::check_edges(&edges).map_err(|e| bad_flag("bins", text, e))?;
            Some(edges)
        }
    };
    if !(args.wrong_sigmas.is_finite() && args.wrong_sigmas > 0.0) {
        return Err(bad_flag(
            "wrong-sigmas",
            args.wrong_sigmas,
            "must be positive",
        ));
    }
    Ok(Options {
        bin_by: match args.bin {
            BinArg::Height => BinBy::Height,
            BinArg::Distance => BinBy::Distance,
        },
        edges,
        truth_sigma: length("truth-sigma", &args.truth_sigma)?,
        wrong_sigmas: args.wrong_sigmas,
        wrong_distance: length("wrong-distance", &args.wrong_distance)?,
    })
}

/// The files `--out DIR` gets.
const SUMMARY: &str = "summary.json";
const PLOT: &str = "error.svg";
const PLOT_PNG: &str = "error.png";

pub fn run(args: &EvaluateArgs) -> Result<()> {
    let options = options(args)?;
    if let Some(dir) = &args.out {
        for name in [SUMMARY, PLOT, PLOT_PNG] {
            crate::paths::refuse_output_over_input(
                Some(&dir.join(name)),
                &[
                    ("--poses", Some(&args.poses)),
                    ("--truth", Some(&args.truth)),
                    ("--config", args.config.as_deref()),
                ],
            )?;
        }
    }
    let rig = crate::load_rig(args.config.as_deref())?;
    let truth = read_truth(&rig, &args.truth)?;
    let poses = read_poses(&rig, &args.poses)?;
    let sensors: Vec<Vector3<f64>> = rig.sensors.iter().map(|s| s.pose.position).collect();
    let evaluation = evaluate(&truth, &poses, &sensors, &options);
    let assumptions = assumptions(&rig, &options, &truth);
    let mut stdout = std::io::stdout().lock();
    for line in &assumptions {
        writeln!(stdout, "{line}").map_err(CliError::runtime)?;
    }
    let ignored = match (evaluation.unmatched_poses, evaluation.unmatched_converged) {
        (0, _) => "no pose at a time the truth lacks".to_string(),
        (1, 1) => "1 pose at no truth frame's time ignored (converged)".to_string(),
        (1, _) => "1 pose at no truth frame's time ignored (not converged)".to_string(),
        (n, c) => format!("{n} poses at no truth frame's time ignored ({c} of them converged)"),
    };
    writeln!(
        stdout,
        "{} truth frames, {} with a pose; {ignored}",
        evaluation.truth_frames, evaluation.matched,
    )
    .map_err(CliError::runtime)?;
    print_table(&mut stdout, &evaluation, options.bin_by).map_err(CliError::runtime)?;
    let Some(dir) = &args.out else {
        return Ok(());
    };
    let dir = crate::output::output_dir(Some(dir), "evaluate", &rig.name)?;
    crate::plot::evaluation_error(
        &dir.join(PLOT),
        &rig.name,
        &format!("{} (mm)", options.bin_by.describe()),
        &evaluation,
    )?;
    let summary = serde_json::json!({
        "rig": { "name": rig.name, "file": rig.source },
        "poses": args.poses,
        "truth": args.truth,
        "options": {
            "bin": options.bin_by,
            "edges_m": evaluation.edges,
            "edges_given": options.edges.is_some(),
            "truth_sigma_m": options.truth_sigma,
            "wrong_sigmas": options.wrong_sigmas,
            "wrong_distance_m": options.wrong_distance,
        },
        "assumptions": assumptions,
        "sensors_mean_z_m": mean_z(&sensors),
        "truth_frames": evaluation.truth_frames,
        "matched": evaluation.matched,
        "unmatched_poses": evaluation.unmatched_poses,
        "unmatched_converged": evaluation.unmatched_converged,
        "bins": evaluation.bins,
        "all": evaluation.all,
        "files": { "plot": PLOT, "plot_png": PLOT_PNG },
    });
    super::simulate::write_json(&dir.join(SUMMARY), &summary)?;
    writeln!(
        stdout,
        "wrote {}/{SUMMARY}, {PLOT}, {PLOT_PNG}",
        dir.display()
    )
    .map_err(CliError::runtime)
}

/// What the figures assume, said before the table and kept in summary.json.
fn assumptions(rig: &Rig, options: &Options, truth: &[Truth]) -> Vec<String> {
    let sensors: Vec<Vector3<f64>> = rig.sensors.iter().map(|s| s.pose.position).collect();
    let bins = match &options.edges {
        Some(edges) => format!(
            "edges {} mm (--bins)",
            edges
                .iter()
                .map(|e| millimetres(*e))
                .collect::<Vec<_>>()
                .join(", ")
        ),
        None => format!(
            "edges every {} mm over the truth's range (a multiple of it past {MAX_DEFAULT_BINS} bins; --bins to set them)",
            millimetres(DEFAULT_STEP)
        ),
    };
    let coordinate = match options.bin_by {
        BinBy::Height => format!(
            "bins by {} ({} mm, the rig file's sensor positions)",
            options.bin_by.describe(),
            millimetres(mean_z(&sensors))
        ),
        BinBy::Distance => format!(
            "bins by {} (the rig file's sensor positions)",
            options.bin_by.describe()
        ),
    };
    let axis = if truth.iter().any(|t| t.axis.is_some()) {
        "axis error: the angle between the truth's axis and the reported one (the rig's fixed axis when it is not estimated)"
    } else {
        "axis error: none (the truth has no hx,hy,hz)"
    };
    vec![
        format!("{coordinate}; {bins}"),
        format!(
            "errors over the converged frames ({}); rej: {}; fail: {}; miss: a truth frame with no pose",
            Class::Converged.statuses().join(", "),
            Class::Rejected.statuses().join(", "),
            Class::Failed.statuses().join(", ")
        ),
        format!(
            "truth sigma assumed {} mm per axis (--truth-sigma), added in quadrature to the reported sigmas; honesty per axis: RMS of error / sqrt(sigma^2 + truth sigma^2), 1 when honest",
            millimetres(options.truth_sigma)
        ),
        format!(
            "wrong: converged with a 3-D error over {} times its 3-D sigma (with the truth's) and over {} mm; chi2/dof: the median of cost / dof over the converged frames with dof > 0",
            options.wrong_sigmas,
            millimetres(options.wrong_distance)
        ),
        axis.to_string(),
    ]
}

/// The table, in mm, degrees and shares; a figure with no frame to take it over prints "-".
pub fn print_table(
    out: &mut dyn Write,
    evaluation: &Evaluation,
    bin_by: BinBy,
) -> std::io::Result<()> {
    writeln!(
        out,
        "{:<18} {:>7} {:>7} {:>7} {:>7} {:>7} {:>9} {:>8} {:>8} {:>8} {:>9} {:>9} {:>7} {:>7} {:>7} {:>8} {:>7}",
        bin_by.column(),
        "frames",
        "conv",
        "rej",
        "fail",
        "miss",
        "RMS mm",
        "x mm",
        "y mm",
        "z mm",
        "sigma mm",
        "axis deg",
        "hon x",
        "hon y",
        "hon z",
        "chi2/dof",
        "wrong"
    )?;
    let cell = |v: Option<f64>, scale: f64, width: usize| match v {
        Some(v) if v.is_finite() => format!("{:>width$.3}", v * scale),
        _ => format!("{:>width$}", "-"),
    };
    let percent = |v: Option<f64>| match v {
        Some(v) => format!("{:>6.1}%", v * 100.0),
        None => format!("{:>7}", "-"),
    };
    let row = |out: &mut dyn Write, b: &BinStats| {
        writeln!(
            out,
            "{:<18} {:>7} {} {} {} {} {} {} {} {} {} {} {} {} {} {} {:>7}",
            b.label,
            b.frames,
            percent(b.converged_share),
            percent(b.rejected_share),
            percent(b.failed_share),
            percent(b.missing_share),
            cell(b.rms_error, 1e3, 9),
            cell(b.rms_error_axes[0], 1e3, 8),
            cell(b.rms_error_axes[1], 1e3, 8),
            cell(b.rms_error_axes[2], 1e3, 8),
            cell(b.rms_sigma, 1e3, 9),
            cell(b.rms_axis_error_deg, 1.0, 9),
            cell(b.honesty[0], 1.0, 7),
            cell(b.honesty[1], 1.0, 7),
            cell(b.honesty[2], 1.0, 7),
            cell(b.median_reduced_chi_square, 1.0, 8),
            if b.converged > 0 {
                b.wrong.to_string()
            } else {
                "-".into()
            }
        )
    };
    for bin in &evaluation.bins {
        row(out, bin)?;
    }
    row(out, &evaluation.all)
}

/// The magnet named `id` in a row, or why not.
fn magnet(rig: &Rig, id: &str) -> std::result::Result<usize, String> {
    rig.magnets.iter().position(|m| m.id == id).ok_or_else(|| {
        let ids: Vec<&str> = rig.magnets.iter().map(|m| m.id.as_str()).collect();
        format!("unknown magnet id {id:?} (the rig has {})", ids.join(", "))
    })
}

/// Why a second row at one time and magnet is refused.
fn once(
    seen: &mut HashSet<(u64, usize)>,
    t_ns: u64,
    magnet: usize,
    rig: &Rig,
) -> std::result::Result<(), String> {
    if seen.insert((t_ns, magnet)) {
        Ok(())
    } else {
        Err(format!(
            "a second row for magnet {} at t = {} s",
            rig.magnets[magnet].id,
            magtrack_core::time::format_seconds(t_ns)
        ))
    }
}

const AXIS: [&str; 3] = ["hx", "hy", "hz"];

fn read_truth(rig: &Rig, path: &Path) -> Result<Vec<Truth>> {
    let optional = ["hx", "hy", "hz", "magnet"];
    let (mut table, found) = Table::open_optional(path, &["t", "x", "y", "z"], &optional)?;
    let refuse = |message: String| -> CliError {
        InputError::Data {
            file: path.to_path_buf(),
            message,
        }
        .into()
    };
    let axes = found[..3].iter().filter(|f| **f).count();
    if axes != 0 && axes != 3 {
        return Err(refuse(
            "the axis needs all three columns hx,hy,hz, or none".into(),
        ));
    }
    let has_magnet = found[3];
    if !has_magnet && rig.magnets.len() > 1 {
        return Err(refuse(format!(
            "missing column magnet: the rig {} has {} magnets",
            rig.name,
            rig.magnets.len()
        )));
    }
    let mut truth = Vec::new();
    let mut seen = HashSet::new();
    let bad = table.for_each(|_, f| {
        let t_ns = seconds_ns("t", f[0])?;
        let position = Vector3::new(finite("x", f[1])?, finite("y", f[2])?, finite("z", f[3])?);
        let axis = if axes == 3 && !f[4..7].iter().all(|v| v.is_empty()) {
            let h = Vector3::new(
                finite(AXIS[0], f[4])?,
                finite(AXIS[1], f[5])?,
                finite(AXIS[2], f[6])?,
            );
            let norm = h.norm();
            if (norm - 1.0).abs() > 0.01 {
                return Err(format!(
                    "hx,hy,hz is not a unit axis (its length is {norm})"
                ));
            }
            Some(h / norm)
        } else {
            None
        };
        let magnet = if has_magnet { magnet(rig, f[7])? } else { 0 };
        once(&mut seen, t_ns, magnet, rig)?;
        truth.push(Truth {
            t_ns,
            magnet,
            position,
            axis,
        });
        Ok(())
    });
    super::track::refuse_bad_rows(path, &bad, ": nothing evaluated")?;
    if truth.is_empty() {
        return Err(refuse("no truth rows".into()));
    }
    Ok(truth)
}

/// A number that may be NaN (the tracker's "no estimate"), or why not.
fn number_or_nan(column: &str, text: &str) -> std::result::Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if v.is_nan() => Ok(v),
        _ => finite(column, text),
    }
}

/// A sigma: empty or NaN (none), else finite and at least zero.
fn sigma(column: &str, text: &str) -> std::result::Result<f64, String> {
    if text.is_empty() {
        return Ok(f64::NAN);
    }
    let v = number_or_nan(column, text)?;
    if v < 0.0 {
        return Err(format!("{column} is negative"));
    }
    Ok(v)
}

fn read_poses(rig: &Rig, path: &Path) -> Result<Vec<Tracked>> {
    let columns = [
        "t", "magnet", "x", "y", "z", "hx", "hy", "hz", "cost", "dof", "status", "sigma_x",
        "sigma_y", "sigma_z",
    ];
    let mut table = Table::open(path, &columns)?;
    let mut poses = Vec::new();
    let mut seen = HashSet::new();
    let bad = table.for_each(|_, f| {
        let t_ns = seconds_ns("t", f[0])?;
        let magnet = magnet(rig, f[1])?;
        let status = Termination::ALL
            .into_iter()
            .find(|s| s.as_str() == f[10])
            .ok_or_else(|| {
                format!(
                    "status {:?} is not a termination the tracker reports",
                    f[10]
                )
            })?;
        // A converged pose has its numbers; a frame not solved writes NaN for what it lacks.
        let converged = Class::of(status) == Class::Converged;
        let value = |i: usize| {
            if converged {
                finite(columns[i], f[i])
            } else {
                number_or_nan(columns[i], f[i])
            }
        };
        let position = Vector3::new(value(2)?, value(3)?, value(4)?);
        let direction = Vector3::new(value(5)?, value(6)?, value(7)?);
        let cost = number_or_nan("cost", f[8])?;
        let dof = f[9]
            .parse::<u32>()
            .map_err(|_| format!("dof {:?} is not a whole number", f[9]))?;
        let sigma = Vector3::new(
            sigma("sigma_x", f[11])?,
            sigma("sigma_y", f[12])?,
            sigma("sigma_z", f[13])?,
        );
        once(&mut seen, t_ns, magnet, rig)?;
        poses.push(Tracked {
            t_ns,
            magnet,
            position,
            direction,
            status,
            sigma,
            cost,
            dof,
        });
        Ok(())
    });
    super::track::refuse_bad_rows(path, &bad, ": nothing evaluated")?;
    Ok(poses)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_bins_print_dashes_not_nan() {
        let truth = vec![Truth {
            t_ns: 0,
            magnet: 0,
            position: Vector3::new(0.0, 0.0, 0.1),
            axis: None,
        }];
        let options = Options {
            edges: Some(vec![0.0, 0.03, 0.06]),
            ..Options::default()
        };
        let evaluation = evaluate(&truth, &[], &[Vector3::zeros()], &options);
        let mut out = Vec::new();
        print_table(&mut out, &evaluation, BinBy::Height).unwrap();
        let text = String::from_utf8(out).unwrap();
        assert!(!text.contains("NaN") && !text.contains("inf"), "{text}");
        let empty = text.lines().find(|l| l.starts_with("0 to 30 mm")).unwrap();
        let cells: Vec<&str> = empty.split_whitespace().collect();
        assert_eq!(cells[4], "0");
        assert!(cells[5..].iter().all(|c| *c == "-"), "{empty}");
        let missing = text.lines().find(|l| l.starts_with(">=60 mm")).unwrap();
        assert!(missing.contains("100.0%"), "{missing}");
    }
}

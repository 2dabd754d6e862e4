//! `magtrack calibrate ...`, and the calibration datasets `simulate --emit-calibration-data`
//! writes.

use crate::cli::CalibrateCommand;
use crate::csv_io::{finite, seconds_ns, Table};
use crate::error::{CliError, InputError, Result};
use magtrack_background::{BackgroundFile, StoredBackground};
use magtrack_core::average::WindowMean;
use magtrack_core::units::{parse_quantity, Dimension};
use magtrack_core::{catalog, Calibrator, Geometry, Invalid, MagnetState, PluginKind, Rig, Solver};
use magtrack_rig_calibration::{
    calibrate_loaded_rig, seed_solver, CalibrationOptions, Dwell, ParamGroup, PegMeasurement,
    RigCalibrationStage,
};
use magtrack_sim::calibration_data::{pegboard, rotation_samples, RawSample};
use magtrack_sim::ErrorModel;
use nalgebra::Vector3;
use std::path::Path;
use std::path::PathBuf;

pub fn run(what: CalibrateCommand) -> Result<()> {
    match what {
        CalibrateCommand::Sensor {
            samples,
            field_magnitude,
            wmm,
            saturation,
            out,
            force,
        } => sensor(
            &samples,
            field_magnitude.as_deref(),
            wmm.as_deref(),
            saturation.as_deref(),
            &out,
            force,
        ),
        CalibrateCommand::Rig {
            config,
            measurements,
            averaged,
            background_averaged,
            solver,
            estimate,
            sweeps,
            learn_noise,
            out,
        } => rig(RigArguments {
            config: config.as_deref(),
            measurements: &measurements,
            averaged,
            background_averaged: background_averaged.unwrap_or(averaged * 5 / 2),
            solver: solver.as_deref(),
            estimate: &estimate,
            sweeps: &sweeps,
            learn_noise,
            out: &out,
        }),
        CalibrateCommand::Background {
            config,
            samples,
            window,
            out,
        } => background(config.as_deref(), &samples, &window, &out),
        CalibrateCommand::Noise {
            config,
            samples,
            window,
            out,
        } => super::noise::run(config.as_deref(), &samples, window.as_deref(), &out),
    }
}

/// A quantity given on the command line, e.g. `--window "10 s"`.
pub(super) fn argument(flag: &str, text: &str, dimension: Dimension) -> Result<f64> {
    parse_quantity(text, dimension).map_err(|e| {
        InputError::Value {
            file: format!("--{flag}").into(),
            invalid: Invalid::new(flag, text, e.to_string()),
        }
        .into()
    })
}

/// Reads a samples CSV (t,sensor,bx,by,bz) into raw samples; bad rows stop the calibration,
/// since a calibration from partly unreadable data is not to be trusted.
pub fn read_samples(rig: &Rig, path: &Path) -> Result<Vec<RawSample>> {
    let mut table = Table::open(path, &["t", "sensor", "bx", "by", "bz"])?;
    let mut samples = Vec::new();
    let bad = table.for_each(|_, f| {
        let t_ns = seconds_ns("t", f[0])?;
        let sensor = rig
            .sensor_index(f[1])
            .ok_or_else(|| format!("unknown sensor id {:?}", f[1]))?;
        let b = Vector3::new(
            finite("bx", f[2])?,
            finite("by", f[3])?,
            finite("bz", f[4])?,
        );
        samples.push((t_ns, sensor, b));
        Ok(())
    });
    super::track::report_bad_rows(path, &bad)?;
    Ok(samples)
}

/// `--wmm LAT,LON,ALT_M,YYYY-MM-DD` to the WMM total intensity, T.
fn wmm_argument(text: &str) -> Result<f64> {
    let bad = |message: String| -> CliError {
        InputError::Value {
            file: "--wmm".into(),
            invalid: Invalid::new("wmm", text, message),
        }
        .into()
    };
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    let [lat, lon, alt, date] = parts[..] else {
        return Err(bad("expected LAT,LON,ALT_M,YYYY-MM-DD".into()));
    };
    let number = |name: &str, v: &str| {
        v.parse::<f64>()
            .map_err(|_| bad(format!("{name} {v:?} is not a number")))
    };
    let ymd: Vec<&str> = date.split('-').collect();
    let [y, m, d] = ymd[..] else {
        return Err(bad(format!("date {date:?} is not YYYY-MM-DD")));
    };
    let date = (
        y.parse::<i32>().map_err(|_| bad(format!("year {y:?}")))?,
        m.parse::<u8>().map_err(|_| bad(format!("month {m:?}")))?,
        d.parse::<u8>().map_err(|_| bad(format!("day {d:?}")))?,
    );
    magtrack_ellipsoid::wmm::wmm_magnitude(
        number("latitude", lat)?,
        number("longitude", lon)?,
        number("altitude", alt)?,
        date,
    )
    .map_err(bad)
}

/// Samples of a CSV grouped by sensor id, in order of first appearance.
fn samples_by_id(path: &Path) -> Result<Vec<(String, Vec<Vector3<f64>>)>> {
    let mut table = Table::open(path, &["t", "sensor", "bx", "by", "bz"])?;
    let mut groups: Vec<(String, Vec<Vector3<f64>>)> = Vec::new();
    let bad = table.for_each(|_, f| {
        seconds_ns("t", f[0])?;
        let b = Vector3::new(
            finite("bx", f[2])?,
            finite("by", f[3])?,
            finite("bz", f[4])?,
        );
        match groups.iter_mut().find(|(id, _)| id == f[1]) {
            Some((_, samples)) => samples.push(b),
            None => groups.push((f[1].to_string(), vec![b])),
        }
        Ok(())
    });
    super::track::report_bad_rows(path, &bad)?;
    Ok(groups)
}

fn sensor(
    samples: &Path,
    magnitude: Option<&str>,
    wmm: Option<&str>,
    saturation: Option<&str>,
    out: &Path,
    force: bool,
) -> Result<()> {
    crate::paths::refuse_output_over_input(Some(out), &[("--samples", Some(samples))])?;
    let expected = match (magnitude, wmm) {
        (Some(m), _) => earth_field(m, force)?,
        (None, Some(w)) => wmm_argument(w)?,
        (None, None) => unreachable!("clap requires one of --field-magnitude and --wmm"),
    };
    let options = magtrack_ellipsoid::fit::FitOptions {
        saturation: saturation
            .map(|s| argument("saturation", s, Dimension::FluxDensity))
            .transpose()?,
    };
    println!("expected field magnitude {:.2} mG", expected * 1e7);
    let mut fits = Vec::new();
    for (id, data) in samples_by_id(samples)? {
        let fit = magtrack_ellipsoid::fit::fit_ellipsoid_with(&data, expected, &options).map_err(
            |e| {
                CliError::from(InputError::Data {
                    file: samples.to_path_buf(),
                    message: format!("sensor {id:?}: {e}"),
                })
            },
        )?;
        let b = fit.bias * 1e7;
        println!(
            "{id}: {} samples, bias ({:.2}, {:.2}, {:.2}) mG, sphericity RMS {:.3} mG before, {:.3} mG after, condition {:.3e}",
            fit.samples,
            b.x,
            b.y,
            b.z,
            fit.residual_before * 1e7,
            fit.residual_after * 1e7,
            fit.condition
        );
        println!(
            "  correction matrix (row-major): {:.5?}",
            fit.matrix.transpose().as_slice()
        );
        for warning in &fit.warnings {
            eprintln!("magtrack: warning: sensor {id:?}: {warning}");
        }
        check_gains(samples, &id, &fit.matrix, expected)?;
        fits.push((id, fit));
    }
    magtrack_ellipsoid::write_file(out, &fits).map_err(CliError::runtime)?;
    println!(
        "wrote {}; use it with [[calibration]] type = \"ellipsoid\", file = \"{}\"",
        out.display(),
        out.display()
    );
    Ok(())
}

/// The Earth's field is 20 to 70 uT everywhere (the World Magnetic Model's range, rounded out).
const EARTH_FIELD: std::ops::RangeInclusive<f64> = 20e-6..=70e-6;

/// `--field-magnitude`, refused outside [`EARTH_FIELD`] unless `force`, with the unit it was
/// probably meant in (a bare number is tesla: 0.55 is 0.55 T, not 0.55 G).
fn earth_field(text: &str, force: bool) -> Result<f64> {
    let value = argument("field-magnitude", text, Dimension::FluxDensity)?;
    if force || EARTH_FIELD.contains(&value) {
        return Ok(value);
    }
    let bare = text.trim().parse::<f64>().ok();
    let meant = bare.and_then(|n| {
        [("G", 1e-4), ("uT", 1e-6), ("mG", 1e-7), ("nT", 1e-9)]
            .into_iter()
            .find(|(_, si)| EARTH_FIELD.contains(&(n * si)))
            .map(|(unit, _)| format!("; a bare number is tesla: did you mean \"{n} {unit}\"?"))
    });
    Err(InputError::Value {
        file: "--field-magnitude".into(),
        invalid: Invalid::new(
            "field-magnitude",
            format!("{text:?} ({:.4} uT)", value * 1e6),
            format!(
                "is not the Earth's field, 20 to 70 uT{}; pass --force to use it anyway",
                meant.unwrap_or_default()
            ),
        ),
    }
    .into())
}

/// The correction's gains (its singular values) must be near 1: far from it, the readings are
/// not on the scale of the expected field (a magnitude or readings in the wrong unit).
fn check_gains(
    samples: &Path,
    id: &str,
    matrix: &nalgebra::Matrix3<f64>,
    expected: f64,
) -> Result<()> {
    let gains = matrix.singular_values();
    if gains.iter().all(|g| (0.5..=2.0).contains(g)) {
        return Ok(());
    }
    Err(InputError::Data {
        file: samples.to_path_buf(),
        message: format!(
            "sensor {id:?}: the fitted gains ({:.4e}, {:.4e}, {:.4e}) are far from 1 (outside 0.5 to 2): readings of {:.4} uT on average against the expected {:.4} uT; is --field-magnitude in the wrong unit, or are the readings not in tesla?",
            gains[0],
            gains[1],
            gains[2],
            expected / gains.mean() * 1e6,
            expected * 1e6
        ),
    }
    .into())
}

/// The registered solver `name` with its default settings, and `max_iterations` where it has
/// that key; an unknown name lists the registered solvers.
fn named_solver(name: &str, max_iterations: u32) -> Result<Box<dyn Solver>> {
    let invalid = |message: String| -> CliError {
        InputError::Value {
            file: "--solver".into(),
            invalid: Invalid::new("solver", name, message),
        }
        .into()
    };
    let Some(info) = catalog::plugins()
        .into_iter()
        .find(|p| p.kind == PluginKind::Solver && p.name == name)
    else {
        let mut message = format!(
            "not a registered solver; registered: {}",
            catalog::names(PluginKind::Solver).join(", ")
        );
        if let Some(nearest) = catalog::nearest(PluginKind::Solver, name) {
            message.push_str(&format!("; did you mean `{nearest}`?"));
        }
        return Err(invalid(message));
    };
    let mut settings = serde_json::json!({ "type": name });
    if info.keys.iter().any(|k| k.name == "max_iterations") {
        settings["max_iterations"] = max_iterations.into();
    }
    serde_json::from_value(settings).map_err(|e| invalid(e.to_string()))
}

/// Reads a measurements CSV: x,y,z, optionally hx,hy,hz and t (s, when the row was recorded, on
/// the samples' clock), then <id>_bx,<id>_by,<id>_bz for every sensor of the rig.
fn read_pegboard(rig: &Rig, path: &Path) -> Result<Vec<PegMeasurement>> {
    let mut columns = vec!["x".to_string(), "y".into(), "z".into()];
    for s in &rig.sensors {
        columns.extend(["bx", "by", "bz"].map(|c| format!("{}_{c}", s.id)));
    }
    let names: Vec<&str> = columns.iter().map(String::as_str).collect();
    let axes = ["hx", "hy", "hz"];
    let (mut table, present) = Table::open_optional(path, &names, &["hx", "hy", "hz", "t"])?;
    let with_time = present[3];
    let with_axis = match present[..3].iter().filter(|&&p| p).count() {
        0 => false,
        3 => true,
        _ => {
            return Err(InputError::Data {
                file: path.to_path_buf(),
                message: "the magnet's axis needs all three columns hx,hy,hz, or none".into(),
            }
            .into())
        }
    };
    let mut pegs = Vec::new();
    let bad = table.for_each(|_, f| {
        let values: Vec<f64> = names
            .iter()
            .zip(f)
            .map(|(name, text)| finite(name, text))
            .collect::<std::result::Result<_, _>>()?;
        let axis = if with_axis {
            let h: Vec<f64> = axes
                .iter()
                .zip(&f[names.len()..])
                .map(|(name, text)| finite(name, text))
                .collect::<std::result::Result<_, _>>()?;
            let a = Vector3::new(h[0], h[1], h[2]);
            if (a.norm() - 1.0).abs() > 1e-3 {
                return Err(format!(
                    "hx,hy,hz = {},{},{} is not a unit vector (norm {:.6})",
                    a.x,
                    a.y,
                    a.z,
                    a.norm()
                ));
            }
            Some(a.normalize())
        } else {
            None
        };
        let t_ns = match with_time {
            true => Some(seconds_ns("t", &f[names.len() + 3])?),
            false => None,
        };
        pegs.push(PegMeasurement {
            t_ns,
            axis,
            magnet_position: Vector3::new(values[0], values[1], values[2]),
            readings: values[3..]
                .chunks_exact(3)
                .map(|b| Vector3::new(b[0], b[1], b[2]))
                .collect(),
        });
        Ok(())
    });
    super::track::report_bad_rows(path, &bad)?;
    Ok(pegs)
}

struct RigArguments<'a> {
    config: Option<&'a Path>,
    measurements: &'a Path,
    averaged: usize,
    background_averaged: usize,
    solver: Option<&'a str>,
    estimate: &'a [String],
    sweeps: &'a [String],
    learn_noise: bool,
    out: &'a Path,
}

fn rig(arguments: RigArguments) -> Result<()> {
    let RigArguments {
        config,
        measurements,
        averaged,
        background_averaged,
        solver,
        estimate,
        sweeps,
        learn_noise,
        out,
    } = arguments;
    crate::paths::refuse_output_over_input(
        Some(out),
        &[("--measurements", Some(measurements)), ("--config", config)],
    )?;
    let rig = crate::load_rig(config)?;
    let mut options = CalibrationOptions {
        learn_noise,
        sweeps: sweeps
            .iter()
            .map(|t| {
                let seconds = argument("sweeps", t.trim(), Dimension::Time)?;
                match seconds.is_finite() && seconds >= 0.0 {
                    true => Ok((seconds * 1e9).round() as u64),
                    false => Err(InputError::Value {
                        file: "--sweeps".into(),
                        invalid: Invalid::new("sweeps", t, "a time on the rows' clock, >= 0"),
                    }
                    .into()),
                }
            })
            .collect::<Result<_>>()?,
        ..CalibrationOptions::default()
    };
    if !estimate.is_empty() {
        options.groups = estimate
            .iter()
            .map(|g| {
                ParamGroup::parse(g).map_err(|message| {
                    CliError::from(InputError::Value {
                        file: "--estimate".into(),
                        invalid: Invalid::new("estimate", format!("{g:?}"), message),
                    })
                })
            })
            .collect::<Result<Vec<_>>>()?;
    }
    let solver = match solver {
        Some(name) => named_solver(name, options.max_iterations)?,
        None => Box::new(seed_solver(options.max_iterations)),
    };
    let mut pegs = read_pegboard(&rig, measurements)?;
    for stage in &rig.calibration {
        println!(
            "applying calibration to the measurements: {}",
            stage.describe()
        );
    }
    let dwell = Dwell {
        averaged,
        background_averaged,
    };
    let calibration = calibrate_loaded_rig(
        &rig,
        &mut pegs,
        measurements,
        dwell,
        &options,
        solver.as_ref(),
    )?;
    println!("{}", calibration.table());
    for warning in &calibration.warnings {
        eprintln!("magtrack: warning: {warning}");
    }
    calibration.write_file(out).map_err(CliError::runtime)?;
    if !calibration.converged {
        return Err(CliError::runtime(format!(
            "the rig calibration did not converge (termination {}): {} is written to look at, but no rig loads it; check the measurements and the rig's nominal geometry",
            calibration.termination,
            out.display()
        )));
    }

    // Figure 3: measured against modelled field, before (nominal rig) and after (calibrated).
    let ids: Vec<String> = rig.sensors.iter().map(|s| s.id.clone()).collect();
    let nominal = Geometry::of_rig(&rig);
    let mut stage =
        RigCalibrationStage::new(out.file_name().map(PathBuf::from).unwrap_or_default());
    stage
        .prepare(
            &ids,
            out.parent()
                .filter(|p| !p.as_os_str().is_empty())
                .unwrap_or(Path::new(".")),
        )
        .map_err(|e| CliError::runtime(format!("{}: {}", out.display(), e.message)))?;
    let mut calibrated = nominal.clone();
    stage.adjust(&mut calibrated);
    let before = model_fit(&rig, &nominal, &pegs, &|_, b| b);
    let after = model_fit(&rig, &calibrated, &pegs, &|k, mut b| {
        stage.correct(k, &mut b);
        b
    });
    let plot = out.with_extension("svg");
    crate::plot::measured_vs_modelled(&plot, &rig.name, &before, &after)?;
    println!(
        "wrote {}, {} and {}; use it with [[calibration]] type = \"rig\", file = \"{}\"{}",
        out.display(),
        plot.display(),
        plot.with_extension("png").display(),
        out.display(),
        if learn_noise {
            ", noise = \"calibrated\""
        } else {
            ""
        }
    );
    Ok(())
}

/// (measured, modelled) per axis, rig frame, for every position and sensor, under `geometry`
/// with readings passed through `correct`.
fn model_fit(
    rig: &Rig,
    geometry: &Geometry,
    pegs: &[PegMeasurement],
    correct: &dyn Fn(usize, Vector3<f64>) -> Vector3<f64>,
) -> Vec<[(f64, f64); 3]> {
    let mut out = Vec::new();
    for peg in pegs {
        // A recorded axis is the moment's (the calibration's small tilt from it left out here).
        let axis = peg.axis.unwrap_or_else(|| geometry.moment.normalize());
        let magnet = MagnetState {
            position: magtrack_tracker::holder::centre(
                &peg.magnet_position,
                &axis,
                &geometry.magnet_offset,
            ),
            moment: axis * geometry.moment.norm(),
        };
        for (k, (pose, reading)) in geometry.sensors.iter().zip(&peg.readings).enumerate() {
            let measured = pose.to_rig(&correct(k, *reading));
            let modelled = rig.magnets[0].model.field(&magnet, &pose.position);
            out.push([0, 1, 2].map(|i| (measured[i], modelled[i])));
        }
    }
    out
}

fn background(config: Option<&Path>, samples: &Path, window: &str, out: &Path) -> Result<()> {
    crate::paths::refuse_output_over_input(
        Some(out),
        &[("--samples", Some(samples)), ("--config", config)],
    )?;
    let rig = crate::load_rig(config)?;
    let text = window;
    let window = argument("window", text, Dimension::Time)?;
    crate::duration::check_seconds(window).map_err(|message| InputError::Value {
        file: "--window".into(),
        invalid: Invalid::new("window", format!("{text:?} ({window} s)"), message),
    })?;
    // The background is learned where it will apply: after the rig's stages that come before a
    // background stage (all of them if it lists none), so from readings they have corrected.
    let before = rig
        .calibration
        .iter()
        .position(|c| c.typetag_name() == "background")
        .unwrap_or(rig.calibration.len());
    let stages = &rig.calibration[..before];
    for stage in stages {
        println!("applying calibration to the samples: {}", stage.describe());
    }
    let mut means = vec![WindowMean::default(); rig.sensors.len()];
    for (t_ns, sensor, mut field) in read_samples(&rig, samples)? {
        for stage in stages {
            stage.correct(sensor, &mut field);
        }
        means[sensor].add_within(t_ns, &field, window);
    }
    let mut stored = Vec::new();
    for (sensor, mean) in rig.sensors.iter().zip(&means) {
        let Some(field) = mean.mean() else {
            eprintln!(
                "magtrack: warning: no samples of sensor {:?}; it gets no background",
                sensor.id
            );
            continue;
        };
        println!(
            "{}: background ({:.2}, {:.2}, {:.2}) mG from {} samples, spread ({:.2}, {:.2}, {:.2}) mG",
            sensor.id,
            field.x * 1e7,
            field.y * 1e7,
            field.z * 1e7,
            mean.count(),
            mean.std().x * 1e7,
            mean.std().y * 1e7,
            mean.std().z * 1e7
        );
        stored.push(StoredBackground {
            id: sensor.id.clone(),
            field: field.into(),
            std: mean.std().into(),
            samples: mean.count(),
            window,
        });
    }
    BackgroundFile {
        learned_after: Some(
            stages
                .iter()
                .map(|s| s.typetag_name().to_string())
                .collect(),
        ),
        sensors: stored,
    }
    .write(out)
    .map_err(CliError::runtime)?;
    println!(
        "wrote {}; use it with [[calibration]] type = \"background\", file = \"{}\"",
        out.display(),
        out.display()
    );
    Ok(())
}

/// Writes `rotation.csv` (each sensor turned in the background field, for `calibrate sensor`) and
/// `pegboard.csv` (10 x 10 magnet positions in two layers, 4 s at the sample rate each, averaged,
/// background-subtracted, for `calibrate rig`) from the rig's simulated truth.
pub fn emit_data(rig: &Rig, dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| InputError::io(dir, e))?;
    let errors = ErrorModel::from_rig(rig);
    let seed = magtrack_sim::simulation(rig).seed;

    let rotation = dir.join("rotation.csv");
    let mut w = csv::Writer::from_path(&rotation).map_err(CliError::runtime)?;
    w.write_record(["t", "sensor", "bx", "by", "bz"])
        .map_err(CliError::runtime)?;
    for (t_ns, k, b) in rotation_samples(rig, &errors, 1000, seed) {
        w.write_record([
            magtrack_core::time::format_seconds(t_ns),
            rig.sensors[k].id.clone(),
            format!("{:e}", b.x),
            format!("{:e}", b.y),
            format!("{:e}", b.z),
        ])
        .map_err(CliError::runtime)?;
    }
    w.flush().map_err(CliError::runtime)?;

    let pegs = dir.join("pegboard.csv");
    let mut w = csv::Writer::from_path(&pegs).map_err(CliError::runtime)?;
    let mut header = vec!["x".to_string(), "y".into(), "z".into()];
    for s in &rig.sensors {
        header.extend(["bx", "by", "bz"].map(|c| format!("{}_{c}", s.id)));
    }
    w.write_record(&header).map_err(CliError::runtime)?;
    for peg in pegboard(rig, &errors, 10, 2, 10.0, 4.0, seed.wrapping_add(1)) {
        let mut row: Vec<String> = peg
            .magnet_position
            .iter()
            .map(|v| format!("{v:e}"))
            .collect();
        for b in &peg.fields {
            row.extend(b.iter().map(|v| format!("{v:e}")));
        }
        w.write_record(&row).map_err(CliError::runtime)?;
    }
    w.flush().map_err(CliError::runtime)?;
    let field = magtrack_sim::calibration_data::calibration_background(&errors).norm();
    println!(
        "calibration data: {} (1000 orientations per sensor in a uniform {:.4} G field: calibrate sensor --field-magnitude \"{:.4} G\"), {} (10 x 10 x 2 positions, 10 s of background then 4 s each)",
        rotation.display(),
        field * 1e4,
        field * 1e4,
        pegs.display()
    );
    Ok(())
}

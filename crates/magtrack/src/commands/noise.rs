//! `magtrack calibrate noise`: each sensor's noise from a recording at rest, printed per axis
//! and written for the rig's `noise` stage.

use crate::csv_io::{finite, seconds_ns, Table};
use crate::error::{CliError, InputError, Result};
use magtrack_core::units::Dimension;
use magtrack_core::Invalid;
use magtrack_noise::{analyse_sensor, NoiseFile, SensorNoise};
use std::path::Path;

/// Milligauss per tesla, the unit the other calibrations print fields in.
const MG: f64 = 1e7;
const AXES: [&str; 3] = ["x", "y", "z"];

/// One sensor's samples as read: times (ns) and raw readings (T, sensor frame).
#[derive(Default)]
struct Recording {
    t_ns: Vec<u64>,
    readings: Vec<[f64; 3]>,
}

pub fn run(config: Option<&Path>, samples: &Path, window: Option<&str>, out: &Path) -> Result<()> {
    crate::paths::refuse_output_over_input(
        Some(out),
        &[("--samples", Some(samples)), ("--config", config)],
    )?;
    let rig = crate::load_rig(config)?;
    let window_ns = window
        .map(|text| {
            let seconds = super::calibrate::argument("window", text, Dimension::Time)?;
            crate::duration::check_seconds(seconds).map_err(|message| InputError::Value {
                file: "--window".into(),
                invalid: Invalid::new("window", format!("{text:?} ({seconds} s)"), message),
            })?;
            Ok::<u64, CliError>((seconds * 1e9).round() as u64)
        })
        .transpose()?;
    let mut recordings = read_recordings(&rig, samples)?;
    if let Some(window_ns) = window_ns {
        for recording in &mut recordings {
            let Some(&first) = recording.t_ns.first() else {
                continue;
            };
            let keep = recording.t_ns.partition_point(|&t| t - first < window_ns);
            recording.t_ns.truncate(keep);
            recording.readings.truncate(keep);
        }
    }
    let refuse = |message: String| -> CliError {
        InputError::Data {
            file: samples.to_path_buf(),
            message,
        }
        .into()
    };
    let missing: Vec<&str> = rig
        .sensors
        .iter()
        .zip(&recordings)
        .filter(|(_, r)| r.readings.is_empty())
        .map(|(s, _)| s.id.as_str())
        .collect();
    if !missing.is_empty() {
        return Err(refuse(format!(
            "no samples of sensor{} {} of the rig: record every sensor at rest",
            if missing.len() == 1 { "" } else { "s" },
            missing.join(", ")
        )));
    }
    // The readings as the sensor gives them, no stage applied: a step and a noise are the
    // sensor's, and the rig's `noise` describes raw readings too.
    let mut sensors = Vec::new();
    for (spec, recording) in rig.sensors.iter().zip(&recordings) {
        let noise =
            analyse_sensor(&spec.id, &recording.t_ns, &recording.readings).map_err(refuse)?;
        print_sensor(&noise, &spec.noise);
        sensors.push(noise);
    }
    NoiseFile { sensors }
        .write(out)
        .map_err(CliError::runtime)?;
    println!(
        "wrote {}; use it with [[calibration]] type = \"noise\", file = \"{}\"",
        out.display(),
        out.display()
    );
    Ok(())
}

/// Every sensor's samples (rig order). Bad rows stop the measurement, as for the other
/// calibrations; so does a sample not after its sensor's previous one, since the Allan deviation
/// needs the recording in time order.
fn read_recordings(rig: &magtrack_core::Rig, path: &Path) -> Result<Vec<Recording>> {
    let mut table = Table::open(path, &["t", "sensor", "bx", "by", "bz"])?;
    let mut recordings: Vec<Recording> = rig.sensors.iter().map(|_| Recording::default()).collect();
    let bad = table.for_each(|_, f| {
        let t_ns = seconds_ns("t", f[0])?;
        let sensor = rig.sensor_index(f[1]).ok_or_else(|| {
            let ids: Vec<&str> = rig.sensors.iter().map(|s| s.id.as_str()).collect();
            format!(
                "unknown sensor id {:?} (the rig has {})",
                f[1],
                ids.join(", ")
            )
        })?;
        let b = [
            finite("bx", f[2])?,
            finite("by", f[3])?,
            finite("bz", f[4])?,
        ];
        let recording = &mut recordings[sensor];
        if let Some(&last) = recording.t_ns.last() {
            if t_ns <= last {
                return Err(format!(
                    "t is not after the sensor's previous sample ({})",
                    magtrack_core::time::format_seconds(last)
                ));
            }
        }
        recording.t_ns.push(t_ns);
        recording.readings.push(b);
        Ok(())
    });
    super::track::report_bad_rows(path, &bad)?;
    Ok(recordings)
}

fn print_sensor(noise: &SensorNoise, rig: &magtrack_core::NoiseModel) {
    println!(
        "{}: {} samples every {:.3} ms{}",
        noise.id,
        noise.samples,
        noise.interval * 1e3,
        match noise.gaps {
            0 => String::new(),
            n => format!(
                " ({n} gap{} over 1.5 intervals: the averaging times assume none)",
                if n == 1 { "" } else { "s" }
            ),
        }
    );
    println!("  axis  sigma/sample  white      density        step        bias instability");
    for k in 0..3 {
        let step = match noise.resolution[k] {
            0.0 => "none seen".to_string(),
            q => format!("{:.3} mG", q * MG),
        };
        println!(
            "  {}     {:>8.3} mG  {:>6.3} mG  {:>6.2} nT/√Hz  {:>11} {:.3} mG at {:.3} s",
            AXES[k],
            noise.measured[k] * MG,
            noise.white[k] * MG,
            noise.density[k] * 1e9,
            step,
            noise.bias_instability[k] * MG,
            noise.bias_instability_tau[k]
        );
    }
    let longest = noise.allan.last().map_or(0.0, |row| row.tau);
    let axes = |flagged: &dyn Fn(usize) -> bool| -> Option<String> {
        let names: Vec<&str> = (0..3).filter(|&k| flagged(k)).map(|k| AXES[k]).collect();
        (!names.is_empty()).then(|| names.join(", "))
    };
    if let Some(names) = axes(&|k| noise.bias_instability_tau[k] == longest) {
        println!(
            "  ({names}: still falling at the longest averaging time, no floor seen: the bias \
             instability is below the figure; record longer to see it)"
        );
    }
    if let Some(names) = axes(&|k| noise.white[k] < noise.resolution[k] / 2.0) {
        println!(
            "  ({names}: white noise under half the step: the readings do not dither uniformly, \
             so the q^2 / 12 split is approximate, and readings held on a step hide noise; the \
             tracker gets the sigma measured here)"
        );
    }
    println!("  overlapping Allan deviation (slope -1/2: white noise; 0: flicker floor; +1/2: random walk)");
    println!("      tau s        x mG      y mG      z mG   slope x/y/z");
    let mut previous: Option<&magtrack_noise::AllanRow> = None;
    for row in &noise.allan {
        let slope = previous.map_or(String::new(), |p| {
            let s: Vec<String> = (0..3)
                .map(|k| {
                    let slope = (row.deviation[k] / p.deviation[k]).ln() / (row.tau / p.tau).ln();
                    format!("{slope:+.2}")
                })
                .collect();
            s.join("/")
        });
        let line = format!(
            "  {:>10.3}  {:>9.4} {:>9.4} {:>9.4}   {slope}",
            row.tau,
            row.deviation[0] * MG,
            row.deviation[1] * MG,
            row.deviation[2] * MG
        );
        println!("{}", line.trim_end());
        previous = Some(row);
    }
    let model = noise.noise_model(rig);
    println!(
        "  the noise stage gives it noise = {{ white = \"{:.4} mG\", resolution = \"{:.4} mG\" }} \
         (largest axis; sigma {:.4} mG per axis)",
        model.white * MG,
        model.resolution * MG,
        model.sigma() * MG
    );
}

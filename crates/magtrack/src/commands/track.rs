//! `magtrack track`: offline tracking of recorded samples through a session (`magtrack-session`).
//! Rows with the same `t` (compared to the nanosecond) form one frame, assembled on the rows'
//! own time (a frame waits for every sensor of the rig, or the default latency budget of sample
//! time); each frame is solved warm-started from the previous pose and written at once, so
//! nothing solved is lost if a later row is bad.

use crate::csv_io::{finite, seconds_ns, BadRows, Table};
use crate::error::{CliError, InputError, Result};
use crate::output::csv_writer;
use magtrack_core::{Pose, Rig};
use magtrack_session::{Assembly, Frame, Intake, Sample, Session};
use nalgebra::Vector3;
use std::path::Path;
use std::sync::Arc;

pub fn run(config: Option<&Path>, samples: &Path, out: Option<&Path>) -> Result<()> {
    crate::paths::refuse_output_over_input(
        out,
        &[("--samples", Some(samples)), ("--config", config)],
    )?;
    if magtrack_live::recording::is_recording(samples) {
        return track_recording(config, samples, out);
    }
    let rig = Arc::new(crate::load_rig(config)?);
    crate::warn_about(&rig);
    let mut table = Table::open(samples, &["t", "sensor", "bx", "by", "bz"])?;
    let mut writer = csv_writer(out)?;
    writer
        .write_record(Pose::CSV_COLUMNS)
        .map_err(CliError::runtime)?;
    // Offline every sensor of the rig is expected in every frame; the rows' time is the clock.
    let mut session = Session::new(rig.clone(), Assembly::same_time())?;
    for stage in &rig.calibration {
        eprintln!("magtrack: calibration: {}", stage.describe());
    }
    let ids: Vec<String> = rig.magnets.iter().map(|m| m.id.clone()).collect();
    let mut error = None;
    let mut write = |pose: &Pose, _: &Frame| {
        if let Err(e) = writer.write_record(pose.csv_record(&ids[pose.magnet])) {
            error.get_or_insert(e);
        }
    };
    let bad = table.for_each(|_, fields| {
        let (t_ns, sensor, field) = parse_sample(&rig, fields)?;
        let sample = Sample {
            sensor,
            sequence: None,
            t_ns,
            field,
        };
        let intake = session.push(&sample, t_ns, &mut write);
        session.tick(t_ns, &mut write);
        match intake {
            Intake::Accepted | Intake::Calibration => Ok(()),
            Intake::Duplicate => Err("sensor already has a reading in this frame".into()),
            Intake::Late => Err(
                "older than a frame already solved (rows more than the latency budget out of time order)"
                    .into(),
            ),
            Intake::UnknownSensor => Err(format!("no sensor {sensor} in the rig")),
        }
    });
    session.finish(&mut write);
    writer.flush().map_err(CliError::runtime)?;
    if let Some(e) = error {
        return Err(CliError::runtime(e));
    }
    let summary = session.summary();
    let consumed = summary.calibration_samples;
    if consumed > 0 {
        eprintln!("magtrack: {consumed} samples went to calibration (background window)");
    }
    if summary.frames == 0 && bad.total() == 0 {
        // Nothing tracked is not a successful run: a file cut after its header, or one that the
        // background window took whole.
        return Err(InputError::Data {
            file: samples.to_path_buf(),
            message: if consumed == 0 {
                "no sample rows after the header: nothing to track".into()
            } else {
                format!("all {consumed} samples went to calibration (background window): nothing left to track")
            },
        }
        .into());
    }
    eprintln!(
        "magtrack: tracked {} frames ({} not converged, {} gated by the filter)",
        summary.frames, summary.failed, summary.gated
    );
    eprintln!(
        "magtrack: acquisition (the warm-started solve refused by the gate, the tracked volume searched) ran on {} frames, recovered {}",
        summary.acquisitions, summary.recovered
    );
    for (sensor, outliers) in rig.sensors.iter().zip(&summary.outliers) {
        if *outliers > 0 {
            eprintln!(
                "magtrack: sensor {}: dropped as an outlier in {outliers} of {} frames (its reading disagreed with the others'; the frame solved without it)",
                sensor.id, summary.frames
            );
        }
    }
    for (sensor, dropped) in rig.sensors.iter().zip(&summary.dropped) {
        if *dropped > 0 {
            eprintln!(
                "magtrack: sensor {}: {dropped} readings dropped as not finite or at or beyond its range{}",
                sensor.id,
                sensor.range.map_or(String::new(), |r| format!(" ({:.4} G)", r * 1e4))
            );
        }
    }
    report_bad_rows(samples, &bad)
}

/// Bad rows are reported one line per reason; the run then exits 2 (the good rows were processed).
pub fn report_bad_rows(file: &Path, bad: &BadRows) -> Result<()> {
    refuse_bad_rows(file, bad, " skipped; the good rows were processed")
}

/// Bad rows reported one line per reason on stderr, then exit 2 saying what became of the file:
/// `outcome`, right after "N bad rows".
pub fn refuse_bad_rows(file: &Path, bad: &BadRows, outcome: &str) -> Result<()> {
    if bad.total() == 0 {
        return Ok(());
    }
    for line in bad.describe(file) {
        eprintln!("magtrack: {line}");
    }
    Err(InputError::Data {
        file: file.to_path_buf(),
        message: format!(
            "{} bad row{}{outcome}",
            bad.total(),
            if bad.total() == 1 { "" } else { "s" }
        ),
    }
    .into())
}

fn parse_sample(
    rig: &Rig,
    fields: &[&str],
) -> std::result::Result<(u64, usize, Vector3<f64>), String> {
    let t_ns = seconds_ns("t", fields[0])?;
    let sensor = rig.sensor_index(fields[1]).ok_or_else(|| {
        let ids: Vec<&str> = rig.sensors.iter().map(|s| s.id.as_str()).collect();
        format!(
            "unknown sensor id {:?} (the rig has {})",
            fields[1],
            ids.join(", ")
        )
    })?;
    let b = Vector3::new(
        finite("bx", fields[2])?,
        finite("by", fields[3])?,
        finite("bz", fields[4])?,
    );
    Ok((t_ns, sensor, b))
}

/// A recording goes through the live tracker's own pipeline, on recorded time, so the poses are
/// the ones a live tracker computes from a replay of it.
fn track_recording(config: Option<&Path>, path: &Path, out: Option<&Path>) -> Result<()> {
    let recording =
        magtrack_live::recording::Recording::read(path).map_err(|message| InputError::Data {
            file: path.to_path_buf(),
            message,
        })?;
    let rig = Arc::new(match config {
        Some(_) => crate::load_rig(config)?,
        None => super::live::recorded_rig(&recording, path)?,
    });
    super::live::check_recorded_sensors(&recording, path, &rig)?;
    crate::warn_about(&rig);
    let mut writer = csv_writer(out)?;
    writer
        .write_record(Pose::CSV_COLUMNS)
        .map_err(CliError::runtime)?;
    use magtrack_live::tracker_service::{sample_of, say_events, session};
    const LABEL: &str = "magtrack track";
    let mut session = session(rig.clone())?;
    let mut error = None;
    let ids: Vec<String> = rig.magnets.iter().map(|m| m.id.clone()).collect();
    let mut write = |pose: &Pose, _: &Frame| {
        if let Err(e) = writer.write_record(pose.csv_record(&ids[pose.magnet])) {
            error.get_or_insert(e);
        }
    };
    for s in &recording.samples {
        session.push(&sample_of(s), s.t_ns, &mut write);
        say_events(LABEL, &session);
        session.tick(s.t_ns, &mut write);
        say_events(LABEL, &session);
    }
    session.finish(&mut write);
    writer.flush().map_err(CliError::runtime)?;
    if let Some(e) = error {
        return Err(CliError::runtime(e));
    }
    // Rates over the recorded time span: offline, the wall time is no measure of the stream.
    let mut summary = session.summary().clone();
    summary.seconds = match (recording.samples.first(), recording.samples.last()) {
        (Some(first), Some(last)) => last.t_ns.saturating_sub(first.t_ns) as f64 * 1e-9,
        _ => 0.0,
    };
    eprintln!("magtrack: {}", summary.describe(&rig));
    Ok(())
}

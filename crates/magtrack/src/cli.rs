//! Command-line arguments.

use clap::{Parser, Subcommand};
use std::path::PathBuf;

/// The parsed command line: one verb and its arguments.
#[derive(Debug, Parser)]
#[command(
    name = "magtrack",
    version,
    about = "Permanent-magnet tracking with magnetometer rigs"
)]
pub struct Cli {
    /// The verb to run.
    #[command(subcommand)]
    pub command: Command,
}

/// The verbs of `magtrack`, each with its arguments.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Simulate tracking on a rig (default: the seed study's one-sensor rig) and report error
    /// against the Cramér-Rao bound per distance bin.
    Simulate {
        /// Rig file; without it, the embedded seed-one-sensor rig.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Output folder (default: a fresh folder under the current directory).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Override the number of Monte-Carlo trials.
        #[arg(long)]
        trials: Option<usize>,
        /// Override the random seed of the first trial.
        #[arg(long)]
        seed: Option<u64>,
        /// Run the seed study's Figure 4 set: one error source at a time.
        #[arg(long)]
        sweep: bool,
        /// Also write calibration datasets (rotation data, peg-board data) from the simulated
        /// truth into this folder, so the calibration flow runs without hardware. The rotation
        /// data turns each sensor in `[simulation] background_field`, or without one in 0.5484 G
        /// (15, -4, -52.6 uT, rig frame): `calibrate sensor --field-magnitude` takes that magnitude.
        #[arg(long, value_name = "DIR")]
        emit_calibration_data: Option<PathBuf>,
        /// Also write the first trial's raw readings as a samples CSV (t,sensor,bx,by,bz), for
        /// `track` and `calibrate background`: the magnet away first (what the rig's background
        /// window learns from, else 10 s), then the trajectory.
        #[arg(long, value_name = "FILE", conflicts_with_all = ["sweep", "estimator"])]
        write_samples: Option<PathBuf>,
        /// The field model the readings come from, as a TOML inline table, when it is not the
        /// one the rig tracks with (overrides `[simulation] truth_model`), e.g.
        /// '{ type = "cylinder", remanence = "1.45 T", diameter = "0.75 in", height = "0.125 in" }'.
        #[arg(long, value_name = "TOML")]
        truth_model: Option<String>,
        /// Track with these estimators instead of the rig's, each on the same readings, and
        /// report them side by side (RMS error per distance bin, lag, frames gated): e.g.
        /// `--estimator frame-by-frame,ekf,ukf`. Repeatable.
        #[arg(
            long,
            value_name = "NAME",
            value_delimiter = ',',
            conflicts_with = "sweep"
        )]
        estimator: Vec<String>,
    },
    /// Calibrate: a sensor's hard and soft iron, its noise at rest, the background field, or the
    /// whole rig.
    Calibrate {
        /// Which calibration to run.
        #[command(subcommand)]
        what: CalibrateCommand,
    },
    /// The rig's magnet field at given points (CSV x,y,z in metres; adds bx,by,bz in tesla).
    Field {
        /// Rig file; without it, the embedded seed-one-sensor rig.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Points CSV (x,y,z in metres).
        #[arg(long)]
        points: PathBuf,
        /// Output CSV (default: stdout).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Track recorded samples offline: a samples CSV (t,sensor,bx,by,bz; rows with the same t form
    /// a frame) or a recording from `magtrack record` (its embedded rig unless --config is given).
    Track {
        /// Rig file; without it, a recording's embedded rig, or for a samples CSV the embedded
        /// seed-one-sensor rig.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Samples CSV (t,sensor,bx,by,bz) or a recording from `magtrack record`.
        #[arg(long)]
        samples: PathBuf,
        /// Output poses CSV (default: stdout).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// List every registered plugin by kind, with its summary and config keys.
    Plugins {
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Run one sensor's driver and publish its samples on the rig's sample channel.
    Sensor {
        /// Rig file; without it, the embedded seed-one-sensor rig.
        #[arg(long)]
        config: Option<PathBuf>,
        /// The sensor's id in the rig.
        #[arg(long)]
        id: String,
    },
    /// Track live: subscribe to the rig's samples, solve each frame, publish poses to the pose
    /// channel and the configured sinks.
    Tracker {
        /// Rig file; without it, the embedded seed-one-sensor rig.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Continue the sinks' records instead of starting them afresh (a CSV sink appends):
        /// how `run` starts a tracker again after it ended.
        #[arg(long)]
        resume: bool,
    },
    /// Start the whole rig (every sensor driver and the tracker, each a process kept running:
    /// restarted when it ends, as `[live] restart` says); stop with Ctrl-C or SIGTERM.
    Run {
        /// Rig file; without it, the embedded seed-one-sensor rig.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Stop by itself after this many seconds.
        #[arg(long, value_parser = crate::duration::seconds)]
        seconds: Option<f64>,
    },
    /// Show live poses, rates and per-sensor health of a running rig.
    Monitor {
        /// Rig file; without it, the embedded seed-one-sensor rig.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Stop by itself after this many seconds.
        #[arg(long, value_parser = crate::duration::seconds)]
        seconds: Option<f64>,
    },
    /// Record the rig's sample stream losslessly (rig config embedded, sequence numbers kept).
    Record {
        /// Rig file; without it, the embedded seed-one-sensor rig.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Recording file to write.
        #[arg(long)]
        out: PathBuf,
        /// Stop by itself after this many seconds (else on Ctrl-C or SIGTERM).
        #[arg(long, value_parser = crate::duration::seconds)]
        seconds: Option<f64>,
        /// Replace `--out` when it exists (else an existing recording is refused).
        #[arg(long)]
        force: bool,
    },
    /// Publish a recording on its rig's sample channel, at recorded speed or as fast as possible.
    Replay {
        /// A recording from `magtrack record` (its rig embedded).
        recording: PathBuf,
        /// As fast as possible (subscribers that fall behind lose the oldest samples).
        #[arg(long)]
        fast: bool,
    },
    /// Where the rig can track its (first) magnet to a target, by the Cramér-Rao bound over a
    /// grid of its tracked volume: writes summary.json and grid.csv, prints the covered fractions;
    /// with --optimize, searches sensor places on a mounting and writes the best rig.
    Design(Box<crate::commands::design::DesignArgs>),
    /// Compare tracked poses (from `track`) with ground truth (an optical tracker, a robot, a
    /// peg board): per bin of height or distance, the share converged, the RMS error, and
    /// whether the reported sigmas were honest; with --out, summary.json and a plot.
    Evaluate(Box<crate::commands::evaluate::EvaluateArgs>),
    /// Print the fully resolved rig as JSON (defaults filled in, SI units).
    Rig {
        /// Rig file; without it, the embedded seed-one-sensor rig.
        #[arg(long)]
        config: Option<PathBuf>,
    },
}

/// The calibrations of `magtrack calibrate`, each with its arguments.
#[derive(Debug, Subcommand)]
pub enum CalibrateCommand {
    /// Fit each sensor's hard and soft iron (ellipsoid to sphere) from samples taken while it is
    /// turned in a uniform field; the expected magnitude is given or from the World Magnetic Model.
    Sensor {
        /// Samples CSV (t,sensor,bx,by,bz), the sensor turned through many orientations.
        #[arg(long)]
        samples: PathBuf,
        /// The uniform field's magnitude, with a unit, e.g. "0.55 G" or "54.3 uT".
        #[arg(long, conflicts_with = "wmm", required_unless_present = "wmm")]
        field_magnitude: Option<String>,
        /// Where and when: LAT,LON,ALT_M,YYYY-MM-DD (degrees, metres above the WGS 84 ellipsoid).
        #[arg(long, value_name = "LAT,LON,ALT_M,DATE")]
        wmm: Option<String>,
        /// Refuse readings at or beyond this range (e.g. "5.5 G" for the PhidgetSpatial).
        #[arg(long)]
        saturation: Option<String>,
        /// Calibration file to write; a rig uses it with `[[calibration]] type = "ellipsoid",
        /// file = "..."`.
        #[arg(long)]
        out: PathBuf,
        /// Take a --field-magnitude outside the Earth's 20 to 70 uT.
        #[arg(long)]
        force: bool,
    },
    /// The joint rig calibration (seed Eq. 7-8) from peg-board measurements: magnet strength,
    /// direction and offset, and every sensor's position offset, rotation and per-axis scale.
    Rig {
        /// Rig file; without it, the embedded seed-one-sensor rig.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Measurements CSV, a row per known magnet pose: x,y,z (m, the holder's point), optionally
        /// hx,hy,hz (the magnet's axis as recorded, a unit vector; without them the rig's
        /// direction), and per sensor id `<id>_bx,<id>_by,<id>_bz` (T, sensor frame), averaged per
        /// pose and background-subtracted (or raw, with --estimate ...,sensor_field).
        #[arg(long)]
        measurements: PathBuf,
        /// Samples averaged into each row (the seed study: 4 s at 125 Hz = 500).
        #[arg(long, default_value_t = 500)]
        averaged: usize,
        /// Samples averaged into the background subtracted from every row of a sensor (default:
        /// 2.5 times --averaged, the seed study's 10 s of background for 4 s per position). With
        /// the sensor's noise and resolution, both set the rows' sigma: the position's mean, and
        /// the background's error common to all rows of the sensor.
        #[arg(long)]
        background_averaged: Option<usize>,
        /// The registered solver for every stage and the joint solve, with its default settings
        /// (the limit of 200 iterations per solve where it has `max_iterations`); default: the
        /// seed study's Levenberg-Marquardt (lambda0 = 0.01).
        #[arg(long, value_name = "NAME")]
        solver: Option<String>,
        /// The parameter groups to estimate, comma-separated, from: strength, direction,
        /// magnet_offset, sensor_offset, sensor_rotation, scale (the seed study's six, the
        /// default), sensor_field (a constant field per sensor: the rows are then raw readings,
        /// not background-subtracted), board_offset (one translation of every sensor),
        /// board_height (the sensors' common height alone) and row_field (a uniform field per
        /// row: the ambient field's change from row to row).
        #[arg(long, value_name = "GROUPS", value_delimiter = ',')]
        estimate: Vec<String>,
        /// When each sweep of the recording after the first began, comma-separated times with
        /// their unit on the rows' clock (their `t` column, which they then need), e.g. "216 s,
        /// 432 s": where the setup changed (the holder re-mounted), so that each sweep's ambient
        /// gradient over the board is fitted and a tracked frame is corrected by its sweep's.
        #[arg(long, value_name = "TIMES", value_delimiter = ',')]
        sweeps: Vec<String>,
        /// Learn each sensor's noise from the residuals (white per axis, and a model error
        /// relative to the magnet's field) and solve again weighted by it; a rig uses it with
        /// `[[calibration]] type = "rig", noise = "calibrated"`.
        #[arg(long)]
        learn_noise: bool,
        /// Calibration file to write; the Figure-3 plot goes beside it (same name, .svg and .png).
        #[arg(long)]
        out: PathBuf,
    },
    /// Measure each sensor's noise from a recording at rest (magnet away or still): per axis the
    /// white noise, the quantisation step, and the overlapping Allan deviation over octave
    /// averaging times with its minimum (bias instability); a rig uses the file with
    /// `[[calibration]] type = "noise", file = "..."`.
    Noise {
        /// Rig file; without it, the embedded seed-one-sensor rig.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Samples CSV (t,sensor,bx,by,bz), raw readings of every sensor of the rig at rest, at
        /// least 1000 per sensor.
        #[arg(long)]
        samples: PathBuf,
        /// Only the first window of each sensor's samples, with a unit (e.g. "10 s": the magnet
        /// away at the start of a recording, as `simulate --write-samples` writes it); default:
        /// every sample.
        #[arg(long)]
        window: Option<String>,
        /// Noise file to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Average the first window of each sensor's samples (magnet away) into a background file.
    Background {
        /// Rig file; without it, the embedded seed-one-sensor rig.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Samples CSV (t,sensor,bx,by,bz), magnet away.
        #[arg(long)]
        samples: PathBuf,
        /// Averaging window, with a unit (the seed study: "10 s").
        #[arg(long, default_value = "10 s")]
        window: String,
        /// Background file to write; a rig uses it with `[[calibration]] type = "background",
        /// file = "..."`.
        #[arg(long)]
        out: PathBuf,
    },
}

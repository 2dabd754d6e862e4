//! One module per verb.

mod calibrate;
pub(crate) mod design;
pub(crate) mod evaluate;
mod field;
mod live;
mod noise;
mod plugins;
mod rig;
mod simulate;
mod supervise;
mod track;

use crate::cli::{Cli, Command};
use crate::error::Result;

pub use simulate::{print_table, write_points};

/// Runs the command line's verb, with every plugin linked.
pub fn run(cli: Cli) -> Result<()> {
    crate::plugins::link();
    match cli.command {
        Command::Simulate {
            config,
            out,
            trials,
            seed,
            sweep,
            emit_calibration_data,
            write_samples,
            truth_model,
            estimator,
        } => simulate::run(
            config.as_deref(),
            out.as_deref(),
            trials,
            seed,
            sweep,
            emit_calibration_data.as_deref(),
            write_samples.as_deref(),
            truth_model.as_deref(),
            &estimator,
        ),
        Command::Calibrate { what } => calibrate::run(what),
        Command::Field {
            config,
            points,
            out,
        } => field::run(config.as_deref(), &points, out.as_deref()),
        Command::Track {
            config,
            samples,
            out,
        } => track::run(config.as_deref(), &samples, out.as_deref()),
        Command::Plugins { json } => plugins::run(json),
        Command::Rig { config } => rig::run(config.as_deref()),
        Command::Design(args) => design::run(&args),
        Command::Evaluate(args) => evaluate::run(&args),
        Command::Sensor { config, id } => live::sensor(config.as_deref(), &id),
        Command::Tracker { config, resume } => live::tracker(config.as_deref(), resume),
        Command::Run { config, seconds } => live::run(config.as_deref(), seconds),
        Command::Record {
            config,
            out,
            seconds,
            force,
        } => live::record(config.as_deref(), &out, seconds, force),
        Command::Replay { recording, fast } => live::replay(&recording, fast),
        Command::Monitor { config, seconds } => live::monitor(config.as_deref(), seconds),
    }
}

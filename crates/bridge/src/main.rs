//! `magtrack-bridge`: relays a rig's sample and pose channels between this host's iceoryx2 and
//! Zenoh, so that processes on other hosts see them as local.

use clap::Parser;
use magtrack_bridge::{run, zenoh_config, Counters, Options, Topics};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

#[derive(Parser)]
#[command(
    name = "magtrack-bridge",
    version,
    about = "Relays a rig's iceoryx2 channels (magtrack/<rig>/samples, magtrack/<rig>/poses) over Eclipse Zenoh between hosts"
)]
struct Cli {
    /// The rig config (its `name` names the channels and the Zenoh keys).
    #[arg(long)]
    config: PathBuf,
    /// A Zenoh config file (JSON5); --connect and --listen add to it.
    #[arg(long)]
    zenoh_config: Option<PathBuf>,
    /// A Zenoh endpoint to connect to, e.g. tcp/192.168.1.10:7447 (repeatable; retried while down).
    #[arg(long)]
    connect: Vec<String>,
    /// A Zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable).
    #[arg(long)]
    listen: Vec<String>,
    /// Local channels put on Zenoh: samples, poses, samples,poses or none.
    #[arg(long, default_value = "samples,poses")]
    send: String,
    /// Zenoh keys published on the local channels: samples, poses, samples,poses or none.
    #[arg(long, default_value = "samples,poses")]
    receive: String,
    /// Seconds between clock-offset measurements to the other bridges.
    #[arg(long, default_value_t = 10.0)]
    clock_every: f64,
    /// Stop after this many seconds (default: until Ctrl-C or SIGTERM).
    #[arg(long)]
    seconds: Option<f64>,
}

/// The rig's name from its config: all the bridge needs of it, so it does not link the plugins.
fn rig_name(path: &std::path::Path) -> Result<String, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let value: toml::Table = text
        .parse()
        .map_err(|e| format!("{}: not TOML: {e}", path.display()))?;
    match value.get("name") {
        Some(toml::Value::String(name)) => Ok(name.clone()),
        Some(other) => Err(format!(
            "{}: name: expected a string, found {other}",
            path.display()
        )),
        None => Err(format!("{}: the rig has no `name`", path.display())),
    }
}

/// A report line in one write, whole even when processes share one stderr.
fn say(mut line: String) {
    line.push('\n');
    let _ = std::io::stderr().lock().write_all(line.as_bytes());
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let options = (|| -> Result<Options, String> {
        if !(cli.clock_every.is_finite() && cli.clock_every > 0.0) {
            return Err(format!(
                "--clock-every {}: expected seconds > 0",
                cli.clock_every
            ));
        }
        // Checked here so that the timer below cannot panic on inf or a negative number.
        if let Some(seconds) = cli.seconds {
            if !(seconds.is_finite() && seconds > 0.0 && seconds <= 365.25 * 86400.0) {
                return Err(format!(
                    "--seconds {seconds}: expected seconds > 0, at most a year"
                ));
            }
        }
        Ok(Options {
            rig: rig_name(&cli.config)?,
            domain: None,
            zenoh: zenoh_config(cli.zenoh_config.as_deref(), &cli.connect, &cli.listen)?,
            send: Topics::parse(&cli.send).map_err(|e| format!("--send: {e}"))?,
            receive: Topics::parse(&cli.receive).map_err(|e| format!("--receive: {e}"))?,
            clock_every: Duration::from_secs_f64(cli.clock_every),
        })
    })();
    let options = match options {
        Ok(o) => o,
        Err(e) => {
            eprintln!("magtrack-bridge: {e}");
            return ExitCode::from(2);
        }
    };
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        if let Err(e) = ctrlc::set_handler(move || stop.store(true, Ordering::Relaxed)) {
            eprintln!("magtrack-bridge: cannot handle Ctrl-C: {e}");
            return ExitCode::FAILURE;
        }
    }
    if let Some(seconds) = cli.seconds {
        let stop = Arc::clone(&stop);
        std::thread::spawn(move || {
            std::thread::sleep(Duration::from_secs_f64(seconds.max(0.0)));
            stop.store(true, Ordering::Relaxed);
        });
    }
    let counters = Arc::new(Counters::default());
    let started = Instant::now();
    let result = run(&options, &stop, &counters, &say);
    eprintln!(
        "magtrack-bridge: {} in {:.1} s",
        counters.describe(),
        started.elapsed().as_secs_f64()
    );
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("magtrack-bridge: {e}");
            ExitCode::FAILURE
        }
    }
}

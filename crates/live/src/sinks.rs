//! Where the tracker's poses go besides the pose channel: CSV, stdout, OpenIGTLink.

use crate::config::SinkConfig;
use magtrack_core::{Pose, Rig};
use magtrack_igtl::{DeviceName, TransformServer};
use nalgebra::Matrix3;
use std::io::Write;
use std::sync::atomic::{AtomicU64, Ordering};

/// Poses a CSV sink of this process could not write (a full disk, a closed pipe). Process-wide so
/// that the command that ran the tracker can report the count and fail after the run, which the
/// tracker service, owning the sinks, does not hand back.
static LOST: AtomicU64 = AtomicU64::new(0);

/// How many poses a CSV sink of this process failed to write so far.
pub fn lost_poses() -> u64 {
    LOST.load(Ordering::Relaxed)
}

pub enum Sink {
    /// Boxed: the writer with its buffer is several hundred bytes. With the magnets' ids.
    Csv(Box<csv::Writer<Box<dyn Write + Send>>>, Vec<String>),
    /// With one device name per magnet.
    OpenIgtLink(TransformServer, Vec<DeviceName>),
}

/// The OpenIGTLink device name of each magnet: the configured one for the first; for another
/// magnet of id `probe`, `ProbeTo<To>` when the configured name is `<From>To<To>` (PLUS's
/// convention), else `<configured>-probe`.
pub fn device_names(configured: &str, rig: &Rig) -> Result<Vec<DeviceName>, String> {
    rig.magnets
        .iter()
        .enumerate()
        .map(|(m, magnet)| {
            let name = match (m, configured.rfind("To")) {
                (0, _) => configured.to_string(),
                (_, Some(at)) if at > 0 => {
                    let mut id = magnet.id.chars();
                    let capital: String = id
                        .next()
                        .map(|c| c.to_uppercase().chain(id).collect())
                        .unwrap_or_default();
                    format!("{capital}{}", &configured[at..])
                }
                _ => format!("{configured}-{}", magnet.id),
            };
            DeviceName::new(&name).map_err(|e| format!("magnet {}: {e}", magnet.id))
        })
        .collect()
}

/// A failed bind, with the likely cause when the port is taken.
fn bind_error(host: &str, port: u16, e: &std::io::Error) -> String {
    if e.kind() == std::io::ErrorKind::AddrInUse {
        format!("OpenIGTLink on {host}:{port}: port {port} in use (another magtrack run?)")
    } else {
        format!("OpenIGTLink on {host}:{port}: {e}")
    }
}

/// Whether every OpenIGTLink sink's port can be bound now: checked before a run starts its
/// sensors, so that a second run fails at once rather than after starting them.
pub fn check_ports(rig: &Rig) -> Result<(), String> {
    for sink in &crate::live(rig).sinks {
        if let SinkConfig::Openigtlink { host, port, .. } = sink {
            if *port != 0 {
                std::net::TcpListener::bind((host.as_str(), *port))
                    .map_err(|e| bind_error(host, *port, &e))?;
            }
        }
    }
    Ok(())
}

/// Checks, without creating or truncating anything, that every CSV sink's path can be a file: not
/// a folder, in a folder that exists. `run` checks it before it starts a driver, so that a sink
/// that cannot open is said first, as a bad value of the rig file.
pub fn check_csv_paths(rig: &Rig) -> Result<(), magtrack_core::Invalid> {
    for (i, sink) in crate::live(rig).sinks.iter().enumerate() {
        let SinkConfig::Csv { path } = sink else {
            continue;
        };
        let key = format!("live.sinks[{i}].path");
        if path.is_dir() {
            return Err(magtrack_core::Invalid::new(
                key,
                path.display(),
                "is a folder: a CSV sink writes a file",
            ));
        }
        let folder = path.parent().filter(|f| !f.as_os_str().is_empty());
        if let Some(folder) = folder.filter(|f| !f.is_dir()) {
            return Err(magtrack_core::Invalid::new(
                key,
                path.display(),
                format!("its folder {} does not exist", folder.display()),
            ));
        }
    }
    Ok(())
}

impl Sink {
    /// Opens a configured sink; a relative CSV path is relative to the working directory, like
    /// every output file.
    pub fn open(config: &SinkConfig, rig: &Rig) -> Result<Sink, String> {
        let ids: Vec<String> = rig.magnets.iter().map(|m| m.id.clone()).collect();
        match config {
            SinkConfig::Csv { path } => {
                let file =
                    std::fs::File::create(path).map_err(|e| format!("{}: {e}", path.display()))?;
                Sink::csv(Box::new(std::io::BufWriter::new(file)), ids)
            }
            SinkConfig::Stdout => Sink::csv(Box::new(std::io::stdout()), ids),
            SinkConfig::Openigtlink { host, port, device } => {
                let addr = format!("{host}:{port}");
                let addr = addr
                    .parse()
                    .map_err(|e| format!("OpenIGTLink address {addr:?}: {e}"))?;
                let devices = device_names(device, rig)?;
                let server =
                    TransformServer::bind(addr, device).map_err(|e| bind_error(host, *port, &e))?;
                let names: Vec<&str> = devices.iter().map(DeviceName::as_str).collect();
                crate::say!(
                    "magtrack tracker: OpenIGTLink server on {} streaming TRANSFORM {names:?}",
                    server.local_addr()
                );
                Ok(Sink::OpenIgtLink(server, devices))
            }
        }
    }

    fn csv(out: Box<dyn Write + Send>, ids: Vec<String>) -> Result<Sink, String> {
        let mut w = csv::Writer::from_writer(out);
        w.write_record(Pose::CSV_COLUMNS)
            .map_err(|e| e.to_string())?;
        Ok(Sink::Csv(Box::new(w), ids))
    }

    /// Hands a pose on, stamped with its frame's time (`pose.t_ns`).
    pub fn send(&mut self, pose: &Pose) -> Result<(), String> {
        match self {
            Sink::Csv(w, ids) => {
                let written = w
                    .write_record(pose.csv_record(&ids[pose.magnet]))
                    .map_err(|e| e.to_string())
                    .and_then(|()| w.flush().map_err(|e| e.to_string()));
                match written {
                    Ok(()) => Ok(()),
                    // Said once: one line per pose would bury everything else on stderr.
                    Err(e) if LOST.fetch_add(1, Ordering::Relaxed) == 0 => Err(format!(
                        "CSV: {e}; this and every later pose it cannot write are lost (counted in the summary)"
                    )),
                    Err(_) => Ok(()),
                }
            }
            Sink::OpenIgtLink(server, devices) => {
                if pose.status.is_success() {
                    // The axis as a rotation of the magnet's z (identity while the direction is
                    // held at +z; see `Pose::orientation` for the roll convention).
                    let rotation: Matrix3<f64> = pose.orientation().into();
                    server.send_pose_as(
                        &devices[pose.magnet],
                        &pose.position,
                        &rotation,
                        pose.t_ns,
                    );
                }
                Ok(())
            }
        }
    }
}

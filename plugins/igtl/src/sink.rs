//! Sink `openigtlink`: a [`TransformServer`] streaming every converged pose as TRANSFORM
//! messages, one device per magnet, to the clients that connect (3D Slicer, PLUS).

use crate::{DeviceName, DropWatch, TransformServer, DEFAULT_DEVICE_NAME, DEFAULT_PORT};
use magtrack_core::catalog::{KeyInfo, PluginKind};
use magtrack_core::sink::{PoseSink, SinkConfig, Unready};
use magtrack_core::{Pose, Rig};
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

/// `type = "openigtlink"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OpenIgtLink {
    /// Address to listen on; "0.0.0.0" to serve other machines.
    #[serde(default = "default_host")]
    pub host: String,
    /// TCP port to listen on (default 18944, Slicer's); 0 for any free one, said when it opens.
    #[serde(default = "default_port")]
    pub port: u16,
    /// Transform name in Slicer; PLUS expects `<From>To<To>`.
    #[serde(default = "default_device")]
    pub device: String,
}

/// Local only unless the rig says otherwise.
fn default_host() -> String {
    "127.0.0.1".into()
}
fn default_port() -> u16 {
    DEFAULT_PORT
}
fn default_device() -> String {
    DEFAULT_DEVICE_NAME.into()
}

magtrack_core::register_plugin! {
    kind: PluginKind::Sink,
    name: "openigtlink",
    summary: "an OpenIGTLink server streaming each converged pose as a TRANSFORM message (3D Slicer's OpenIGTLinkIF, PLUS), one device per magnet; slow clients never slow the tracker",
    keys: &[
        KeyInfo { name: "host", kind: "string", default: "\"127.0.0.1\"", doc: "address to listen on; \"0.0.0.0\" to serve other machines" },
        KeyInfo { name: "port", kind: "integer", default: "18944", doc: "TCP port (Slicer's default); 0 for any free one, said when it opens" },
        KeyInfo { name: "device", kind: "string", default: "\"MagnetToTracker\"", doc: "the first magnet's device (transform) name; another magnet of id `probe` is `ProbeTo<To>` (PLUS's `<From>To<To>`), else `<device>-probe`" },
    ],
    example: "port = 18944",
}

/// The device name of each magnet: the configured one for the first; for another magnet of id
/// `probe`, `ProbeTo<To>` when the configured name is `<From>To<To>` (PLUS's convention), else
/// `<configured>-probe`.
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

#[typetag::serde(name = "openigtlink")]
impl SinkConfig for OpenIgtLink {
    /// Whether the port can be bound now (bound and let go at once).
    fn preflight(&self) -> Result<(), Unready> {
        if self.port != 0 {
            std::net::TcpListener::bind((self.host.as_str(), self.port))
                .map_err(|e| Unready::Unavailable(bind_error(&self.host, self.port, &e)))?;
        }
        Ok(())
    }

    fn open(&self, rig: &Rig) -> Result<Box<dyn PoseSink>, String> {
        let addr = format!("{}:{}", self.host, self.port);
        let addr = addr
            .parse()
            .map_err(|e| format!("OpenIGTLink address {addr:?}: {e}"))?;
        let devices = device_names(&self.device, rig)?;
        let server = TransformServer::bind(addr, &self.device)
            .map_err(|e| bind_error(&self.host, self.port, &e))?;
        Ok(Box::new(IgtlSink {
            server,
            devices,
            drops: DropWatch::default(),
        }))
    }
}

/// An open OpenIGTLink sink.
struct IgtlSink {
    server: TransformServer,
    /// One device name per magnet.
    devices: Vec<DeviceName>,
    drops: DropWatch,
}

impl PoseSink for IgtlSink {
    fn opened(&self) -> Option<String> {
        let names: Vec<&str> = self.devices.iter().map(DeviceName::as_str).collect();
        Some(format!(
            "OpenIGTLink server on {} streaming TRANSFORM {names:?}",
            self.server.local_addr()
        ))
    }

    fn send(&mut self, pose: &Pose) -> Result<(), String> {
        if pose.status.is_success() {
            // The axis as a rotation of the magnet's z (identity while the direction is held at
            // +z; see `Pose::orientation` for the roll convention).
            let rotation: Matrix3<f64> = pose.orientation().into();
            self.server.send_pose_as(
                &self.devices[pose.magnet],
                &pose.position,
                &rotation,
                pose.t_ns,
            );
        }
        match self.drops.look(&self.server) {
            Some(said) => Err(said),
            None => Ok(()),
        }
    }
}

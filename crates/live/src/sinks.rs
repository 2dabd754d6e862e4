//! Where the tracker's poses go besides the pose channel: CSV, stdout, OpenIGTLink.

use magtrack_core::rig::SinkConfig;
use magtrack_core::Pose;
use magtrack_igtl::TransformServer;
use nalgebra::Matrix3;
use std::io::Write;

pub enum Sink {
    /// Boxed: the writer with its buffer is several hundred bytes.
    Csv(Box<csv::Writer<Box<dyn Write + Send>>>),
    OpenIgtLink(TransformServer),
}

impl Sink {
    /// Opens a configured sink; a relative CSV path is relative to the working directory, like
    /// every output file.
    pub fn open(config: &SinkConfig) -> Result<Sink, String> {
        match config {
            SinkConfig::Csv { path } => {
                let file =
                    std::fs::File::create(path).map_err(|e| format!("{}: {e}", path.display()))?;
                Sink::csv(Box::new(std::io::BufWriter::new(file)))
            }
            SinkConfig::Stdout => Sink::csv(Box::new(std::io::stdout())),
            SinkConfig::Openigtlink { host, port, device } => {
                let addr = format!("{host}:{port}");
                let addr = addr
                    .parse()
                    .map_err(|e| format!("OpenIGTLink address {addr:?}: {e}"))?;
                let server = TransformServer::bind(addr, device)
                    .map_err(|e| format!("OpenIGTLink on {host}:{port}: {e}"))?;
                crate::say!(
                    "magtrack tracker: OpenIGTLink server on {} streaming TRANSFORM {device:?}",
                    server.local_addr()
                );
                Ok(Sink::OpenIgtLink(server))
            }
        }
    }

    fn csv(out: Box<dyn Write + Send>) -> Result<Sink, String> {
        let mut w = csv::Writer::from_writer(out);
        w.write_record(Pose::CSV_COLUMNS)
            .map_err(|e| e.to_string())?;
        Ok(Sink::Csv(Box::new(w)))
    }

    /// Hands a pose on; `t_ns` is the frame time in ns.
    pub fn send(&mut self, pose: &Pose, t_ns: u64) -> Result<(), String> {
        match self {
            Sink::Csv(w) => {
                w.write_record(pose.csv_record())
                    .map_err(|e| e.to_string())?;
                w.flush().map_err(|e| e.to_string())
            }
            Sink::OpenIgtLink(server) => {
                if pose.status.is_success() {
                    // The axis as a rotation of the magnet's z (identity while the direction is
                    // held at +z; see `axis_rotation` for the roll convention).
                    let rotation: Matrix3<f64> =
                        magtrack_tracker::state::axis_rotation(&pose.direction).into();
                    server.send_pose(&pose.position, &rotation, t_ns);
                }
                Ok(())
            }
        }
    }
}

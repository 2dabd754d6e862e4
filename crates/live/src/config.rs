//! The `[live]` section of the rig file, owned here: how the tracker service assembles frames from
//! the sample stream, how long a silent sensor is waited for, the hosts' clock skew, and the sinks
//! poses go to (the OpenIGTLink defaults are the igtl crate's). The core knows it only as a
//! registered section.

use magtrack_core::error::Invalid;
use magtrack_core::rig::Rig;
use magtrack_core::section::RigSection;
use magtrack_core::units::Time;
use magtrack_tracker::frames::{FramePolicy, DEFAULT_LATENCY};
use serde::Deserialize;
use std::path::PathBuf;

/// `[live]`: how samples become frames, and where poses go.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LiveConfig {
    #[serde(default)]
    pub frames: FramePolicy,
    #[serde(default)]
    pub sinks: Vec<SinkConfig>,
    /// A sensor silent for this long is reported lost and frames go on without it.
    #[serde(default = "default_sensor_timeout")]
    pub sensor_timeout: Time,
    /// How far the clocks of the hosts whose sensors meet in one frame may disagree (samples
    /// relayed from other hosts carry their host's time): a window frame takes a sample this much
    /// beyond its window. 0 (default) for sensors on one host.
    #[serde(default = "default_skew")]
    pub skew: Time,
    /// How long a frame waits for a live sensor that has not reported in it before it is
    /// solved without it (on the host clock); a sample that comes later is dropped and counted.
    #[serde(default = "default_latency")]
    pub latency: Time,
}

fn default_latency() -> Time {
    Time::new(DEFAULT_LATENCY)
}

fn default_skew() -> Time {
    Time::new(0.0)
}

fn default_sensor_timeout() -> Time {
    Time::new(0.5)
}

impl Default for LiveConfig {
    fn default() -> Self {
        LiveConfig {
            frames: FramePolicy::default(),
            sinks: Vec::new(),
            sensor_timeout: default_sensor_timeout(),
            skew: default_skew(),
            latency: default_latency(),
        }
    }
}

/// Where poses go, besides the pose channel.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum SinkConfig {
    /// The poses CSV format of `magtrack track`.
    Csv { path: PathBuf },
    /// The same on standard output.
    Stdout,
    /// An OpenIGTLink server streaming TRANSFORM messages (3D Slicer, PLUS).
    Openigtlink {
        /// Address to listen on; "0.0.0.0" to serve other machines.
        #[serde(default = "default_igtl_host")]
        host: String,
        #[serde(default = "default_igtl_port")]
        port: u16,
        /// Transform name in Slicer; PLUS expects `<From>To<To>`.
        #[serde(default = "default_igtl_device")]
        device: String,
    },
}

/// Local only unless the rig says otherwise.
fn default_igtl_host() -> String {
    "127.0.0.1".into()
}
fn default_igtl_port() -> u16 {
    magtrack_igtl::DEFAULT_PORT
}
fn default_igtl_device() -> String {
    magtrack_igtl::DEFAULT_DEVICE_NAME.into()
}

impl RigSection for LiveConfig {
    const KEY: &'static str = "live";

    fn check(&self, _rig: &Rig) -> Result<(), Invalid> {
        // A zero timeout declares a sensor lost between any two of its samples.
        let timeout = self.sensor_timeout.si;
        if !(timeout > 0.0 && timeout.is_finite()) {
            return Err(Invalid::new(
                "live.sensor_timeout",
                format!("{timeout} s"),
                "must be positive (longer than a sensor's sample period)",
            ));
        }
        for (key, value) in [
            ("live.skew", self.skew.si),
            ("live.latency", self.latency.si),
        ] {
            if !(value >= 0.0 && value.is_finite()) {
                return Err(Invalid::new(
                    key,
                    format!("{value} s"),
                    "must be zero or positive",
                ));
            }
        }
        match self.frames {
            FramePolicy::Window { window } if !(window.si > 0.0 && window.si.is_finite()) => {
                Err(Invalid::new(
                    "live.frames.window",
                    format!("{} s", window.si),
                    "must be positive",
                ))
            }
            FramePolicy::Latest { rate } if !(rate.si > 0.0 && rate.si.is_finite()) => {
                Err(Invalid::new(
                    "live.frames.rate",
                    format!("{} Hz", rate.si),
                    "must be positive",
                ))
            }
            _ => Ok(()),
        }
    }

    fn to_json(&self, _rig: &Rig) -> serde_json::Value {
        let frames = match self.frames {
            FramePolicy::Window { window } => {
                serde_json::json!({ "policy": "window", "window": window.si })
            }
            FramePolicy::SameTime => serde_json::json!({ "policy": "same_time" }),
            FramePolicy::Latest { rate } => {
                serde_json::json!({ "policy": "latest", "rate": rate.si })
            }
        };
        let sinks: Vec<serde_json::Value> = self
            .sinks
            .iter()
            .map(|sink| match sink {
                SinkConfig::Csv { path } => {
                    serde_json::json!({ "type": "csv", "path": path.display().to_string() })
                }
                SinkConfig::Stdout => serde_json::json!({ "type": "stdout" }),
                SinkConfig::Openigtlink { host, port, device } => serde_json::json!({
                    "type": "openigtlink", "host": host, "port": port, "device": device,
                }),
            })
            .collect();
        serde_json::json!({
            "frames": frames,
            "sinks": sinks,
            "sensor_timeout": self.sensor_timeout.si,
            "skew": self.skew.si,
            "latency": self.latency.si,
        })
    }
}

magtrack_core::register_section!(LiveConfig);

/// The rig's `[live]` section.
pub fn live(rig: &Rig) -> &LiveConfig {
    rig.section::<LiveConfig>()
}

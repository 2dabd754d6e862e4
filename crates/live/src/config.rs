//! The `[live]` section of the rig file, owned here: how the tracker service assembles frames from
//! the sample stream, how long a silent sensor is waited for, the hosts' clock skew, how `run`
//! restarts a process that ends, and the sinks poses go to (plugins of the `sink` kind: each is
//! its crate's). The core knows it only as a registered section.

use crate::restart::Restart;
use magtrack_core::error::Invalid;
use magtrack_core::rig::Rig;
use magtrack_core::section::RigSection;
use magtrack_core::sink::SinkConfig;
use magtrack_core::units::Time;
use magtrack_tracker::frames::{FramePolicy, DEFAULT_LATENCY};
use serde::Deserialize;

/// `[live]`: how samples become frames, and where poses go.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LiveConfig {
    /// How the sample stream is cut into frames (default: a 4 ms window).
    #[serde(default)]
    pub frames: FramePolicy,
    /// Where poses go besides the pose channel (`type` names a registered sink).
    #[serde(default)]
    pub sinks: Vec<Box<dyn SinkConfig>>,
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
    /// How `run` restarts a driver or the tracker that ends while the rig runs.
    #[serde(default)]
    pub restart: Restart,
    /// How long the tracker and the rig's subscribers poll for a message before each sleep on
    /// its notification (0, the default: they sleep at once; see `magtrack_ipc::Receiver::with_spin`).
    #[serde(default = "default_spin")]
    pub spin: Time,
}

fn default_spin() -> Time {
    Time::new(0.0)
}

impl LiveConfig {
    /// [`LiveConfig::spin`] as a duration.
    pub fn spin(&self) -> std::time::Duration {
        std::time::Duration::from_secs_f64(self.spin.si)
    }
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
            restart: Restart::default(),
            spin: default_spin(),
        }
    }
}

impl RigSection for LiveConfig {
    const KEY: &'static str = "live";

    fn check(&self, rig: &Rig) -> Result<(), Invalid> {
        for (i, sink) in self.sinks.iter().enumerate() {
            sink.validate(rig)
                .map_err(|invalid| invalid.within(&format!("live.sinks[{i}]")))?;
        }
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
            ("live.spin", self.spin.si),
        ] {
            if !(value >= 0.0 && value.is_finite()) {
                return Err(Invalid::new(
                    key,
                    format!("{value} s"),
                    "must be zero or positive",
                ));
            }
        }
        self.restart.check()?;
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
        // Each sink as its plugin writes itself: `type` and every key, defaults resolved.
        let sinks: Vec<serde_json::Value> = self
            .sinks
            .iter()
            .map(|sink| serde_json::to_value(sink).unwrap_or(serde_json::Value::Null))
            .collect();
        serde_json::json!({
            "frames": frames,
            "sinks": sinks,
            "sensor_timeout": self.sensor_timeout.si,
            "skew": self.skew.si,
            "latency": self.latency.si,
            "spin": self.spin.si,
            "restart": {
                "initial": self.restart.initial.si,
                "max": self.restart.max.si,
                "attempts": self.restart.attempts,
            },
        })
    }
}

magtrack_core::register_section!(LiveConfig);

/// The rig's `[live]` section.
pub fn live(rig: &Rig) -> &LiveConfig {
    rig.section::<LiveConfig>()
}

//! A sink and an estimator defined here, outside the tree: each a type, its `typetag` name and
//! its catalog entry, and nothing else; a rig file names them and the live sinks and the session
//! use them as they use the workspace's own.

use magtrack_core::catalog::{self, KeyInfo, PluginKind};
use magtrack_core::sink::{PoseSink, SinkConfig};
use magtrack_core::{Pose, Rig, SensorReading};
use magtrack_fixtures::rigs::exact_readings;
use magtrack_session::{Assembly, Frame, Sample, Session};
use magtrack_tracker::{Estimator, EstimatorConfig, Tracker};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// Every pose a `collect` sink of this process was sent, with its label.
static COLLECTED: Mutex<Vec<(String, Pose)>> = Mutex::new(Vec::new());

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Collect {
    label: String,
}

#[typetag::serde(name = "collect")]
impl SinkConfig for Collect {
    fn validate(&self, _rig: &Rig) -> Result<(), magtrack_core::Invalid> {
        match self.label.is_empty() {
            true => Err(magtrack_core::Invalid::new(
                "label",
                "\"\"",
                "must name the sink",
            )),
            false => Ok(()),
        }
    }

    fn open(&self, _rig: &Rig) -> Result<Box<dyn PoseSink>, String> {
        Ok(Box::new(Collector(self.label.clone())))
    }
}

struct Collector(String);

impl PoseSink for Collector {
    fn send(&mut self, pose: &Pose) -> Result<(), String> {
        COLLECTED.lock().unwrap().push((self.0.clone(), *pose));
        Ok(())
    }
}

magtrack_core::register_plugin! {
    kind: PluginKind::Sink,
    name: "collect",
    summary: "keeps every pose in memory (a test's)",
    keys: &[KeyInfo { name: "label", kind: "string", default: "required", doc: "names the sink" }],
    example: "label = \"a\"",
}

/// Frames the `counting` estimators of this process were given.
static UPDATES: AtomicU64 = AtomicU64::new(0);

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CountingConfig {}

#[typetag::serde(name = "counting")]
impl EstimatorConfig for CountingConfig {
    fn build(&self, tracker: Tracker) -> Box<dyn Estimator> {
        Box::new(Counting(tracker))
    }
}

magtrack_core::register_plugin! {
    kind: PluginKind::Estimator,
    name: "counting",
    summary: "frame-by-frame, counting its frames (a test's)",
    keys: &[],
    example: "",
}

/// Frame-by-frame tracking that counts the frames it is given.
struct Counting(Tracker);

impl Estimator for Counting {
    fn update(&mut self, t_ns: u64, readings: &[SensorReading]) -> &[Pose] {
        UPDATES.fetch_add(1, Ordering::Relaxed);
        self.0.update(t_ns, readings)
    }
    fn predict(&mut self, t_ns: u64) -> &[Pose] {
        self.0.predict(t_ns)
    }
    fn reset(&mut self) {
        Estimator::reset(&mut self.0)
    }
    fn observe(&mut self, sensor: usize, t_ns: u64, raw: &Vector3<f64>) -> bool {
        self.0.observe(sensor, t_ns, raw)
    }
    fn dropped(&self) -> &[u64] {
        self.0.dropped()
    }
    fn acquisitions(&self) -> (u64, u64) {
        self.0.acquisitions()
    }
    fn outliers(&self) -> &[u64] {
        self.0.outliers()
    }
    fn frame_outliers(&self) -> &[usize] {
        self.0.frame_outliers()
    }
    fn strength(&self) -> f64 {
        Estimator::strength(&self.0)
    }
}

fn rig(extra: &str) -> Result<Rig, magtrack_core::InputError> {
    magtrack::plugins::link();
    let text = magtrack_fixtures::rigs::config_text("seed-two-sensors.toml", &[]);
    Rig::parse(
        &format!("{text}\n{extra}"),
        &magtrack_fixtures::rigs::configs().join("seed-two-sensors.toml"),
    )
}

#[test]
fn a_sink_and_an_estimator_from_outside_the_tree_are_named_by_a_rig_and_used() {
    let rig = Arc::new(
        rig("[estimator]\ntype = \"counting\"\n\n[live]\nsinks = [{ type = \"collect\", label = \"here\" }, { type = \"csv\", path = \"/dev/null\" }]\n")
            .unwrap_or_else(|e| panic!("{e}")),
    );
    // Listed with the workspace's own.
    assert!(catalog::names(PluginKind::Sink).contains(&"collect"));
    assert!(catalog::names(PluginKind::Sink).contains(&"openigtlink"));
    assert!(catalog::names(PluginKind::Estimator).contains(&"counting"));
    let json = magtrack_core::section::RigSection::to_json(magtrack_live::live(&rig), &rig);
    assert_eq!(
        json["sinks"][0],
        serde_json::json!({ "type": "collect", "label": "here" })
    );

    let mut sinks = magtrack_live::sinks::open(&rig, magtrack_core::sink::Opening::Fresh).unwrap();
    let mut session = Session::new(rig.clone(), Assembly::same_time()).unwrap();
    let mut out = |pose: &Pose, _: &Frame| {
        sinks[0].send(pose).unwrap();
    };
    for i in 0..10u64 {
        let at = magtrack_core::MagnetState {
            position: Vector3::new(0.002 * i as f64, 0.0, 0.2),
            moment: rig.magnets[0].direction * rig.magnets[0].strength,
        };
        for r in exact_readings(&rig, &at) {
            let sample = Sample {
                sensor: r.sensor,
                sequence: None,
                t_ns: i * 8_000_000,
                field: r.field,
            };
            session.push(&sample, sample.t_ns, &mut out);
        }
    }
    assert_eq!(
        UPDATES.load(Ordering::Relaxed),
        10,
        "the rig's estimator was not used"
    );
    let collected = COLLECTED.lock().unwrap();
    assert_eq!(collected.len(), 10);
    for (i, (label, pose)) in collected.iter().enumerate() {
        assert_eq!(label, "here");
        assert!(pose.status.is_success(), "{pose:?}");
        assert!(
            (pose.position.x - 0.002 * i as f64).abs() < 1e-6,
            "{pose:?}"
        );
    }
}

/// A value the sink refuses names the file, the key within `[live]` and the value; a sink no
/// crate registered lists the registered ones.
#[test]
fn a_bad_sink_is_refused_by_key_and_an_unknown_one_lists_the_registered() {
    let error =
        rig("[live]\nsinks = [{ type = \"stdout\" }, { type = \"collect\", label = \"\" }]\n")
            .unwrap_err()
            .to_string();
    assert!(
        error.contains("seed-two-sensors.toml") && error.contains("live.sinks[1].label"),
        "{error}"
    );
    let error = rig("[live]\nsinks = [{ type = \"colect\" }]\n")
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("registered sink plugins:")
            && error.contains("openigtlink")
            && error.contains("did you mean `collect`?"),
        "{error}"
    );
}

//! The `[estimator]` section of the rig file, owned here and kept as written: which estimator
//! turns frames into poses is resolved when one is built ([`estimator_config`](crate::estimator_config)),
//! so that `--estimator NAME` can swap the type and keep the keys that are its.

use magtrack_core::rig::Rig;
use magtrack_core::section::RigSection;
use serde::Deserialize;

/// `[estimator]` as written; absent: frame-by-frame.
#[derive(Debug, Default, Deserialize)]
#[serde(transparent)]
pub struct EstimatorSection {
    pub table: Option<toml::Table>,
}

impl RigSection for EstimatorSection {
    const KEY: &'static str = "estimator";

    fn to_json(&self, _rig: &Rig) -> serde_json::Value {
        serde_json::to_value(&self.table).unwrap_or(serde_json::Value::Null)
    }
}

magtrack_core::register_section!(EstimatorSection);

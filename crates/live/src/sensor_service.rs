//! `magtrack sensor`: one driver, its readings published on the rig's sample channel.

use magtrack_core::{DriverError, DriverEvent, DropCounts, OpenContext, Rig};
use magtrack_ipc::{service_name, Node, SamplePayload, Topic};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// What a sensor service did.
#[derive(Debug, Default, Clone)]
pub struct SensorSummary {
    /// Readings published on the sample channel (also the next sample's sequence number).
    pub published: u64,
    /// Input the driver dropped, counted by reason.
    pub dropped: DropCounts,
    /// Times the driver reported its device disconnected.
    pub disconnects: u64,
}

/// Runs the driver of sensor `index` until `stop` is set, publishing every reading.
pub fn run(rig: &Rig, index: usize, stop: &AtomicBool) -> Result<SensorSummary, DriverError> {
    let spec = &rig.sensors[index];
    // A simulated sensor draws from the rig's simulation; a hardware driver needs none.
    let world = magtrack_core::sensor::simulated_world(rig, spec.driver.as_ref());
    let cx = OpenContext {
        world: world.as_deref(),
        ..OpenContext::of(rig, index)
    };
    let mut source = spec.driver.open(&cx)?;
    let node = Node::new().map_err(|e| DriverError::new(e.to_string()))?;
    let sender = node
        .publisher::<SamplePayload>(&service_name(&rig.name, Topic::Samples))
        .map_err(|e| DriverError::new(e.to_string()))?;
    let mut summary = SensorSummary::default();
    while !stop.load(Ordering::Relaxed) {
        match source.next_event(Duration::from_millis(100))? {
            None => {}
            Some(DriverEvent::Reading(reading)) => {
                let payload = SamplePayload {
                    sensor: index as u32,
                    reserved: 0,
                    sequence: summary.published,
                    t_ns: reading.t_ns,
                    field: reading.field.into(),
                };
                sender
                    .send(payload)
                    .map_err(|e| DriverError::new(e.to_string()))?;
                summary.published += 1;
            }
            Some(DriverEvent::Dropped { reason }) => {
                let count = summary.dropped.entry(reason.clone()).or_default();
                *count += 1;
                // Report the first of each reason, then every thousandth: visible, not a flood.
                if *count == 1 || *count % 1000 == 0 {
                    crate::say!(
                        "magtrack sensor {}: dropped input ({count}x so far): {reason}",
                        spec.id
                    );
                }
            }
            Some(DriverEvent::Disconnected { reason }) => {
                summary.disconnects += 1;
                crate::say!(
                    "magtrack sensor {}: disconnected: {reason}; reconnecting",
                    spec.id
                );
            }
            Some(DriverEvent::Connected { description }) => {
                crate::say!("magtrack sensor {}: connected: {description}", spec.id);
            }
        }
    }
    Ok(summary)
}

//! Samples and poses between processes: iceoryx2 publish-subscribe (zero-copy shared memory)
//! paired with an iceoryx2 event service, so a subscriber sleeps until a publisher notifies it
//! instead of polling. Service names derive from the rig name in [`service_name`].
//!
//! Processes meet in one iceoryx2 domain: iceoryx2's default unless the environment variable
//! [`DOMAIN_VAR`] names another (iceoryx2's file prefix), so that two sets of processes on one
//! host can be kept apart (tests of the cross-host bridge, two rigs of the same name).

#![warn(missing_docs)]

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::time::Duration;

pub use iceoryx2::prelude::ZeroCopySend;
pub use magtrack_payload::{PosePayload, SamplePayload};

/// Why a channel could not be set up or used.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelError(pub String);

impl std::fmt::Display for ChannelError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for ChannelError {}

fn error(context: &str, e: impl std::fmt::Debug) -> ChannelError {
    ChannelError(format!("{context}: {e:?}"))
}

/// The channels of a rig.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Topic {
    /// Sensor readings ([`SamplePayload`]), from the sensor drivers to the tracker.
    Samples,
    /// Tracked poses ([`PosePayload`]), from the tracker to whoever subscribes.
    Poses,
}

/// `magtrack/<rig>/samples` or `magtrack/<rig>/poses`: the one place service names are made.
pub fn service_name(rig: &str, topic: Topic) -> String {
    let safe: String = rig
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    let leaf = match topic {
        Topic::Samples => "samples",
        Topic::Poses => "poses",
    };
    format!("magtrack/{safe}/{leaf}")
}

/// Queue sizes: a subscriber that falls behind by more than this loses the oldest samples
/// (iceoryx2's safe overflow), and the publisher never blocks.
pub const BUFFER: usize = 1024;
/// Sensors and trackers that may share a rig's channels.
const MAX_PORTS: usize = 64;

/// The environment variable naming the iceoryx2 domain (letters, digits, `-`, `_`); unset or
/// empty: iceoryx2's default domain.
pub const DOMAIN_VAR: &str = "MAGTRACK_IPC_DOMAIN";

/// The iceoryx2 config of domain `domain`: the global config with the file prefix
/// `iox2_<domain>_`, so that no shared memory, event or service file is shared with another domain.
fn domain_config(domain: &str) -> Result<Config, ChannelError> {
    let ok = domain
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
    if !ok || domain.len() > 64 {
        return Err(ChannelError(format!(
            "{DOMAIN_VAR}={domain:?}: a domain is up to 64 letters, digits, '-' or '_'"
        )));
    }
    let mut config = Config::global_config().clone();
    config.global.prefix = FileName::new(format!("iox2_{domain}_").as_bytes())
        .map_err(|e| error(&format!("{DOMAIN_VAR}={domain:?}"), e))?;
    Ok(config)
}

/// Who published a message: lets a relay skip what it published itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Origin(iceoryx2::identifiers::UniquePublisherId);

impl Origin {
    /// The publisher's id, unique on its host while it lives (a restarted process gets a new one).
    pub fn value(&self) -> u128 {
        self.0.value()
    }
}

/// The iceoryx2 node of this process.
pub struct Node {
    node: iceoryx2::node::Node<ipc::Service>,
}

impl Node {
    /// The node in the domain [`DOMAIN_VAR`] names (iceoryx2's default when unset).
    pub fn new() -> Result<Node, ChannelError> {
        let domain = std::env::var(DOMAIN_VAR).ok();
        Node::in_domain(domain.as_deref())
    }

    /// The node in iceoryx2 domain `domain` (`None` or empty: the default domain), whatever the
    /// environment says: for a process that works in two domains at once (tests, benches).
    pub fn in_domain(domain: Option<&str>) -> Result<Node, ChannelError> {
        // iceoryx2 warns on every start that it runs on its default config: not news to our users.
        set_log_level_from_env_or(LogLevel::Error);
        let builder = NodeBuilder::new()
            // The tracker and drivers handle Ctrl-C and SIGTERM themselves.
            .signal_handling_mode(SignalHandlingMode::Disabled);
        let builder = match domain {
            Some(domain) if !domain.is_empty() => builder.config(&domain_config(domain)?),
            _ => builder,
        };
        let node = builder
            .create::<ipc::Service>()
            .map_err(|e| error("cannot create the iceoryx2 node", e))?;
        Ok(Node { node })
    }

    fn services<T: std::fmt::Debug + ZeroCopySend + 'static>(
        &self,
        name: &str,
    ) -> Result<(PortFactoryPubSub<T>, PortFactoryEvent), ChannelError> {
        let service_name: ServiceName = name
            .try_into()
            .map_err(|e| error(&format!("bad service name {name:?}"), e))?;
        let pubsub = self
            .node
            .service_builder(&service_name)
            .publish_subscribe::<T>()
            .enable_safe_overflow(true)
            .subscriber_max_buffer_size(BUFFER)
            .history_size(0)
            .max_publishers(MAX_PORTS)
            .max_subscribers(MAX_PORTS)
            .open_or_create()
            .map_err(|e| error(&format!("cannot open {name}"), e))?;
        let event = self
            .node
            .service_builder(&service_name)
            .event()
            .max_notifiers(MAX_PORTS)
            .max_listeners(MAX_PORTS)
            .open_or_create()
            .map_err(|e| error(&format!("cannot open the event service of {name}"), e))?;
        Ok((pubsub, event))
    }

    /// A publisher on `name` that notifies subscribers after every message.
    pub fn publisher<T: std::fmt::Debug + ZeroCopySend + Copy + 'static>(
        &self,
        name: &str,
    ) -> Result<Sender<T>, ChannelError> {
        let (pubsub, event) = self.services::<T>(name)?;
        Ok(Sender {
            publisher: pubsub
                .publisher_builder()
                .max_loaned_samples(4)
                .create()
                .map_err(|e| error("cannot create a publisher", e))?,
            notifier: event
                .notifier_builder()
                .create()
                .map_err(|e| error("cannot create a notifier", e))?,
        })
    }

    /// A subscriber on `name`, woken by the publishers' notifications.
    pub fn subscriber<T: std::fmt::Debug + ZeroCopySend + Copy + 'static>(
        &self,
        name: &str,
    ) -> Result<Receiver<T>, ChannelError> {
        let (pubsub, event) = self.services::<T>(name)?;
        Ok(Receiver {
            subscriber: pubsub
                .subscriber_builder()
                .create()
                .map_err(|e| error("cannot create a subscriber", e))?,
            listener: event
                .listener_builder()
                .create()
                .map_err(|e| error("cannot create a listener", e))?,
            spin: Duration::ZERO,
        })
    }
}

type PortFactoryPubSub<T> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>;
type PortFactoryEvent = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

/// Publishes messages of type `T`.
pub struct Sender<T: std::fmt::Debug + ZeroCopySend + 'static> {
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
}

impl<T: std::fmt::Debug + ZeroCopySend + Copy + 'static> Sender<T> {
    /// What receivers see as the origin of this sender's messages.
    pub fn origin(&self) -> Origin {
        Origin(self.publisher.id())
    }

    /// Writes `value` into shared memory, hands it to every subscriber and wakes them.
    pub fn send(&self, value: T) -> Result<(), ChannelError> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| error("cannot loan a sample", e))?;
        sample
            .write_payload(value)
            .send()
            .map_err(|e| error("cannot send", e))?;
        self.notifier
            .notify()
            .map_err(|e| error("cannot notify", e))?;
        Ok(())
    }
}

/// Receives messages of type `T`.
pub struct Receiver<T: std::fmt::Debug + ZeroCopySend + 'static> {
    subscriber: Subscriber<ipc::Service, T, ()>,
    listener: Listener<ipc::Service>,
    spin: Duration,
}

impl<T: std::fmt::Debug + ZeroCopySend + Copy + 'static> Receiver<T> {
    /// Makes every wait first poll for a message for up to `spin`, on the CPU, before it sleeps
    /// on the notification: a message that comes within it is taken without the kernel's
    /// wake-up (tens of microseconds on a VM), at the cost of up to `spin` of CPU per wait.
    /// Zero (the default): no spin.
    pub fn with_spin(mut self, spin: Duration) -> Self {
        self.spin = spin;
        self
    }

    /// Sleeps until a publisher notifies (or `timeout` passes), then hands every waiting message
    /// to `each`. Returns how many there were.
    pub fn wait_and_drain(
        &self,
        timeout: Duration,
        mut each: impl FnMut(T),
    ) -> Result<usize, ChannelError> {
        self.wait_and_drain_with_origin(timeout, |_, value| each(value))
    }

    /// [`Receiver::wait_and_drain`], with who published each message.
    pub fn wait_and_drain_with_origin(
        &self,
        timeout: Duration,
        mut each: impl FnMut(Origin, T),
    ) -> Result<usize, ChannelError> {
        let mut count = self.drain(&mut each)?;
        if count == 0 && !self.spin.is_zero() && self.spin_for_a_message()? {
            count = self.drain(&mut each)?;
        }
        // Below a microsecond iceoryx2 would pass a zero timeout to the kernel, which means
        // "wait forever": such a call only drains.
        if count == 0 && timeout >= Duration::from_micros(1) {
            match self.listener.timed_wait(|_| {}, timeout) {
                // A signal (Ctrl-C, SIGTERM) ends the wait early: the caller checks its stop flag.
                Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => return Ok(0),
                Err(e) => return Err(error("cannot wait for a notification", e)),
                Ok(_) => {}
            }
            count = self.drain(&mut each)?;
        } else {
            // Notifications for what was drained: consume them so the next wait sleeps.
            self.listener
                .try_wait(|_| {})
                .map_err(|e| error("cannot read notifications", e))?;
        }
        Ok(count)
    }

    /// Polls for a message for up to `spin`: whether one came.
    fn spin_for_a_message(&self) -> Result<bool, ChannelError> {
        let until = std::time::Instant::now() + self.spin;
        loop {
            let waiting = self
                .subscriber
                .has_samples()
                .map_err(|e| error("cannot look for messages", e))?;
            if waiting {
                return Ok(true);
            }
            if std::time::Instant::now() >= until {
                return Ok(false);
            }
            std::hint::spin_loop();
        }
    }

    fn drain(&self, each: &mut impl FnMut(Origin, T)) -> Result<usize, ChannelError> {
        let mut count = 0;
        while let Some(sample) = self
            .subscriber
            .receive()
            .map_err(|e| error("cannot receive", e))?
        {
            each(Origin(sample.header().publisher_id()), *sample);
            count += 1;
        }
        Ok(count)
    }
}

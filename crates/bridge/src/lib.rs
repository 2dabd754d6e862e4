//! The cross-host bridge: a rig's iceoryx2 sample and pose channels relayed to and from Zenoh key
//! expressions of the same names (`magtrack/<rig>/samples`, `magtrack/<rig>/poses`), payload
//! bytes, sequence numbers and timestamps unchanged.
//!
//! - Out (iceoryx2 to Zenoh): one thread per topic waits on the local channel and puts every
//!   message, tagged with this bridge's id and the local publisher it came from
//!   ([`wire::Tag`]), skipping what this bridge published itself.
//! - In (Zenoh to iceoryx2): Zenoh's callbacks hand messages to one thread that checks their
//!   sequence per stream ([`sequence::SequenceCheck`]: gaps reported, duplicates dropped), skips
//!   its own, and publishes them locally. Nothing that came in goes out again, so no topology
//!   of bridges loops.
//! - Links: a liveliness token per bridge; a bridge reports every other bridge of the rig that
//!   appears or goes away. Zenoh reconnects to `connect` endpoints by itself.
//! - Clocks: every bridge answers `magtrack/<rig>/clock/<id>` with its Unix-epoch time; each
//!   queries the others periodically and reports the offset (remote minus local, at the middle
//!   of the round trip) and the round trip.

#![warn(missing_docs)]

pub mod sequence;
pub mod wire;

use magtrack_ipc::{service_name, Node, Origin, PosePayload, Receiver, SamplePayload, Topic};
use sequence::{SequenceCheck, Stream, Verdict, POSES};
use std::collections::{HashMap, HashSet};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, SystemTime, UNIX_EPOCH};
use wire::Tag;
use zenoh::Wait;

/// Which topics go which way.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Topics {
    /// The sensor sample channel (`magtrack/<rig>/samples`).
    pub samples: bool,
    /// The pose channel (`magtrack/<rig>/poses`).
    pub poses: bool,
}

impl Topics {
    /// Samples and poses.
    pub const ALL: Topics = Topics {
        samples: true,
        poses: true,
    };
    /// Neither topic.
    pub const NONE: Topics = Topics {
        samples: false,
        poses: false,
    };

    /// `samples`, `poses`, `samples,poses`, or `none`.
    pub fn parse(text: &str) -> Result<Topics, String> {
        let mut t = Topics::NONE;
        for part in text.split(',').map(str::trim) {
            match part {
                "samples" => t.samples = true,
                "poses" => t.poses = true,
                "none" => {}
                other => {
                    return Err(format!(
                        "unknown topic {other:?}: expected samples, poses (comma-separated) or none"
                    ))
                }
            }
        }
        Ok(t)
    }
}

/// A bridge's settings.
#[derive(Debug, Clone)]
pub struct Options {
    /// The rig's name, as in its config (channels and keys derive from it).
    pub rig: String,
    /// The iceoryx2 domain (`None`: the process's, see `magtrack_ipc::DOMAIN_VAR`).
    pub domain: Option<String>,
    /// The Zenoh session's config (see [`zenoh_config`]).
    pub zenoh: zenoh::Config,
    /// Local channels put on Zenoh.
    pub send: Topics,
    /// Zenoh keys published on the local channels.
    pub receive: Topics,
    /// How often the clock offset to every other bridge is measured and reported.
    pub clock_every: Duration,
}

/// A Zenoh config: the file, else Zenoh's defaults (peer mode, multicast scouting on the LAN);
/// explicit endpoints turn multicast scouting off (the topology is then the one given) and make
/// a lost `connect` link retried every 0.2 s to 2 s, forever.
pub fn zenoh_config(
    file: Option<&std::path::Path>,
    connect: &[String],
    listen: &[String],
) -> Result<zenoh::Config, String> {
    let mut config = match file {
        Some(path) => zenoh::Config::from_file(path)
            .map_err(|e| format!("Zenoh config {}: {e}", path.display()))?,
        None => zenoh::Config::default(),
    };
    for endpoint in connect.iter().chain(listen) {
        check_endpoint(endpoint)?;
    }
    let list = |v: &[String]| serde_json_list(v);
    let mut set = |key: &str, value: &str| {
        config
            .insert_json5(key, value)
            .map_err(|e| format!("Zenoh config {key} = {value}: {e}"))
    };
    if !connect.is_empty() {
        set("connect/endpoints", &list(connect))?;
        // Connect in the background, retrying forever: open does not fail while the other
        // end is down, and a link that drops is reconnected (Zenoh's connectors).
        set("connect/timeout_ms", "-1")?;
        set("connect/exit_on_failure", "false")?;
        set(
            "connect/retry",
            "{ period_init_ms: 200, period_max_ms: 2000, period_increase_factor: 2 }",
        )?;
    }
    if !listen.is_empty() {
        set("listen/endpoints", &list(listen))?;
    }
    if !connect.is_empty() || !listen.is_empty() {
        set("scouting/multicast/enabled", "false")?;
    }
    Ok(config)
}

/// Refuses an IP endpoint (`tcp/HOST:PORT`, `udp/...`, `quic/...`, `tls/...`, `ws/...`) whose
/// port is not a port: Zenoh would retry connecting to it forever rather than say so.
pub fn check_endpoint(endpoint: &str) -> Result<(), String> {
    let bad = |why: &str| Err(format!("endpoint {endpoint:?}: {why}"));
    let Some((protocol, rest)) = endpoint.split_once('/') else {
        return bad("expected PROTOCOL/ADDRESS, e.g. tcp/192.168.1.10:7447");
    };
    if !["tcp", "udp", "quic", "tls", "ws"].contains(&protocol) {
        return Ok(());
    }
    // The address ends at Zenoh's metadata (`?`) or config (`#`) part.
    let address = rest.split(['?', '#']).next().unwrap_or_default();
    let Some((host, port)) = address.rsplit_once(':') else {
        return bad("no port: expected HOST:PORT, e.g. tcp/192.168.1.10:7447");
    };
    if host.is_empty() {
        return bad("no host before the port");
    }
    match port.parse::<u16>() {
        Ok(_) => Ok(()),
        Err(_) => bad(&format!("port {port:?} is not a port number (0 to 65535)")),
    }
}

fn serde_json_list(v: &[String]) -> String {
    let quoted: Vec<String> = v
        .iter()
        .map(|s| format!("\"{}\"", s.replace('\\', "\\\\").replace('"', "\\\"")))
        .collect();
    format!("[{}]", quoted.join(","))
}

/// The Unix-epoch time, ns.
pub fn unix_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// What a bridge did, counted while it runs.
#[derive(Debug, Default)]
pub struct Counters {
    /// Samples put on Zenoh from the local channel.
    pub samples_out: AtomicU64,
    /// Poses put on Zenoh from the local channel.
    pub poses_out: AtomicU64,
    /// Samples from Zenoh published on the local channel (duplicates not counted).
    pub samples_in: AtomicU64,
    /// Poses from Zenoh published on the local channel (duplicates not counted).
    pub poses_in: AtomicU64,
    /// Messages missing by sequence number on arrival.
    pub missing: AtomicU64,
    /// Messages seen twice (or older than one delivered), dropped.
    pub duplicates: AtomicU64,
    /// Zenoh messages refused: not a bridge's tag, or not a payload.
    pub malformed: AtomicU64,
}

impl Counters {
    /// One line for a person with every count so far.
    pub fn describe(&self) -> String {
        let g = |a: &AtomicU64| a.load(Ordering::Relaxed);
        format!(
            "{} samples and {} poses out, {} samples and {} poses in, {} missing by sequence, {} duplicates dropped, {} malformed",
            g(&self.samples_out),
            g(&self.poses_out),
            g(&self.samples_in),
            g(&self.poses_in),
            g(&self.missing),
            g(&self.duplicates),
            g(&self.malformed)
        )
    }
}

fn hex(id: u64) -> String {
    format!("{id:016x}")
}

/// A message from Zenoh for the in thread.
enum Incoming {
    Sample(Tag, SamplePayload),
    // Boxed: a pose is 16 times a sample, and samples are the many.
    Pose(Tag, Box<PosePayload>),
}

/// Runs the bridge until `stop` is set. `say` gets every report line (links, gaps, clocks).
pub fn run(
    options: &Options,
    stop: &AtomicBool,
    counters: &Arc<Counters>,
    say: &(dyn Fn(String) + Sync),
) -> Result<(), String> {
    let id: u64 = {
        // Unique enough among a rig's bridges: time, process and a stack address.
        let seed = unix_ns() ^ ((std::process::id() as u64) << 32) ^ (&stop as *const _ as u64);
        seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1
    };
    let samples_key = service_name(&options.rig, Topic::Samples);
    let poses_key = service_name(&options.rig, Topic::Poses);
    let root = samples_key
        .strip_suffix("/samples")
        .expect("service names end in the topic")
        .to_string();
    let session = zenoh::open(options.zenoh.clone())
        .wait()
        .map_err(|e| format!("cannot open the Zenoh session: {e}"))?;

    std::thread::scope(|scope| -> Result<(), String> {
        // In: Zenoh to iceoryx2. Its publishers' origins are what the out threads skip.
        let (to_in, incoming) = mpsc::channel::<Incoming>();
        let (origins_tx, origins_rx) = mpsc::channel::<Result<Vec<Origin>, String>>();
        let in_thread = scope.spawn(|| {
            relay_in(options, incoming, origins_tx, stop, counters, say);
        });
        let body = || -> Result<(), String> {
            let own: HashSet<Origin> = origins_rx
                .recv()
                .map_err(|_| "the in thread ended before it started".to_string())??
                .into_iter()
                .collect();

            let mut subscribers = Vec::new();
            if options.receive.samples {
                let tx = Mutex::new(to_in.clone());
                let counters = Arc::clone(counters);
                subscribers.push(
                    session
                        .declare_subscriber(&samples_key)
                        .callback(move |sample| {
                            let tag = sample.attachment().and_then(|a| Tag::decode(&a.to_bytes()));
                            let payload = wire::decode_sample(&sample.payload().to_bytes());
                            match (tag, payload) {
                                (Some(tag), Some(p)) if tag.bridge != id => {
                                    let _ = tx.lock().unwrap().send(Incoming::Sample(tag, p));
                                }
                                (Some(tag), Some(_)) if tag.bridge == id => {}
                                _ => {
                                    counters.malformed.fetch_add(1, Ordering::Relaxed);
                                }
                            }
                        })
                        .wait()
                        .map_err(|e| format!("cannot subscribe to {samples_key}: {e}"))?,
                );
            }
            if options.receive.poses {
                let tx = Mutex::new(to_in.clone());
                let counters = Arc::clone(counters);
                subscribers.push(
                    session
                        .declare_subscriber(&poses_key)
                        .callback(move |sample| {
                            let tag = sample.attachment().and_then(|a| Tag::decode(&a.to_bytes()));
                            let payload = wire::decode_pose(&sample.payload().to_bytes());
                            match (tag, payload) {
                                (Some(tag), Some(p)) if tag.bridge != id => {
                                    let _ =
                                        tx.lock().unwrap().send(Incoming::Pose(tag, Box::new(p)));
                                }
                                (Some(tag), Some(_)) if tag.bridge == id => {}
                                _ => {
                                    counters.malformed.fetch_add(1, Ordering::Relaxed);
                                }
                            }
                        })
                        .wait()
                        .map_err(|e| format!("cannot subscribe to {poses_key}: {e}"))?,
                );
            }
            // Held to the end: with nothing received from Zenoh, the in thread still waits for stop.
            let _in_open = to_in;

            // Out: iceoryx2 to Zenoh, one thread per topic.
            let mut outs = Vec::new();
            if options.send.samples {
                let publisher = session
                    .declare_publisher(samples_key.clone())
                    .express(false)
                    .wait()
                    .map_err(|e| format!("cannot publish on {samples_key}: {e}"))?;
                let own = own.clone();
                outs.push(scope.spawn(move || {
                    relay_out::<SamplePayload, { wire::SAMPLE_BYTES }>(
                        options,
                        Topic::Samples,
                        id,
                        &own,
                        stop,
                        &counters.samples_out,
                        wire::encode_sample,
                        |bytes, tag| {
                            publisher
                                .put(bytes.to_vec())
                                .attachment(tag.to_vec())
                                .wait()
                        },
                    )
                }));
            }
            if options.send.poses {
                let publisher = session
                    .declare_publisher(poses_key.clone())
                    .express(false)
                    .wait()
                    .map_err(|e| format!("cannot publish on {poses_key}: {e}"))?;
                let own = own.clone();
                outs.push(scope.spawn(move || {
                    relay_out::<PosePayload, { wire::POSE_BYTES }>(
                        options,
                        Topic::Poses,
                        id,
                        &own,
                        stop,
                        &counters.poses_out,
                        wire::encode_pose,
                        |bytes, tag| {
                            publisher
                                .put(bytes.to_vec())
                                .attachment(tag.to_vec())
                                .wait()
                        },
                    )
                }));
            }

            // The clock: answered by every bridge.
            let clock_key = format!("{root}/clock/{}", hex(id));
            let reply_key = clock_key.clone();
            let _queryable = session
                .declare_queryable(&clock_key)
                .callback(move |query| {
                    let _ = query
                        .reply(reply_key.as_str(), unix_ns().to_le_bytes().to_vec())
                        .wait();
                })
                .wait()
                .map_err(|e| format!("cannot declare {clock_key}: {e}"))?;

            // Links: declared last, so that a bridge that sees this one also has its subscribers.
            let (link_tx, links) = mpsc::channel::<(bool, String)>();
            let link_tx = Mutex::new(link_tx);
            let bridges_key = format!("{root}/bridge");
            let own_token_key = format!("{bridges_key}/{}", hex(id));
            let _watch = session
                .liveliness()
                .declare_subscriber(format!("{bridges_key}/*"))
                .history(true)
                .callback(move |sample| {
                    let other = sample.key_expr().as_str().rsplit('/').next().unwrap_or("");
                    let up = sample.kind() == zenoh::sample::SampleKind::Put;
                    let _ = link_tx.lock().unwrap().send((up, other.to_string()));
                })
                .wait()
                .map_err(|e| format!("cannot watch {bridges_key}: {e}"))?;
            let _token = session
                .liveliness()
                .declare_token(&own_token_key)
                .wait()
                .map_err(|e| format!("cannot declare {own_token_key}: {e}"))?;
            say(format!(
                "magtrack-bridge {}: rig {}, Zenoh {}; sending {}, receiving {}",
                hex(id),
                options.rig,
                session.zid(),
                describe(options.send),
                describe(options.receive)
            ));

            let mut peers: HashSet<String> = HashSet::new();
            let own_hex = hex(id);
            let mut next_clock = std::time::Instant::now();
            while !stop.load(Ordering::Relaxed) {
                match links.recv_timeout(Duration::from_millis(100)) {
                    Ok((up, other)) if other != own_hex => {
                        if up {
                            if peers.insert(other.clone()) {
                                say(format!("magtrack-bridge: link to bridge {other} up"));
                                next_clock = std::time::Instant::now();
                            }
                        } else if peers.remove(&other) {
                            say(format!(
                                "magtrack-bridge: link to bridge {other} lost; {}",
                                if peers.is_empty() {
                                    "no other bridge reachable: waiting for one".to_string()
                                } else {
                                    format!("{} other bridge(s) still reachable", peers.len())
                                }
                            ));
                        }
                    }
                    _ => {}
                }
                if !peers.is_empty() && std::time::Instant::now() >= next_clock {
                    next_clock = std::time::Instant::now() + options.clock_every;
                    measure_clocks(&session, &root, &own_hex, say);
                }
                if outs.iter().any(|t| t.is_finished()) || in_thread.is_finished() {
                    break;
                }
            }
            stop.store(true, Ordering::Relaxed);
            let mut result = Ok(());
            for t in outs {
                if let Err(e) = t
                    .join()
                    .unwrap_or_else(|_| Err("a relay thread panicked".into()))
                {
                    result = Err(e);
                }
            }
            drop(subscribers);
            result
        };
        let result = body();
        // On an error too: the threads end and the scope can close.
        stop.store(true, Ordering::Relaxed);
        in_thread.join().map_err(|_| "the in thread panicked")?;
        result
    })?;
    let _ = session.close().wait();
    Ok(())
}

fn describe(t: Topics) -> &'static str {
    match (t.samples, t.poses) {
        (true, true) => "samples and poses",
        (true, false) => "samples",
        (false, true) => "poses",
        (false, false) => "nothing",
    }
}

/// One round of clock queries: for every other bridge, the offset of its clock from this one's
/// at the middle of the round trip (Cristian's algorithm; the error is at most half the round
/// trip's asymmetry).
fn measure_clocks(session: &zenoh::Session, root: &str, own_hex: &str, say: &dyn Fn(String)) {
    let t0 = unix_ns();
    let replies = match session
        .get(format!("{root}/clock/*"))
        .timeout(Duration::from_secs(1))
        .wait()
    {
        Ok(r) => r,
        Err(e) => {
            say(format!("magtrack-bridge: clock query failed: {e}"));
            return;
        }
    };
    while let Ok(reply) = replies.recv() {
        let t3 = unix_ns();
        let Ok(sample) = reply.result() else { continue };
        let other = sample.key_expr().as_str().rsplit('/').next().unwrap_or("");
        if other == own_hex {
            continue;
        }
        let Ok(bytes) = <[u8; 8]>::try_from(sample.payload().to_bytes().as_ref()) else {
            continue;
        };
        let remote = u64::from_le_bytes(bytes) as i128;
        let offset_ns = remote - (t0 as i128 + t3 as i128) / 2;
        let rtt_ns = t3.saturating_sub(t0);
        say(format!(
            "magtrack-bridge: clock: bridge {other} is {:+.3} ms from this host (round trip {:.3} ms)",
            offset_ns as f64 * 1e-6,
            rtt_ns as f64 * 1e-6
        ));
    }
}

/// iceoryx2 to Zenoh for one topic, until `stop`.
#[allow(clippy::too_many_arguments)]
fn relay_out<T, const N: usize>(
    options: &Options,
    topic: Topic,
    id: u64,
    own: &HashSet<Origin>,
    stop: &AtomicBool,
    count: &AtomicU64,
    encode: fn(&T) -> [u8; N],
    put: impl Fn(&[u8], &[u8]) -> zenoh::Result<()>,
) -> Result<(), String>
where
    T: std::fmt::Debug + magtrack_ipc::ZeroCopySend + Copy + 'static,
{
    let node = Node::in_domain_or_env(options.domain.as_deref()).map_err(|e| e.to_string())?;
    let receiver: Receiver<T> = node
        .subscriber(&service_name(&options.rig, topic))
        .map_err(|e| e.to_string())?;
    let mut failures = 0u64;
    while !stop.load(Ordering::Relaxed) {
        receiver
            .wait_and_drain_with_origin(Duration::from_millis(20), |origin, value| {
                if own.contains(&origin) {
                    return;
                }
                let tag = Tag {
                    bridge: id,
                    source: origin.value(),
                }
                .encode();
                match put(&encode(&value), &tag) {
                    Ok(()) => {
                        count.fetch_add(1, Ordering::Relaxed);
                    }
                    Err(e) => {
                        failures += 1;
                        if failures % 1000 == 1 {
                            eprintln!("magtrack-bridge: put failed ({failures}x): {e}");
                        }
                    }
                }
            })
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// Zenoh to iceoryx2, until `stop` (or every sender of `incoming` is gone).
fn relay_in(
    options: &Options,
    incoming: mpsc::Receiver<Incoming>,
    origins: mpsc::Sender<Result<Vec<Origin>, String>>,
    stop: &AtomicBool,
    counters: &Counters,
    say: &(dyn Fn(String) + Sync),
) {
    let setup = || -> Result<_, String> {
        let node = Node::in_domain_or_env(options.domain.as_deref()).map_err(|e| e.to_string())?;
        let samples = node
            .publisher::<SamplePayload>(&service_name(&options.rig, Topic::Samples))
            .map_err(|e| e.to_string())?;
        let poses = node
            .publisher::<PosePayload>(&service_name(&options.rig, Topic::Poses))
            .map_err(|e| e.to_string())?;
        Ok((node, samples, poses))
    };
    let (_node, samples, poses) = match setup() {
        Ok(ports) => {
            let _ = origins.send(Ok(vec![ports.1.origin(), ports.2.origin()]));
            ports
        }
        Err(e) => {
            let _ = origins.send(Err(e));
            return;
        }
    };
    let mut check = SequenceCheck::default();
    // Per stream (a publisher's sensor, or its poses): gaps seen, to report the first and every
    // hundredth.
    let mut gaps: HashMap<Stream, u64> = HashMap::new();
    let mut report_gap = |stream: Stream, what: String, missing: u64, sequence: u64, after: u64| {
        let seen = gaps.entry(stream).or_default();
        *seen += 1;
        let total = counters.missing.fetch_add(missing, Ordering::Relaxed) + missing;
        if *seen % 100 == 1 {
            say(format!(
                "magtrack-bridge: {what}: {missing} missing (sequence {sequence} after {after}); {seen} gaps of it, {total} missing in all so far"
            ));
        }
    };
    while !stop.load(Ordering::Relaxed) {
        let message = match incoming.recv_timeout(Duration::from_millis(100)) {
            Ok(m) => m,
            Err(mpsc::RecvTimeoutError::Timeout) => continue,
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        };
        let (tag, stream, sequence, what) = match &message {
            Incoming::Sample(tag, s) => (*tag, s.sensor, s.sequence, "sample"),
            Incoming::Pose(tag, p) => (*tag, POSES, p.sequence, "pose"),
        };
        match check.check(tag.source, stream, sequence) {
            Verdict::Duplicate => {
                counters.duplicates.fetch_add(1, Ordering::Relaxed);
                continue;
            }
            Verdict::Gap { missing, after } => {
                let name = match what {
                    "sample" => format!("sensor {stream} from bridge {}", hex(tag.bridge)),
                    _ => format!("poses from bridge {}", hex(tag.bridge)),
                };
                report_gap((tag.source, stream), name, missing, sequence, after);
            }
            Verdict::InOrder => {}
        }
        let sent = match message {
            Incoming::Sample(_, s) => {
                counters.samples_in.fetch_add(1, Ordering::Relaxed);
                samples.send(s)
            }
            Incoming::Pose(_, p) => {
                counters.poses_in.fetch_add(1, Ordering::Relaxed);
                poses.send(*p)
            }
        };
        if let Err(e) = sent {
            say(format!("magtrack-bridge: local channel: {e}"));
        }
    }
}

trait InDomainOrEnv: Sized {
    fn in_domain_or_env(domain: Option<&str>) -> Result<Self, magtrack_ipc::ChannelError>;
}

impl InDomainOrEnv for Node {
    /// The given domain, else the one the environment names.
    fn in_domain_or_env(domain: Option<&str>) -> Result<Node, magtrack_ipc::ChannelError> {
        match domain {
            Some(d) => Node::in_domain(Some(d)),
            None => Node::new(),
        }
    }
}

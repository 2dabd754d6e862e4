//! A bridge in this process, fed over Zenoh by a hand-made peer that repeats, reorders, skips and
//! garbles messages: only what is new in its stream reaches the iceoryx2 channel, in order.

use magtrack_bridge::wire::{encode_sample, Tag};
use magtrack_bridge::{run, zenoh_config, Counters, Options, Topics};
use magtrack_ipc::{service_name, Node, SamplePayload, Topic};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

const PATIENCE: Duration = Duration::from_secs(60);

fn sample(sensor: u32, sequence: u64) -> SamplePayload {
    SamplePayload {
        sensor,
        reserved: 0,
        sequence,
        t_ns: 1_000_000 * sequence,
        field: [sequence as f64 * 1e-6, 0.0, -1e-6],
    }
}

#[test]
fn repeated_and_older_messages_are_dropped_gaps_counted_strangers_refused() {
    let pid = std::process::id();
    let rig = format!("bridge-dup-{pid}");
    let domain = format!("btdup{pid}");
    let port = magtrack_fixtures::net::free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let options = Options {
        rig: rig.clone(),
        domain: Some(domain.clone()),
        zenoh: zenoh_config(None, &[], std::slice::from_ref(&endpoint)).unwrap(),
        send: Topics::NONE,
        receive: Topics {
            samples: true,
            poses: false,
        },
        clock_every: Duration::from_secs(3600),
    };
    let stop = AtomicBool::new(false);
    let counters = Arc::new(Counters::default());
    let (said_tx, said) = mpsc::channel::<String>();
    let said_tx = Mutex::new(said_tx);
    let say = move |line: String| {
        let _ = said_tx.lock().unwrap().send(line);
    };

    std::thread::scope(|scope| {
        let bridge = scope.spawn(|| run(&options, &stop, &counters, &say));
        let first = said.recv_timeout(PATIENCE).expect("the bridge starts");
        assert!(first.contains("receiving samples"), "{first}");

        let node = Node::in_domain(Some(&domain)).unwrap();
        let rx = node
            .subscriber::<SamplePayload>(&service_name(&rig, Topic::Samples))
            .unwrap();
        let session = zenoh::open(zenoh_config(None, &[endpoint], &[]).unwrap())
            .wait()
            .unwrap();
        let publisher = session
            .declare_publisher(service_name(&rig, Topic::Samples))
            .wait()
            .unwrap();
        let deadline = Instant::now() + PATIENCE;
        while !publisher.matching_status().wait().unwrap().matching() {
            assert!(Instant::now() < deadline, "the bridge never subscribed");
            std::thread::sleep(Duration::from_millis(10));
        }
        let tag = |source: u128| Tag { bridge: 7, source }.encode().to_vec();
        let put = |s: SamplePayload, attachment: Option<Vec<u8>>| {
            let bytes = encode_sample(&s).to_vec();
            match attachment {
                Some(a) => publisher.put(bytes).attachment(a).wait().unwrap(),
                None => publisher.put(bytes).wait().unwrap(),
            }
        };
        put(sample(0, 10), Some(tag(1))); // the first seen: delivered
        put(sample(0, 11), Some(tag(1)));
        put(sample(0, 11), Some(tag(1))); // repeated
        put(sample(0, 10), Some(tag(1))); // older
        put(sample(1, 0), Some(tag(1))); // another sensor: its own stream
        put(sample(0, 15), Some(tag(1))); // 12, 13, 14 lost
        put(sample(0, 0), Some(tag(2))); // a restarted driver: a new publisher, a new stream
        put(sample(0, 99), None); // not from a bridge
        put(sample(0, 16), Some(tag(1))); // the last, so that the test knows when all is in

        let mut got = Vec::new();
        let deadline = Instant::now() + PATIENCE;
        while !got.contains(&(0, 16)) {
            assert!(Instant::now() < deadline, "received only {got:?}");
            rx.wait_and_drain(Duration::from_millis(50), |s| {
                assert_eq!(s, sample(s.sensor, s.sequence), "payload unchanged");
                got.push((s.sensor, s.sequence));
            })
            .unwrap();
        }
        stop.store(true, Ordering::Relaxed);
        bridge.join().unwrap().unwrap();
        assert_eq!(
            got,
            vec![(0, 10), (0, 11), (1, 0), (0, 15), (0, 0), (0, 16)]
        );
        assert_eq!(counters.duplicates.load(Ordering::Relaxed), 2);
        assert_eq!(counters.missing.load(Ordering::Relaxed), 3);
        assert_eq!(counters.malformed.load(Ordering::Relaxed), 1);
        let lines: Vec<String> = said.try_iter().collect();
        assert!(
            lines.iter().any(|l| l.contains("sensor 0 from bridge")
                && l.contains("3 missing (sequence 15 after 11)")),
            "{lines:?}"
        );
    });
}

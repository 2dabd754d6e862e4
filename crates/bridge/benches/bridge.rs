//! The bridge pair on loopback: two bridges in this process, each in its own iceoryx2 domain,
//! joined over Zenoh TCP on 127.0.0.1; samples published in domain A, received in domain B.
//! `cargo bench -p magtrack-bridge` prints
//! - latency: one sample per millisecond, from the publisher's send in A to the subscriber's
//!   receive in B (one clock: both ends are this process), p50, p99, max;
//! - rate: 8 sensors at 1 kHz each (8 samples every millisecond) for 5 s: samples delivered per
//!   second and samples lost (by sequence number, per sensor);
//! - the ceiling: as fast as the publisher can for 1 s, what comes through.
//!
//! Percentiles of single messages are what matters here, so this is a plain measurement
//! (harness = false), not a criterion loop.

use magtrack_bridge::{run, unix_ns, zenoh_config, Counters, Options, Topics};
use magtrack_ipc::{service_name, Node, SamplePayload, Topic};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

const RIG: &str = "bridge-bench";

fn bridge(domain: &str, link: (&str, String), send: Topics, receive: Topics) -> Options {
    let (connect, listen) = match link.0 {
        "connect" => (vec![link.1], vec![]),
        _ => (vec![], vec![link.1]),
    };
    Options {
        rig: RIG.into(),
        domain: Some(domain.into()),
        zenoh: zenoh_config(None, &connect, &listen).unwrap(),
        send,
        receive,
        clock_every: Duration::from_secs(3600),
    }
}

fn percentile(sorted: &[u64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize] as f64 * 1e-3
}

fn main() {
    let pid = std::process::id();
    let (a, b) = (format!("bench{pid}a"), format!("bench{pid}b"));
    let port = magtrack_fixtures::net::free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let stop = AtomicBool::new(false);
    let (said_tx, said) = mpsc::channel::<String>();
    let said_tx = Mutex::new(said_tx);
    let say = move |line: String| {
        let _ = said_tx.lock().unwrap().send(line);
    };
    let only_samples = Topics {
        samples: true,
        poses: false,
    };
    let options_b = bridge(&b, ("listen", endpoint.clone()), Topics::NONE, only_samples);
    let options_a = bridge(&a, ("connect", endpoint), only_samples, Topics::NONE);
    let (counters_a, counters_b) = (Arc::new(Counters::default()), Arc::new(Counters::default()));

    let received = Mutex::new(Vec::<(u32, u64, u64)>::with_capacity(200_000));
    let listening = AtomicBool::new(false);
    let done = AtomicBool::new(false);
    std::thread::scope(|scope| {
        scope.spawn(|| run(&options_b, &stop, &counters_b, &say).unwrap());
        scope.spawn(|| run(&options_a, &stop, &counters_a, &say).unwrap());
        let mut ups = 0;
        while ups < 2 {
            let line = said
                .recv_timeout(Duration::from_secs(60))
                .expect("the bridges link up");
            eprintln!("{line}");
            ups += line.contains("link to bridge") as usize;
        }

        // Domain B's subscriber: latencies and sequence numbers of what arrives.
        scope.spawn(|| {
            let node = Node::in_domain(Some(&b)).unwrap();
            let rx = node
                .subscriber::<SamplePayload>(&service_name(RIG, Topic::Samples))
                .unwrap();
            listening.store(true, Ordering::Release);
            let mut local = Vec::with_capacity(200_000);
            while !done.load(Ordering::Acquire) {
                rx.wait_and_drain(Duration::from_millis(10), |s| {
                    local.push((s.sensor, s.sequence, unix_ns().saturating_sub(s.t_ns)));
                })
                .unwrap();
            }
            *received.lock().unwrap() = local;
        });
        while !listening.load(Ordering::Acquire) {
            std::thread::yield_now();
        }
        let node = Node::in_domain(Some(&a)).unwrap();
        let tx = node
            .publisher::<SamplePayload>(&service_name(RIG, Topic::Samples))
            .unwrap();
        let sequence: [Cell<u64>; 8] = Default::default();
        let sent = || sequence.iter().map(Cell::get).sum::<u64>();
        let send = |sensor: usize| {
            tx.send(SamplePayload {
                sensor: sensor as u32,
                reserved: 0,
                sequence: sequence[sensor].get(),
                t_ns: unix_ns(),
                field: [1e-5, 2e-5, 3e-5],
            })
            .unwrap();
            sequence[sensor].set(sequence[sensor].get() + 1);
        };
        // Paced: `per_ms` samples (sensors 0..per_ms) every millisecond for `ms` milliseconds.
        let paced = |per_ms: usize, ms: u64| {
            let start = Instant::now();
            for k in 0..ms {
                let due = start + Duration::from_millis(k);
                if let Some(wait) = due.checked_duration_since(Instant::now()) {
                    std::thread::sleep(wait);
                }
                for s in 0..per_ms {
                    send(s);
                }
            }
            start.elapsed()
        };
        // Warm-up, then the three runs; a short quiet gap between runs marks them apart.
        paced(1, 200);
        let settle = |d: u64| std::thread::sleep(Duration::from_millis(d));
        settle(300);
        paced(1, 2000);
        settle(300);
        let marks1 = counters_b.samples_in.load(Ordering::Relaxed);
        let sent1 = sent();
        let rate_time = paced(8, 5000);
        settle(500);
        let marks2 = counters_b.samples_in.load(Ordering::Relaxed);
        let sent2 = sent();
        let flood_start = Instant::now();
        while flood_start.elapsed() < Duration::from_secs(1) {
            for s in 0..8 {
                send(s);
            }
        }
        let sent3 = sent();
        settle(1000);
        let marks3 = counters_b.samples_in.load(Ordering::Relaxed);
        done.store(true, Ordering::Release);
        stop.store(true, Ordering::Relaxed);

        std::thread::sleep(Duration::from_millis(50));
        let got = received.lock().unwrap();
        // The latency run: sensor 0's samples with sequence 200..2200.
        let mut latency: Vec<u64> = got
            .iter()
            .filter(|(s, q, _)| *s == 0 && (200..2200).contains(q))
            .map(|(_, _, l)| *l)
            .collect();
        latency.sort_unstable();
        println!(
            "bridge pair, loopback, 1 sample/ms: {} samples, latency p50 {:.1} us, p99 {:.1} us, max {:.1} us",
            latency.len(),
            percentile(&latency, 0.5),
            percentile(&latency, 0.99),
            percentile(&latency, 1.0)
        );
        let offered = sent2 - sent1;
        let delivered = marks2 - marks1;
        let mut rate_latency: Vec<u64> = got
            .iter()
            .filter(|(s, q, _)| *s != 0 || (2200..7200).contains(q))
            .filter(|(s, q, _)| *s == 0 || *q < 5000)
            .map(|(_, _, l)| *l)
            .collect();
        rate_latency.sort_unstable();
        println!(
            "8 sensors at 1 kHz for {:.2} s: {offered} offered, {delivered} delivered ({:.0}/s), {} lost; latency p50 {:.1} us, p99 {:.1} us",
            rate_time.as_secs_f64(),
            delivered as f64 / rate_time.as_secs_f64(),
            offered - delivered,
            percentile(&rate_latency, 0.5),
            percentile(&rate_latency, 0.99)
        );
        println!(
            "as fast as one publisher can, 1 s: {} offered, {} delivered",
            sent3 - sent2,
            marks3 - marks2
        );
        println!("bridge B: {}", counters_b.describe());
    });
}

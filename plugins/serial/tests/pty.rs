//! The serial driver against real pseudo-terminals: the driver opens the slave side by its path
//! (or a symlink to it) as it would open /dev/ttyACM0, the test writes to the master side as the
//! board would. Every wait is bounded; every source is dropped (its thread joined) at the end.

mod common;

use common::Pty;
use magtrack_core::clock::host_ns;
use magtrack_core::{DriverEvent, Reading, SampleSource};
use magtrack_serial::{DropReason, Serial, SerialSource, MAX_LINE, QUEUE_CAPACITY};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

fn driver(port: &Path, extra: &str) -> Serial {
    let text = format!("port = {:?}\n{extra}", port.to_str().unwrap());
    toml::from_str(&text).unwrap_or_else(|e| panic!("{text}: {e}"))
}

/// Events until `done` says so (given everything so far), or the deadline.
fn collect(
    source: &mut SerialSource,
    limit: Duration,
    mut done: impl FnMut(&[DriverEvent]) -> bool,
) -> Vec<DriverEvent> {
    let deadline = Instant::now() + limit;
    let mut events = vec![];
    while !done(&events) {
        let left = deadline.saturating_duration_since(Instant::now());
        assert!(!left.is_zero(), "timed out; events so far: {events:#?}");
        if let Some(event) = source
            .next_event(left.min(Duration::from_millis(50)))
            .unwrap()
        {
            events.push(event);
        }
    }
    events
}

fn readings(events: &[DriverEvent]) -> Vec<Reading> {
    events
        .iter()
        .filter_map(|e| match e {
            DriverEvent::Reading(r) => Some(*r),
            _ => None,
        })
        .collect()
}

fn count_readings(n: usize) -> impl FnMut(&[DriverEvent]) -> bool {
    move |events| readings(events).len() >= n
}

/// Waits for the first event, which must be `Connected`.
fn connected(source: &mut SerialSource) {
    let events = collect(source, Duration::from_secs(30), |e| !e.is_empty());
    assert!(
        matches!(&events[0], DriverEvent::Connected { description } if description.contains("baud")),
        "{events:?}"
    );
}

fn close(a: Vector3<f64>, b: Vector3<f64>) -> bool {
    (a - b).norm() <= 1e-12 * b.norm().max(1e-30)
}

#[test]
fn timed_lines_in_milligauss() {
    let mut pty = Pty::new();
    let mut source = driver(&pty.path, "fields = \"t,bx,by,bz\"\nunit = \"mG\"")
        .start(Path::new("/"))
        .unwrap();
    connected(&mut source);
    let before = host_ns();
    pty.write(b"\n1000,1,2,3\r\n1010, -4.5 ,5e1,0\n1012.5,0.001,-0,+7\n");
    let events = collect(&mut source, Duration::from_secs(30), count_readings(3));
    let after = host_ns();
    let r = readings(&events);
    assert_eq!(events.len(), 3, "no drops expected: {events:?}");
    let mg = 1e-7;
    assert!(close(r[0].field, Vector3::new(1.0, 2.0, 3.0) * mg));
    assert!(close(r[1].field, Vector3::new(-4.5, 50.0, 0.0) * mg));
    assert!(close(r[2].field, Vector3::new(0.001, 0.0, 7.0) * mg));
    // Anchored at the first line's arrival, then device time.
    assert!(before <= r[0].t_ns && r[0].t_ns <= after);
    assert_eq!(r[1].t_ns - r[0].t_ns, 10_000_000);
    assert_eq!(r[2].t_ns - r[0].t_ns, 12_500_000);
    let stats = source.stats().snapshot();
    assert_eq!(
        (stats.lines, stats.readings, stats.dropped_total()),
        (3, 3, 0)
    );
    assert_eq!(stats.connects, 1);
}

#[test]
fn untimed_whitespace_lines_in_microtesla_and_every_line_end() {
    let mut pty = Pty::new();
    let mut source = driver(&pty.path, "fields = \"bx by bz\"\nunit = \"uT\"")
        .start(Path::new("/"))
        .unwrap();
    connected(&mut source);
    let before = host_ns();
    // LF, CRLF, CR alone, LFCR, tabs and runs of spaces.
    pty.write(b"\r\n1.5 -2 3\n  4\t5   6  \r\n7 8 9\r10 11 12\n\r-13 14 15\n");
    let events = collect(&mut source, Duration::from_secs(30), count_readings(5));
    let after = host_ns();
    assert_eq!(events.len(), 5, "no drops expected: {events:?}");
    let r = readings(&events);
    let ut = 1e-6;
    let expected = [
        [1.5, -2.0, 3.0],
        [4.0, 5.0, 6.0],
        [7.0, 8.0, 9.0],
        [10.0, 11.0, 12.0],
        [-13.0, 14.0, 15.0],
    ];
    for (got, want) in r.iter().zip(expected) {
        assert!(close(got.field, Vector3::from(want) * ut), "{got:?}");
    }
    // Host arrival times: within the window, never decreasing.
    assert!(r.windows(2).all(|w| w[0].t_ns <= w[1].t_ns));
    assert!(before <= r[0].t_ns && r[4].t_ns <= after);
}

#[test]
fn gauss_tesla_and_nanotesla_units() {
    for (unit, factor) in [("G", 1e-4), ("T", 1.0), ("nT", 1e-9), ("0.15 uT", 0.15e-6)] {
        let mut pty = Pty::new();
        let mut source = driver(&pty.path, &format!("unit = {unit:?}"))
            .start(Path::new("/"))
            .unwrap();
        connected(&mut source);
        pty.write(b"\n0.5,-0.25,2\n");
        let events = collect(&mut source, Duration::from_secs(30), count_readings(1));
        let want = Vector3::new(0.5, -0.25, 2.0) * factor;
        assert!(
            close(readings(&events)[0].field, want),
            "{unit}: {events:?}"
        );
    }
}

#[test]
fn a_line_written_in_two_writes() {
    let mut pty = Pty::new();
    let mut source = driver(
        &pty.path,
        "fields = \"t,bx,by,bz\"\nunit = \"uT\"\ntime_unit = \"us\"",
    )
    .start(Path::new("/"))
    .unwrap();
    connected(&mut source);
    pty.write(b"\n5000,1.0,2.");
    std::thread::sleep(Duration::from_millis(80));
    assert!(source
        .next_event(Duration::from_millis(20))
        .unwrap()
        .is_none());
    pty.write(b"5,3\r");
    std::thread::sleep(Duration::from_millis(80));
    // The LF of this CRLF comes in the next write: it must not make an empty line.
    pty.write(b"\n6000,4,5,6\n");
    let events = collect(&mut source, Duration::from_secs(30), count_readings(2));
    assert_eq!(events.len(), 2, "{events:?}");
    let r = readings(&events);
    assert!(close(r[0].field, Vector3::new(1.0, 2.5, 3.0) * 1e-6));
    assert!(close(r[1].field, Vector3::new(4.0, 5.0, 6.0) * 1e-6));
    assert_eq!(r[1].t_ns - r[0].t_ns, 1_000_000);
    assert_eq!(source.stats().snapshot().dropped_total(), 0);
}

/// The reason category of a Dropped event.
fn category(reason: &str) -> DropReason {
    *DropReason::ALL
        .iter()
        .find(|r| reason.starts_with(r.as_str()))
        .unwrap_or_else(|| panic!("unknown reason {reason:?}"))
}

#[test]
fn junk_is_dropped_with_its_reason_and_good_lines_survive() {
    let mut pty = Pty::new();
    let mut source = driver(
        &pty.path,
        "fields = \"t,bx,by,bz\"\nunit = \"mG\"\nrange = \"1 G\"",
    )
    .start(Path::new("/"))
    .unwrap();
    connected(&mut source);
    let long = "9".repeat(MAX_LINE + 100);
    let script: Vec<(Vec<u8>, Option<DropReason>)> = vec![
        (b"d1,3.5,2,1\n".to_vec(), Some(DropReason::PartialLine)), // cut by the connect
        (b"1,1,2,3\n".to_vec(), None),
        (b"hello world\n".to_vec(), Some(DropReason::WrongFieldCount)),
        (b"a,b,c,d\n".to_vec(), Some(DropReason::NotANumber)),
        (b"2,NaN,2,3\n".to_vec(), Some(DropReason::NotFinite)),
        (b"3,1,inf,3\n".to_vec(), Some(DropReason::NotFinite)),
        (b"4,1,2\n".to_vec(), Some(DropReason::WrongFieldCount)),
        (b"5,1,2,3,4\n".to_vec(), Some(DropReason::WrongFieldCount)),
        (b"6,20000,0,0\n".to_vec(), Some(DropReason::OutOfRange)), // 2 G: a G/mG mix-up
        (b"7,0,-10000.5,0\n".to_vec(), Some(DropReason::OutOfRange)),
        (b"8,0,0,999.5\n".to_vec(), None), // just inside the range
        (b"\n".to_vec(), Some(DropReason::EmptyLine)),
        (b"   \t \r\n".to_vec(), Some(DropReason::EmptyLine)),
        (b"\xff\xfe,1,2,3\n".to_vec(), Some(DropReason::NotText)),
        (b"9,1,2,3 mG\n".to_vec(), Some(DropReason::NotANumber)),
        (
            format!("{long}\n").into_bytes(),
            Some(DropReason::LineTooLong),
        ),
        (b"10,-1,-2,-3\n".to_vec(), None),
    ];
    for (bytes, _) in &script {
        pty.write(bytes);
    }
    let expected: Vec<Option<DropReason>> = script.iter().map(|(_, r)| *r).collect();
    let events = collect(&mut source, Duration::from_secs(30), |e| {
        e.len() >= expected.len()
    });
    let got: Vec<Option<DropReason>> = events
        .iter()
        .map(|e| match e {
            DriverEvent::Reading(_) => None,
            DriverEvent::Dropped { reason } => Some(category(reason)),
            other => panic!("unexpected {other:?}"),
        })
        .collect();
    assert_eq!(got, expected, "{events:#?}");
    let r = readings(&events);
    assert!(close(r[1].field, Vector3::new(0.0, 0.0, 999.5e-7)));
    assert!(close(r[2].field, Vector3::new(-1.0, -2.0, -3.0) * 1e-7));
    assert_eq!(r[2].t_ns - r[0].t_ns, 9_000_000);
    // Messages say what was wrong, where.
    let reasons: Vec<&str> = events
        .iter()
        .filter_map(|e| match e {
            DriverEvent::Dropped { reason } => Some(reason.as_str()),
            _ => None,
        })
        .collect();
    assert!(
        reasons[1].contains("line 2: 2 fields, expected 4 (t,bx,by,bz)"),
        "{}",
        reasons[1]
    );
    assert!(reasons[2].contains("t = \"a\""), "{}", reasons[2]);
    assert!(
        reasons[7].contains("bx = 20000 mG is beyond the range 1000 mG"),
        "{}",
        reasons[7]
    );
    let stats = source.stats().snapshot();
    let mut want = BTreeMap::new();
    for reason in expected.iter().flatten() {
        *want.entry(reason.as_str().to_string()).or_insert(0u64) += 1;
    }
    assert_eq!(stats.dropped, want);
    assert_eq!(stats.readings, 3);
    assert_eq!(source.drop_counts(), want);
}

/// One random line: its text and what should become of it.
enum Expect {
    Good(Option<f64>, Vector3<f64>),
    Bad(DropReason),
}

fn random_line(rng: &mut ChaCha8Rng, t: &mut u64) -> (Vec<u8>, Expect) {
    let value = |rng: &mut ChaCha8Rng| (rng.random_range(-50_000..50_000) as f64) / 100.0; // mG
    let (x, y, z) = (value(rng), value(rng), value(rng));
    let good = |t: u64| format!("{t},{x:.2},{y:.2},{z:.2}");
    let field = Vector3::new(x, y, z) * 1e-7;
    let (text, expect) = match rng.random_range(0..22) {
        0 => ("".into(), Expect::Bad(DropReason::EmptyLine)),
        1 => (
            format!("{t},{x:.2},{y:.2}"),
            Expect::Bad(DropReason::WrongFieldCount),
        ),
        2 => (
            format!("{t},{x},{y},{z},1"),
            Expect::Bad(DropReason::WrongFieldCount),
        ),
        3 => (
            format!("{t},{x},zz{y},{z}"),
            Expect::Bad(DropReason::NotANumber),
        ),
        4 => (
            format!("{t},{x},{y},nan"),
            Expect::Bad(DropReason::NotFinite),
        ),
        5 => (
            format!("{t},{x},-inf,{z}"),
            Expect::Bad(DropReason::NotFinite),
        ),
        6 => (
            format!("{t},{x},{y},{}", 20_000.0 + x.abs()),
            Expect::Bad(DropReason::OutOfRange),
        ),
        7 => (
            "MMC5983 ready".into(),
            Expect::Bad(DropReason::WrongFieldCount),
        ),
        8 => {
            let mut bytes = good(*t).into_bytes();
            bytes[1] = 0xC3; // a lone UTF-8 lead byte: noise on the line
            return (bytes, Expect::Bad(DropReason::NotText));
        }
        9 => (
            "7".repeat(MAX_LINE + 1),
            Expect::Bad(DropReason::LineTooLong),
        ),
        _ => {
            *t += rng.random_range(1..20);
            (good(*t), Expect::Good(Some(*t as f64), field))
        }
    };
    (text.into_bytes(), expect)
}

#[test]
fn a_random_burst_arrives_whole_and_counted() {
    let mut pty = Pty::new();
    let mut source = driver(
        &pty.path,
        "fields = \"t,bx,by,bz\"\nunit = \"mG\"\nrange = \"1 G\"",
    )
    .start(Path::new("/"))
    .unwrap();
    connected(&mut source);
    let mut rng = ChaCha8Rng::seed_from_u64(20_240_601);
    let mut t = 1_000;
    let mut bytes = b"\n".to_vec();
    let mut good = vec![];
    let mut bad: BTreeMap<String, u64> = BTreeMap::new();
    let mut previous_end = "\n";
    let lines = 3000;
    for _ in 0..lines {
        let (text, expect) = random_line(&mut rng, &mut t);
        // An empty line repeats the previous line end: a lone CR after a lone LF (or the other
        // way round) is one line end, not an empty line.
        let end = if text.is_empty() {
            previous_end
        } else {
            ["\n", "\r\n", "\r"][rng.random_range(0..3)]
        };
        previous_end = end;
        bytes.extend_from_slice(&text);
        bytes.extend_from_slice(end.as_bytes());
        match expect {
            Expect::Good(t, field) => good.push((t, field)),
            Expect::Bad(reason) => *bad.entry(reason.as_str().to_string()).or_default() += 1,
        }
    }
    // Written in random pieces, now and then with a pause, so lines straddle reads.
    let writer = std::thread::spawn(move || {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut rest = &bytes[..];
        while !rest.is_empty() {
            let n = rng.random_range(1..=200).min(rest.len());
            pty.write(&rest[..n]);
            rest = &rest[n..];
            if rng.random_range(0..50) == 0 {
                std::thread::sleep(Duration::from_millis(2));
            }
        }
        pty
    });
    let stats = source.stats();
    let events = collect(&mut source, Duration::from_secs(60), |_| {
        stats.snapshot().lines == lines as u64
    });
    let pty = writer.join().unwrap();
    // The counts are updated before the events are queued: drain what is left.
    let mut events = events;
    while let Some(e) = source.next_event(Duration::from_millis(200)).unwrap() {
        events.push(e);
    }
    let r = readings(&events);
    assert_eq!(r.len(), good.len());
    let t0 = good[0].0.unwrap();
    for (got, (t, field)) in r.iter().zip(&good) {
        assert!(close(got.field, *field), "{got:?} vs {field:?}");
        assert_eq!(got.t_ns - r[0].t_ns, ((t.unwrap() - t0) * 1e6) as u64);
    }
    let snapshot = stats.snapshot();
    assert_eq!(snapshot.dropped, bad);
    assert_eq!(snapshot.readings, good.len() as u64);
    let dropped_events = events
        .iter()
        .filter(|e| matches!(e, DriverEvent::Dropped { .. }))
        .count() as u64;
    assert_eq!(dropped_events, snapshot.dropped_total());
    assert_eq!(snapshot.lost_events, 0);
    assert_eq!(
        bad.len(),
        7,
        "the burst should hold every kind of junk: {bad:?}"
    );
    drop(source); // before the pty hangs up
    drop(pty);
}

/// Points `link` at `target`, replacing it atomically.
fn point(link: &Path, target: &Path) {
    let tmp = link.with_extension("tmp");
    let _ = std::fs::remove_file(&tmp);
    std::os::unix::fs::symlink(target, &tmp).unwrap();
    std::fs::rename(&tmp, link).unwrap();
}

#[test]
fn hang_up_then_reconnect_through_a_symlink() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("ttyBOARD");
    let mut first = Pty::new();
    point(&link, &first.path);
    let mut source = driver(
        &link,
        "unit = \"uT\"\nreconnect = { initial = \"20 ms\", max = \"160 ms\" }",
    )
    .start(Path::new("/"))
    .unwrap();
    connected(&mut source);
    first.write(b"\n1,2,3\n4,5");
    let events = collect(&mut source, Duration::from_secs(30), count_readings(1));
    assert_eq!(events.len(), 1);
    std::thread::sleep(Duration::from_millis(100)); // "4,5" is read, waiting for its line end

    // The board goes away: its path dangles (as a udev link would), and the tty hangs up.
    point(&link, &dir.path().join("gone"));
    drop(first);
    let events = collect(&mut source, Duration::from_secs(30), |e| {
        e.iter()
            .any(|e| matches!(e, DriverEvent::Disconnected { .. }))
    });
    assert!(
        matches!(&events[0], DriverEvent::Dropped { reason } if reason.starts_with("partial line: cut by the disconnect: \"4,5\"")),
        "{events:?}"
    );
    match &events[1] {
        DriverEvent::Disconnected { reason } => {
            assert!(reason.contains("ttyBOARD"), "{reason}")
        }
        other => panic!("{other:?}"),
    }
    // Backoff: attempts at about 20, 60, 140, 300, 460, 620 ms: a few, not a spin.
    std::thread::sleep(Duration::from_millis(700));
    let stats = source.stats().snapshot();
    assert!(
        (3..=8).contains(&stats.failed_reconnects),
        "{} failed reconnects in 700 ms",
        stats.failed_reconnects
    );
    assert_eq!(stats.disconnects, 1);
    assert!(source
        .next_event(Duration::from_millis(10))
        .unwrap()
        .is_none());

    // A new board behind the same path.
    let mut second = Pty::new();
    point(&link, &second.path);
    let events = collect(&mut source, Duration::from_secs(30), |e| !e.is_empty());
    assert!(
        matches!(&events[0], DriverEvent::Connected { .. }),
        "{events:?}"
    );
    second.write(b"\n7,8,9\n");
    let events = collect(&mut source, Duration::from_secs(30), count_readings(1));
    assert_eq!(events.len(), 1, "{events:?}");
    assert!(close(
        readings(&events)[0].field,
        Vector3::new(7.0, 8.0, 9.0) * 1e-6
    ));
    let stats = source.stats().snapshot();
    assert_eq!((stats.connects, stats.disconnects), (2, 1));
    assert_eq!(stats.dropped_total(), 1);
    drop(source); // before the pty hangs up
    drop(second);
}

#[test]
fn open_errors_say_what_to_fix_and_the_port_is_exclusive() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("ttyACM9");
    let err = driver(&missing, "unit = \"mG\"")
        .start(Path::new("/"))
        .err()
        .unwrap();
    assert!(err.message.contains("ttyACM9"), "{}", err.message);
    assert!(err.message.contains("no such port"), "{}", err.message);
    let err = driver(&missing, "unit = \"mG\"\nfields = \"bx,by,bw\"")
        .start(Path::new("/"))
        .err()
        .unwrap();
    assert!(
        err.message.starts_with("fields: unknown field \"bw\""),
        "{}",
        err.message
    );
    let err = driver(dir.path(), "unit = \"mG\"")
        .start(Path::new("/"))
        .err()
        .unwrap();
    assert!(err.message.contains("cannot open"), "{}", err.message);

    // One driver per port; once dropped (thread joined, port closed) the next one opens it.
    let mut pty = Pty::new();
    let serial = driver(&pty.path, "unit = \"mG\"");
    let mut first = serial.start(Path::new("/")).unwrap();
    connected(&mut first);
    let err = serial.start(Path::new("/")).err().unwrap();
    assert!(err.message.contains("in use"), "{}", err.message);
    let stats = first.stats();
    let started = Instant::now();
    drop(first);
    assert!(started.elapsed() < Duration::from_secs(1));
    assert_eq!(stats.snapshot().connects, 1);
    let mut second = serial.start(Path::new("/")).unwrap();
    connected(&mut second);
    pty.write(b"\n1,1,1\n");
    collect(&mut second, Duration::from_secs(30), count_readings(1));
}

#[test]
fn a_slow_consumer_loses_no_counts() {
    // Not reading for a while loses nothing that fits the queue; lines stay in order.
    let mut pty = Pty::new();
    let mut source = driver(&pty.path, "unit = \"mG\"")
        .start(Path::new("/"))
        .unwrap();
    connected(&mut source);
    pty.write(b"\n");
    for i in 0..500 {
        pty.write(format!("{i},0,0\n").as_bytes());
    }
    std::thread::sleep(Duration::from_millis(200));
    let events = collect(&mut source, Duration::from_secs(30), count_readings(500));
    let r = readings(&events);
    assert!(r
        .iter()
        .enumerate()
        .all(|(i, r)| r.field.x == i as f64 * 1e-7));
    assert_eq!(r.len(), 500);
    assert!(source.drop_counts().is_empty());
}

#[test]
fn a_consumer_far_behind_loses_events_but_not_counts() {
    let mut pty = Pty::new();
    let mut source = driver(&pty.path, "unit = \"mG\"")
        .start(Path::new("/"))
        .unwrap();
    connected(&mut source);
    let lines = QUEUE_CAPACITY + 1000;
    let mut bytes = b"\n".to_vec();
    for i in 0..lines {
        bytes.extend_from_slice(format!("{},0,0\n", i % 1000).as_bytes());
    }
    let writer = std::thread::spawn(move || {
        pty.write(&bytes);
        pty
    });
    let stats = source.stats();
    let deadline = Instant::now() + Duration::from_secs(60);
    while stats.snapshot().lines < lines as u64 {
        assert!(Instant::now() < deadline, "{:?}", stats.snapshot());
        std::thread::sleep(Duration::from_millis(20));
    }
    let pty = writer.join().unwrap();
    let snapshot = stats.snapshot();
    assert_eq!(snapshot.readings, lines as u64);
    assert_eq!(snapshot.lost_events, 1000);
    let mut queued = 0;
    while let Some(event) = source.next_event(Duration::from_millis(100)).unwrap() {
        assert!(matches!(event, DriverEvent::Reading(_)));
        queued += 1;
    }
    assert_eq!(queued, QUEUE_CAPACITY);
    drop(source);
    drop(pty);
}

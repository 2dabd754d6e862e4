//! The server under misbehaving clients, on loopback only: a client that never reads, one that
//! leaves mid-stream, one that connects late, one too many. Every loop is bounded in count and
//! time, and every server stops when dropped.

use magtrack_igtl::{
    crc64, igtl_timestamp_to_ns, DropWatch, Header, ServerConfig, TransformBody, TransformServer,
    HEADER_LEN, IDENTITY, TRANSFORM_BODY_LEN,
};
use std::io::{ErrorKind, Read, Write};
use std::net::{Ipv4Addr, SocketAddr, TcpStream};
use std::thread;
use std::time::{Duration, Instant};

const DEVICE: &str = "MagnetToTracker";
const STEP_NS: u64 = 1_000_000; // pose i is sent with timestamp i ms after 1970

fn loopback() -> SocketAddr {
    SocketAddr::from((Ipv4Addr::LOCALHOST, 0))
}

/// Pose `i`: x = i mm, so that the body tells the index too.
fn send_pose(server: &TransformServer, i: u64) {
    server.send([i as f64 * 1e-3, 0.0, 0.1], IDENTITY, i * STEP_NS);
}

fn connect(server: &TransformServer) -> TcpStream {
    let stream = TcpStream::connect(server.local_addr()).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    stream
}

/// Reads one message, checks its header and CRC, and returns the pose index it carries.
fn read_index(stream: &mut TcpStream) -> std::io::Result<u64> {
    let mut header = [0u8; HEADER_LEN];
    stream.read_exact(&mut header)?;
    let header = Header::parse(&header);
    assert_eq!(header.version, 1);
    assert_eq!(header.type_name, "TRANSFORM");
    assert_eq!(header.device_name, DEVICE);
    assert_eq!(header.body_size, TRANSFORM_BODY_LEN as u64);
    let mut body = [0u8; TRANSFORM_BODY_LEN];
    stream.read_exact(&mut body)?;
    assert_eq!(crc64(&body), header.crc, "CRC of the body");
    let index = igtl_timestamp_to_ns(header.timestamp) / STEP_NS;
    let decoded = TransformBody::parse(&body);
    assert_eq!(decoded.translation_mm, [index as f32, 0.0, 100.0]);
    Ok(index)
}

/// Polls `condition` every millisecond for at most `timeout`.
fn wait_until(timeout: Duration, mut condition: impl FnMut() -> bool) -> bool {
    let start = Instant::now();
    while start.elapsed() < timeout {
        if condition() {
            return true;
        }
        thread::sleep(Duration::from_millis(1));
    }
    condition()
}

fn wait_for_clients(server: &TransformServer, n: usize) {
    assert!(
        wait_until(Duration::from_secs(30), || server.stats().clients == n),
        "expected {n} clients: {:?}",
        server.stats()
    );
}

/// A client thread that reads until it gets pose `last` (or its stream fails), returning every
/// index it got and the stream, still open.
fn spawn_reader(mut stream: TcpStream, last: u64) -> thread::JoinHandle<(Vec<u64>, TcpStream)> {
    thread::spawn(move || {
        let mut got = Vec::new();
        while let Ok(i) = read_index(&mut stream) {
            got.push(i);
            if i == last {
                break;
            }
        }
        (got, stream)
    })
}

#[test]
fn a_client_that_never_reads_does_not_slow_send() {
    let server = TransformServer::bind(loopback(), DEVICE).unwrap();
    let stalled = connect(&server); // never read
    let reader = connect(&server);
    let stalled_addr = stalled.local_addr().unwrap();
    let reader_addr = reader.local_addr().unwrap();
    wait_for_clients(&server, 2);

    // 20 000 poses as fast as possible, then more rounds (bounded) until the stalled client's
    // socket buffers are full and its queue drops.
    const ROUND: u64 = 20_000;
    const LAST: u64 = 50 * ROUND - 1;
    let reading = spawn_reader(reader, LAST);
    let stalled_dropped = || {
        server
            .stats()
            .per_client
            .iter()
            .find(|c| c.peer == stalled_addr)
            .map_or(0, |c| c.dropped)
    };
    let mut slowest_round = Duration::ZERO;
    let mut i = 0;
    for round in 0..50 {
        let start = Instant::now();
        for _ in 0..ROUND {
            send_pose(&server, i);
            i += 1;
        }
        let took = start.elapsed();
        slowest_round = slowest_round.max(took);
        assert!(
            took < Duration::from_secs(1),
            "round {round}: {ROUND} sends took {took:?}"
        );
        if stalled_dropped() > 0 {
            break;
        }
    }
    // The reading client gets the newest pose whatever it missed on the way.
    if i <= LAST {
        send_pose(&server, LAST);
    }
    let (got, _reader) = reading.join().unwrap();
    assert_eq!(
        got.last(),
        Some(&LAST),
        "the reading client missed the newest pose"
    );
    assert!(got.windows(2).all(|w| w[0] < w[1]), "poses out of order");

    let stats = server.stats();
    let stalled_stats = stats
        .per_client
        .iter()
        .find(|c| c.peer == stalled_addr)
        .unwrap();
    let reader_stats = stats
        .per_client
        .iter()
        .find(|c| c.peer == reader_addr)
        .unwrap();
    eprintln!(
        "{} poses, slowest round of {ROUND} sends {slowest_round:?}; stalled client: {stalled_stats:?}; \
         reading client: {reader_stats:?} ({} received)",
        stats.poses,
        got.len()
    );
    assert!(stalled_stats.dropped > 0, "{stats:?}");
    // The sink says it once per client that falls behind, naming it, and not again.
    let mut watch = DropWatch::default();
    let said = watch.look(&server).expect("the drops are said");
    assert!(said.contains(&stalled_addr.to_string()), "{said}");
    for k in 0..100 {
        send_pose(&server, LAST + 1 + k);
        assert_eq!(watch.look(&server), None, "said twice");
    }
    assert_eq!(
        stats.dropped,
        stalled_stats.dropped + reader_stats.dropped,
        "{stats:?}"
    );
    assert_eq!(stats.clients, 2);
    // Every pose was either written to the reading client or dropped from its queue.
    assert!(
        wait_until(Duration::from_secs(30), || {
            let s = server.stats();
            let r = s.per_client.iter().find(|c| c.peer == reader_addr).unwrap();
            r.sent + r.dropped == s.poses
        }),
        "{:?}",
        server.stats()
    );

    // Stopping returns promptly although a writer is blocked on the stalled client.
    let start = Instant::now();
    let addr = server.local_addr();
    drop(server);
    let took = start.elapsed();
    assert!(took < Duration::from_secs(2), "drop took {took:?}");
    assert!(
        TcpStream::connect(addr).is_err(),
        "still listening after drop"
    );
    drop(stalled);
}

#[test]
fn a_client_that_leaves_mid_stream_is_removed_and_others_are_served() {
    let config = ServerConfig {
        queue_capacity: 10_000,
        ..ServerConfig::default()
    };
    let server = TransformServer::bind_with(loopback(), DEVICE, config).unwrap();
    let mut leaving = connect(&server);
    let staying = connect(&server);
    wait_for_clients(&server, 2);
    // Enough poses that the reset is seen long before they run out, however slow the machine,
    // and no more than the queue holds, so none is dropped however slow the reader.
    const LAST: u64 = 9_999;
    let reading = spawn_reader(staying, LAST);

    let mut i = 0;
    while i < 300 {
        send_pose(&server, i);
        i += 1;
    }
    for expected in 0..50 {
        assert_eq!(read_index(&mut leaving).unwrap(), expected);
    }
    drop(leaving); // with unread data: the peer resets the connection
    let start = Instant::now();
    while server.stats().clients != 1 {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "{:?}",
            server.stats()
        );
        assert!(i < LAST);
        send_pose(&server, i);
        i += 1;
        thread::sleep(Duration::from_millis(1));
    }
    eprintln!("removed after {:?}, {} poses", start.elapsed(), i);
    while i <= LAST {
        send_pose(&server, i);
        i += 1;
        if i % 100 == 0 {
            thread::sleep(Duration::from_millis(1));
        }
    }
    let (got, _staying) = reading.join().unwrap();
    let stats = server.stats();
    assert_eq!(stats.dropped, 0, "{stats:?}");
    assert_eq!(
        got,
        (0..=LAST).collect::<Vec<_>>(),
        "the staying client missed poses"
    );
    assert_eq!(stats.clients, 1);
    assert_eq!(stats.accepted, 2);
    assert_eq!(stats.poses, LAST + 1);
}

#[test]
fn a_client_that_connects_late_gets_the_following_poses() {
    let config = ServerConfig {
        queue_capacity: 10_000,
        ..ServerConfig::default()
    };
    let server = TransformServer::bind_with(loopback(), DEVICE, config).unwrap();
    let early = connect(&server);
    wait_for_clients(&server, 1);
    const LAST: u64 = 199;
    let early_reading = spawn_reader(early, LAST);
    for i in 0..100 {
        send_pose(&server, i);
    }
    let mut late = connect(&server);
    // What a client sends is read and discarded (a receiver may send status messages).
    late.write_all(&[0x5a; 1000]).unwrap();
    wait_for_clients(&server, 2);
    let late_reading = spawn_reader(late, LAST);
    for i in 100..=LAST {
        send_pose(&server, i);
    }
    let (early_got, _early) = early_reading.join().unwrap();
    let (late_got, _late) = late_reading.join().unwrap();
    assert_eq!(early_got, (0..=LAST).collect::<Vec<_>>());
    assert_eq!(late_got, (100..=LAST).collect::<Vec<_>>());
    let stats = server.stats();
    assert_eq!((stats.clients, stats.dropped), (2, 0), "{stats:?}");
}

#[test]
fn connections_beyond_max_clients_are_closed() {
    let config = ServerConfig {
        max_clients: 1,
        ..ServerConfig::default()
    };
    let server = TransformServer::bind_with(loopback(), DEVICE, config).unwrap();
    let mut first = connect(&server);
    wait_for_clients(&server, 1);
    let mut second = connect(&server);
    assert!(
        wait_until(Duration::from_secs(30), || server.stats().refused == 1),
        "{:?}",
        server.stats()
    );
    let mut byte = [0u8; 1];
    match second.read(&mut byte) {
        Ok(0) => {}
        Err(e) if e.kind() == ErrorKind::ConnectionReset => {}
        other => panic!("the refused client read {other:?}"),
    }
    send_pose(&server, 7);
    assert_eq!(read_index(&mut first).unwrap(), 7);
    assert_eq!(server.stats().clients, 1);
}

#[test]
fn bind_checks_its_arguments() {
    let error = TransformServer::bind(loopback(), "ABCDEFGHIJKLMNOPQRSTU")
        .err()
        .unwrap();
    assert_eq!(error.kind(), ErrorKind::InvalidInput);
    assert!(error.to_string().contains("21 bytes"), "{error}");
    let server = TransformServer::bind(loopback(), "ABCDEFGHIJKLMNOPQRST").unwrap();
    assert_eq!(server.device_name(), "ABCDEFGHIJKLMNOPQRST");
    assert_ne!(server.local_addr().port(), 0);
    let zero_queue = ServerConfig {
        queue_capacity: 0,
        ..ServerConfig::default()
    };
    let error = TransformServer::bind_with(loopback(), DEVICE, zero_queue)
        .err()
        .unwrap();
    assert_eq!(error.kind(), ErrorKind::InvalidInput);
}

#[test]
fn send_pose_takes_nalgebra_types() {
    let server = TransformServer::bind(loopback(), DEVICE).unwrap();
    let mut client = connect(&server);
    wait_for_clients(&server, 1);
    let rotation = nalgebra::Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let position = nalgebra::Vector3::new(0.001, 0.002, 0.003);
    server.send_pose(&position, &rotation, 5 * STEP_NS);
    let mut message = [0u8; HEADER_LEN + TRANSFORM_BODY_LEN];
    client.read_exact(&mut message).unwrap();
    let body = TransformBody::parse(message[HEADER_LEN..].try_into().unwrap());
    assert_eq!(
        body.rotation,
        [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    );
    assert_eq!(body.translation_mm, [1.0, 2.0, 3.0]);
}

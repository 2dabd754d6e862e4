//! The slow-subscriber policy and the event-woken wait, tested over real iceoryx2 channels.
//!
//! - A publisher that outruns a subscriber which does not read never blocks and never fails; the
//!   subscriber then finds exactly the newest `BUFFER` messages, in order: the oldest were dropped
//!   (iceoryx2's safe overflow), and the gap in the sequence numbers is how a consumer counts them.
//! - `wait_and_drain` sleeps for its timeout when nothing comes, and wakes promptly when a
//!   publisher on another thread sends; with a spin it polls first, then sleeps all the same.
//!
//! Every test uses its own service name (process id, test name, a clock reading), so parallel
//! tests and earlier runs never share a channel.

use magtrack_ipc::{Node, SamplePayload, BUFFER};
use std::sync::mpsc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

fn unique_service(test: &str) -> String {
    let nanos = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_nanos();
    format!(
        "magtrack-test/{}-{test}-{nanos}/samples",
        std::process::id()
    )
}

fn sample(sequence: u64) -> SamplePayload {
    SamplePayload {
        sensor: 0,
        reserved: 0,
        sequence,
        t_ns: sequence * 1_000_000,
        field: [sequence as f64 * 1e-9, -1e-6, 2e-6],
    }
}

#[test]
fn slow_subscriber_keeps_the_newest_buffer_and_the_publisher_never_blocks() {
    const SENT: u64 = 5000;
    assert!(
        SENT as usize > 2 * BUFFER,
        "the test must overflow the buffer"
    );
    let name = unique_service("overflow");
    let node = Node::new().unwrap();
    // The subscriber exists before the publisher sends (history is 0: nothing is replayed).
    let receiver = node.subscriber::<SamplePayload>(&name).unwrap();
    let sender = node.publisher::<SamplePayload>(&name).unwrap();

    let started = Instant::now();
    for sequence in 0..SENT {
        if let Err(e) = sender.send(sample(sequence)) {
            panic!("send {sequence} of {SENT} failed with a subscriber that does not read: {e}");
        }
    }
    let elapsed = started.elapsed();
    // A sanity bound, not a benchmark: a blocked publisher would take forever, a few microseconds
    // per send take milliseconds.
    assert!(
        elapsed < Duration::from_secs(2),
        "{SENT} sends took {elapsed:?}: the publisher is held up by the slow subscriber"
    );

    let mut received = Vec::new();
    let count = receiver
        .wait_and_drain(Duration::from_millis(100), |s| received.push(s))
        .unwrap();
    assert_eq!(count, received.len());
    assert_eq!(
        received.len(),
        BUFFER,
        "the subscriber holds exactly its buffer of the newest messages"
    );
    let first = SENT - BUFFER as u64;
    for (k, s) in received.iter().enumerate() {
        assert_eq!(
            *s,
            sample(first + k as u64),
            "message {k}: the newest {BUFFER} in order, payload intact"
        );
    }
    // What a consumer sees: the first message it gets is past the start by the number dropped.
    let dropped = received[0].sequence;
    assert_eq!(dropped, SENT - BUFFER as u64, "the oldest were dropped");

    // Nothing is left, and the channel goes on working after the overflow.
    let empty = receiver
        .wait_and_drain(Duration::from_millis(20), |_| panic!("nothing is left"))
        .unwrap();
    assert_eq!(empty, 0);
    sender.send(sample(SENT)).unwrap();
    let mut after = Vec::new();
    receiver
        .wait_and_drain(Duration::from_secs(1), |s| after.push(s))
        .unwrap();
    assert_eq!(after, vec![sample(SENT)]);
    assert_eq!(
        after[0].sequence - received[BUFFER - 1].sequence,
        1,
        "no gap once the consumer keeps up"
    );
}

#[test]
fn wait_and_drain_sleeps_for_the_timeout_when_nothing_is_sent() {
    let name = unique_service("sleeps");
    let node = Node::new().unwrap();
    let receiver = node.subscriber::<SamplePayload>(&name).unwrap();
    let _sender = node.publisher::<SamplePayload>(&name).unwrap();
    let timeout = Duration::from_millis(200);
    let started = Instant::now();
    let count = receiver
        .wait_and_drain(timeout, |_| panic!("nothing was sent"))
        .unwrap();
    let elapsed = started.elapsed();
    assert_eq!(count, 0);
    assert!(
        elapsed >= timeout - Duration::from_millis(5),
        "returned after {elapsed:?}, before the {timeout:?} timeout: it did not sleep"
    );
    assert!(
        elapsed < timeout * 20,
        "returned after {elapsed:?}, long past the {timeout:?} timeout"
    );
}

#[test]
fn wait_and_drain_wakes_promptly_on_a_send_from_another_thread() {
    let name = unique_service("wakes");
    let node = Node::new().unwrap();
    let receiver = node.subscriber::<SamplePayload>(&name).unwrap();
    // Long, so that returning well before it can only be the notification's doing, even on a
    // slow, busy machine.
    let timeout = Duration::from_secs(30);
    let (taken, taken_rx) = mpsc::channel::<()>();

    let started = Instant::now();
    let publisher = {
        let name = name.clone();
        std::thread::spawn(move || {
            // Its own node: iceoryx2's ipc ports belong to the thread that made them.
            let node = Node::new().unwrap();
            let sender = node.publisher::<SamplePayload>(&name).unwrap();
            // Likely, not certain, to find the receiver already waiting; either way it must
            // return with the sample long before its timeout.
            std::thread::sleep(Duration::from_millis(100));
            sender.send(sample(7)).unwrap();
            // Keep the publisher alive until the message has been taken.
            let _ = taken_rx.recv();
        })
    };

    let mut received = Vec::new();
    let count = receiver
        .wait_and_drain(timeout, |s| received.push(s))
        .unwrap();
    let woke = started.elapsed();
    taken.send(()).unwrap();
    publisher.join().unwrap();

    assert_eq!(count, 1);
    assert_eq!(received, vec![sample(7)]);
    assert!(
        woke < timeout / 3,
        "woke after {woke:?} with a {timeout:?} timeout: the notification did not wake it"
    );
}

/// With a spin, a wait polls before it sleeps: a message sent from another thread is taken
/// (during the spin or, on a machine slow enough to miss it, by the notification), its
/// notification is consumed with it, and a wait with nothing sent spins and then sleeps for its
/// whole timeout: it is not woken by a stale notification.
#[test]
fn a_spinning_wait_takes_what_is_sent_and_then_spins_and_sleeps_when_nothing_is() {
    let name = unique_service("spins");
    let node = Node::new().unwrap();
    let spin = Duration::from_millis(300);
    let receiver = node
        .subscriber::<SamplePayload>(&name)
        .unwrap()
        .with_spin(spin);
    let (sent, sent_rx) = mpsc::channel::<()>();
    let (taken, taken_rx) = mpsc::channel::<()>();
    let publisher = {
        let name = name.clone();
        std::thread::spawn(move || {
            let node = Node::new().unwrap();
            let sender = node.publisher::<SamplePayload>(&name).unwrap();
            sender.send(sample(3)).unwrap();
            sent.send(()).unwrap();
            let _ = taken_rx.recv();
        })
    };
    sent_rx.recv().unwrap();
    let mut received = Vec::new();
    let count = receiver
        .wait_and_drain(Duration::from_secs(30), |s| received.push(s))
        .unwrap();
    assert_eq!((count, received), (1, vec![sample(3)]));

    let timeout = Duration::from_millis(200);
    let started = Instant::now();
    let count = receiver
        .wait_and_drain(timeout, |_| panic!("nothing was sent"))
        .unwrap();
    let elapsed = started.elapsed();
    taken.send(()).unwrap();
    publisher.join().unwrap();
    assert_eq!(count, 0);
    assert!(
        elapsed >= spin + timeout - Duration::from_millis(5),
        "returned after {elapsed:?}: it did not spin {spin:?} and then sleep {timeout:?}"
    );
}

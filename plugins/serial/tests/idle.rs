//! The reader blocks instead of spinning: connected and silent, or disconnected and backing off,
//! it uses next to no CPU. Its own test binary, so no other test's work is counted.

mod common;

use common::Pty;
use magtrack_core::{DriverEvent, SampleSource};
use magtrack_serial::Serial;
use std::path::Path;
use std::time::{Duration, Instant};

fn cpu_time() -> Duration {
    // SAFETY: getrusage writes into the zeroed struct.
    let usage = unsafe {
        let mut usage: libc::rusage = std::mem::zeroed();
        assert_eq!(libc::getrusage(libc::RUSAGE_SELF, &mut usage), 0);
        usage
    };
    let tv = |t: libc::timeval| Duration::new(t.tv_sec as u64, t.tv_usec as u32 * 1000);
    tv(usage.ru_utime) + tv(usage.ru_stime)
}

#[test]
fn idle_and_backing_off_use_no_cpu() {
    let pty = Pty::new();
    // Through a symlink that dangles once the pty is gone, so reconnect attempts cannot reach a
    // pty someone else opens with the same number.
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("tty");
    std::os::unix::fs::symlink(&pty.path, &link).unwrap();
    let mut serial = Serial::new(&link, "uT");
    serial.reconnect.initial = magtrack_core::units::Time::new(0.01);
    serial.reconnect.max = magtrack_core::units::Time::new(0.05);
    let mut source = serial.start(Path::new("/")).unwrap();
    let first = source.next_event(Duration::from_secs(30)).unwrap();
    assert!(
        matches!(first, Some(DriverEvent::Connected { .. })),
        "{first:?}"
    );

    let (cpu, wall) = (cpu_time(), Instant::now());
    assert!(source
        .next_event(Duration::from_millis(600))
        .unwrap()
        .is_none());
    let idle = cpu_time() - cpu;
    assert!(wall.elapsed() >= Duration::from_millis(600));
    assert!(
        idle < Duration::from_millis(60),
        "connected and idle: {idle:?} of CPU in 600 ms"
    );

    std::fs::remove_file(&link).unwrap(); // every reconnect attempt fails
    drop(pty);
    let event = source.next_event(Duration::from_secs(30)).unwrap();
    assert!(
        matches!(event, Some(DriverEvent::Disconnected { .. })),
        "{event:?}"
    );
    let cpu = cpu_time();
    assert!(source
        .next_event(Duration::from_millis(600))
        .unwrap()
        .is_none());
    let backing_off = cpu_time() - cpu;
    assert!(
        backing_off < Duration::from_millis(60),
        "reconnecting: {backing_off:?} of CPU in 600 ms"
    );
    let failed = source.stats().snapshot().failed_reconnects;
    // At most one attempt per 50 ms (no spinning); at least a few, however late the timer fires.
    assert!((2..=20).contains(&failed), "{failed} attempts at 50 ms");
}

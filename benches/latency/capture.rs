//! The tracker's stderr to a file while it runs (its gap reports would flood the table).

use std::io::{BufRead, Write};
use std::sync::atomic::{AtomicI32, Ordering};

extern "C" {
    fn dup(fd: i32) -> i32;
    fn dup2(old: i32, new: i32) -> i32;
}

static SAVED_STDERR: AtomicI32 = AtomicI32::new(-1);

pub(crate) fn restore_stderr() {
    let saved = SAVED_STDERR.swap(-1, Ordering::SeqCst);
    if saved >= 0 {
        // SAFETY: dup2 of a descriptor this process duplicated from its own stderr.
        unsafe {
            dup2(saved, 2);
        }
    }
}

pub(crate) struct StderrCapture {
    file: std::fs::File,
    path: std::path::PathBuf,
}

impl StderrCapture {
    pub(crate) fn start(tag: &str) -> StderrCapture {
        use std::os::fd::AsRawFd;
        let path = std::env::temp_dir().join(format!(
            "magtrack-latency-{}-{tag}.stderr",
            std::process::id()
        ));
        let file = std::fs::File::create(&path).expect("temporary stderr file");
        let _ = std::io::stderr().flush();
        // SAFETY: plain descriptor duplication on this process's own descriptors.
        unsafe {
            let saved = dup(2);
            assert!(saved >= 0, "dup(2) failed");
            SAVED_STDERR.store(saved, Ordering::SeqCst);
            dup2(file.as_raw_fd(), 2);
        }
        StderrCapture { file, path }
    }

    /// Restores stderr; returns (lines, lines reporting missing samples, first line).
    pub(crate) fn finish(self) -> (usize, usize, String) {
        let _ = std::io::stderr().flush();
        restore_stderr();
        drop(self.file);
        let text = std::fs::File::open(&self.path).expect("reopen stderr file");
        let lines: Vec<String> = std::io::BufReader::new(text)
            .lines()
            .map_while(Result::ok)
            .collect();
        let _ = std::fs::remove_file(&self.path);
        let gaps = lines.iter().filter(|l| l.contains("missing")).count();
        let other = lines
            .iter()
            .find(|l| !l.contains("joined") && !l.contains("missing"))
            .cloned()
            .unwrap_or_default();
        (lines.len(), gaps, other)
    }
}

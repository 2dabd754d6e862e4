//! Log lines that stay whole when several processes share one stderr, as `magtrack run` and the
//! drivers it starts do: `eprintln!` writes a line in pieces, and two processes' pieces can
//! interleave mid-line. [`say!`](macro@crate::say) formats the whole line first and writes it in one
//! call, which a pipe keeps whole up to PIPE_BUF (4096 bytes on Linux).

use std::io::Write;

/// Writes `line` and a newline to stderr in one write.
pub fn line(args: std::fmt::Arguments) {
    let mut text = args.to_string();
    text.push('\n');
    // Nowhere to report a failure to write a log line.
    let _ = std::io::stderr().lock().write_all(text.as_bytes());
}

/// `eprintln!`, one write per line.
#[macro_export]
macro_rules! say {
    ($($arg:tt)*) => {
        $crate::say::line(format_args!($($arg)*))
    };
}

//! Machine load and thread CPU, from /proc.

/// (busy, steal, total) jiffies of all CPUs, from /proc/stat; busy excludes steal (time the
/// hypervisor ran something else while a vCPU wanted to run).
pub(crate) fn cpu_jiffies() -> (u64, u64, u64) {
    let text = std::fs::read_to_string("/proc/stat").unwrap_or_default();
    let line = text.lines().next().unwrap_or("");
    let v: Vec<u64> = line
        .split_whitespace()
        .skip(1)
        .filter_map(|x| x.parse().ok())
        .collect();
    if v.len() < 8 {
        return (0, 0, 0);
    }
    let total: u64 = v.iter().take(8).sum();
    let idle = v[3] + v[4];
    let steal = v[7];
    (total - idle - steal, steal, total)
}

/// utime + stime of this process, jiffies.
pub(crate) fn self_jiffies() -> u64 {
    let text = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Fields after the command name in parentheses; utime and stime are fields 14 and 15.
    let rest = text.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    // Fields from 3 (state) on; utime and stime are fields 14 and 15.
    let v: Vec<&str> = rest.split_whitespace().collect();
    let field = |n: usize| {
        v.get(n - 3)
            .and_then(|x| x.parse::<u64>().ok())
            .unwrap_or(0)
    };
    field(14) + field(15)
}

pub(crate) fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().map(String::from))
        .unwrap_or_else(|| "?".into())
}

/// The calling thread's id (from /proc/thread-self).
pub(crate) fn current_tid() -> Option<u64> {
    let link = std::fs::read_link("/proc/thread-self").ok()?;
    link.file_name()?.to_str()?.parse().ok()
}

/// Voluntary context switches (sleeps) of thread `tid` of this process.
pub(crate) fn thread_sleeps(tid: u64) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/self/task/{tid}/status")).ok()?;
    s.lines()
        .find_map(|l| l.strip_prefix("voluntary_ctxt_switches:"))?
        .trim()
        .parse()
        .ok()
}

/// Nanoseconds on CPU of thread `tid` of this process.
pub(crate) fn thread_cpu_ns(tid: u64) -> Option<u64> {
    if let Ok(s) = std::fs::read_to_string(format!("/proc/self/task/{tid}/schedstat")) {
        return s.split_whitespace().next()?.parse().ok();
    }
    // Without schedstat: utime + stime in clock ticks (assumed 100 Hz).
    let s = std::fs::read_to_string(format!("/proc/self/task/{tid}/stat")).ok()?;
    let v: Vec<&str> = s.rsplit_once(')')?.1.split_whitespace().collect();
    let field = |n: usize| v.get(n - 3)?.parse::<u64>().ok();
    Some((field(14)? + field(15)?) * 10_000_000)
}

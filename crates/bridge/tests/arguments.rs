//! The bridge's command line: `--version`, and an endpoint that cannot be one refused at once
//! (exit 2, the endpoint named) instead of retried forever.

use std::path::Path;
use std::process::Command;

fn bridge(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_magtrack-bridge"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn version_is_printed() {
    let out = bridge(&["--version"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("magtrack-bridge") && stdout.contains(env!("CARGO_PKG_VERSION")),
        "{stdout}"
    );
}

#[test]
fn an_endpoint_without_a_valid_port_or_a_bad_duration_is_refused() {
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/seed-two-sensors.toml");
    let config = config.to_str().unwrap();
    for (flag, endpoint, needle) in [
        (
            "--connect",
            "tcp/127.0.0.1:99999",
            "\"99999\" is not a port",
        ),
        ("--listen", "tcp/0.0.0.0:http", "\"http\" is not a port"),
        ("--connect", "tcp/127.0.0.1", "no port"),
    ] {
        let out = bridge(&["--config", config, flag, endpoint, "--seconds", "30"]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{endpoint}: {stderr}");
        assert!(
            stderr.contains(endpoint) && stderr.contains(needle),
            "{stderr}"
        );
    }
    for seconds in ["inf", "-1", "1e300"] {
        let flag = format!("--seconds={seconds}");
        let out = bridge(&["--config", config, &flag]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{seconds}: {stderr}");
        assert!(
            stderr.contains("--seconds") && !stderr.contains("panicked"),
            "{stderr}"
        );
    }
}

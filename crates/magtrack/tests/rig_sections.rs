//! The rig file's top-level sections as a user meets them: each registered by the crate that owns
//! it, a key nobody registered refused with the known ones listed, an error inside a section
//! naming the file, the key path and the value, and a key that moved naming where it went.

mod common;

use common::{configs, edited, expect_input_error, magtrack, text};
use std::path::Path;

/// `magtrack rig` on the file refuses it (exit 2, no panic) with every needle in the message.
fn refused(dir: &Path, config: &str, needles: &[&str]) {
    expect_input_error(&["rig", "--config", config], dir, needles);
}

#[test]
fn an_unknown_top_level_key_is_refused_with_the_known_sections_listed() {
    let dir = tempfile::tempdir().unwrap();
    let config = edited(dir.path(), "unknown.toml", "[simulation]", "[simulaton]");
    refused(
        dir.path(),
        &config,
        &[
            "unknown.toml",
            "`simulaton`",
            "unknown top-level key",
            "name, description, magnets, sensors, solver, tracking, calibration",
            "estimator, live, simulation",
            "did you mean `simulation`?",
        ],
    );
}

#[test]
fn an_error_inside_a_section_names_the_file_the_key_path_and_the_value() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // A bad type, found while deserialising: the key path within the section and the line.
    let config = edited(d, "type.toml", "trials = 10", "trials = \"ten\"");
    refused(
        d,
        &config,
        &["type.toml", "simulation.trials", "line", "\"ten\""],
    );
    // A bad value, found by the section's check.
    let config = edited(
        d,
        "points.toml",
        "seed = 1",
        "seed = 1\n[simulation.trajectory]\npoints = 1",
    );
    refused(
        d,
        &config,
        &[
            "points.toml",
            "simulation.trajectory.points",
            "at least 2",
            "value: 1",
        ],
    );
    // An unknown key inside a section.
    let config = edited(d, "key.toml", "seed = 1", "seed = 1\nrates = 3");
    refused(
        d,
        &config,
        &["key.toml", "simulation", "unknown field `rates`"],
    );
    // The live crate's section the same.
    let config = edited(
        d,
        "live.toml",
        "[simulation]",
        "[live]\nsensor_timeout = \"2 cm\"\n\n[simulation]",
    );
    refused(
        d,
        &config,
        &["live.toml", "live.sensor_timeout", "\"2 cm\""],
    );
}

#[test]
fn a_key_that_moved_says_where_it_went() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let config = edited(
        d,
        "workspace.toml",
        "[tracking.volume]",
        "[simulation.workspace]",
    );
    refused(
        d,
        &config,
        &[
            "workspace.toml",
            "`simulation.workspace`",
            "moved to `tracking.volume`",
        ],
    );
    let config = edited(
        d,
        "margin.toml",
        "distance = \"mean\"",
        "distance = \"mean\"\ngate = { workspace_margin = \"2 cm\" }",
    );
    refused(
        d,
        &config,
        &[
            "margin.toml",
            "`tracking.gate.workspace_margin`",
            "moved to `tracking.gate.volume_margin`",
        ],
    );
}

#[test]
fn each_section_prints_its_own_json() {
    let dir = tempfile::tempdir().unwrap();
    let config = configs().join("live-two-sensors.toml");
    let out = magtrack(&["rig", "--config", config.to_str().unwrap()], dir.path());
    assert!(out.status.success(), "{}", text(&out.stderr));
    let rig: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let corner = |c: &str, i: usize| rig["tracking"]["volume"][c][i].as_f64().unwrap();
    assert!((corner("min", 2) - 0.05).abs() < 1e-15 && (corner("max", 0) - 0.15).abs() < 1e-15);
    assert_eq!(rig["simulation"]["trials"], 10);
    assert!(rig["simulation"].get("workspace").is_none());
    assert_eq!(rig["live"]["frames"]["policy"], "window");
    assert_eq!(rig["live"]["sensor_timeout"], 0.5);
}

/// The workspace's list of what its crates register (`magtrack_core::in_tree`, which lets a
/// program that links only some of them pass over the rest) is what they register: the CLI links
/// every crate, so its registries are the whole of it.
#[test]
fn the_in_tree_lists_are_what_the_crates_register() {
    use magtrack_core::catalog::{plugins, PluginKind};
    use magtrack_core::in_tree::{DRIVERS, SECTIONS};
    magtrack::plugins::link();
    let sections: Vec<(&str, &str)> = magtrack_core::section::registered()
        .iter()
        .map(|s| (s.key, s.package))
        .collect();
    assert_eq!(sections, SECTIONS);
    let mut drivers: Vec<(&str, &str)> = plugins()
        .iter()
        .filter(|p| p.kind == PluginKind::Sensor)
        .map(|p| (p.name, p.package))
        .collect();
    drivers.sort();
    assert_eq!(drivers, DRIVERS);
}

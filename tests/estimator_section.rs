//! `[estimator]` checked when the rig loads, for any library user (not only the CLI): an unknown
//! type lists the registered estimators, a bad value names its key path and the value.

mod common;

use magtrack_core::{InputError, Rig};

fn parse(estimator: &str) -> Result<Rig, InputError> {
    let text = std::fs::read_to_string(common::root().join("configs/seed-two-sensors.toml"))
        .unwrap()
        .replacen(
            "[tracking]",
            &format!("[estimator]\n{estimator}\n\n[tracking]"),
            1,
        );
    magtrack::plugins::link();
    Rig::parse(&text, &common::root().join("configs/estimator.toml"))
}

fn refused(estimator: &str, needles: &[&str]) {
    let message = parse(estimator).unwrap_err().to_string();
    for needle in needles {
        assert!(
            message.contains(needle),
            "expected {needle:?} in: {message}"
        );
    }
}

#[test]
fn a_good_estimator_loads() {
    parse("type = \"ekf\"\nmotion = \"constant-position\"").unwrap();
    parse("type = \"frame-by-frame\"").unwrap();
}

#[test]
fn an_unknown_type_lists_the_registered_estimators() {
    refused(
        "type = \"kalman\"",
        &[
            "estimator.toml",
            "`estimator.type`",
            "registered estimator plugins: ekf, frame-by-frame, ukf",
            "(value: kalman)",
        ],
    );
}

#[test]
fn a_bad_value_names_its_key_and_the_value() {
    refused(
        "type = \"ekf\"\nreacquire_after = 0",
        &["`estimator.reacquire_after`", "at least 1", "(value: 0)"],
    );
    refused(
        "type = \"ukf\"\ngate_p = 2.0",
        &["`estimator.gate_p`", "(0, 1)", "(value: 2)"],
    );
    // Found while deserialising (a filter's keys name themselves inside the tagged table).
    refused(
        "type = \"ekf\"\ninitial_velocity = \"5 mG/s\"",
        &["`estimator.initial_velocity`", "5 mG/s"],
    );
    refused("type = \"ekf\"\ngain = 2", &["`estimator`", "gain"]);
}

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
        &["`estimator.gate_p`", "(0, 1)", "(value: 2.0)"],
    );
    // Found while deserialising.
    refused(
        "type = \"ekf\"\ninitial_velocity = \"5 mG/s\"",
        &["`estimator.initial_velocity`", "5 mG/s"],
    );
    refused(
        "type = \"ekf\"\ngain = 2",
        &["`estimator.gain`", "unknown field", "(value: 2)"],
    );
}

/// Every error inside `[estimator]`, found while reading the section or when checking its
/// values, names the full key path and quotes the value as the file writes it, like every other
/// section's errors; the registered estimators are listed only for the `type` key.
#[test]
fn errors_inside_the_section_name_the_full_key_and_the_value_as_written() {
    let cases: &[(&str, &str, &str)] = &[
        ("gate_p = \"x\"", "estimator.gate_p", "x"),
        ("reacquire_after = -1", "estimator.reacquire_after", "-1"),
        (
            "motion = \"constant-acceleration\"",
            "estimator.motion",
            "constant-acceleration",
        ),
        ("initialise = \"now\"", "estimator.initialise", "now"),
        (
            "process_noise = { speed = 1 }",
            "estimator.process_noise.speed",
            "1",
        ),
        (
            "initial_velocity = \"5 mG/s\"",
            "estimator.initial_velocity",
            "5 mG/s",
        ),
        (
            "initial_velocity = \"-10 cm/s\"",
            "estimator.initial_velocity",
            "-10 cm/s",
        ),
        (
            "process_noise = { direction = \"1 m/s^0.5\" }",
            "estimator.process_noise.direction",
            "1 m/s^0.5",
        ),
        (
            "process_noise.direction = \"10 mrad/s\"",
            "estimator.process_noise.direction",
            "10 mrad/s",
        ),
    ];
    for (line, key, value) in cases {
        let message = parse(&format!("type = \"ekf\"\n{line}"))
            .unwrap_err()
            .to_string();
        let want_key = format!("estimator.toml: key `{key}`: ");
        let want_value = format!("(value: {value})");
        assert!(message.contains(&want_key), "{line}: {message}");
        assert!(message.ends_with(&want_value), "{line}: {message}");
        assert!(!message.contains("at `"), "{line}: {message}");
        assert!(!message.contains('\n'), "{line}: {message}");
        assert!(!message.contains("registered"), "{line}: {message}");
    }
    // The value within the message is quoted whole, unit and all.
    let message = parse("type = \"ekf\"\ninitial_velocity = \"5 mG/s\"")
        .unwrap_err()
        .to_string();
    assert!(message.contains("\"5 mG/s\": "), "{message}");
    // A type that is not a name is refused, not taken for frame-by-frame.
    let message = parse("type = 3").unwrap_err().to_string();
    assert!(message.contains("key `estimator.type`"), "{message}");
}

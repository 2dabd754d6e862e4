//! More bad input, found by trying files as a tester damages them: a CSV row run into the next, a
//! samples file with nothing after its header, a damaged recording. Each is refused with exit
//! status 2, naming the file (once) and the line or what is wrong.

mod common;

use common::{configs, expect_input_error, magtrack, text};
use std::path::Path;

/// A samples CSV of the two-sensor rig: `frames` frames of both sensors, 8 ms apart, with `edit`
/// applied to the data rows (0-based, after the header).
fn samples_csv(path: &Path, frames: usize, edit: impl Fn(usize, String) -> String) {
    let mut text = String::from("t,sensor,bx,by,bz\n");
    for k in 0..frames {
        for (i, id) in ["left", "right"].into_iter().enumerate() {
            let row = format!("{},{id},1e-6,2e-6,-3e-5", k as f64 * 0.008);
            text.push_str(&edit(2 * k + i, row));
            text.push('\n');
        }
    }
    std::fs::write(path, text).unwrap();
}

fn two_sensors() -> String {
    configs()
        .join("seed-two-sensors.toml")
        .to_string_lossy()
        .into_owned()
}

#[test]
fn a_row_with_more_fields_than_the_header_is_a_bad_row() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // Row 7 (line 9) has a stray field: a damaged line, not a column to ignore.
    samples_csv(&d.join("s.csv"), 10, |i, row| {
        if i == 7 {
            format!("{row},-3e-5")
        } else {
            row
        }
    });
    let config = two_sensors();
    expect_input_error(
        &[
            "track",
            "--config",
            &config,
            "--samples",
            "s.csv",
            "--out",
            "p.csv",
        ],
        d,
        &[
            "s.csv",
            "1 bad row",
            "6 fields where the header has 5",
            "line 9",
        ],
    );
    // The good rows were tracked: the frame of the bad row solved without it is still a frame.
    let poses = std::fs::read_to_string(d.join("p.csv")).unwrap();
    assert_eq!(poses.lines().count(), 1 + 10, "{poses}");
}

#[test]
fn a_samples_file_with_nothing_after_its_header_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("s.csv"), "t,sensor,bx,by,bz\n").unwrap();
    let config = two_sensors();
    expect_input_error(
        &[
            "track",
            "--config",
            &config,
            "--samples",
            "s.csv",
            "--out",
            "p.csv",
        ],
        d,
        &["s.csv", "no sample rows after the header"],
    );
}

#[test]
fn a_damaged_recording_is_named_once() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // The magic and a rig length of 100 bytes, then 10 of them.
    let mut bytes = b"MTREC01\n".to_vec();
    bytes.extend_from_slice(&100u64.to_le_bytes());
    bytes.extend_from_slice(b"name = \"x\"");
    std::fs::write(d.join("cut.rec"), &bytes).unwrap();
    for args in [
        vec!["track", "--samples", "cut.rec", "--out", "p.csv"],
        vec!["replay", "cut.rec"],
    ] {
        let out = magtrack(&args, d);
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains("the embedded rig is cut short"), "{stderr}");
        assert_eq!(stderr.matches("cut.rec").count(), 1, "{args:?}: {stderr}");
    }
}

#[test]
fn a_magnet_stronger_than_any_permanent_magnet_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let original = std::fs::read_to_string(configs().join("seed-two-sensors.toml")).unwrap();
    let cases = [
        // Gauss written as a bare number, which is tesla.
        (
            "gauss.toml",
            "remanence = \"1.45 T\"",
            "remanence = 14500",
            ["magnets[0].model.remanence", "14500 T", "above 2 T"],
        ),
        // Overflows the squared fields: the load warning printed NaN and every pose was refused.
        (
            "huge.toml",
            "remanence = \"1.45 T\"",
            "moment = \"1e300 A m^2\"",
            ["magnets[0].model.moment", "1e300 A m^2", "above 1e6 A m^2"],
        ),
    ];
    for (name, from, to, needles) in cases {
        std::fs::write(d.join(name), original.replacen(from, to, 1)).unwrap();
        let mut needles = needles.to_vec();
        needles.push(name);
        expect_input_error(&["rig", "--config", name], d, &needles);
    }
}

/// Poses written onto a full disk (`/dev/full`): the run fails (exit status 1, a run that could
/// not finish, not bad input) and says which output the disk refused, not only the OS's words.
#[cfg(target_os = "linux")]
#[test]
fn poses_written_to_a_full_disk_name_the_output_that_failed() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let samples = d.join("samples.csv");
    samples_csv(&samples, 40, |_, row| row);
    let out = magtrack(
        &[
            "track",
            "--config",
            &two_sensors(),
            "--samples",
            samples.to_str().unwrap(),
            "--out",
            "/dev/full",
        ],
        d,
    );
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("writing /dev/full: No space left on device"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}

//! The custom solver example, run as a user runs it: a solver defined in the example's own file,
//! named by a rig's `[solver]`, tracking the same frames as the built-in Levenberg-Marquardt.

use std::process::Command;

mod common;

#[test]
fn the_custom_solver_tracks_every_frame_where_the_built_in_one_does() {
    let example = common::example("custom_solver");
    let output = Command::new(&example)
        .output()
        .unwrap_or_else(|e| panic!("{}: {e}", example.display()));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    let stdout = String::from_utf8(output.stdout).unwrap();
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines.len(), 30, "{stdout}");
    for (i, line) in lines.iter().enumerate() {
        let fields: Vec<&str> = line.split(',').collect();
        assert_eq!(fields.len(), 6, "{line}");
        assert_eq!(fields[0], (i as u64 * 8_000_000).to_string(), "{line}");
        assert!(fields[4].starts_with("converged"), "{line}");
        // The magnet 2 cm from its nominal (0, 0, 200) mm along an arc in the x-y plane, its
        // readings exact: both solvers find it, to well within a micrometre of each other.
        let angle = i as f64 * 0.05;
        let expected = [20.0 * angle.cos(), 20.0 * angle.sin(), 200.0];
        for (axis, e) in expected.iter().enumerate() {
            let v: f64 = fields[1 + axis].parse().unwrap();
            assert!((v - e).abs() < 1e-3, "axis {axis}: {line}");
        }
        let apart: f64 = fields[5].parse().unwrap();
        assert!(apart < 1.0, "{apart} um from Levenberg-Marquardt's: {line}");
    }
}

//! Embedding magtrack: a rig from its TOML file, samples in, poses out. The samples here are
//! what the rig's sensors read of its magnet moving along a short arc, from the rig's own field
//! model (a real program has them from its drivers, a file or a socket); the poses are printed
//! as `t_ns,x_mm,y_mm,z_mm,status`, one per line.
//!
//! `cargo run --release -p magtrack-embed --example embed [RIG.toml]` (default: the repository's
//! `configs/seed-two-sensors.toml`).

use magtrack_embed::{Assembly, Frame, MagnetState, Pose, Sample, Session};
use std::path::PathBuf;
use std::process::ExitCode;

fn main() -> ExitCode {
    let path = std::env::args_os().nth(1).map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../configs/seed-two-sensors.toml"),
        PathBuf::from,
    );
    let rig = match magtrack_embed::load_rig(&path) {
        Ok(rig) => rig,
        Err(e) => {
            eprintln!("embed: {e}");
            return ExitCode::from(2);
        }
    };
    for note in &rig.notes {
        eprintln!("embed: note: {note}");
    }
    // Frames of samples sharing a timestamp, every sensor expected in each: as a file gives them.
    let mut session = match Session::new(rig.clone(), Assembly::same_time()) {
        Ok(session) => session,
        Err(e) => {
            eprintln!("embed: {e}");
            return ExitCode::from(2);
        }
    };
    let magnet = &rig.magnets[0];
    let mut print = |pose: &Pose, _: &Frame| {
        let p = pose.position * 1e3;
        println!(
            "{},{:.4},{:.4},{:.4},{}",
            pose.t_ns,
            p.x,
            p.y,
            p.z,
            pose.status.as_str()
        );
    };
    for i in 0..50u64 {
        let angle = i as f64 * 0.05;
        let at = MagnetState {
            position: magnet.position
                + 0.02 * nalgebra::Vector3::new(angle.cos(), angle.sin(), 0.0),
            moment: magnet.direction * magnet.strength,
        };
        // 125 Hz: frame i at 8 ms steps.
        let t_ns = i * 8_000_000;
        for (k, sensor) in rig.sensors.iter().enumerate() {
            let field = magnet.model.field(&at, &sensor.pose.position);
            let sample = Sample {
                sensor: k,
                sequence: Some(i),
                t_ns,
                field: sensor.pose.to_sensor(&field),
            };
            session.push(&sample, t_ns, &mut print);
        }
    }
    session.finish(&mut print);
    let summary = session.summary();
    eprintln!(
        "embed: {} samples, {} frames, {} not converged",
        summary.samples, summary.frames, summary.failed
    );
    ExitCode::SUCCESS
}

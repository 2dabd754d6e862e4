//! Rigs and readings: the cube rig's sensors, the magnet's path, the rig from TOML text and the
//! noise-free readings along the path.

use magtrack_core::Rig;
use magtrack_fixtures::cube;
use nalgebra::Vector3;
use std::sync::atomic::{AtomicU64, Ordering};

/// The cube rig's sensor positions (`magtrack_fixtures::cube`), m.
fn sensor_positions(count: usize) -> Vec<[f64; 3]> {
    cube::positions(count).into_iter().map(Into::into).collect()
}

/// Centre of the path: 15 cm above the single sensor, the cube's centre for eight.
fn path_centre(count: usize) -> Vector3<f64> {
    if count == 1 {
        cube::truth()
    } else {
        Vector3::new(0.0, 0.0, cube::EDGE / 2.0)
    }
}

/// Path points per cycle (one cycle per second at 1 kHz).
pub(crate) const PATH_POINTS: usize = 1000;

/// A short closed path: a 2 cm circle with a 1 cm vertical wobble (125 um per 1 kHz frame).
pub(crate) fn path(count: usize) -> Vec<Vector3<f64>> {
    let c = path_centre(count);
    (0..PATH_POINTS)
        .map(|k| {
            let a = 2.0 * std::f64::consts::PI * k as f64 / PATH_POINTS as f64;
            c + Vector3::new(0.02 * a.cos(), 0.02 * a.sin(), 0.01 * (2.0 * a).sin())
        })
        .collect()
}

fn unique_rig_name(tag: &str) -> String {
    static RUN: AtomicU64 = AtomicU64::new(0);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos();
    format!(
        "latency-bench-{tag}-{}-{}-{nanos}",
        std::process::id(),
        RUN.fetch_add(1, Ordering::Relaxed)
    )
}

/// The bench rig of `count` sensors; its tracker and subscribers spin for `spin_us` before each
/// sleep (`[live] spin`, 0: none).
pub(crate) fn rig(tag: &str, count: usize, spin_us: u64) -> Rig {
    let start = path(count)[0];
    let mut text = format!(
        "name = \"{}\"\n\n[[magnets]]\nposition = [{}, {}, {}]\ndirection = [0, 0, 1]\n\
         [magnets.model]\ntype = \"dipole\"\nmoment = \"{} A m^2\"\n",
        unique_rig_name(tag),
        start.x,
        start.y,
        start.z,
        cube::MOMENT
    );
    for (k, p) in sensor_positions(count).iter().enumerate() {
        text.push_str(&format!(
            "\n[[sensors]]\nid = \"s{k}\"\nposition = [{}, {}, {}]\n\
             noise = {{ white = \"1 mG\", resolution = \"3 mG\" }}\n\
             driver = {{ type = \"simulated\" }}\n",
            p[0], p[1], p[2]
        ));
    }
    text.push_str(&format!(
        "\n[solver]\ntype = \"levenberg-marquardt\"\n\n[tracking]\ninitial_guess = [{}, {}, {}]\n\
         \n[live]\n# samples of one frame share t_ns exactly; frames are 1 ms apart at the fastest\n\
         frames = {{ policy = \"window\", window = \"0.5 ms\" }}\nspin = \"{spin_us} us\"\n",
        start.x, start.y, start.z
    ));
    magtrack::plugins::link();
    Rig::parse(&text, "latency-bench.toml".as_ref()).expect("bench rig parses")
}

/// Noise-free readings (sensor frame) of every sensor at every path point.
pub(crate) fn readings(rig: &Rig, path: &[Vector3<f64>]) -> Vec<Vec<[f64; 3]>> {
    path.iter()
        .map(|p| {
            let state = rig.magnets[0].state_at(*p);
            rig.sensors
                .iter()
                .map(|s| {
                    let b = rig.magnets[0].model.field(&state, &s.pose.position);
                    s.pose.to_sensor(&b).into()
                })
                .collect()
        })
        .collect()
}

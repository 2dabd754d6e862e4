//! `simulate`'s bound column is the bound of the readings the tracker used: a sensor whose
//! reading was dropped as saturated adds nothing to that frame's Fisher information.

use magtrack_core::Rig;
use magtrack_sim::{simulate, ErrorModel};
use magtrack_tracker::{position_crlb, Tracker};
use std::path::Path;

/// Three sensors 10 cm apart under the seed magnet, each saturating at 0.5 G (the magnet's field
/// passes that within about 13 cm on its axis), 1 mG white noise.
fn rig() -> Rig {
    let _ = std::hint::black_box(magtrack_dipole::dipole_field as fn(_, _) -> _);
    let _ = std::hint::black_box(magtrack_lm::LevenbergMarquardt::default());
    magtrack_simulated::link();
    let sensor = |id: &str, x: f64| {
        format!(
            "[[sensors]]\nid = \"{id}\"\nposition = [{x}, 0, 0]\nrange = \"0.5 G\"\n\
             noise = {{ white = \"1 mG\", resolution = \"0 mG\" }}\ndriver = {{ type = \"simulated\" }}\n"
        )
    };
    let text = format!(
        "name = \"saturating\"\n[[magnets]]\nposition = [0, 0, 0.2]\n\
         model = {{ type = \"dipole\", moment = 1.04 }}\n{}{}{}\
         [simulation]\ntrials = 2\n[simulation.trajectory]\npoints = 600\n",
        sensor("a", -0.1),
        sensor("b", 0.0),
        sensor("c", 0.1)
    );
    Rig::parse(&text, Path::new("saturating.toml")).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn the_bound_counts_only_the_readings_not_dropped() {
    let rig = rig();
    let errors = ErrorModel::from_rig(&rig);
    let points = simulate(&rig, &errors, &|| {}).unwrap();
    let sensors = Tracker::new(&rig).sensors().to_vec();
    let magnet = &rig.magnets[0];
    let range = rig.sensors[0].range.unwrap();
    let (mut checked, mut saturated) = (0, 0);
    for p in &points {
        let state = magnet.state_at(p.truth);
        // A reading 1 mG of noise cannot move across the range is certainly kept or dropped.
        let peaks: Vec<f64> = sensors
            .iter()
            .map(|s| {
                s.to_sensor(&magnet.model.field(&state, s.position()))
                    .amax()
            })
            .collect();
        if peaks.iter().any(|b| (b - range).abs() < 1e-6) {
            continue;
        }
        let kept: Vec<_> = sensors
            .iter()
            .zip(&peaks)
            .filter(|(_, b)| **b < range)
            .map(|(s, _)| *s)
            .collect();
        let expected = position_crlb(magnet.model.as_ref(), &state, &kept)
            .map_or(f64::INFINITY, |c| c.trace().sqrt());
        let everyone = position_crlb(magnet.model.as_ref(), &state, &sensors)
            .unwrap()
            .trace()
            .sqrt();
        assert!(
            p.crlb == expected || (p.crlb - expected).abs() <= 1e-9 * expected,
            "at {}: bound {} m, the kept {} sensors' {expected} m (all three: {everyone} m)",
            p.truth,
            p.crlb,
            kept.len()
        );
        checked += 1;
        if kept.len() < sensors.len() {
            saturated += 1;
            // Dropping a reading costs information: the bound of all three would understate it.
            assert!(p.crlb > 1.01 * everyone, "at {}", p.truth);
        }
    }
    eprintln!("{checked} poses checked, {saturated} with a saturated sensor");
    assert!(checked > points.len() * 9 / 10, "{checked}");
    assert!(
        saturated > points.len() / 20,
        "{saturated}: the test needs saturation"
    );
    assert!(saturated < checked, "and unsaturated poses");
}

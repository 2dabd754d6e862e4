//! The tracker's Monte-Carlo error against the bound map: within statistical tolerance where
//! the readings carry white noise, and the departures explained where the rig's truth is not the
//! tracker's model (a magnet mounted off its point) or the readings are quantised, not noisy.

mod common;

use common::{config, link_plugins};
use magtrack_core::Rig;
use magtrack_design::validate::{validate, Reason, ValidateOptions};

fn rig(name: &str, extra_simulation: &str) -> Rig {
    link_plugins();
    let text = std::fs::read_to_string(config(name)).unwrap();
    let text = text.replacen(
        "[simulation]\n",
        &format!("[simulation]\n{extra_simulation}"),
        1,
    );
    Rig::parse(&text, &config(name)).unwrap_or_else(|e| panic!("{e}"))
}

const TRIALS: usize = 400;

fn options() -> ValidateOptions {
    ValidateOptions {
        spacing: 0.02,
        points: 6,
        trials: TRIALS,
        ..ValidateOptions::default()
    }
}

#[test]
fn the_tracker_reaches_the_bound_within_statistical_tolerance() {
    // The relative standard error of an RMS over n trials of a 3-D Gaussian error is at most
    // 1 / sqrt(2 n) (all the variance on one axis): four of them.
    let band = 4.0 / (2.0 * TRIALS as f64).sqrt();
    for name in ["cube-eight-sensors.toml", "cube-eight-sensors-turning.toml"] {
        let checks = validate(&rig(name, ""), &options()).unwrap();
        assert_eq!(checks.len(), 6, "{name}");
        for c in &checks {
            assert!(c.bound < 0.005 && c.trials == TRIALS, "{name}: {c:?}");
            assert!((c.ratio - 1.0).abs() < band, "{name}: {c:?}");
            assert_eq!(c.far, 0, "{name}: {c:?}");
            assert!(!c.departs, "{name}: {c:?}");
        }
        // Different points for another seed.
        let other = validate(
            &rig(name, ""),
            &ValidateOptions {
                seed: 2,
                ..options()
            },
        )
        .unwrap();
        assert_ne!(other[0].position, checks[0].position);
    }
}

#[test]
fn a_magnet_off_its_mount_point_departs_as_model_bias() {
    // The truth 2 mm off the point the tracker is told: the mean error is the offset.
    let rig = rig(
        "cube-eight-sensors.toml",
        "magnet_position_error = [\"2 mm\", \"0 mm\", \"0 mm\"]\n",
    );
    let checks = validate(&rig, &options()).unwrap();
    for c in &checks {
        assert!((c.mean_error - 0.002).abs() < 0.3 * c.bound + 2e-4, "{c:?}");
        // Where the bound is well under the offset, the RMS is far over it, and said why.
        if c.bound < 0.0015 {
            assert!(c.departs && c.ratio > 1.15, "{c:?}");
            assert!(c.reasons.contains(&Reason::ModelBias), "{c:?}");
            assert!(!c.reasons.contains(&Reason::Quantisation), "{c:?}");
        }
    }
    assert!(checks.iter().any(|c| c.departs));
}

#[test]
fn readings_quantised_without_noise_depart_as_quantisation() {
    // The seed rig: 3 mG resolution, no white noise; the bound counts q^2 / 12 as noise.
    let checks = validate(&rig("seed-one-sensor.toml", ""), &options()).unwrap();
    let departing: Vec<_> = checks.iter().filter(|c| c.departs).collect();
    assert!(!departing.is_empty());
    for c in departing {
        assert_eq!(c.reasons, vec![Reason::Quantisation], "{c:?}");
    }
}

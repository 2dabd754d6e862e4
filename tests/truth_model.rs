//! Readings from the exact cylinder, tracked with the dipole model (docs/field-models.md's
//! table): inside 15 cm the model's error, not the resolution, limits the fit; with two sensors the
//! chi-square gate refuses the nearest frames it cannot fit rather than report them; beyond 15 cm
//! the dipole is exact enough.

use magtrack_core::Rig;
use magtrack_sim::{simulate, ErrorModel, PointResult};

const SEED_DISC: &str =
    "truth_model = { type = \"cylinder\", remanence = \"1.45 T\", diameter = \"0.75 in\", height = \"0.125 in\" }\n";

fn run(config: &str, truth: bool) -> Vec<PointResult> {
    magtrack::plugins::link();
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("configs")
        .join(config);
    let mut text = std::fs::read_to_string(&path).unwrap();
    if truth {
        assert!(text.contains("[simulation]\n"));
        text = text.replacen("[simulation]\n", &format!("[simulation]\n{SEED_DISC}"), 1);
    }
    let mut rig = Rig::parse(&text, &path).unwrap();
    assert_eq!(magtrack_sim::simulation(&rig).truth_model.is_some(), truth);
    rig.section_mut::<magtrack_sim::SimulationConfig>().trials = 3;
    simulate(&rig, &ErrorModel::from_rig(&rig), &|| {}).unwrap()
}

/// RMS error (m) of the converged poses between `from` and `to` m, and how many were refused.
fn bin(points: &[PointResult], from: f64, to: f64) -> (f64, usize) {
    let inside: Vec<&PointResult> = points
        .iter()
        .filter(|p| (from..to).contains(&p.distance))
        .collect();
    let good: Vec<f64> = inside
        .iter()
        .filter(|p| p.status().is_success())
        .map(|p| p.error * p.error)
        .collect();
    (
        (good.iter().sum::<f64>() / good.len() as f64).sqrt(),
        inside.len() - good.len(),
    )
}

#[test]
fn the_dipole_fit_of_the_real_disc_is_limited_by_the_model_inside_15_cm() {
    for (config, sensors) in [("seed-one-sensor.toml", 1), ("seed-two-sensors.toml", 2)] {
        let (dipole, disc) = (run(config, false), run(config, true));
        let (near_dipole, _) = bin(&dipole, 0.05, 0.10);
        let (near_disc, refused) = bin(&disc, 0.05, 0.10);
        let (far_dipole, _) = bin(&dipole, 0.15, 0.20);
        let (far_disc, far_refused) = bin(&disc, 0.15, 0.20);
        eprintln!(
            "{config}: 5-10 cm {near_dipole:e} / {near_disc:e} m ({refused} refused); 15-20 cm {far_dipole:e} / {far_disc:e} m"
        );
        assert!(near_disc > 5.0 * near_dipole, "{config}");
        assert!((far_disc / far_dipole - 1.0).abs() < 0.25, "{config}");
        assert_eq!(far_refused, 0, "{config}");
        if sensors == 2 {
            // The misfit is seen: a share of the nearest frames is refused.
            assert!(refused > 0, "{config}");
        } else {
            // No degree of freedom: nothing can be refused by the fit.
            assert_eq!(refused, 0, "{config}");
        }
    }
}

//! A rig calibration whose solve does not converge is not passed off as one: `calibrate rig`
//! fails (exit 1, with the reason), and a rig that names the file it wrote is refused at load.
//! The solver that cannot converge is one Levenberg-Marquardt step, registered here as a user's
//! solver would be.

use clap::Parser;
use magtrack_core::catalog::PluginKind;
use magtrack_core::{Solver, SolverInstance};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Levenberg-Marquardt stopped after one iteration: no calibration converges with it.
#[derive(Debug, Serialize, Deserialize)]
struct OneStep {}

#[typetag::serde(name = "one-step")]
impl Solver for OneStep {
    fn instance(&self, n: usize, m_max: usize) -> Box<dyn SolverInstance> {
        magtrack_lm::LevenbergMarquardt {
            max_iterations: 1,
            ..Default::default()
        }
        .instance(n, m_max)
    }
}

magtrack_core::register_plugin! {
    kind: PluginKind::Solver,
    name: "one-step",
    summary: "one Levenberg-Marquardt iteration (a solver that cannot converge)",
    keys: &[],
    example: "",
}

/// The peg-board CSV of the rig's simulated truth, as `simulate --emit-calibration-data` writes.
fn pegboard_csv(rig: &magtrack_core::Rig, path: &Path) {
    let errors = magtrack_sim::ErrorModel::from_rig(rig);
    let mut w = csv::Writer::from_path(path).unwrap();
    let mut header = vec!["x".to_string(), "y".into(), "z".into()];
    for s in &rig.sensors {
        header.extend(["bx", "by", "bz"].map(|c| format!("{}_{c}", s.id)));
    }
    w.write_record(&header).unwrap();
    for peg in magtrack_sim::calibration_data::pegboard(rig, &errors, 10, 2, 10.0, 4.0, 2) {
        let mut row: Vec<String> = peg.magnet_position.iter().map(|v| v.to_string()).collect();
        for b in &peg.fields {
            row.extend(b.iter().map(|v| v.to_string()));
        }
        w.write_record(&row).unwrap();
    }
    w.flush().unwrap();
}

#[test]
fn an_unconverged_rig_calibration_fails_and_is_refused_at_load() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let configs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
    let config = configs.join("seed-two-sensors.toml");
    let rig = magtrack::load_rig(Some(&config)).unwrap();
    pegboard_csv(&rig, &d.join("peg.csv"));
    let out = d.join("cal.toml");
    let cli = magtrack::cli::Cli::parse_from([
        "magtrack",
        "calibrate",
        "rig",
        "--config",
        config.to_str().unwrap(),
        "--measurements",
        d.join("peg.csv").to_str().unwrap(),
        "--solver",
        "one-step",
        "--out",
        out.to_str().unwrap(),
    ]);
    let error = magtrack::commands::run(cli).expect_err("an unconverged calibration fails");
    assert_eq!(error.exit_code(), 1, "{error}");
    let message = error.to_string();
    assert!(
        message.contains("did not converge") && message.contains("max_iterations"),
        "{message}"
    );

    let text = std::fs::read_to_string(&config).unwrap()
        + "\n[[calibration]]\ntype = \"rig\"\nfile = \"cal.toml\"\n";
    std::fs::write(d.join("calibrated.toml"), text).unwrap();
    let loaded = magtrack::load_rig(Some(&d.join("calibrated.toml")))
        .err()
        .expect("refused at load")
        .to_string();
    for needle in ["cal.toml", "`converged` = false", "max_iterations"] {
        assert!(loaded.contains(needle), "{needle} in {loaded}");
    }
}

//! `[simulation]` is a section the sim crate registers from outside the core: the core hands it
//! its table, keeps it, and gives it back typed; an absent section is the default.

use magtrack_core::Rig;
use magtrack_sim::{simulation, SimulationConfig};
use std::path::Path;

const RIG: &str = r#"
name = "section"
[[magnets]]
model = { type = "dipole", moment = 1.04 }
[[sensors]]
id = "s"
position = [0, 0, 0]
driver = { type = "simulated" }
"#;

fn parse(text: &str) -> Result<Rig, magtrack_core::InputError> {
    let _ = std::hint::black_box(magtrack_dipole::dipole_field as fn(_, _) -> _);
    let _ = std::hint::black_box(magtrack_lm::LevenbergMarquardt::default());
    magtrack_simulated::link();
    Rig::parse(text, Path::new("section.toml"))
}

#[test]
fn the_simulation_section_is_parsed_kept_and_changed_by_its_owner() {
    let mut rig = parse(&format!(
        "{RIG}\n[simulation]\ntrials = 3\nrate = \"50 Hz\"\n"
    ))
    .unwrap();
    assert_eq!(simulation(&rig).trials, 3);
    assert_eq!(simulation(&rig).rate.si, 50.0);
    rig.section_mut::<SimulationConfig>().trials = 7;
    assert_eq!(rig.section::<SimulationConfig>().trials, 7);
    assert_eq!(rig.to_json()["simulation"]["trials"], 7);
}

#[test]
fn an_absent_section_is_its_default() {
    let rig = parse(RIG).unwrap();
    assert_eq!(simulation(&rig).trials, SimulationConfig::default().trials);
    assert!(simulation(&rig).truth_model.is_none());
}

#[test]
fn a_bad_value_names_the_file_the_key_path_and_the_value() {
    let message = parse(&format!("{RIG}\n[simulation]\ntrials = 0\n"))
        .unwrap_err()
        .to_string();
    assert!(
        message.contains("section.toml")
            && message.contains("simulation.trials")
            && message.contains("value: 0"),
        "{message}"
    );
}

#[test]
fn the_old_workspace_key_says_where_the_tracked_volume_went() {
    let text = format!("{RIG}\n[simulation.workspace]\nmin = [0, 0, 0]\nmax = [1, 1, 1]\n");
    let message = parse(&text).unwrap_err().to_string();
    assert!(
        message.contains("section.toml") && message.contains("moved to `tracking.volume`"),
        "{message}"
    );
}

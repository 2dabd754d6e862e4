//! Calibration stages inside the tracker: what they recover, on simulated data with the errors
//! injected.

mod common;

use magtrack_sim::{simulate, ErrorModel, Report};

fn two_sensor_rig(extra: &str) -> magtrack_core::Rig {
    let text = std::fs::read_to_string(common::root().join("configs/seed-two-sensors.toml"))
        .unwrap()
        .replace("white = \"0 mG\"", "white = \"1 mG\"")
        .replacen("trials = 10", "trials = 2", 1)
        + extra;
    magtrack::plugins::link();
    magtrack_core::Rig::parse(&text, &common::root().join("configs/test.toml")).unwrap()
}

#[test]
fn background_window_recovers_tracking_in_the_earths_field() {
    let mut clean = two_sensor_rig("");
    clean
        .section_mut::<magtrack_sim::SimulationConfig>()
        .trajectory
        .points = 1000;
    let reference =
        Report::from_points(&simulate(&clean, &ErrorModel::from_rig(&clean), &|| {}).unwrap());

    let mut rig = two_sensor_rig("\n[[calibration]]\ntype = \"background\"\nwindow = \"10 s\"\n");
    rig.section_mut::<magtrack_sim::SimulationConfig>()
        .trajectory
        .points = 1000;
    rig.section_mut::<magtrack_sim::SimulationConfig>()
        .background_field = [150e-7, -40e-7, -526e-7].map(magtrack_core::units::FluxDensity::new);
    let report = Report::from_points(&simulate(&rig, &ErrorModel::from_rig(&rig), &|| {}).unwrap());
    let (calibrated, uncalibrated) = (
        report.total.rms_error,
        report.total.rms_error_uncalibrated.unwrap(),
    );
    eprintln!(
        "RMS without background {:.3} mm; with it, subtracted {:.3} mm, not subtracted {:.1} mm",
        reference.total.rms_error * 1e3,
        calibrated * 1e3,
        uncalibrated * 1e3
    );
    // 10 s of 1 mG noise leaves a ~0.03 mG background error: tracking is as good as without one.
    assert!(
        calibrated < 1.2 * reference.total.rms_error,
        "{calibrated} vs {}",
        reference.total.rms_error
    );
    assert!(uncalibrated > 20.0 * calibrated);
}

//! Links every in-tree plugin into the binary. A plugin crate nothing references is not linked and
//! its registrations vanish; naming each one here keeps them, and a test checks the names.

extern crate magtrack_background;
extern crate magtrack_dipole;
extern crate magtrack_ellipsoid;
extern crate magtrack_gauss_newton;
extern crate magtrack_lm;
extern crate magtrack_phidget;
extern crate magtrack_rig_calibration;
extern crate magtrack_serial;
extern crate magtrack_simulated;

/// The plugin names this build must register, by kind.
pub const EXPECTED: &[(magtrack_core::PluginKind, &str)] = &[
    (magtrack_core::PluginKind::FieldModel, "dipole"),
    (magtrack_core::PluginKind::Sensor, "simulated"),
    (magtrack_core::PluginKind::Sensor, "serial"),
    (magtrack_core::PluginKind::Sensor, "phidget"),
    (magtrack_core::PluginKind::Solver, "levenberg-marquardt"),
    (magtrack_core::PluginKind::Solver, "gauss-newton"),
    (magtrack_core::PluginKind::Calibrator, "background"),
    (magtrack_core::PluginKind::Calibrator, "ellipsoid"),
    (magtrack_core::PluginKind::Calibrator, "rig"),
];

/// Forces the linker to keep each plugin crate (their `inventory` registrations live in them).
pub fn link() {
    let _ = std::hint::black_box(magtrack_dipole::dipole_field as fn(_, _) -> _);
    let _ = std::hint::black_box(magtrack_lm::LevenbergMarquardt::default());
    let _ = std::hint::black_box(magtrack_gauss_newton::GaussNewton::default());
    let _ = std::hint::black_box(magtrack_simulated::Simulated::default());
    let _ = std::hint::black_box(magtrack_serial::Serial::new("/dev/ttyACM0", "uT"));
    let _ = std::hint::black_box(magtrack_phidget::Phidget::default());
    let _ = std::hint::black_box(magtrack_background::Background::default());
    let _ = std::hint::black_box(magtrack_ellipsoid::Ellipsoid::new("cal.toml"));
    let _ = std::hint::black_box(magtrack_rig_calibration::RigCalibrationStage::new(""));
}

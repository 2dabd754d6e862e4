//! Links every in-tree plugin into the binary. A plugin crate nothing references is not linked and
//! its registrations vanish. The one list below names each plugin crate with the names it
//! registers; `link()`, [`CRATES`] and [`EXPECTED`] all derive from it, and tests check the names
//! against the catalog and the crates against `plugins/`. Adding an in-tree plugin: its Cargo
//! dependency, a `pub fn link() {}` anchor in the crate, and one line here.

use magtrack_core::PluginKind;

/// From `crate: Kind "name", ...;` lines: the `extern crate`s, [`CRATES`], [`EXPECTED`] and
/// `link()`.
macro_rules! in_tree_plugins {
    ($($krate:ident: $($kind:ident $name:literal),+;)+) => {
        $(extern crate $krate;)+

        /// The in-tree plugin crates this build links (Rust names, `_` for `-`).
        pub const CRATES: &[&str] = &[$(stringify!($krate)),+];

        /// The plugin names this build must register, by kind.
        pub const EXPECTED: &[(PluginKind, &str)] = &[$($((PluginKind::$kind, $name)),+),+];

        /// Forces the linker to keep each plugin crate (their `inventory` registrations live in
        /// them): each crate's `link` anchor is referenced by address.
        pub fn link() {
            $(let _ = std::hint::black_box($krate::link as fn());)+
        }
    };
}

in_tree_plugins! {
    magtrack_dipole: FieldModel "dipole";
    magtrack_cylinder: FieldModel "cylinder";
    magtrack_ring: FieldModel "ring";
    magtrack_simulated: Sensor "simulated";
    magtrack_serial: Sensor "serial";
    magtrack_phidget: Sensor "phidget";
    magtrack_lm: Solver "levenberg-marquardt";
    magtrack_gauss_newton: Solver "gauss-newton";
    magtrack_background: Calibrator "background";
    magtrack_ellipsoid: Calibrator "ellipsoid";
    magtrack_rig_calibration: Calibrator "rig";
    magtrack_ekf: Estimator "ekf";
    magtrack_ukf: Estimator "ukf";
}

/// The plugins the engine crates register themselves (not plugin crates under `plugins/`).
pub const BUILT_IN: &[(PluginKind, &str)] = &[(PluginKind::Estimator, "frame-by-frame")];

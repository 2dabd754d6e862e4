//! What the design tests share: the rigs in `configs/`, with the plugins they name linked.
#![allow(dead_code)] // each test file uses its own part

use magtrack_core::Rig;
use std::path::{Path, PathBuf};

/// Links the plugins the rigs in `configs/` use (the dipole, the simulated driver, LM).
pub fn link_plugins() {
    magtrack_dipole::link();
    magtrack_simulated::link();
    magtrack_lm::link();
}

/// The path of `configs/<name>`.
pub fn config(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs")
        .join(name)
}

/// The rig `configs/<name>`, loaded (plugins linked first).
pub fn rig(name: &str) -> Rig {
    link_plugins();
    Rig::load(&config(name)).unwrap_or_else(|e| panic!("{e}"))
}

//! Links every in-tree plugin into the binary. A plugin crate nothing references is not linked and
//! its registrations vanish. `build.rs` takes the plugin crates from this crate's dependencies
//! (those under `plugins/`) and generates [`CRATES`] and `link()`; tests check that each linked
//! crate registers a plugin and that every crate under `plugins/` is linked. Adding an in-tree
//! plugin: its crate (with a `pub fn link() {}` anchor) and its dependency line in
//! `crates/magtrack/Cargo.toml`.

include!(concat!(env!("OUT_DIR"), "/plugins.rs"));

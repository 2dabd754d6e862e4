//! The magtrack workspace's own package: it owns the cross-crate tests in `tests/` and the
//! criterion benches in `benches/`. The Rust examples of the README and of the `docs/` pages are
//! compiled and run as its doc tests.
#![doc = include_str!("../README.md")]

/// `docs/plugins.md`: a custom field model, a ring magnet as its own crate, a custom solver.
#[doc = include_str!("../docs/plugins.md")]
mod docs_plugins {}

#![warn(missing_docs)]
//! Nothing to call: this crate exists for its `Cargo.toml`, which declares the features that the
//! tests' dev-dependencies turn on, so that the CLI built alone and the workspace's tests share one
//! build of every dependency.

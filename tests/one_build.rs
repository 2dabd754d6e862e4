//! The README's two commands share one build: every dependency the CLI's build
//! (`cargo build --release --workspace --bin magtrack`) compiles, it compiles with the features the
//! tests' build (`cargo test --release --workspace`) gives it, so the second reuses the first.
//!
//! `cargo tree` resolves features as a build does: without dev-dependencies (`-e normal,build`) as
//! the CLI's build, with them as the tests' build. A crate whose features differ between the two is
//! compiled twice, and with it every crate above it; `crates/build-features` declares what the
//! dev-dependencies add.

use std::collections::BTreeSet;
use std::process::Command;

/// The (package, features) pairs `cargo tree` lists for the workspace with these edge kinds; with
/// `cli_only`, only those under the `magtrack` package, the CLI.
fn resolved_features(edges: &str, cli_only: bool) -> BTreeSet<(String, String)> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let output = Command::new(cargo)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([
            "tree",
            "--workspace",
            "--frozen",
            "--no-dedupe",
            "--prefix",
            "depth",
            "-e",
            edges,
        ])
        // The trailing `|` keeps cargo's "(*)" and "(proc-macro)" marks out of the features.
        .args(["-f", "{p}|{f}|"])
        .output()
        .expect("cargo tree runs");
    assert!(
        output.status.success(),
        "cargo tree -e {edges} failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let mut in_cli = false;
    String::from_utf8(output.stdout)
        .expect("cargo tree prints UTF-8")
        .lines()
        .filter_map(|line| {
            let (depth, rest) = line.split_at(line.find(|c: char| !c.is_ascii_digit())?);
            if depth == "0" {
                in_cli = rest.starts_with("magtrack v");
            }
            let mut fields = rest.split('|');
            let pair = (fields.next()?.trim().to_owned(), fields.next()?.to_owned());
            (in_cli || !cli_only).then_some(pair)
        })
        .collect()
}

#[test]
fn the_cli_build_compiles_every_dependency_as_the_test_build_does() {
    let cli = resolved_features("normal,build", true);
    let tests = resolved_features("normal,build,dev", false);
    assert!(
        cli.len() > 100,
        "cargo tree listed only {} packages",
        cli.len()
    );
    let built_twice: Vec<_> = cli.difference(&tests).collect();
    assert!(
        built_twice.is_empty(),
        "the CLI's build compiles these with features the tests' build does not use, so the \
         second README command rebuilds them and everything above them; declare the tests' \
         features in crates/build-features/Cargo.toml:\n{built_twice:#?}"
    );
}

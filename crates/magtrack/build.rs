//! Generates the plugin linking (`$OUT_DIR/plugins.rs`, included by `src/plugins.rs`) from this
//! crate's manifest: every `[dependencies]` entry whose path is a directory under the
//! workspace's `plugins/` is a plugin crate, so adding one is that one dependency line.

use std::fs;
use std::path::{Path, PathBuf};

fn read_manifest(path: &Path) -> toml::Table {
    let text =
        fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    toml::from_str(&text).unwrap_or_else(|e| panic!("parsing {}: {e}", path.display()))
}

/// The dependency's directory: its own `path`, or the workspace's entry for it
/// (`name.workspace = true`).
fn dependency_dir(
    name: &str,
    spec: &toml::Value,
    crate_dir: &Path,
    workspace: &toml::Table,
    workspace_dir: &Path,
) -> Option<PathBuf> {
    let spec = spec.as_table()?;
    if let Some(path) = spec.get("path").and_then(|p| p.as_str()) {
        return Some(crate_dir.join(path));
    }
    if spec.get("workspace").and_then(|w| w.as_bool()) == Some(true) {
        let path = workspace
            .get("workspace")?
            .get("dependencies")?
            .get(name)?
            .get("path")?
            .as_str()?;
        return Some(workspace_dir.join(path));
    }
    None
}

fn main() {
    let crate_dir = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap());
    let workspace_dir = crate_dir.join("../..");
    let manifest_path = crate_dir.join("Cargo.toml");
    let workspace_path = workspace_dir.join("Cargo.toml");
    println!("cargo::rerun-if-changed={}", manifest_path.display());
    println!("cargo::rerun-if-changed={}", workspace_path.display());

    let manifest = read_manifest(&manifest_path);
    let workspace = read_manifest(&workspace_path);
    let plugins_dir = workspace_dir.join("plugins").canonicalize().unwrap();
    let mut plugins: Vec<String> = Vec::new();
    if let Some(dependencies) = manifest.get("dependencies").and_then(|d| d.as_table()) {
        for (name, spec) in dependencies {
            let Some(dir) = dependency_dir(name, spec, &crate_dir, &workspace, &workspace_dir)
            else {
                continue;
            };
            let dir = dir
                .canonicalize()
                .unwrap_or_else(|e| panic!("dependency `{name}`: {}: {e}", dir.display()));
            if dir.parent() == Some(plugins_dir.as_path()) {
                plugins.push(name.clone());
            }
        }
    }
    plugins.sort();

    let mut out = String::from(
        "/// The plugin crates this build links (their Cargo names).\n\
         pub const CRATES: &[&str] = &[\n",
    );
    for name in &plugins {
        out += &format!("    {name:?},\n");
    }
    out += "];\n\n\
            /// Forces the linker to keep each plugin crate (their `inventory` registrations live\n\
            /// in them): each crate's `link` anchor is referenced by address.\n\
            pub fn link() {\n";
    for name in &plugins {
        let rust_name = name.replace('-', "_");
        out += &format!("    let _ = std::hint::black_box({rust_name}::link as fn());\n");
    }
    out += "}\n";
    let out_path = PathBuf::from(std::env::var("OUT_DIR").unwrap()).join("plugins.rs");
    fs::write(&out_path, out).unwrap_or_else(|e| panic!("writing {}: {e}", out_path.display()));
}

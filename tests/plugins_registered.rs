//! Every plugin crate under `plugins/` is linked into the binary, registers in the catalog, and
//! the catalog and typetag know the same names. No hand list: the linked crates come from
//! `crates/magtrack`'s dependencies (its build script), the names from the registrations.

use magtrack_core::{catalog, PluginKind};

const KINDS: [PluginKind; 6] = [
    PluginKind::FieldModel,
    PluginKind::Sensor,
    PluginKind::Solver,
    PluginKind::Calibrator,
    PluginKind::Estimator,
    PluginKind::Sink,
];

#[test]
fn every_linked_plugin_crate_registers_a_plugin() {
    magtrack::plugins::link();
    for package in magtrack::plugins::CRATES {
        assert!(
            !catalog::registered_by(package).is_empty(),
            "plugin crate `{package}` is linked but registers nothing (no `register_plugin!`, \
             or its `link` anchor is not referenced); registered: {:?}",
            catalog::plugins()
                .iter()
                .map(|p| (p.package, p.name))
                .collect::<Vec<_>>()
        );
    }
    for kind in KINDS {
        assert!(
            !catalog::names(kind).is_empty(),
            "no {} plugin registered",
            kind.name()
        );
    }
    // The check can fail: a package that registered nothing has no entries.
    assert!(catalog::registered_by("no-such-package").is_empty());
    assert!(!catalog::registered_by("magtrack-dipole").is_empty());
}

/// Package names of the crates under `plugins/`.
fn plugin_crates_in_the_tree() -> Vec<String> {
    let plugins_dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("plugins");
    let mut names: Vec<String> = std::fs::read_dir(plugins_dir)
        .unwrap()
        .map(|entry| {
            let manifest = entry.unwrap().path().join("Cargo.toml");
            let text = std::fs::read_to_string(&manifest).unwrap();
            let manifest: toml::Table = toml::from_str(&text).unwrap();
            manifest["package"]["name"].as_str().unwrap().to_string()
        })
        .collect();
    names.sort();
    names
}

#[test]
fn every_plugin_crate_in_the_tree_is_linked() {
    let mut linked: Vec<String> = magtrack::plugins::CRATES
        .iter()
        .map(|c| c.to_string())
        .collect();
    linked.sort();
    let in_tree = plugin_crates_in_the_tree();
    assert_eq!(
        in_tree, linked,
        "the crates under plugins/ and the plugin dependencies of crates/magtrack differ"
    );
    // The comparison can fail: a crate missing from the linked ones is seen.
    assert!(in_tree.contains(&"magtrack-dipole".to_string()));
    assert_ne!(in_tree, linked[1..].to_vec());
}

/// The names typetag knows for one kind: those its error for an unknown name lists ("unknown
/// variant `x`, expected one of `a`, `b`").
fn typetag_names(kind: PluginKind) -> Vec<String> {
    let text = "type = \"no-such-plugin\"";
    let error = match kind {
        PluginKind::Solver => toml::from_str::<Box<dyn magtrack_core::Solver>>(text).err(),
        PluginKind::Sensor => toml::from_str::<Box<dyn magtrack_core::Sensor>>(text).err(),
        PluginKind::FieldModel => toml::from_str::<Box<dyn magtrack_core::FieldModel>>(text).err(),
        PluginKind::Calibrator => toml::from_str::<Box<dyn magtrack_core::Calibrator>>(text).err(),
        PluginKind::Estimator => {
            toml::from_str::<Box<dyn magtrack_tracker::EstimatorConfig>>(text).err()
        }
        PluginKind::Sink => toml::from_str::<Box<dyn magtrack_core::sink::SinkConfig>>(text).err(),
    }
    .expect("an unknown name is an error")
    .to_string();
    let (_, expected) = error
        .split_once("expected")
        .unwrap_or_else(|| panic!("no list of names in `{error}`"));
    let mut names: Vec<String> = expected
        .split('`')
        .skip(1)
        .step_by(2)
        .map(str::to_string)
        .collect();
    names.sort();
    names
}

#[test]
fn catalog_names_match_typetag_names() {
    // A catalog entry typetag does not know lists a plugin users cannot load; a typetag name
    // without an entry is a plugin `magtrack plugins` and the kits do not see.
    magtrack::plugins::link();
    for kind in KINDS {
        let mut catalog_names: Vec<String> =
            catalog::names(kind).iter().map(|n| n.to_string()).collect();
        catalog_names.sort();
        // The core's stand-in for a driver whose crate a program did not link is no plugin a
        // user picks.
        let typetag_names: Vec<String> = typetag_names(kind)
            .into_iter()
            .filter(|n| n != magtrack_core::in_tree::UNLINKED_DRIVER)
            .collect();
        assert_eq!(
            catalog_names,
            typetag_names,
            "{}: the catalog's names and typetag's differ",
            kind.name()
        );
    }
    // The check can fail: the list is read, and a name nobody registered is not on it.
    let solvers = typetag_names(PluginKind::Solver);
    assert!(
        solvers.contains(&"levenberg-marquardt".to_string()),
        "{solvers:?}"
    );
    assert!(!solvers.contains(&"no-such-plugin".to_string()));
}

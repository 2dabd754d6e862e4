//! Every in-tree plugin is linked into the binary and registered under its stable name.

use magtrack_core::{catalog, PluginKind};

#[test]
fn every_expected_plugin_is_registered() {
    magtrack::plugins::link();
    for (kind, name) in magtrack::plugins::EXPECTED
        .iter()
        .chain(magtrack::plugins::BUILT_IN)
    {
        assert!(
            catalog::names(*kind).contains(name),
            "{} plugin `{name}` is not registered; registered: {:?}",
            kind.name(),
            catalog::plugins()
                .iter()
                .map(|p| p.name)
                .collect::<Vec<_>>()
        );
    }
    // And nothing else: every registered name of every kind is on the list, and every kind has one.
    for kind in [
        PluginKind::FieldModel,
        PluginKind::Sensor,
        PluginKind::Solver,
        PluginKind::Calibrator,
        PluginKind::Estimator,
    ] {
        let expected: Vec<&str> = magtrack::plugins::EXPECTED
            .iter()
            .chain(magtrack::plugins::BUILT_IN)
            .filter(|(k, _)| *k == kind)
            .map(|(_, name)| *name)
            .collect();
        assert!(!expected.is_empty(), "no {} plugin expected", kind.name());
        for name in catalog::names(kind) {
            assert!(
                expected.contains(&name),
                "{} plugin `{name}` is registered but not in magtrack::plugins' list",
                kind.name()
            );
        }
    }
    // The check can fail: a name nobody registered is not in the catalog.
    assert!(!catalog::names(PluginKind::Sensor).contains(&"no-such-driver"));
}

/// Package names of the crates under `plugins/`, as Rust names (`_` for `-`).
fn plugin_crates_in_the_tree() -> Vec<String> {
    let plugins_dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("plugins");
    let mut names: Vec<String> = std::fs::read_dir(plugins_dir)
        .unwrap()
        .map(|entry| {
            let manifest = entry.unwrap().path().join("Cargo.toml");
            let text = std::fs::read_to_string(&manifest).unwrap();
            let manifest: toml::Table = toml::from_str(&text).unwrap();
            manifest["package"]["name"]
                .as_str()
                .unwrap()
                .replace('-', "_")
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
        "the crates under plugins/ and magtrack::plugins' list differ"
    );
    // The comparison can fail: a crate missing from the list is seen.
    assert!(in_tree.contains(&"magtrack_dipole".to_string()));
    assert_ne!(in_tree, linked[1..].to_vec());
}

#[test]
fn catalog_names_match_typetag_names() {
    // A catalog entry whose name typetag does not know would list a plugin users cannot load.
    magtrack::plugins::link();
    for plugin in catalog::plugins() {
        let text = format!("type = \"{}\"", plugin.name);
        // Most plugins need keys besides `type`: an error is fine, as long as the name is known.
        let error = match plugin.kind {
            magtrack_core::PluginKind::Solver => {
                toml::from_str::<Box<dyn magtrack_core::Solver>>(&text).err()
            }
            magtrack_core::PluginKind::Sensor => {
                toml::from_str::<Box<dyn magtrack_core::Sensor>>(&text).err()
            }
            magtrack_core::PluginKind::FieldModel => {
                toml::from_str::<Box<dyn magtrack_core::FieldModel>>(&text).err()
            }
            magtrack_core::PluginKind::Calibrator => {
                toml::from_str::<Box<dyn magtrack_core::Calibrator>>(&text).err()
            }
            magtrack_core::PluginKind::Estimator => {
                toml::from_str::<Box<dyn magtrack_tracker::EstimatorConfig>>(&text).err()
            }
        };
        let known = !error.is_some_and(|e| e.to_string().contains("unknown variant"));
        assert!(
            known,
            "catalog lists `{}` but typetag does not know it",
            plugin.name
        );
    }
    // The check itself can fail: a name nobody registered is unknown.
    let error =
        toml::from_str::<Box<dyn magtrack_core::Sensor>>("type = \"no-such-driver\"").unwrap_err();
    assert!(error.to_string().contains("unknown variant"), "{error}");
}

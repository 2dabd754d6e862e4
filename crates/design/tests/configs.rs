//! docs/design.md's table of the best rigs `magtrack design --optimize` found
//! (configs/design-*.toml) beside the seed study's one- and two-sensor rigs, held to what the map
//! computes: every rig's covered fractions at 5 mm and 2 mm, 5-DOF (position and axis; the seed
//! rigs, which estimate the position alone, are mapped with the axis estimated too), on the page's
//! grid (2 cm cells, the worst of the nominal axis and 26 more). A row's figures printed on the page must read
//! as the computed ones rounded to the page's decimals.

mod common;

use common::{config, link_plugins};
use magtrack_core::rig::EstimatedState;
use magtrack_core::Rig;
use magtrack_design::{map, MapOptions};
use magtrack_fixtures::readme::{self, table};

/// docs/design.md's grid for the table.
const OPTIONS: MapOptions = MapOptions {
    spacing: 0.02,
    directions: 26,
};

fn percent(value: f64) -> String {
    format!("{:.1} %", value * 100.0)
}

#[test]
fn the_table_of_designed_rigs_is_what_their_maps_cover() {
    link_plugins();
    let page = readme::docs("design.md");
    let rows = table(&page, "| rig (5-DOF)");
    assert_eq!(rows[0][4], "covered at 5 mm");
    assert_eq!(rows[0][5], "covered at 2 mm");
    let mut computed = String::new();
    let mut wrong = Vec::new();
    let mut designed = 0;
    for row in &rows[1..] {
        let name = row[0].trim_matches('`');
        let path = config(&format!("{name}.toml"));
        let mut rig = Rig::load(&path).unwrap_or_else(|e| panic!("{e}"));
        let text = std::fs::read_to_string(&path).unwrap();
        if name.starts_with("design-") {
            designed += 1;
            // Each says how it was found, and the page's count and mount are the file's.
            assert!(
                text.starts_with("# Found by `magtrack design --optimize"),
                "{name}"
            );
            let comment: Vec<&str> = text
                .lines()
                .take_while(|l| l.starts_with("# "))
                .map(|l| &l[2..])
                .collect();
            let comment = comment.join(" ");
            assert!(
                comment.contains(&format!("--sensors {} --mount {}", row[3], row[2])),
                "{name}: {comment}"
            );
        }
        assert_eq!(rig.sensors.len().to_string(), row[3], "{name}");
        if !rig.magnets[0].estimate.contains(&EstimatedState::Direction) {
            rig.magnets[0].estimate.push(EstimatedState::Direction);
        }
        let m = map(&rig, &OPTIONS).unwrap();
        assert!(m.direction_estimated());
        let (five, two) = (m.covered_fraction(0.005), m.covered_fraction(0.002));
        computed += &format!("{name}: {} | {}\n", percent(five), percent(two));
        if row[4] != percent(five) || row[5] != percent(two) {
            wrong.push(name.to_string());
        }
    }
    assert!(
        wrong.is_empty(),
        "docs/design.md rows {wrong:?} differ; computed:\n{computed}"
    );
    assert!(designed >= 12, "{designed} designed rigs in the table");
    // Every designed rig in configs/ is in the table.
    for entry in std::fs::read_dir(config("")).unwrap() {
        let name = entry.unwrap().file_name().into_string().unwrap();
        if let Some(stem) = name
            .strip_prefix("design-")
            .and_then(|s| s.strip_suffix(".toml"))
        {
            assert!(
                rows.iter().any(|r| r[0] == format!("`design-{stem}`")),
                "{name} is not in the docs/design.md table"
            );
        }
    }
}

/// The residuals of docs/design.md's example: 0.5 mm, 0.2 deg, 0.2 %.
const RESIDUALS: magtrack_design::Residuals = magtrack_design::Residuals {
    mount_position: 5e-4,
    mount_rotation: 0.2 * std::f64::consts::PI / 180.0,
    scale: 0.002,
};

#[test]
fn the_table_with_calibration_residuals_is_what_the_maps_cover() {
    link_plugins();
    let page = readme::docs("design.md");
    let rows = table(&page, "| rig (5-DOF, residuals folded in)");
    assert_eq!(rows[0][1], "covered at 5 mm");
    assert_eq!(rows[0][3], "covered at 2 mm");
    let mut computed = String::new();
    let mut wrong = Vec::new();
    for row in &rows[1..] {
        let name = row[0].trim_matches('`');
        let rig = Rig::load(&config(&format!("{name}.toml"))).unwrap();
        let tracker = magtrack_tracker::Tracker::new(&rig);
        let plain = map(&rig, &OPTIONS).unwrap();
        let folded =
            magtrack_design::map_with_residuals(&rig, tracker.sensors(), &OPTIONS, &RESIDUALS)
                .unwrap();
        let cells = [
            percent(folded.covered_fraction(0.005)),
            percent(plain.covered_fraction(0.005)),
            percent(folded.covered_fraction(0.002)),
            percent(plain.covered_fraction(0.002)),
        ];
        computed += &format!("| `{name}` | {} |\n", cells.join(" | "));
        if row[1..] != cells {
            wrong.push(name.to_string());
        }
        // Residuals only cost coverage.
        assert!(folded.covered_fraction(0.002) <= plain.covered_fraction(0.002));
    }
    assert!(
        wrong.is_empty(),
        "docs/design.md rows {wrong:?} differ; computed:\n{computed}"
    );
}

#[test]
fn the_validation_table_is_what_the_tracker_does() {
    use magtrack_design::validate::{validate, Reason, ValidateOptions};
    link_plugins();
    let page = readme::docs("design.md");
    let rows = table(&page, "| rig (validation)");
    let mut computed = String::new();
    let mut wrong = Vec::new();
    for row in &rows[1..] {
        let name = row[0].trim_matches('`');
        let rig = Rig::load(&config(&format!("{name}.toml"))).unwrap();
        let checks = validate(&rig, &ValidateOptions::default()).unwrap();
        let departing: Vec<_> = checks.iter().filter(|c| c.departs).collect();
        let (lo, hi) = checks.iter().fold((f64::INFINITY, 0f64), |(lo, hi), c| {
            (lo.min(c.ratio), hi.max(c.ratio))
        });
        let mut reasons: Vec<&str> = Vec::new();
        for r in [
            Reason::LocalMinima,
            Reason::ModelBias,
            Reason::NearSingular,
            Reason::Quantisation,
        ] {
            if departing.iter().any(|c| c.reasons.contains(&r)) {
                reasons.push(match r {
                    Reason::LocalMinima => "local minima",
                    Reason::ModelBias => "model bias",
                    Reason::NearSingular => "near-singular",
                    Reason::Quantisation => "quantisation",
                });
            }
        }
        if departing.iter().any(|c| c.reasons.is_empty()) {
            reasons.push("not found");
        }
        let cells = [
            checks.len().to_string(),
            departing.len().to_string(),
            format!("{lo:.2} to {hi:.2}"),
            if reasons.is_empty() {
                "-".to_string()
            } else {
                reasons.join(", ")
            },
        ];
        computed += &format!("| `{name}` | {} |\n", cells.join(" | "));
        if row[1..] != cells {
            wrong.push(name.to_string());
        }
    }
    assert!(
        wrong.is_empty(),
        "docs/design.md rows {wrong:?} differ; computed:\n{computed}"
    );
}

//! `magtrack design`: where the rig can track its first magnet to a target, by the Cramér-Rao
//! bound over a grid of its workspace.

use super::calibrate::argument;
use crate::error::{CliError, InputError, Result};
use crate::output::output_dir;
use magtrack_core::units::Dimension;
use magtrack_core::Invalid;
use magtrack_design::{map, BoundMap, MapOptions, Percentiles, Summary};
use std::io::Write;
use std::path::Path;
use std::time::Instant;

/// How many of the worst points the summary lists.
const WORST: usize = 10;

pub fn run(
    config: Option<&Path>,
    out: Option<&Path>,
    target: &str,
    angle_target: &str,
    grid: &str,
    directions: usize,
) -> Result<()> {
    let rig = crate::load_rig(config)?;
    let target = positive("target", target, Dimension::Length)?;
    let angle_target = positive("angle-target", angle_target, Dimension::Angle)?;
    let spacing = positive("grid", grid, Dimension::Length)?;
    if directions == 0 {
        return Err(InputError::Value {
            file: "--directions".into(),
            invalid: Invalid::new("directions", 0, "must be at least 1"),
        }
        .into());
    }
    let options = MapOptions {
        spacing,
        directions,
    };
    let started = Instant::now();
    let bound = map(&rig, &options).map_err(|invalid| {
        let file = match invalid.key.as_str() {
            "grid" => "--grid".into(),
            "directions" => "--directions".into(),
            _ => rig.source.clone(),
        };
        CliError::from(InputError::Value { file, invalid })
    })?;
    let elapsed = started.elapsed().as_secs_f64();
    let summary = bound.summary(target, angle_target, WORST);
    let dir = output_dir(out, "design", &rig.name)?;
    write_grid(&dir.join("grid.csv"), &bound)?;
    plot_slice(&dir.join("slice.svg"), &rig.name, &bound, target)?;
    let states = states(&bound);
    let json = serde_json::json!({
        "rig": rig.name,
        "magnet": rig.magnets[0].id,
        "estimated": states,
        "units": "m, rad; null where the bound is singular (the states are not determined)",
        "summary": summary,
    });
    let text = serde_json::to_string_pretty(&json).map_err(CliError::runtime)?;
    let path = dir.join("summary.json");
    std::fs::write(&path, text + "\n").map_err(|e| InputError::io(&path, e))?;
    report(&rig.name, &states, &summary, elapsed);
    if rig.magnets.len() > 1 {
        println!(
            "note: the map is of the first magnet ({}) alone; the other {} are not in its problem",
            rig.magnets[0].id,
            rig.magnets.len() - 1
        );
    }
    println!("wrote {}", dir.display());
    Ok(())
}

/// A quantity option that must be positive.
fn positive(flag: &str, text: &str, dimension: Dimension) -> Result<f64> {
    let value = argument(flag, text, dimension)?;
    if value > 0.0 {
        Ok(value)
    } else {
        Err(InputError::Value {
            file: format!("--{flag}").into(),
            invalid: Invalid::new(flag, text, "must be positive"),
        }
        .into())
    }
}

fn states(bound: &BoundMap) -> Vec<&'static str> {
    let layout = bound.layout;
    let mut states = vec!["position"];
    if layout.magnet(0).direction {
        states.push("direction");
    }
    if layout.magnet(0).strength {
        states.push("strength");
    }
    if layout.background {
        states.push("background");
    }
    states
}

/// The middle z layer of the map as a heat map (SVG, PNG beside it).
fn plot_slice(path: &Path, rig: &str, bound: &BoundMap, target: f64) -> Result<()> {
    let [nx, ny, nz] = bound.counts;
    let layer = &bound.points[(nz / 2) * nx * ny..(nz / 2 + 1) * nx * ny];
    let cells: Vec<([f64; 2], f64)> = layer
        .iter()
        .map(|p| ([p.position[0], p.position[1]], p.sigma_position))
        .collect();
    let z = layer[0].position[2];
    crate::plot::bound_slice(
        path,
        &format!("{rig}: position sigma (CRLB) at z = {:.1} cm", z * 1e2),
        &cells,
        [bound.steps[0], bound.steps[1]],
        target,
    )
}

fn write_grid(path: &Path, bound: &BoundMap) -> Result<()> {
    let file = std::fs::File::create(path).map_err(|e| InputError::io(path, e))?;
    let mut w = std::io::BufWriter::new(file);
    let direction = bound.direction_estimated();
    let io = |e| CliError::from(InputError::io(path, e));
    if direction {
        writeln!(w, "x,y,z,sigma_position,sigma_direction").map_err(io)?;
    } else {
        writeln!(w, "x,y,z,sigma_position").map_err(io)?;
    }
    for p in &bound.points {
        let [x, y, z] = p.position;
        write!(w, "{x:e},{y:e},{z:e},{:e}", p.sigma_position).map_err(io)?;
        if let Some(d) = p.sigma_direction {
            write!(w, ",{d:e}").map_err(io)?;
        }
        writeln!(w).map_err(io)?;
    }
    w.flush().map_err(io)
}

fn millimetres(p: &Percentiles) -> String {
    format!(
        "median {:.2} mm, 90 % {:.2} mm, 99 % {:.2} mm, max {:.2} mm",
        p.p50 * 1e3,
        p.p90 * 1e3,
        p.p99 * 1e3,
        p.max * 1e3
    )
}

fn report(rig: &str, states: &[&str], s: &Summary, seconds: f64) {
    println!(
        "rig {rig}: Cramér-Rao bound of {} over {} x {} x {} = {} points ({:.1} x {:.1} x {:.1} mm cells){} in {seconds:.2} s",
        states.join(" + "),
        s.counts[0],
        s.counts[1],
        s.counts[2],
        s.points,
        s.steps[0] * 1e3,
        s.steps[1] * 1e3,
        s.steps[2] * 1e3,
        if s.direction_estimated {
            format!(", worst of {} magnet directions", s.directions)
        } else {
            String::new()
        },
    );
    println!(
        "position sigma <= {:.2} mm: {:.1} % of the workspace",
        s.target * 1e3,
        s.covered_fraction * 100.0
    );
    if let (Some(t), Some(f)) = (s.angle_target, s.angle_covered_fraction) {
        println!(
            "direction sigma <= {:.2} deg: {:.1} % of the workspace",
            t.to_degrees(),
            f * 100.0
        );
    }
    println!("position sigma: {}", millimetres(&s.sigma_position));
    if let Some(d) = &s.sigma_direction {
        println!(
            "direction sigma: median {:.3} deg, 90 % {:.3} deg, 99 % {:.3} deg, max {:.3} deg",
            d.p50.to_degrees(),
            d.p90.to_degrees(),
            d.p99.to_degrees(),
            d.max.to_degrees()
        );
    }
    if s.singular > 0 {
        println!("singular (not determined): {} points", s.singular);
    }
    if let Some(w) = s.worst.first() {
        println!(
            "worst point: ({:.1}, {:.1}, {:.1}) cm, position sigma {:.2} mm",
            w.position[0] * 1e2,
            w.position[1] * 1e2,
            w.position[2] * 1e2,
            w.sigma_position * 1e3
        );
    }
}

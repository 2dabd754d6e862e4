//! `magtrack field`: the field of the rig's magnets (at their nominal poses) at given points.

use crate::csv_io::{finite, Table};
use crate::error::{CliError, Result};
use crate::output::csv_writer;
use nalgebra::Vector3;
use std::path::Path;

pub fn run(config: Option<&Path>, points: &Path, out: Option<&Path>) -> Result<()> {
    crate::paths::refuse_output_over_input(
        out,
        &[("--points", Some(points)), ("--config", config)],
    )?;
    let rig = crate::load_rig(config)?;
    let mut table = Table::open(points, &["x", "y", "z"])?;
    let mut writer = csv_writer(out)?;
    writer
        .write_record(["x", "y", "z", "bx", "by", "bz"])
        .map_err(CliError::runtime)?;
    let magnets: Vec<_> = rig
        .magnets
        .iter()
        .map(|m| (m.model.as_ref(), m.state_at(m.position)))
        .collect();
    let mut write_error = None;
    let bad = table.for_each(|_, fields| {
        let p: Vec<f64> = ["x", "y", "z"]
            .iter()
            .zip(fields)
            .map(|(name, text)| finite(name, text))
            .collect::<std::result::Result<_, _>>()?;
        let point = Vector3::new(p[0], p[1], p[2]);
        let b: Vector3<f64> = magnets
            .iter()
            .map(|(model, state)| model.field(state, &point))
            .sum();
        if !b.iter().all(|v| v.is_finite()) {
            return Err("field is not finite at this point (on the magnet?)".into());
        }
        // The shortest decimal that reads back to the same value ("0.0", "0.3", "2.6e-5"), as the
        // poses CSV writes them; `{:e}` wrote "0e0" and "3e-1".
        let row = [p[0], p[1], p[2], b.x, b.y, b.z].map(|v| format!("{v:?}"));
        if let Err(e) = writer.write_record(&row) {
            write_error.get_or_insert(e);
        }
        Ok(())
    });
    writer.flush().map_err(CliError::runtime)?;
    if let Some(e) = write_error {
        return Err(CliError::runtime(e));
    }
    super::track::report_bad_rows(points, &bad)
}

#![warn(missing_docs)]
//! The Python package `magtrack`: its native module `magtrack._native`, built by maturin
//! (`bash tests/setup.sh` installs it into `.venv`). Readings and results are numpy arrays in SI
//! units, times int64 nanoseconds; a bad input raises `magtrack.InputError` with the message the
//! CLI prints (the file, the key path, the bad value). Long calls release the GIL.

mod analysis;
mod arrays;
mod calibration;
mod errors;
mod poses;
mod python_model;
mod rig;
mod session;

use pyo3::prelude::*;

/// Links every plugin a rig in `configs/` names (the field models, solvers, estimators,
/// calibration stages, the drivers, the simulated one among them) and the simulator's section.
fn link() {
    magtrack_embed::link();
    magtrack_simulated::link();
}

#[pymodule]
#[pyo3(name = "_native")]
fn native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    link();
    m.add("InputError", m.py().get_type::<errors::InputError>())?;
    m.add_class::<rig::PyRig>()?;
    m.add_class::<session::PySession>()?;
    m.add_function(wrap_pyfunction!(session::track, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::bound, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::simulate, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::design_map, m)?)?;
    m.add_function(wrap_pyfunction!(calibration::calibrate_rig, m)?)?;
    m.add_function(wrap_pyfunction!(python_model::register_field_model, m)?)?;
    m.add(
        "POSE_COLUMNS",
        magtrack_core::Pose::numeric_columns().collect::<Vec<_>>(),
    )?;
    Ok(())
}

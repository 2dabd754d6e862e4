//! `magtrack.calibrate_rig`: a rig calibrated from rows recorded at known poses, as
//! `magtrack calibrate rig` does it.

use crate::arrays::{times_ns, vectors};
use crate::errors::input_error;
use crate::rig::PyRig;
use magtrack_rig_calibration::{
    calibrate_loaded_rig, seed_solver, CalibrationOptions, Dwell, ParamGroup, PegMeasurement,
};
use numpy::{AllowTypeChange, PyArrayLike3, PyUntypedArrayMethods};
use pyo3::prelude::*;
use std::path::{Path, PathBuf};

/// Calibrates `rig` from rows at known poses: `positions` (n, 3) the magnet holder's point, m;
/// `readings` (n, sensors, 3) each sensor's reading in its own frame, T (background-subtracted,
/// or raw when `estimate` has `sensor_field`); `axes` (n, 3) the recorded axis per row (default:
/// the rig's direction). `estimate` lists the parameter groups (default the seed study's six),
/// `averaged` and `background_averaged` how many samples each row and its background are the
/// mean of, `learn_noise` learns each sensor's noise from the residuals. `t_ns` (n,) int64 is
/// when each row was recorded, on the clock of the samples the calibrated rig will track, and
/// `sweeps` when each sweep of the recording after the first began (int64 ns, increasing), as
/// `calibrate rig --sweeps` takes them: each sweep's ambient gradient is fitted. Returns the calibration
/// (the file's keys as a dict, with `table`, the printed report); `out` also writes the file a
/// rig loads with `[[calibration]] type = "rig", file = "..."`. The GIL is released while it runs.
#[pyfunction]
#[pyo3(signature = (rig, positions, readings, axes = None, estimate = None, averaged = 500, background_averaged = 1250, learn_noise = false, out = None, t_ns = None, sweeps = None))]
#[allow(clippy::too_many_arguments)]
pub fn calibrate_rig<'py>(
    py: Python<'py>,
    rig: &PyRig,
    positions: &Bound<'py, PyAny>,
    readings: &Bound<'py, PyAny>,
    axes: Option<&Bound<'py, PyAny>>,
    estimate: Option<Vec<String>>,
    averaged: usize,
    background_averaged: usize,
    learn_noise: bool,
    out: Option<PathBuf>,
    t_ns: Option<&Bound<'py, PyAny>>,
    sweeps: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let rig = rig.rig.clone();
    let positions = vectors(positions, "positions")?;
    let readings: PyArrayLike3<'py, f64, AllowTypeChange> = readings.extract().map_err(|e| {
        pyo3::exceptions::PyTypeError::new_err(format!(
            "readings: expected an (n, sensors, 3) array of floats ({e})"
        ))
    })?;
    let n = positions.shape()[0];
    let shape = readings.shape();
    if shape != [n, rig.sensors.len(), 3] {
        return Err(input_error(format!(
            "readings: expected shape ({n}, {}, 3) for {n} positions and the rig's {} sensors, got {shape:?}",
            rig.sensors.len(),
            rig.sensors.len()
        )));
    }
    let axes = axes.map(|a| vectors(a, "axes")).transpose()?;
    if let Some(a) = &axes {
        if a.shape()[0] != n {
            return Err(input_error(format!(
                "axes: {} rows for {n} positions",
                a.shape()[0]
            )));
        }
    }
    let t_ns = t_ns.map(|t| times_ns(t, "t_ns")).transpose()?;
    if let Some(t) = &t_ns {
        if t.len() != n {
            return Err(input_error(format!(
                "t_ns: {} times for {n} positions",
                t.len()
            )));
        }
    }
    let times = |t: &[i64], name: &str| -> PyResult<Vec<u64>> {
        t.iter()
            .map(|&v| u64::try_from(v).map_err(|_| input_error(format!("{name}: {v} is before 0"))))
            .collect()
    };
    let row_times = match &t_ns {
        Some(t) => Some(times(t.as_slice()?, "t_ns")?),
        None => None,
    };
    let mut options = CalibrationOptions {
        learn_noise,
        sweeps: match sweeps {
            Some(s) => times(times_ns(s, "sweeps")?.as_slice()?, "sweeps")?,
            None => Vec::new(),
        },
        ..CalibrationOptions::default()
    };
    if let Some(groups) = estimate {
        options.groups = groups
            .iter()
            .map(|g| {
                ParamGroup::parse(g)
                    .map_err(|message| input_error(format!("estimate: {g:?}: {message}")))
            })
            .collect::<PyResult<_>>()?;
    }
    let (p, b) = (positions.as_array(), readings.as_array());
    let a = axes.as_ref().map(|a| a.as_array());
    let mut rows = Vec::with_capacity(n);
    for k in 0..n {
        let axis = match &a {
            Some(a) => {
                let h = nalgebra::Vector3::new(a[(k, 0)], a[(k, 1)], a[(k, 2)]);
                if !((h.norm() - 1.0).abs() <= 1e-3) {
                    return Err(input_error(format!(
                        "axes[{k}]: {:?} is not a unit vector (norm {:.6})",
                        [h.x, h.y, h.z],
                        h.norm()
                    )));
                }
                Some(h.normalize())
            }
            None => None,
        };
        let readings: Vec<_> = (0..rig.sensors.len())
            .map(|s| nalgebra::Vector3::new(b[(k, s, 0)], b[(k, s, 1)], b[(k, s, 2)]))
            .collect();
        if !readings.iter().all(|r| r.iter().all(|v| v.is_finite()))
            || !p.row(k).iter().all(|v| v.is_finite())
        {
            return Err(input_error(format!(
                "row {k}: a position or reading is not finite"
            )));
        }
        rows.push(PegMeasurement {
            t_ns: row_times.as_ref().map(|t| t[k]),
            magnet_position: nalgebra::Vector3::new(p[(k, 0)], p[(k, 1)], p[(k, 2)]),
            axis,
            readings,
        });
    }
    let dwell = Dwell {
        averaged,
        background_averaged,
    };
    let name = out
        .clone()
        .unwrap_or_else(|| PathBuf::from("<measurements>"));
    let calibration = py
        .detach(|| {
            let solver = seed_solver(options.max_iterations);
            calibrate_loaded_rig(&rig, &mut rows, Path::new(&name), dwell, &options, &solver)
        })
        .map_err(input_error)?;
    crate::python_model::raise_pending()?;
    if let Some(path) = &out {
        calibration.write_file(path).map_err(input_error)?;
    }
    let text = calibration
        .to_toml()
        .map_err(|e| input_error(format!("the calibration as TOML: {e}")))?;
    let dict = py.import("tomllib")?.call_method1("loads", (text,))?;
    dict.set_item("table", calibration.table())?;
    Ok(dict)
}

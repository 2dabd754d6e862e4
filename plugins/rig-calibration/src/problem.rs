//! The least-squares problem of Eq. 7-8, whitened, with its analytic Jacobian.
//!
//! For row k (magnet mount at p_mag_k, magnet frame F_k: the minimal rotation taking +z to the
//! row's recorded axis, or to the rig's direction) and sensor i (nominal position p_i, nominal
//! rotation R0_i, sensor to rig):
//!
//! ```text
//! rho_ik = w_ik [ R_i diag(s_i) (b_ik - f_i) - B(m F_k H, r_ik) ],   R_i = R0_i Exp(w_i),
//! r_ik  = (p_i + e_i) - (p_mag_k + F_k e_mag),
//! ```
//!
//! all in the rig (peg) frame; b_ik is the reading (sensor frame), averaged and
//! background-subtracted, or raw with the constant field f_i estimated; H = H(a, b) is the
//! moment's direction in the magnet's frame (the chart at +z), so that with per-row axes it is a
//! fixed small rotation between the recorded axis and the moment; e_mag is in the magnet's frame
//! and turns with it. w_ik = 1 / sigma_i, or the row's own weight when the noise has a part
//! relative to the magnet's field (see [`crate::residual_noise`]).
//! The background's error is common to all positions of a sensor (see [`crate::noise`]): per
//! sensor and rig axis, the residuals over the positions are whitened with
//! C^(-1/2) = (I - gamma_i 1 1^T / K) / sigma_i (K positions), i.e. gamma_i times their mean is
//! subtracted before dividing by the independent part sigma_i; the Jacobian rows likewise. The
//! background error is taken as isotropic, so whitening in the rig frame equals whitening in the
//! sensor frame.
//! With a uniform field per row (`row_field`), row k's model gains + g_k (rig frame) for every
//! sensor. g_k enters linearly, so it is fitted in closed form and projected out (variable
//! projection): per row and rig axis, the whitened residuals and Jacobian rows lose their
//! weighted mean, rho_ik -= w_ik sum_j w_jk rho_jk / sum_j w_jk^2. The weights are fixed during
//! a solve, so the projection is constant and the projected problem exact. A field common to
//! every sensor's constant f_i is then undetermined (it trades with the g_k): see
//! [`crate::gauge`].
//! Derivatives (before the weight), with (B, dB/dp, dB/dM) from
//! [`FieldModel::field_and_jacobian`] at magnet position p_mag_k + F_k e_mag, moment M = m F_k H
//! and point p_i + e_i:
//!
//! * d/dm = -dB/dM F_k H;  d/d(a, b) = -m dB/dM F_k dH/d(a, b)
//! * d/de_mag = -dB/dp F_k;  d/de_i = +dB/dp (a field depends on point minus magnet position only)
//! * d/ds_ij = R_i[:, j] (b_ik - f_i)_j;  d/df_i = -R_i diag(s_i)
//! * d/dw_i = -R_i [diag(s_i) (b_ik - f_i)]_x J_r(w_i), J_r the right Jacobian of SO(3):
//!   Exp(w + d) = Exp(w) Exp(J_r(w) d) to first order.

use crate::gauge::{free_columns, Column, ScaleGauge};
use crate::noise::ReadingNoise;
use crate::params::{
    num_params, sensor_offset, vec3, DirectionChart, ParamGroup, RigParams, DIRECTION, GLOBALS,
    MAGNET_OFFSET, PER_SENSOR, STRENGTH,
};
use crate::PegMeasurement;
use magtrack_core::{FieldModel, Geometry, MagnetState, Problem, SensorPose};
use magtrack_tracker::state::axis_rotation;
use nalgebra::{Matrix3, Matrix3x2, Rotation3, Vector3};

/// Skew-symmetric matrix `[v]_x`: `[v]_x u = v x u`.
#[inline]
pub(crate) fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Right Jacobian of SO(3) at rotation vector w:
/// `J_r = I - (1 - cos t) / t^2 [w]_x + (t - sin t) / t^3 [w]_x^2`, t = |w| (series near 0).
pub fn right_jacobian(w: &Vector3<f64>) -> Matrix3<f64> {
    let t2 = w.norm_squared();
    let t = t2.sqrt();
    let (c1, c2) = if t < 1e-4 {
        (0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0)
    } else {
        ((1.0 - t.cos()) / t2, (t - t.sin()) / (t2 * t))
    };
    let k = skew(w);
    Matrix3::identity() - k * c1 + k * k * c2
}

/// Exp of a rotation vector.
#[inline]
pub fn exp_rotation(w: &Vector3<f64>) -> Matrix3<f64> {
    Rotation3::new(*w).into_inner()
}

/// Whether the rows' magnet axes differ (more than 1e-9 between any two): the magnet's offset,
/// in its own frame, then points differently in different rows.
pub fn turning(measurements: &[PegMeasurement]) -> bool {
    let mut axes = measurements.iter().filter_map(|m| m.axis);
    match axes.next() {
        Some(first) => axes.any(|a| (a - first).norm() > 1e-9),
        None => false,
    }
}

/// The whitened calibration problem over a chosen set of free parameters. The solver's variables
/// y map to the full parameter vector by x = base + A y (A from the free groups and the gauge).
pub struct RigProblem<'a> {
    model: &'a dyn FieldModel,
    sensors: Vec<SensorPose>,
    /// Per sensor: (1 / sigma of the independent part, gamma of the common part).
    whitening: Vec<(f64, f64)>,
    /// Per row and sensor (row-major): the weight 1 / sigma_ik when the rows are weighed one by
    /// one (a noise relative to the magnet's field); empty: the sensor's `whitening` weight.
    row_weights: Vec<f64>,
    measurements: &'a [PegMeasurement],
    /// The rig's direction: the axis of rows that record none.
    nominal_direction: Vector3<f64>,
    /// Per row: F_k, the magnet's frame (magnet to rig).
    frames: Vec<Matrix3<f64>>,
    /// The chart of H, the moment's direction in the magnet's frame, at +z.
    frame: DirectionChart,
    base: Vec<f64>,
    columns: Vec<Column>,
    full: Vec<f64>,
    /// Per sensor: R_i = R0_i Exp(w_i) and J_r(w_i) at the current point.
    rotations: Vec<(Matrix3<f64>, Matrix3<f64>)>,
    /// Per rig axis: the mean over positions of one sensor's residuals and Jacobian rows.
    means: Vec<f64>,
    /// Per sensor: the columns its rows depend on (see [`columns_by_sensor`]).
    sensor_columns: Vec<Vec<(usize, usize, f64)>>,
    /// A uniform field per row is fitted and projected out of the residuals.
    row_fields: bool,
    /// Per (row, sensor), rows outermost: an ambient field known to be there besides the
    /// magnet's (T, rig frame; each sweep's gradient), held while the rest is solved; empty:
    /// none.
    ambient: Vec<Vector3<f64>>,
}

impl<'a> RigProblem<'a> {
    /// The problem for the nominal geometry (sensor poses and moment; `magnet_offset` is ignored),
    /// per-sensor noise `sigma` (T, 1 sigma per axis, rig order, independent between readings)
    /// and the measurements. It starts at zero errors, unit scales and the nominal moment, with
    /// every parameter free and no gauge.
    pub fn new(
        model: &'a dyn FieldModel,
        nominal: &Geometry,
        sigma: &[f64],
        measurements: &'a [PegMeasurement],
    ) -> Self {
        let noise: Vec<ReadingNoise> = sigma
            .iter()
            .map(|&s| ReadingNoise::independent(s))
            .collect();
        Self::with_noise(model, nominal, &noise, measurements)
    }

    /// As [`RigProblem::new`], with each sensor's noise split into the part independent between
    /// positions and the part common to them (the subtracted background's).
    pub fn with_noise(
        model: &'a dyn FieldModel,
        nominal: &Geometry,
        noise: &[ReadingNoise],
        measurements: &'a [PegMeasurement],
    ) -> Self {
        let n = nominal.sensors.len();
        let base = RigParams::nominal(nominal.moment.norm(), n).to_vec();
        let columns = (0..base.len()).map(|i| vec![(i, 1.0)]).collect();
        let nominal_direction = nominal.moment.normalize();
        RigProblem {
            model,
            sensors: nominal.sensors.clone(),
            whitening: noise
                .iter()
                .map(|s| s.whitening(measurements.len()))
                .collect(),
            row_weights: Vec::new(),
            measurements,
            nominal_direction,
            frames: measurements
                .iter()
                .map(|m| {
                    axis_rotation(&m.axis.unwrap_or(nominal_direction))
                        .to_rotation_matrix()
                        .into_inner()
                })
                .collect(),
            frame: DirectionChart::at(&Vector3::z()),
            full: base.clone(),
            base,
            columns,
            rotations: vec![(Matrix3::identity(), Matrix3::identity()); n],
            means: Vec::new(),
            sensor_columns: Vec::new(),
            row_fields: false,
            ambient: Vec::new(),
        }
        .with_columns_indexed()
    }

    /// The chart of the moment's direction in the magnet's frame (around +z).
    pub fn direction_frame(&self) -> &DirectionChart {
        &self.frame
    }

    /// The magnet's frame of rows without a recorded axis: the minimal rotation taking +z to the
    /// rig's direction.
    pub fn nominal_frame(&self) -> Matrix3<f64> {
        axis_rotation(&self.nominal_direction)
            .to_rotation_matrix()
            .into_inner()
    }

    /// Weighs each (row, sensor) reading by its own 1 / sigma (row-major, rows outermost; one
    /// per reading), or by the sensors' noise again when `weights` is empty.
    pub fn set_row_weights(&mut self, weights: Vec<f64>) {
        assert!(
            weights.is_empty() || weights.len() == self.measurements.len() * self.sensors.len(),
            "one weight per row and sensor"
        );
        self.row_weights = weights;
    }

    /// Fits a uniform field per row (rig frame) and projects it out of the residuals, or not.
    pub fn set_row_fields(&mut self, on: bool) {
        self.row_fields = on;
    }

    /// Holds an ambient field per (row, sensor) reading (T, rig frame, rows outermost) as
    /// known: the residuals are what is left of the readings besides it. Empty: none.
    pub(crate) fn set_ambient(&mut self, ambient: Vec<Vector3<f64>>) {
        assert!(
            ambient.is_empty() || ambient.len() == self.measurements.len() * self.sensors.len(),
            "one ambient field per row and sensor"
        );
        self.ambient = ambient;
    }

    /// The ambient fields held as known, per (row, sensor), rows outermost (empty: none).
    pub(crate) fn ambient(&self) -> &[Vector3<f64>] {
        &self.ambient
    }

    /// The ambient field held as known at (row k, sensor i).
    pub(crate) fn ambient_at(&self, k: usize, i: usize) -> Vector3<f64> {
        match self.ambient.is_empty() {
            true => Vector3::zeros(),
            false => self.ambient[k * self.sensors.len() + i],
        }
    }

    /// Whether a uniform field per row is fitted.
    pub fn row_fields(&self) -> bool {
        self.row_fields
    }

    /// The 1 / sigma the reading of (row k, sensor i) is weighed by.
    pub fn weight(&self, k: usize, i: usize) -> f64 {
        match self.row_weights.is_empty() {
            true => self.whitening[i].0,
            false => self.row_weights[k * self.sensors.len() + i],
        }
    }

    /// The residual (T, rig frame, not whitened) and the modelled field of every (row, sensor)
    /// at full parameters `x`, rows outermost; with row fields, less the row's fitted field.
    pub fn raw_residuals(&self, x: &[f64]) -> Vec<(Vector3<f64>, Vector3<f64>)> {
        let mut out = self.unprojected_residuals(x);
        if self.row_fields {
            let n = self.sensors.len();
            for (k, g) in self.fitted_row_fields(&out).iter().enumerate() {
                for (r, _) in &mut out[k * n..(k + 1) * n] {
                    *r -= g;
                }
            }
        }
        out
    }

    /// Per row, the uniform field (T, rig frame) that fits the row's residuals `residuals`
    /// ([`RigProblem::unprojected_residuals`]) best: their mean weighed by 1 / sigma^2.
    fn fitted_row_fields(&self, residuals: &[(Vector3<f64>, Vector3<f64>)]) -> Vec<Vector3<f64>> {
        let n = self.sensors.len();
        (0..self.measurements.len())
            .map(|k| {
                let (sum, weight) = (0..n).fold((Vector3::zeros(), 0.0), |(sum, weight), i| {
                    let w2 = self.weight(k, i).powi(2);
                    (sum + residuals[k * n + i].0 * w2, weight + w2)
                });
                sum / weight
            })
            .collect()
    }

    /// Per row, the uniform field (T, rig frame) fitted at full parameters `x` (zeros without
    /// row fields).
    pub fn row_field_values(&self, x: &[f64]) -> Vec<Vector3<f64>> {
        match self.row_fields {
            true => self.fitted_row_fields(&self.unprojected_residuals(x)),
            false => vec![Vector3::zeros(); self.measurements.len()],
        }
    }

    /// Per (row, sensor) reading, rows outermost, the leverage of its row's fitted field: the
    /// hat matrix's diagonal w_ik^2 / sum_j w_jk^2 (the same on each axis); zeros without row
    /// fields.
    pub fn row_field_leverage(&self) -> Vec<f64> {
        let n = self.sensors.len();
        (0..self.measurements.len())
            .flat_map(|k| {
                let total: f64 = (0..n).map(|i| self.weight(k, i).powi(2)).sum();
                (0..n).map(move |i| match self.row_fields {
                    true => self.weight(k, i).powi(2) / total,
                    false => 0.0,
                })
            })
            .collect()
    }

    /// Moves `x` into the row fields' gauge: the rows' mean fitted field is put into every
    /// sensor's constant field, f_i += (R_i diag(s_i))^-1 g (exact: each corrected reading and
    /// each row's field move by -g together), so that the rows' fields are the changes about it.
    pub fn to_row_gauge(&self, x: &mut [f64]) {
        if !self.row_fields || self.measurements.is_empty() {
            return;
        }
        let fields = self.row_field_values(x);
        let mean = fields.iter().sum::<Vector3<f64>>() / fields.len() as f64;
        for i in 0..self.sensors.len() {
            let (rotation, _) = self.rotation_at(x, i);
            let scale = Matrix3::from_diagonal(&vec3(x, sensor_offset(i) + 6));
            if let Some(inverse) = (rotation * scale).try_inverse() {
                let first = sensor_offset(i) + 9;
                let f = vec3(x, first) + inverse * mean;
                x[first..first + 3].copy_from_slice(f.as_slice());
            }
        }
    }

    /// [`RigProblem::raw_residuals`] before the row fields are taken out.
    fn unprojected_residuals(&self, x: &[f64]) -> Vec<(Vector3<f64>, Vector3<f64>)> {
        let p = RigParams::from_slice(x);
        let h = self.frame.direction(p.direction[0], p.direction[1]);
        let mut out = Vec::with_capacity(self.measurements.len() * self.sensors.len());
        for (k, m) in self.measurements.iter().enumerate() {
            let f = &self.frames[k];
            let state = MagnetState {
                position: m.magnet_position + f * p.magnet_offset,
                moment: f * h * p.strength,
            };
            for (i, (sensor, sp)) in self.sensors.iter().zip(&p.sensors).enumerate() {
                let rotation = sensor.rotation * exp_rotation(&sp.rotation);
                let corrected = rotation * sp.scale.component_mul(&(m.readings[i] - sp.field));
                let field = self.model.field(&state, &(sensor.position + sp.offset));
                out.push((corrected - field - self.ambient_at(k, i), field));
            }
        }
        out
    }

    /// Sensor `i` at full parameters `x`: its position (m, rig frame), its rotation R_i (sensor
    /// to rig) and its per-axis scale s_i.
    pub(crate) fn calibrated_sensor(
        &self,
        x: &[f64],
        i: usize,
    ) -> (Vector3<f64>, Matrix3<f64>, Vector3<f64>) {
        let position = self.sensors[i].position + vec3(x, sensor_offset(i));
        (
            position,
            self.rotation_at(x, i).0,
            vec3(x, sensor_offset(i) + 6),
        )
    }

    /// Sensor `i`'s stated 1-sigma (the independent part of its noise), T.
    pub fn stated_sigma(&self, i: usize) -> f64 {
        1.0 / self.whitening[i].0
    }

    /// Sensor `i`'s nominal rotation (sensor to rig).
    pub fn sensor_rotation(&self, i: usize) -> Matrix3<f64> {
        self.sensors[i].rotation
    }

    /// Number of sensors.
    pub fn num_sensors(&self) -> usize {
        self.sensors.len()
    }

    /// Sets the point the free variables are measured from (y = 0 is `base`).
    pub fn set_base(&mut self, base: &[f64]) {
        assert_eq!(base.len(), self.base.len(), "parameter vector length");
        self.base.copy_from_slice(base);
    }

    /// Frees `groups` (everything else stays at the base values), applying the gauge constraints
    /// when `gauge` is Some (see [`crate::gauge`]).
    pub fn set_free(&mut self, groups: &[ParamGroup], gauge: Option<ScaleGauge>) {
        let turning = turning(self.measurements);
        self.set_columns(free_columns(self.sensors.len(), groups, gauge, turning));
    }

    pub(crate) fn set_columns(&mut self, columns: Vec<Column>) {
        self.sensor_columns = columns_by_sensor(&columns, self.sensors.len());
        self.columns = columns;
    }

    fn with_columns_indexed(mut self) -> Self {
        self.sensor_columns = columns_by_sensor(&self.columns, self.sensors.len());
        self
    }

    /// The solver's columns: x = base + A y, one column of A each.
    pub(crate) fn columns(&self) -> &[Column] {
        &self.columns
    }

    /// The point y = 0 stands for.
    pub(crate) fn base(&self) -> &[f64] {
        &self.base
    }

    /// Number of rows (positions).
    pub(crate) fn num_positions(&self) -> usize {
        self.measurements.len()
    }

    /// The full parameter vector at solver variables `y`.
    pub fn full_params(&self, y: &[f64]) -> Vec<f64> {
        let mut x = self.base.clone();
        apply_columns(&self.columns, y, &mut x);
        x
    }

    /// Index of the first residual of (position k, sensor i): 3 per pair, positions outermost.
    pub fn residual_index(&self, position: usize, sensor: usize) -> usize {
        3 * (position * self.sensors.len() + sensor)
    }
}

fn apply_columns(columns: &[Column], y: &[f64], x: &mut [f64]) {
    for (column, &value) in columns.iter().zip(y) {
        for &(i, a) in column {
            x[i] += a * value;
        }
    }
}

/// Width of one (position, sensor) pair's local Jacobian: the globals, then the sensor's own
/// parameters. A row depends on nothing else (the block-arrow structure the analysis uses).
pub(crate) const LOCAL: usize = GLOBALS + PER_SENSOR;

/// Position of full index `index` in the local columns of sensor `sensor` (6 globals, then the
/// sensor's 12), None when the residuals of that sensor do not depend on it.
#[inline]
pub(crate) fn local_index(index: usize, sensor: usize) -> Option<usize> {
    if index < GLOBALS {
        return Some(index);
    }
    let first = sensor_offset(sensor);
    (first..first + PER_SENSOR)
        .contains(&index)
        .then(|| GLOBALS + index - first)
}

/// Full index of local column `local` of sensor `sensor` (the inverse of [`local_index`]).
#[inline]
pub(crate) fn full_index(local: usize, sensor: usize) -> usize {
    match local < GLOBALS {
        true => local,
        false => sensor_offset(sensor) + local - GLOBALS,
    }
}

/// Per sensor, the solver columns its rows depend on: (column, local index, coefficient), in
/// column order and, within a column, in its entries' order (so sums come out as a scan over
/// every column would give them).
fn columns_by_sensor(columns: &[Column], sensors: usize) -> Vec<Vec<(usize, usize, f64)>> {
    (0..sensors)
        .map(|i| {
            columns
                .iter()
                .enumerate()
                .flat_map(|(col, column)| {
                    column
                        .iter()
                        .filter_map(move |&(index, a)| local_index(index, i).map(|l| (col, l, a)))
                })
                .collect()
        })
        .collect()
}

/// What every row shares at one full parameter vector.
struct Shared {
    strength: f64,
    /// H in the magnet's frame and its derivatives by (a, b).
    h0: Vector3<f64>,
    dh0: Matrix3x2<f64>,
    e_mag: Vector3<f64>,
}

impl Shared {
    fn at(frame: &DirectionChart, x: &[f64]) -> Self {
        let (a, b) = (x[DIRECTION], x[DIRECTION + 1]);
        Shared {
            strength: x[STRENGTH],
            h0: frame.direction(a, b),
            dh0: frame.jacobian(a, b),
            e_mag: vec3(x, MAGNET_OFFSET),
        }
    }
}

impl RigProblem<'_> {
    /// Sensor `i`'s rotation R_i = R0_i Exp(w_i) and J_r(w_i) at full parameters `x`.
    fn rotation_at(&self, x: &[f64], i: usize) -> (Matrix3<f64>, Matrix3<f64>) {
        let w = vec3(x, sensor_offset(i) + 3);
        (
            self.sensors[i].rotation * exp_rotation(&w),
            right_jacobian(&w),
        )
    }

    /// The weighted residual of (row k, sensor i) at full parameters `x`, and when `local` is
    /// given its Jacobian by the globals and the sensor's own parameters (3 x [`LOCAL`]).
    #[inline]
    fn pair(
        &self,
        x: &[f64],
        shared: &Shared,
        rotation: &(Matrix3<f64>, Matrix3<f64>),
        k: usize,
        i: usize,
        local: Option<&mut [[f64; LOCAL]; 3]>,
    ) -> Vector3<f64> {
        let measurement = &self.measurements[k];
        let f = self.frames[k];
        let h = f * shared.h0;
        let strength = shared.strength;
        let state = MagnetState {
            position: measurement.magnet_position + f * shared.e_mag,
            moment: h * strength,
        };
        let first = sensor_offset(i);
        let point = self.sensors[i].position + vec3(x, first);
        let scale = vec3(x, first + 6);
        let reading = measurement.readings[i] - vec3(x, first + 9);
        let scaled = scale.component_mul(&reading);
        let (rotation, jr) = rotation;
        let corrected = rotation * scaled;
        let weight = self.weight(k, i);
        let field = match local {
            Some(local) => {
                let (dh_a, dh_b) = (f * shared.dh0.column(0), f * shared.dh0.column(1));
                let (field, fj) = self.model.field_and_jacobian(&state, &point);
                let d_strength = -(fj.d_moment * h) * weight;
                let d_a = -(fj.d_moment * dh_a) * (strength * weight);
                let d_b = -(fj.d_moment * dh_b) * (strength * weight);
                let d_magnet = -fj.d_position * f * weight;
                let d_offset = fj.d_position * weight;
                let d_rotation = -(rotation * skew(&scaled) * jr) * weight;
                let d_scale = rotation * Matrix3::from_diagonal(&reading) * weight;
                let d_field = -(rotation * Matrix3::from_diagonal(&scale)) * weight;
                for (c, local_row) in local.iter_mut().enumerate() {
                    local_row[0] = d_strength[c];
                    local_row[1] = d_a[c];
                    local_row[2] = d_b[c];
                    for j in 0..3 {
                        local_row[3 + j] = d_magnet[(c, j)];
                        local_row[6 + j] = d_offset[(c, j)];
                        local_row[9 + j] = d_rotation[(c, j)];
                        local_row[12 + j] = d_scale[(c, j)];
                        local_row[15 + j] = d_field[(c, j)];
                    }
                }
                field
            }
            None => self.model.field(&state, &point),
        };
        (corrected - field - self.ambient_at(k, i)) * weight
    }

    /// Sensor `i`'s rows at full parameters `x`, whitened and decorrelated as [`Problem::evaluate`]
    /// gives them: `r` (3 per position, positions outermost) and their Jacobian by the full
    /// parameters the rows depend on, `jac` row-major with [`LOCAL`] columns (the globals, then
    /// the sensor's own; see [`full_index`]). False when anything is not finite.
    pub(crate) fn sensor_rows(&self, x: &[f64], i: usize, r: &mut [f64], jac: &mut [f64]) -> bool {
        let positions = self.measurements.len();
        debug_assert_eq!(r.len(), 3 * positions);
        debug_assert_eq!(jac.len(), 3 * positions * LOCAL);
        let shared = Shared::at(&self.frame, x);
        let rotation = self.rotation_at(x, i);
        let mut local = [[0.0; LOCAL]; 3];
        for k in 0..positions {
            let residual = self.pair(x, &shared, &rotation, k, i, Some(&mut local));
            r[3 * k..3 * k + 3].copy_from_slice(residual.as_slice());
            for c in 0..3 {
                jac[(3 * k + c) * LOCAL..(3 * k + c + 1) * LOCAL].copy_from_slice(&local[c]);
            }
        }
        let gamma = self.whitening[i].1;
        if gamma != 0.0 && positions > 0 {
            let per_position = 1.0 / positions as f64;
            for c in 0..3 {
                let mut means = [0.0; 1 + LOCAL];
                for k in 0..positions {
                    let row = 3 * k + c;
                    means[0] += r[row] * per_position;
                    for (m, v) in means[1..]
                        .iter_mut()
                        .zip(&jac[row * LOCAL..(row + 1) * LOCAL])
                    {
                        *m += v * per_position;
                    }
                }
                for k in 0..positions {
                    let row = 3 * k + c;
                    r[row] -= gamma * means[0];
                    for (v, m) in jac[row * LOCAL..(row + 1) * LOCAL]
                        .iter_mut()
                        .zip(&means[1..])
                    {
                        *v -= gamma * m;
                    }
                }
            }
        }
        r.iter().chain(jac.iter()).all(|v| v.is_finite())
    }
}

impl Problem for RigProblem<'_> {
    fn num_params(&self) -> usize {
        self.columns.len()
    }

    fn num_residuals(&self) -> usize {
        3 * self.sensors.len() * self.measurements.len()
    }

    fn evaluate(&mut self, y: &[f64], r: &mut [f64], jac: Option<&mut [f64]>) -> bool {
        let n_sensors = self.sensors.len();
        debug_assert_eq!(self.full.len(), num_params(n_sensors));
        self.full.copy_from_slice(&self.base);
        apply_columns(&self.columns, y, &mut self.full);
        if !self.full.iter().all(|v| v.is_finite()) {
            return false;
        }
        let shared = Shared::at(&self.frame, &self.full);
        for i in 0..n_sensors {
            self.rotations[i] = self.rotation_at(&self.full, i);
        }
        let n_cols = self.columns.len();
        let mut jac = jac;
        // Local Jacobian of one (position, sensor) pair: 3 rows x (6 globals + 12 sensor).
        let mut local = [[0.0; LOCAL]; 3];
        for k in 0..self.measurements.len() {
            for i in 0..n_sensors {
                let row = 3 * (k * n_sensors + i);
                let x = &self.full;
                let residual = match jac.as_deref_mut() {
                    Some(jac) => {
                        let residual =
                            self.pair(x, &shared, &self.rotations[i], k, i, Some(&mut local));
                        let out = &mut jac[row * n_cols..(row + 3) * n_cols];
                        out.fill(0.0);
                        // Only the columns this sensor's rows depend on; the rest stay zero.
                        for &(col, l, a) in &self.sensor_columns[i] {
                            for c in 0..3 {
                                out[c * n_cols + col] += a * local[c][l];
                            }
                        }
                        residual
                    }
                    None => self.pair(x, &shared, &self.rotations[i], k, i, None),
                };
                if !residual.iter().all(|v| v.is_finite()) {
                    return false;
                }
                r[row..row + 3].copy_from_slice(residual.as_slice());
            }
        }
        self.decorrelate(r, jac.as_deref_mut());
        if self.row_fields {
            self.project_row_fields(r, jac.as_deref_mut());
        }
        match jac {
            Some(jac) => jac[..3 * n_sensors * self.measurements.len() * n_cols]
                .iter()
                .all(|v| v.is_finite()),
            None => true,
        }
    }
}

impl RigProblem<'_> {
    /// Takes each row's fitted uniform field out of the whitened residuals `r` and the Jacobian
    /// rows (the module's note): per row and rig axis, w_ik sum_j w_jk v_jk / sum_j w_jk^2 is
    /// subtracted from every v_ik.
    fn project_row_fields(&mut self, r: &mut [f64], mut jac: Option<&mut [f64]>) {
        let n_sensors = self.sensors.len();
        let n_cols = self.columns.len();
        let width = 1 + if jac.is_some() { n_cols } else { 0 };
        self.means.clear();
        self.means.resize(width, 0.0);
        for k in 0..self.measurements.len() {
            let total: f64 = (0..n_sensors).map(|i| self.weight(k, i).powi(2)).sum();
            if total <= 0.0 {
                continue;
            }
            for c in 0..3 {
                self.means.fill(0.0);
                for i in 0..n_sensors {
                    let row = 3 * (k * n_sensors + i) + c;
                    let w = self.weight(k, i) / total;
                    self.means[0] += r[row] * w;
                    if let Some(jac) = jac.as_deref() {
                        for (m, v) in self.means[1..]
                            .iter_mut()
                            .zip(&jac[row * n_cols..(row + 1) * n_cols])
                        {
                            *m += v * w;
                        }
                    }
                }
                for i in 0..n_sensors {
                    let row = 3 * (k * n_sensors + i) + c;
                    let w = self.weight(k, i);
                    r[row] -= w * self.means[0];
                    if let Some(jac) = jac.as_deref_mut() {
                        for (v, m) in jac[row * n_cols..(row + 1) * n_cols]
                            .iter_mut()
                            .zip(&self.means[1..])
                        {
                            *v -= w * m;
                        }
                    }
                }
            }
        }
    }

    /// The common-error part of the whitening: per sensor and rig axis, subtracts gamma_i times
    /// the mean over the positions from the (already 1 / sigma_i-scaled) residuals and Jacobian
    /// rows.
    fn decorrelate(&mut self, r: &mut [f64], mut jac: Option<&mut [f64]>) {
        let n_sensors = self.sensors.len();
        let positions = self.measurements.len();
        let n_cols = self.columns.len();
        let width = 1 + if jac.is_some() { n_cols } else { 0 };
        self.means.clear();
        self.means.resize(width, 0.0);
        for (i, &(_, gamma)) in self.whitening.iter().enumerate() {
            if gamma == 0.0 || positions == 0 {
                continue;
            }
            let per_position = 1.0 / positions as f64;
            for c in 0..3 {
                let rows = (0..positions).map(|k| 3 * (k * n_sensors + i) + c);
                self.means.fill(0.0);
                for row in rows.clone() {
                    self.means[0] += r[row] * per_position;
                    if let Some(jac) = jac.as_deref() {
                        for (m, v) in self.means[1..]
                            .iter_mut()
                            .zip(&jac[row * n_cols..(row + 1) * n_cols])
                        {
                            *m += v * per_position;
                        }
                    }
                }
                for row in rows {
                    r[row] -= gamma * self.means[0];
                    if let Some(jac) = jac.as_deref_mut() {
                        for (v, m) in jac[row * n_cols..(row + 1) * n_cols]
                            .iter_mut()
                            .zip(&self.means[1..])
                        {
                            *v -= gamma * m;
                        }
                    }
                }
            }
        }
    }
}

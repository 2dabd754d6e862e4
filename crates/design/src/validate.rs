//! Does the real tracker reach the bound? Monte-Carlo trials of the tracker at sampled grid
//! points, each trial a cold start (the tracker's own acquisition) on readings drawn with every
//! error source the rig configures (`magtrack simulate`'s `measure` and `ErrorModel`), the RMS
//! position error set against the bound at the magnet's nominal direction.
//!
//! A point departs when |RMS / bound - 1| exceeds the tolerance; [`Reason`] says why when the
//! trials tell: some trials far off (a local minimum), a mean error the spread does not explain
//! (model bias: the truth differs from the model the tracker fits), a bound that changes fast
//! within its own sigma (near-singular geometry, where the linearised bound is no guide), or
//! readings whose quantisation is coarser than their noise (the bound counts it as noise).

use crate::{bound_at, grid, mapped_layout, optimize::Space, Residuals};
use magtrack_core::{FieldModel, Invalid, MagnetState, Rig, SensorReading};
use magtrack_sim::run::measure;
use magtrack_sim::ErrorModel;
use magtrack_tracker::Tracker;
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

/// How the validation runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValidateOptions {
    /// Grid spacing the points are drawn from, m.
    pub spacing: f64,
    /// Points drawn among those whose bound is under `bound_limit`.
    pub points: usize,
    /// Trials per point.
    pub trials: usize,
    /// m: only points with a bound under this are drawn.
    pub bound_limit: f64,
    /// A point departs when |RMS / bound - 1| exceeds this.
    pub tolerance: f64,
    /// Seed of the draw of points; point k's trials draw their readings with `seed + 1 + k`.
    pub seed: u64,
}

impl Default for ValidateOptions {
    fn default() -> Self {
        ValidateOptions {
            spacing: 0.01,
            points: 20,
            trials: 200,
            bound_limit: 0.005,
            tolerance: 0.15,
            seed: 1,
        }
    }
}

/// Why a point departs from its bound, when the trials tell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Reason {
    /// Some trials ended more than [`FAR`] bounds off: the solve found another minimum.
    LocalMinima,
    /// The mean error is more than three of its standard errors and a third of the bound (and
    /// the quantisation is not coarse).
    ModelBias,
    /// The bound one sigma away differs from this point's by more than a third.
    NearSingular,
    /// Quantisation coarser than the white noise (q^2 / 12 > white^2): not the noise the bound
    /// assumes.
    Quantisation,
}

impl Reason {
    /// A short phrase for a person saying what the reason means.
    pub fn describe(self) -> &'static str {
        match self {
            Reason::LocalMinima => "local minima (trials far off)",
            Reason::ModelBias => "model bias (a mean error the spread does not explain)",
            Reason::NearSingular => {
                "near-singular geometry (the bound changes fast within its sigma)"
            }
            Reason::Quantisation => "quantisation coarser than the noise",
        }
    }
}

/// Trials far off: this many bounds from the truth.
pub const FAR: f64 = 5.0;

/// The trials at one point.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PointCheck {
    /// m, rig frame.
    pub position: [f64; 3],
    /// The bound (sqrt trace of the position block) at the nominal direction, m.
    pub bound: f64,
    /// RMS position error over the trials, m.
    pub rms: f64,
    /// RMS / bound.
    pub ratio: f64,
    /// |mean error vector|, m.
    pub mean_error: f64,
    /// Trials more than FAR bounds off.
    pub far: usize,
    /// Trials run at the point.
    pub trials: usize,
    /// |ratio - 1| > tolerance.
    pub departs: bool,
    /// Why, when it departs and the trials tell.
    pub reasons: Vec<Reason>,
}

/// Trials of the real tracker at `options.points` points drawn from the grid where the bound at
/// the nominal direction is under the limit. The first magnet only (the others stay away).
pub fn validate(rig: &Rig, options: &ValidateOptions) -> Result<Vec<PointCheck>, Invalid> {
    if options.trials < 2 {
        return Err(Invalid::new("trials", options.trials, "must be at least 2"));
    }
    let layout = mapped_layout(rig)?;
    let space = Space::of_rig(rig, 0.0);
    let (_, _, candidates) = grid(&space.min, &space.max, options.spacing)?;
    let errors = ErrorModel::from_rig(rig);
    let nominal = Tracker::uncalibrated(rig).with_noise(&errors.noise);
    let sensors = nominal.sensors().to_vec();
    let magnet = &rig.magnets[0];
    let model = magnet.model.as_ref();
    let axis = [magnet.direction];
    let bound = |p: &Vector3<f64>| {
        bound_at(
            model,
            layout,
            magnet.strength,
            &axis,
            p,
            &sensors,
            &Residuals::default(),
        )
        .sigma_position
    };
    let mut eligible: Vec<Vector3<f64>> = candidates
        .into_par_iter()
        .filter(|p| bound(p) < options.bound_limit)
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
    let n = options.points.min(eligible.len());
    for i in 0..n {
        let j = rng.random_range(i..eligible.len());
        eligible.swap(i, j);
    }
    eligible.truncate(n);
    let truth_model: &dyn FieldModel = magtrack_sim::truth_model(rig).as_ref();
    let coarse = rig
        .sensors
        .iter()
        .any(|s| s.noise.resolution * s.noise.resolution / 12.0 > s.noise.white * s.noise.white);
    let checks = eligible
        .par_iter()
        .enumerate()
        .map(|(k, p)| {
            let sigma = bound(p);
            let mut rng = ChaCha8Rng::seed_from_u64(options.seed.wrapping_add(1 + k as u64));
            let truth = [(
                truth_model,
                MagnetState {
                    position: p + errors.magnet_position,
                    moment: errors.magnet_rotation * magnet.direction * magnet.strength,
                },
            )];
            let (mut sum, mut sum2, mut far) = (Vector3::zeros(), 0.0, 0);
            for _ in 0..options.trials {
                let readings: Vec<SensorReading> = rig
                    .sensors
                    .iter()
                    .enumerate()
                    .map(|(s, sensor)| {
                        SensorReading::new(
                            s,
                            measure(
                                &truth,
                                errors.background,
                                &sensor.pose,
                                &errors.sensors[s],
                                &errors.noise[s],
                                &mut rng,
                            ),
                        )
                    })
                    .collect();
                let mut tracker = Tracker::new(rig).with_noise(&errors.noise);
                let e = tracker.track(0, &readings).position - p;
                sum += e;
                sum2 += e.norm_squared();
                if e.norm() > FAR * sigma {
                    far += 1;
                }
            }
            let t = options.trials as f64;
            let rms = (sum2 / t).sqrt();
            let mean = sum / t;
            let ratio = rms / sigma;
            let departs = (ratio - 1.0).abs() > options.tolerance;
            let mut reasons = Vec::new();
            if departs {
                if far > 0 {
                    reasons.push(Reason::LocalMinima);
                }
                // The standard error of the mean is about sigma / sqrt(trials). Under coarse
                // quantisation the readings barely vary and their error is a fixed offset: that
                // is the quantisation's, not the model's.
                if !coarse && mean.norm() > 3.0 * sigma / t.sqrt() && mean.norm() > sigma / 3.0 {
                    reasons.push(Reason::ModelBias);
                }
                let steep = (0..3).any(|i| {
                    [-1.0, 1.0].iter().any(|s| {
                        let mut q = *p;
                        q[i] += s * sigma;
                        let b = bound(&q);
                        !(b.is_finite() && (b / sigma - 1.0).abs() <= 1.0 / 3.0)
                    })
                });
                if steep {
                    reasons.push(Reason::NearSingular);
                }
                if coarse {
                    reasons.push(Reason::Quantisation);
                }
            }
            PointCheck {
                position: [p.x, p.y, p.z],
                bound: sigma,
                rms,
                ratio,
                mean_error: mean.norm(),
                far,
                trials: options.trials,
                departs,
                reasons,
            }
        })
        .collect();
    Ok(checks)
}

//! Estimators side by side on the same trajectory and readings: RMS error per distance bin, the
//! lag of the estimate behind the truth, and the fraction of frames gated.

use crate::errors::ErrorModel;
use crate::report::Report;
use crate::run::{simulate_with, PointResult};
use magtrack_core::rig::Rig;
use magtrack_core::time::secs_since;
use magtrack_core::{InputError, Termination};
use magtrack_tracker::estimator_config;
use serde::Serialize;

/// One estimator's figures.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    /// Its `type` name.
    pub estimator: String,
    /// Its simulate report: per distance bin, RMS error beside the bound.
    pub report: Report,
    /// The delay of the estimate behind the truth, s: the peak of their cross-correlation
    /// ([`lag`]), the mean over the trials.
    pub lag: f64,
    /// Frames whose innovation a filter's gate refused, as a fraction of all frames.
    pub gated: f64,
    /// The points, for the caller's own output.
    #[serde(skip)]
    pub points: Vec<PointResult>,
}

/// Runs `rig` with `errors` under each estimator in `names` (`type` names; the rig's
/// `[estimator]` keys carried over where they apply, as with `--estimator`).
pub fn compare(
    rig: &Rig,
    errors: &ErrorModel,
    names: &[&str],
    on_trial_done: &(dyn Fn() + Sync),
) -> Result<Vec<Comparison>, InputError> {
    let configs = names
        .iter()
        .map(|name| estimator_config(rig, Some(name)))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(names
        .iter()
        .zip(configs)
        .map(|(name, config)| {
            let points = simulate_with(rig, errors, config.as_ref(), on_trial_done);
            let gated = points
                .iter()
                .filter(|p| p.pose.status == Termination::Gated)
                .count() as f64
                / points.len().max(1) as f64;
            Comparison {
                estimator: name.to_string(),
                report: Report::for_noise(&points, &errors.noise),
                lag: mean_lag(&points),
                gated,
                points,
            }
        })
        .collect())
}

/// The most frames a lag is looked for over, either way.
const MAX_LAG: usize = 25;

/// The mean over the trials of each trial's [`lag`], s: frames times the trial's frame period
/// (from its first and last frames' timestamps).
pub fn mean_lag(points: &[PointResult]) -> f64 {
    let trials = points.iter().map(|p| p.trial).max().map_or(0, |t| t + 1);
    let lags: Vec<f64> = (0..trials)
        .filter_map(|trial| {
            let mut path: Vec<&PointResult> = points.iter().filter(|p| p.trial == trial).collect();
            path.sort_by_key(|p| p.index);
            let estimate: Vec<[f64; 3]> = path.iter().map(|p| p.pose.position.into()).collect();
            let truth: Vec<[f64; 3]> = path.iter().map(|p| p.truth.into()).collect();
            let period = match (path.first(), path.last()) {
                (Some(first), Some(last)) if path.len() > 1 => {
                    secs_since(last.pose.t_ns, first.pose.t_ns) / (path.len() - 1) as f64
                }
                _ => return None,
            };
            lag(&estimate, &truth).map(|frames| frames * period)
        })
        .collect();
    lags.iter().sum::<f64>() / lags.len().max(1) as f64
}

/// How many frames `estimate` trails `truth`: the shift L maximising the normalised
/// cross-correlation of e_k and x_(k-L) (each mean-subtracted, the three axes summed) over
/// |L| <= `MAX_LAG`, every shift over the same frames k of the estimate (those with a finite
/// estimate and room for every shift), refined between frames by the parabola through the peak
/// and its neighbours. None when no peak lies inside the range.
pub fn lag(estimate: &[[f64; 3]], truth: &[[f64; 3]]) -> Option<f64> {
    let n = estimate.len().min(truth.len());
    let range = MAX_LAG as isize + 1;
    let frames: Vec<usize> = (range as usize..n.saturating_sub(range as usize))
        .filter(|&k| estimate[k].iter().all(|c| c.is_finite()))
        .collect();
    if frames.len() < 2 {
        return None;
    }
    let count = frames.len() as f64;
    let mut me = [0.0; 3];
    for &k in &frames {
        for (m, e) in me.iter_mut().zip(&estimate[k]) {
            *m += e / count;
        }
    }
    let e_norm: f64 = frames
        .iter()
        .map(|&k| {
            (0..3)
                .map(|c| (estimate[k][c] - me[c]).powi(2))
                .sum::<f64>()
        })
        .sum();
    let correlation = |shift: isize| -> f64 {
        let at = |k: usize| &truth[(k as isize - shift) as usize];
        let mut mx = [0.0; 3];
        for &k in &frames {
            for (m, x) in mx.iter_mut().zip(at(k)) {
                *m += x / count;
            }
        }
        let (mut sum, mut x_norm) = (0.0, 0.0);
        for &k in &frames {
            for c in 0..3 {
                let x = at(k)[c] - mx[c];
                sum += (estimate[k][c] - me[c]) * x;
                x_norm += x * x;
            }
        }
        sum / (e_norm * x_norm).sqrt()
    };
    let values: Vec<f64> = (-range..=range).map(correlation).collect();
    let peak = (1..values.len() - 1).max_by(|&a, &b| values[a].total_cmp(&values[b]))?;
    if peak == 1 || peak == values.len() - 2 {
        return None;
    }
    let (a, b, c) = (values[peak - 1], values[peak], values[peak + 1]);
    let curvature = a - 2.0 * b + c;
    let refine = if curvature < 0.0 {
        0.5 * (a - c) / curvature
    } else {
        0.0
    };
    Some((peak as isize - range) as f64 + refine)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_lag_is_the_delay_of_a_shifted_copy() {
        let truth: Vec<[f64; 3]> = (0..600)
            .map(|k| {
                let t = k as f64 * 0.01;
                [t.sin(), (1.3 * t).cos(), (0.7 * t).sin()]
            })
            .collect();
        for delay in [0usize, 3, 7] {
            let mut estimate = vec![[f64::NAN; 3]; delay];
            estimate.extend_from_slice(&truth[..truth.len() - delay]);
            let found = lag(&estimate, &truth).unwrap();
            assert!((found - delay as f64).abs() < 0.05, "{delay}: {found}");
        }
        // Half a frame late: the parabola finds it between frames.
        let half: Vec<[f64; 3]> = (0..600)
            .map(|k| {
                let t = (k as f64 - 0.5) * 0.01;
                [t.sin(), (1.3 * t).cos(), (0.7 * t).sin()]
            })
            .collect();
        let found = lag(&half, &truth).unwrap();
        assert!((found - 0.5).abs() < 0.1, "{found}");
    }
}

//! The overlapping Allan deviation of one sensor axis recorded at rest (IEEE Std 952-1997 and
//! 1554-2005), over octave-spaced averaging times: white noise falls with slope -1/2, a flicker
//! floor is flat, a random walk rises with slope +1/2, a linear drift with slope +1.
//!
//! For averaging factor m (tau = m tau0) and readings y_0..y_{N-1}:
//! sigma^2(tau) = 1 / (2 (N - 2m + 1)) sum_j (ybar_{j+m} - ybar_j)^2, ybar_j the mean of
//! y_j..y_{j+m-1}. The sums come from the `allan` crate, fed the readings as frequency data.

use allan::{Config, DataType, Style};

/// The Allan deviation at one averaging time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AllanPoint {
    /// Samples averaged (m).
    pub averaged: usize,
    /// Averaging time, s (m times the sample interval).
    pub tau: f64,
    /// Allan deviation, in the readings' unit (T).
    pub deviation: f64,
}

/// Octave averaging factors 1, 2, 4, ... up to a quarter of the record, so that the longest
/// still averages about N/2 overlapping differences rather than a handful.
pub fn octave_factors(samples: usize) -> Vec<usize> {
    let mut factors = Vec::new();
    let mut m = 1;
    while 4 * m <= samples {
        factors.push(m);
        m *= 2;
    }
    factors
}

/// The overlapping Allan deviation of `readings` (equally spaced by `interval` seconds) at every
/// octave averaging factor [`octave_factors`] gives. Empty below 4 readings.
pub fn overlapping_allan_deviation(readings: &[f64], interval: f64) -> Vec<AllanPoint> {
    // The crate integrates frequency data into a running sum; about the mean that sum stays
    // within a few sigma sqrt(N) instead of growing to N times a 50 uT offset, whose rounding
    // would eat into differences of nT.
    let mean = readings.iter().sum::<f64>() / readings.len().max(1) as f64;
    octave_factors(readings.len())
        .into_iter()
        .filter_map(|m| {
            let mut estimator = Config::new()
                .style(Style::SingleTau(m as u32))
                .max_tau(m)
                .data_type(DataType::Frequency)
                .build_allan();
            for y in readings {
                estimator.record(y - mean);
            }
            // The crate records the integral before adding each reading: one more record closes
            // it over the last reading (the value recorded itself never enters).
            estimator.record(0.0);
            let deviation = estimator.get(m)?.deviation()?;
            Some(AllanPoint {
                averaged: m,
                tau: m as f64 * interval,
                deviation,
            })
        })
        .collect()
}

/// The bias instability: the Allan deviation's minimum over the averaging times and where it
/// falls. `None` for an empty curve.
pub fn minimum(curve: &[AllanPoint]) -> Option<AllanPoint> {
    curve
        .iter()
        .copied()
        .min_by(|a, b| a.deviation.total_cmp(&b.deviation))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The definition summed directly: an independent check of the crate's sums and of the
    /// last reading's inclusion.
    fn by_definition(y: &[f64], m: usize) -> f64 {
        let means: Vec<f64> = (0..=y.len() - m)
            .map(|j| y[j..j + m].iter().sum::<f64>() / m as f64)
            .collect();
        let terms = y.len() - 2 * m + 1;
        let sum: f64 = (0..terms).map(|j| (means[j + m] - means[j]).powi(2)).sum();
        (sum / (2.0 * terms as f64)).sqrt()
    }

    #[test]
    fn octaves_stop_at_a_quarter_of_the_record() {
        assert_eq!(octave_factors(3), Vec::<usize>::new());
        assert_eq!(octave_factors(4), vec![1]);
        assert_eq!(octave_factors(64), vec![1, 2, 4, 8, 16]);
        assert_eq!(octave_factors(63), vec![1, 2, 4, 8]);
    }

    #[test]
    fn matches_the_definition_summed_directly() {
        // A deterministic, irregular series with an offset like the Earth's field.
        let y: Vec<f64> = (0..203)
            .map(|k| 5e-5 + 1e-7 * ((k as f64 * 0.7).sin() + (k as f64 * 0.13).cos() * 0.5))
            .collect();
        let curve = overlapping_allan_deviation(&y, 0.008);
        assert_eq!(curve.len(), octave_factors(y.len()).len());
        for point in &curve {
            let expected = by_definition(&y, point.averaged);
            assert!(
                (point.deviation - expected).abs() <= 1e-9 * expected,
                "m = {}: {} against {expected}",
                point.averaged,
                point.deviation
            );
            assert_eq!(point.tau, point.averaged as f64 * 0.008);
        }
    }

    #[test]
    fn a_linear_drift_gives_drift_times_tau_over_root_two() {
        // y = 5e-5 T + d t: consecutive means differ by d tau exactly.
        let (drift, interval) = (2e-9, 0.01);
        let y: Vec<f64> = (0..4096)
            .map(|k| 5e-5 + drift * k as f64 * interval)
            .collect();
        for point in overlapping_allan_deviation(&y, interval) {
            let expected = drift * point.tau / 2f64.sqrt();
            assert!(
                (point.deviation - expected).abs() <= 1e-6 * expected,
                "tau = {}: {} against {expected}",
                point.tau,
                point.deviation
            );
        }
    }

    #[test]
    fn the_minimum_is_the_smallest_deviation() {
        let curve = [(1, 3.0), (2, 2.0), (4, 2.5)].map(|(m, d)| AllanPoint {
            averaged: m,
            tau: m as f64,
            deviation: d,
        });
        assert_eq!(minimum(&curve).unwrap().averaged, 2);
        assert!(minimum(&[]).is_none());
    }
}

//! The quantisation step of one sensor axis: the lattice its readings sit on, if they do.
//! An ADC's readings are k q (plus an offset); the smallest gap between distinct readings is q
//! when the noise dithers across neighbouring steps, and every other gap is a whole multiple.

/// What the readings say about their step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Step {
    /// Every reading is offset + k q for integers k: the step q (in the readings' unit).
    Lattice(f64),
    /// The readings are not on a common lattice (or its step is below what they resolve).
    NoneSeen,
    /// Every reading is the same value: the noise is below the step, which cannot be seen.
    Constant,
}

impl Step {
    /// The step, 0 when none is seen (the noise model's "no quantisation").
    pub fn size(self) -> f64 {
        match self {
            Step::Lattice(q) => q,
            Step::NoneSeen | Step::Constant => 0.0,
        }
    }
}

/// A gap counts as a whole number of steps within this fraction of a step: far above the
/// rounding of decimal CSV values (about 1e-16 of the reading, 1e-10 of a step), far below the
/// spacing of readings that are not on a lattice.
const LATTICE_TOLERANCE: f64 = 1e-4;

/// The step of `readings`: the smallest gap between distinct values, if every gap is a whole
/// multiple of it; refined to the span over the whole number of steps it covers.
pub fn quantisation_step(readings: &[f64]) -> Step {
    let mut distinct = readings.to_vec();
    distinct.sort_by(f64::total_cmp);
    distinct.dedup();
    if distinct.len() < 2 {
        return Step::Constant;
    }
    let gaps: Vec<f64> = distinct.windows(2).map(|w| w[1] - w[0]).collect();
    let smallest = gaps.iter().copied().fold(f64::INFINITY, f64::min);
    let on_lattice = gaps.iter().all(|gap| {
        let steps = gap / smallest;
        (steps - steps.round()).abs() <= LATTICE_TOLERANCE
    });
    if !on_lattice {
        return Step::NoneSeen;
    }
    let span = distinct[distinct.len() - 1] - distinct[0];
    Step::Lattice(span / (span / smallest).round())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_the_step_of_readings_on_a_lattice() {
        // 3 mG (3e-7 T) steps about an Earth-like offset, with gaps of 1, 2 and 5 steps, as
        // parsed from decimal text.
        let q = 3e-7;
        let readings: Vec<f64> = [0, 1, 3, 1, 8, 0, 3]
            .iter()
            .map(|k| format!("{:e}", 4.2e-5 + *k as f64 * q).parse().unwrap())
            .collect();
        let Step::Lattice(step) = quantisation_step(&readings) else {
            panic!("no lattice found");
        };
        assert!((step - q).abs() <= 1e-9 * q, "{step}");
    }

    #[test]
    fn readings_off_a_lattice_show_none() {
        let readings: Vec<f64> = (0..500).map(|k| 4.2e-5 + 1e-7 * (k as f64).sin()).collect();
        assert_eq!(quantisation_step(&readings), Step::NoneSeen);
        // Steps of 1 and 1.5: the gap of 1.5 is not a whole multiple of the smallest.
        assert_eq!(quantisation_step(&[0.0, 1.0, 2.5]), Step::NoneSeen);
    }

    #[test]
    fn one_value_is_constant() {
        assert_eq!(quantisation_step(&[1e-5; 10]), Step::Constant);
        assert_eq!(Step::Constant.size(), 0.0);
    }
}

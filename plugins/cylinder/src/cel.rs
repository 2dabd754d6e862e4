//! Bulirsch's generalised complete elliptic integral
//!
//! cel(kc, p, c, s) = integral over [0, pi/2] of
//! (c cos^2 t + s sin^2 t) / ((cos^2 t + p sin^2 t) sqrt(cos^2 t + kc^2 sin^2 t)) dt
//!
//! (R. Bulirsch, "Numerical calculation of elliptic integrals and elliptic functions. III",
//! Numer. Math. 13, 305-315 (1969)), with K(m) = cel(sqrt(1-m), 1, 1, 1), E(m) = cel(sqrt(1-m), 1, 1,
//! 1-m), Pi(n, m) = cel(sqrt(1-m), 1-n, 1, 1). For p < 0 it is the Cauchy principal value.
//!
//! The iteration is Bulirsch's (the one magpylib uses): an arithmetic-geometric-mean recurrence in kc
//! that converges quadratically; it stops when two means agree to 1e-8, which leaves an error near
//! 1e-16. [`cel_lanes`] runs several integrals in lock-step from a *prepared* state (the state after
//! the first step), so that a caller can set that state from exact expressions where the first step
//! would cancel (the cylinder's radial terms near its axis), and so that independent integrals
//! overlap in the processor.

/// Stop when consecutive means agree to this (relative); the result is then good to ~1e-16.
const TOLERANCE: f64 = 1e-8;
/// The iteration converges quadratically: 1e-300 < kc needs fewer than 12 steps.
const MAX_STEPS: usize = 40;

/// The state of Bulirsch's iteration for one integral after its first step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CelState {
    /// Current complementary modulus (|kc| at the start).
    pub qc: f64,
    /// The recurrence's running p (from the transformed p's square root plus kc over it).
    pub p: f64,
    /// The previous mean (1 after the first step).
    pub g: f64,
    /// The recurrence's running coefficient c of the numerator.
    pub c: f64,
    /// The recurrence's running coefficient s of the numerator.
    pub s: f64,
    /// The current mean.
    pub em: f64,
    /// |kc| times the product of the means so far.
    pub kk: f64,
}

impl CelState {
    /// The prepared state of cel(kc, p, c, s): the parameter transformation (p <= 0 included) and
    /// the first step. kc must not be zero.
    #[inline]
    pub fn new(kc: f64, p: f64, c: f64, s: f64) -> CelState {
        let kc = kc.abs();
        let (mut p, mut c, mut s) = (p, c, s);
        if p > 0.0 {
            p = p.sqrt();
            s /= p;
        } else {
            let f = kc * kc;
            let g = 1.0 - p;
            let q = (1.0 - f) * (s - c * p);
            p = ((f - p) / g).sqrt();
            c = (c - s) / g;
            s = -q / (g * g * p) + c * p;
        }
        Self::after_first_step(kc, p, c, s)
    }

    /// The first step from the transformed parameters (p > 0 already its square root).
    #[inline]
    pub fn after_first_step(kc: f64, p: f64, c: f64, s: f64) -> CelState {
        let g = kc / p;
        CelState {
            qc: kc,
            p: p + g,
            g: 1.0,
            c: c + s / p,
            s: 2.0 * (s + c * g),
            em: 1.0 + kc,
            kk: kc,
        }
    }
}

/// Runs N prepared integrals to convergence in lock-step (a lane that has converged takes further
/// steps harmlessly: they leave its value unchanged to rounding) and returns their values. A lane
/// with kc = 0 (a logarithmic singularity) does not converge: it returns NaN after `MAX_STEPS`.
#[inline]
pub fn cel_lanes<const N: usize>(mut st: [CelState; N]) -> [f64; N] {
    let converged = |st: &[CelState; N]| st.iter().all(|l| (l.g - l.qc).abs() <= l.g * TOLERANCE);
    let mut steps = 0;
    while !converged(&st) {
        if steps == MAX_STEPS {
            return [f64::NAN; N];
        }
        steps += 1;
        for l in st.iter_mut() {
            l.qc = 2.0 * l.kk.sqrt();
            l.kk = l.em * l.qc;
            let g = l.kk / l.p;
            let c = l.c;
            l.c = c + l.s / l.p;
            l.s = 2.0 * (l.s + c * g);
            l.p += g;
            l.g = l.em;
            l.em += l.qc;
        }
    }
    st.map(|l| std::f64::consts::FRAC_PI_2 * (l.s + l.c * l.em) / (l.em * (l.em + l.p)))
}

/// cel(kc, p, c, s); NaN for kc = 0 (where the integral diverges unless c = s = 0).
pub fn cel(kc: f64, p: f64, c: f64, s: f64) -> f64 {
    if kc == 0.0 {
        return f64::NAN;
    }
    cel_lanes([CelState::new(kc, p, c, s)])[0]
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn close(a: f64, b: f64, tol: f64) {
        assert!(
            (a - b).abs() <= tol * b.abs(),
            "{a:e} vs {b:e} ({:e})",
            (a - b) / b
        );
    }

    #[test]
    fn published_values() {
        // K(m), E(m): Abramowitz & Stegun Table 17.1 / DLMF 19 (m = k^2), to 16 digits.
        let k = |m: f64| cel((1.0 - m).sqrt(), 1.0, 1.0, 1.0);
        let e = |m: f64| cel((1.0 - m).sqrt(), 1.0, 1.0, 1.0 - m);
        close(k(0.0), FRAC_PI_2, 1e-15);
        close(k(0.5), 1.854_074_677_301_372, 1e-15);
        close(k(0.75), 2.156_515_647_499_643, 1e-15);
        close(k(0.9), 2.578_092_113_348_173, 1e-15);
        close(k(0.99), 3.695_637_362_989_875, 1e-14);
        close(e(0.5), 1.350_643_881_047_675, 1e-15);
        close(e(0.9), 1.104_774_732_704_073, 1e-15);
        close(e(0.99), 1.015_993_545_025_224, 1e-14);
        // K(k = sin 45 deg) = Gamma(1/4)^2 / (4 sqrt(pi)).
        close(
            k(0.5),
            3.625_609_908_221_908f64.powi(2) / (4.0 * PI.sqrt()),
            1e-15,
        );
        // Pi(n, 0) = pi / (2 sqrt(1 - n)), n < 1; for n > 1 the principal value is 0.
        for n in [-3.0, -0.5, 0.3, 0.9] {
            close(
                cel(1.0, 1.0 - n, 1.0, 1.0),
                FRAC_PI_2 / (1.0 - n).sqrt(),
                1e-15,
            );
        }
        // kc = 1: the integrand is rational: (pi/2) (c + s / sqrt p) / (1 + sqrt p), p > 0.
        for (p, c, s) in [(0.3, 1.0, -1.0), (4.0, 2.0, 0.5), (1e-6, 1.0, 1e-3)] {
            let q: f64 = f64::sqrt(p);
            close(
                cel(1.0, p, c, s),
                FRAC_PI_2 * (c + s / q) / (1.0 + q),
                1e-14,
            );
        }
        // cel(kc, 1, 1, -1) = (2E - (1 + kc^2) K) / (1 - kc^2)... checked where it does not cancel.
        let (kc, m) = (0.3f64, 1.0 - 0.09);
        close(
            cel(kc, 1.0, 1.0, -1.0),
            (2.0 * e(m) - (1.0 + kc * kc) * k(m)) / m,
            1e-14,
        );
        assert!(cel(0.0, 1.0, 1.0, 1.0).is_nan());
    }

    #[test]
    fn agrees_with_the_ellip_crate() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut worst: f64 = 0.0;
        for _ in 0..20_000 {
            let kc = 10f64.powf(rng.random_range(-8.0..1.0));
            let p = if rng.random_bool(0.8) {
                10f64.powf(rng.random_range(-8.0..2.0))
            } else {
                -10f64.powf(rng.random_range(-3.0..1.0))
            };
            let c = rng.random_range(-2.0..2.0);
            let s = rng.random_range(-2.0..2.0);
            let ours = cel(kc, p, c, s);
            let theirs = ellip::cel(kc, p, c, s).unwrap();
            // Relative to the scale of the terms, not the (possibly cancelling) value.
            let scale = cel(kc, p.abs(), c.abs(), s.abs());
            worst = worst.max((ours - theirs).abs() / scale);
        }
        assert!(worst < 1e-13, "worst {worst:e}");
    }

    #[test]
    fn lanes_equal_single_calls() {
        let args = [
            (0.5, 1.0, 1.0, -1.0),
            (1e-3, 0.25, 1.0, 0.5),
            (0.9, 0.0, 1.0, 0.0),
            (2.0, -0.5, 1.0, 1.0),
        ];
        let lanes = cel_lanes(args.map(|(k, p, c, s)| CelState::new(k, p, c, s)));
        for ((k, p, c, s), v) in args.iter().zip(lanes) {
            close(v, cel(*k, *p, *c, *s), 1e-15);
        }
        // p = 0, s = 0: the integrand is c / sqrt(cos^2 + kc^2 sin^2): c K.
        close(cel(0.6, 0.0, 1.0, 0.0), cel(0.6, 1.0, 1.0, 1.0), 1e-15);
    }
}

//! The stopping tolerances every built-in solver takes (`ftol`, `xtol`, `gtol`: the thresholds of
//! [`super::decrement_converged`], [`super::step_converged`] and [`super::gradient_converged`]),
//! written once: their defaults (serde's `default = "...::ftol"` paths), their catalog entries
//! and their check, so that the solvers cannot drift apart on them.

use crate::catalog::KeyInfo;
use crate::error::{positive, Invalid};

/// The default relative cost test.
pub fn ftol() -> f64 {
    1e-12
}

/// The default relative step test.
pub fn xtol() -> f64 {
    1e-10
}

/// The default gradient (cosine) test.
pub fn gtol() -> f64 {
    1e-10
}

/// The default absolute chi-square test for whitened problems.
pub fn chi_square_tol() -> f64 {
    1e-6
}

/// The floor [`super::gain_threshold`] takes for `problem` at `chi_square_tol`: the tolerance
/// when the problem's cost is a chi-square, else none.
pub fn chi_square_floor(problem: &dyn crate::Problem, chi_square_tol: f64) -> f64 {
    if problem.whitened() {
        chi_square_tol
    } else {
        0.0
    }
}

/// The catalog entry of `chi_square_tol`.
pub const CHI_SQUARE_TOL_KEY: KeyInfo = KeyInfo {
    name: "chi_square_tol",
    kind: "number",
    default: "1e-6",
    doc: "absolute chi-square left to gain at which a whitened solve stops (0: off)",
};

/// The catalog entry of `ftol`; `doc` says what the solver compares it with.
pub const fn ftol_key(doc: &'static str) -> KeyInfo {
    KeyInfo {
        name: "ftol",
        kind: "number",
        default: "1e-12",
        doc,
    }
}

/// The catalog entry of `xtol`.
pub const XTOL_KEY: KeyInfo = KeyInfo {
    name: "xtol",
    kind: "number",
    default: "1e-10",
    doc: "relative step test",
};

/// The catalog entry of `gtol`.
pub const GTOL_KEY: KeyInfo = KeyInfo {
    name: "gtol",
    kind: "number",
    default: "1e-10",
    doc: "gradient (cosine) test",
};

/// Each tolerance must be positive and finite, `chi_square_tol` zero or more (zero turns it off);
/// the first that is not is named.
pub fn check(ftol: f64, xtol: f64, gtol: f64, chi_square_tol: f64) -> Result<(), Invalid> {
    for (key, v) in [("ftol", ftol), ("xtol", xtol), ("gtol", gtol)] {
        positive(key, Some(v))?;
    }
    if !(chi_square_tol.is_finite() && chi_square_tol >= 0.0) {
        return Err(Invalid::new(
            "chi_square_tol",
            chi_square_tol,
            "must be zero or more, and finite",
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_catalog_defaults_are_the_serde_defaults() {
        let parsed = |text: &str| text.parse::<f64>().unwrap();
        assert_eq!(parsed(ftol_key("").default), ftol());
        assert_eq!(parsed(XTOL_KEY.default), xtol());
        assert_eq!(parsed(GTOL_KEY.default), gtol());
        assert_eq!(parsed(CHI_SQUARE_TOL_KEY.default), chi_square_tol());
    }

    #[test]
    fn the_first_tolerance_not_positive_is_named() {
        assert!(check(ftol(), xtol(), gtol(), chi_square_tol()).is_ok());
        assert!(check(ftol(), xtol(), gtol(), 0.0).is_ok());
        let key = |ftol, xtol, gtol, chi2| check(ftol, xtol, gtol, chi2).unwrap_err().key;
        assert_eq!(key(0.0, -1.0, f64::NAN, 0.0), "ftol");
        assert_eq!(key(1e-3, -1.0, f64::NAN, 0.0), "xtol");
        assert_eq!(key(1e-3, 1e-3, f64::NAN, 0.0), "gtol");
        assert_eq!(key(1e-3, 1e-3, f64::INFINITY, 0.0), "gtol");
        assert_eq!(key(1e-3, 1e-3, 1e-3, -1e-9), "chi_square_tol");
        assert_eq!(key(1e-3, 1e-3, 1e-3, f64::NAN), "chi_square_tol");
    }
}

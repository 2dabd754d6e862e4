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

/// Each tolerance must be positive and finite; the first that is not is named.
pub fn check(ftol: f64, xtol: f64, gtol: f64) -> Result<(), Invalid> {
    for (key, v) in [("ftol", ftol), ("xtol", xtol), ("gtol", gtol)] {
        positive(key, Some(v))?;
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
    }

    #[test]
    fn the_first_tolerance_not_positive_is_named() {
        assert!(check(ftol(), xtol(), gtol()).is_ok());
        let key = |ftol, xtol, gtol| check(ftol, xtol, gtol).unwrap_err().key;
        assert_eq!(key(0.0, -1.0, f64::NAN), "ftol");
        assert_eq!(key(1e-3, -1.0, f64::NAN), "xtol");
        assert_eq!(key(1e-3, 1e-3, f64::NAN), "gtol");
        assert_eq!(key(1e-3, 1e-3, f64::INFINITY), "gtol");
    }
}

//! The point-dipole field model (seed study Eq. 1):
//! B(r) = mu0 / (4 pi) [3 (m.r) r / |r|^5 - m / |r|^3], r = point - magnet position.
//!
//! The moment comes from the config directly, or from remanence and volume (m = Br V / mu0), or from
//! remanence and a cylinder's diameter and height.

#![warn(missing_docs)]

use magtrack_core::catalog::{KeyInfo, PluginKind};
use magtrack_core::units::{FluxDensity, Length, Moment, Volume};
use magtrack_core::{strength, FieldJacobian, FieldModel, Invalid, MagnetState, MU0};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// Link anchor: `magtrack::plugins::link` references it so that a binary keeps this crate and its
/// plugin registrations. Never inlined, so the reference reaches this crate.
#[inline(never)]
pub fn link() {}

/// A point dipole. Give `moment`, or `remanence` with `volume`, or `remanence` with `diameter` and
/// `height` (a cylinder magnetised along its axis).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Dipole {
    /// The moment's magnitude, given directly.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub moment: Option<Moment>,
    /// The magnet's remanence Br, for m = Br V / mu0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub remanence: Option<FluxDensity>,
    /// The magnet's volume V.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub volume: Option<Volume>,
    /// A cylinder's diameter, for V with `height`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diameter: Option<Length>,
    /// A cylinder's height, along its moment.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub height: Option<Length>,
}

magtrack_core::register_plugin! {
    kind: PluginKind::FieldModel,
    name: "dipole",
    summary: "point dipole (Eq. 1) with analytic Jacobian; moment given or from remanence and volume",
    keys: &[
        KeyInfo { name: "moment", kind: "magnetic moment", default: "from remanence", doc: "moment magnitude" },
        KeyInfo { name: "remanence", kind: "flux density", default: "none", doc: "Br; with volume or diameter+height gives m = Br V / mu0" },
        KeyInfo { name: "volume", kind: "volume", default: "none", doc: "magnet volume" },
        KeyInfo { name: "diameter", kind: "length", default: "none", doc: "cylinder diameter" },
        KeyInfo { name: "height", kind: "length", default: "none", doc: "cylinder height (along the moment)" },
    ],
    example: "moment = \"1.04 A m^2\"",
}

impl Dipole {
    /// A dipole of the given moment magnitude, A m^2.
    pub fn with_moment(moment: f64) -> Self {
        Dipole {
            moment: Some(Moment::new(moment)),
            remanence: None,
            volume: None,
            diameter: None,
            height: None,
        }
    }

    fn cylinder_volume(&self) -> Option<f64> {
        match (self.diameter, self.height) {
            (Some(d), Some(h)) => Some(std::f64::consts::PI * d.si * d.si / 4.0 * h.si),
            _ => None,
        }
    }

    /// Magnet volume, m^3, when the config gives one.
    pub fn volume(&self) -> Option<f64> {
        self.volume.map(|v| v.si).or_else(|| self.cylinder_volume())
    }
}

/// Dipole field (Eq. 1) at offset `r` = point - magnet position, for moment `m`.
#[inline]
pub fn dipole_field(m: &Vector3<f64>, r: &Vector3<f64>) -> Vector3<f64> {
    let inv_r2 = 1.0 / r.norm_squared();
    let k = MU0 / (4.0 * std::f64::consts::PI) * inv_r2 * inv_r2.sqrt();
    (r * (3.0 * m.dot(r) * inv_r2) - m) * k
}

/// Dipole field and its Jacobian with respect to the magnet position p (= -dB/dr) and moment m:
/// dB_i/dr_j = 3 mu0 / (4 pi |r|^5) [m_i r_j + m_j r_i + (m.r) delta_ij - 5 (m.r) r_i r_j / |r|^2],
/// dB/dm = mu0 / (4 pi) [3 r r^T / |r|^5 - I / |r|^3].
#[inline]
pub fn dipole_field_and_jacobian(
    m: &Vector3<f64>,
    r: &Vector3<f64>,
) -> (Vector3<f64>, FieldJacobian) {
    let r2 = r.norm_squared();
    let inv_r2 = 1.0 / r2;
    let inv_r3 = inv_r2 * inv_r2.sqrt();
    let k3 = MU0 / (4.0 * std::f64::consts::PI) * inv_r3;
    let mr = m.dot(r);
    let field = (r * (3.0 * mr * inv_r2) - m) * k3;
    let k5 = 3.0 * k3 * inv_r2;
    let rr = r * r.transpose();
    let d_r = (m * r.transpose() + r * m.transpose() + Matrix3::from_diagonal_element(mr)
        - rr * (5.0 * mr * inv_r2))
        * k5;
    let d_moment = rr * (3.0 * k3 * inv_r2) - Matrix3::from_diagonal_element(k3);
    (
        field,
        FieldJacobian {
            d_position: -d_r,
            d_moment,
        },
    )
}

#[typetag::serde(name = "dipole")]
impl FieldModel for Dipole {
    fn moment(&self) -> f64 {
        strength::moment(self.moment, self.remanence, self.volume())
    }

    fn geometry(&self) -> Option<serde_json::Value> {
        let mut g = serde_json::Map::new();
        if let (Some(d), Some(h)) = (self.diameter, self.height) {
            g.insert("shape".into(), "cylinder".into());
            g.insert("diameter".into(), d.si.into());
            g.insert("height".into(), h.si.into());
        }
        if let Some(v) = self.volume() {
            g.insert("volume".into(), v.into());
        }
        if let Some(br) = self.remanence {
            g.insert("remanence".into(), br.si.into());
        }
        (!g.is_empty()).then_some(serde_json::Value::Object(g))
    }

    fn validate(&self) -> Result<(), Invalid> {
        strength::positive("volume", self.volume.map(|q| q.si))?;
        strength::positive("diameter", self.diameter.map(|q| q.si))?;
        strength::positive("height", self.height.map(|q| q.si))?;
        if self.diameter.is_some() != self.height.is_some() {
            return Err(Invalid::new(
                if self.diameter.is_some() {
                    "height"
                } else {
                    "diameter"
                },
                "missing",
                "a cylinder needs both diameter and height",
            ));
        }
        strength::check(
            self.moment,
            self.remanence,
            self.volume(),
            "volume, or diameter and height",
        )
    }

    fn field(&self, magnet: &MagnetState, point: &Vector3<f64>) -> Vector3<f64> {
        dipole_field(&magnet.moment, &(point - magnet.position))
    }

    fn field_and_jacobian(
        &self,
        magnet: &MagnetState,
        point: &Vector3<f64>,
    ) -> (Vector3<f64>, FieldJacobian) {
        dipole_field_and_jacobian(&magnet.moment, &(point - magnet.position))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use magtrack_core::field::central_difference_jacobian;
    use rand::{Rng, SeedableRng};

    #[test]
    fn on_axis_and_equatorial_closed_forms() {
        let m = 1.04;
        let model = Dipole::with_moment(m);
        for &d in &[0.05, 0.1, 0.2, 0.3] {
            let state = MagnetState {
                position: Vector3::new(0.01, -0.02, 0.03),
                moment: Vector3::new(0.0, 0.0, m),
            };
            let axial = model.field(&state, &(state.position + Vector3::new(0.0, 0.0, d)));
            let expected = MU0 * m / (2.0 * std::f64::consts::PI * d.powi(3));
            assert!((axial.z - expected).abs() < 1e-12 * expected);
            assert!(axial.x.abs() < 1e-15 * expected && axial.y.abs() < 1e-15 * expected);

            let equatorial = model.field(&state, &(state.position + Vector3::new(d, 0.0, 0.0)));
            let expected = MU0 * m / (4.0 * std::f64::consts::PI * d.powi(3));
            assert!((equatorial.z + expected).abs() < 1e-12 * expected);
        }
    }

    #[test]
    fn moment_from_remanence_and_cylinder_matches_the_seed_magnet() {
        let model = Dipole {
            moment: None,
            remanence: Some(FluxDensity::new(1.45)),
            volume: None,
            diameter: Some(Length::new(0.01905)),
            height: Some(Length::new(0.003175)),
        };
        model.validate().unwrap();
        let v = model.volume().unwrap();
        assert!((v - 9.05e-7).abs() < 0.01e-7, "{v}");
        assert!((model.moment() - 1.04).abs() < 0.01, "{}", model.moment());
    }

    #[test]
    fn analytic_jacobian_matches_central_differences() {
        let model = Dipole::with_moment(1.0);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for _ in 0..200 {
            let state = MagnetState {
                position: Vector3::from_fn(|_, _| rng.random_range(-0.2..0.2)),
                moment: Vector3::from_fn(|_, _| rng.random_range(-1.5..1.5)),
            };
            let direction = Vector3::<f64>::from_fn(|_, _| rng.random_range(-1.0..1.0)).normalize();
            let point = state.position + direction * rng.random_range(0.03..0.4);
            let (b, analytic) = model.field_and_jacobian(&state, &point);
            let (b_fd, numeric) = central_difference_jacobian(&model, &state, &point);
            assert!((b - b_fd).norm() <= 1e-14 * b.norm());
            let rel = |a: &Matrix3<f64>, n: &Matrix3<f64>| (a - n).norm() / n.norm();
            assert!(rel(&analytic.d_position, &numeric.d_position) < 1e-6);
            assert!(rel(&analytic.d_moment, &numeric.d_moment) < 1e-6);
            // dB/dr is symmetric and trace-free (curl- and divergence-free field).
            let d_r = -analytic.d_position;
            assert!((d_r - d_r.transpose()).norm() < 1e-12 * d_r.norm());
            assert!(d_r.trace().abs() < 1e-12 * d_r.norm());
        }
    }

    #[test]
    fn validation_names_the_bad_key() {
        let bad = Dipole {
            moment: Some(Moment::new(-1.0)),
            ..Dipole::with_moment(1.0)
        };
        assert_eq!(bad.validate().unwrap_err().key, "moment");
        let half_cylinder = Dipole {
            moment: None,
            remanence: Some(FluxDensity::new(1.4)),
            volume: None,
            diameter: Some(Length::new(0.01)),
            height: None,
        };
        assert_eq!(half_cylinder.validate().unwrap_err().key, "height");
    }
}

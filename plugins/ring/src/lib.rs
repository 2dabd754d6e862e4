//! An axially magnetised ring (field model `ring`): an annular cylinder of outer diameter Do,
//! inner diameter Di and height h, written as a plugin outside the core on top of the exact
//! cylinder of `magtrack-cylinder`.
//!
//! A uniformly magnetised ring is the solid cylinder of diameter Do minus the solid cylinder of
//! diameter Di with the same polarisation J (superposition of the magnetisation). The ring's moment
//! |m| fixes J from the ring's own volume, J = mu0 |m| / V (V = pi (Ro^2 - Ri^2) h), so each
//! cylinder is handed the moment that gives it that J: m_outer = s_o m and m_inner = s_i m with
//! s_o = V_outer / V and s_i = V_inner / V (s_o - s_i = 1). Then
//!
//! B = B_outer(s_o m) - B_inner(s_i m),
//! dB/dposition = dB_outer/dposition - dB_inner/dposition,
//! dB/dm = s_o dB_outer/dm' - s_i dB_inner/dm' (chained through the scaling).
//!
//! Singular points are the cylinders': on a rim the cylinder with that rim contributes zero (the
//! other one its field there), on a mantle the mean of the two sides. magpylib's `CylinderSegment`
//! returns the same.

#![warn(missing_docs)]

use magtrack_core::catalog::{KeyInfo, PluginKind};
use magtrack_core::units::{FluxDensity, Length, Moment};
use magtrack_core::{strength, FieldJacobian, FieldModel, Invalid, MagnetState};
use magtrack_cylinder::Cylinder;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Link anchor: `magtrack::plugins::link` references it so that a binary keeps this crate and its
/// plugin registrations. Never inlined, so the reference reaches this crate.
#[inline(never)]
pub fn link() {}

/// An axially magnetised ring. Give `outer_diameter`, `inner_diameter` (smaller) and `height`,
/// and `moment` or `remanence` (m = Br V / mu0 with the ring's volume V).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ring {
    /// Moment magnitude, A m^2; exactly one of this and `remanence` is given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub moment: Option<Moment>,
    /// Remanence Br, T: gives the moment Br V / mu0 from the ring's volume.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub remanence: Option<FluxDensity>,
    /// Outer diameter Do, m.
    pub outer_diameter: Length,
    /// Diameter Di of the hole, m; less than `outer_diameter`.
    pub inner_diameter: Length,
    /// Height along the moment, m.
    pub height: Length,
}

magtrack_core::register_plugin! {
    kind: PluginKind::FieldModel,
    name: "ring",
    summary: "axially magnetised ring: exact cylinder outer minus inner, inside and outside, analytic Jacobian",
    keys: &[
        KeyInfo { name: "moment", kind: "magnetic moment", default: "from remanence", doc: "moment magnitude" },
        KeyInfo { name: "remanence", kind: "flux density", default: "none", doc: "Br; gives m = Br V / mu0 (V the ring's volume)" },
        KeyInfo { name: "outer_diameter", kind: "length", default: "required", doc: "outer diameter" },
        KeyInfo { name: "inner_diameter", kind: "length", default: "required", doc: "diameter of the hole, less than outer_diameter" },
        KeyInfo { name: "height", kind: "length", default: "required", doc: "ring height (along the moment)" },
    ],
    example: "remanence = \"1.3 T\", outer_diameter = \"10 mm\", inner_diameter = \"5 mm\", height = \"3 mm\"",
}

impl Ring {
    /// A ring of the given moment magnitude (A m^2), outer and inner diameter and height (m).
    pub fn with_moment(moment: f64, outer_diameter: f64, inner_diameter: f64, height: f64) -> Self {
        Ring {
            moment: Some(Moment::new(moment)),
            remanence: None,
            outer_diameter: Length::new(outer_diameter),
            inner_diameter: Length::new(inner_diameter),
            height: Length::new(height),
        }
    }

    /// A ring of remanence `br` (T), outer and inner diameter and height (m).
    pub fn with_remanence(br: f64, outer_diameter: f64, inner_diameter: f64, height: f64) -> Self {
        Ring {
            moment: None,
            remanence: Some(FluxDensity::new(br)),
            outer_diameter: Length::new(outer_diameter),
            inner_diameter: Length::new(inner_diameter),
            height: Length::new(height),
        }
    }

    /// The ring's volume, pi (Ro^2 - Ri^2) h, m^3.
    pub fn volume(&self) -> f64 {
        let (ro, ri) = (self.outer_diameter.si / 2.0, self.inner_diameter.si / 2.0);
        PI * (ro - ri) * (ro + ri) * self.height.si
    }

    /// The solid cylinder the ring is cut from (its moment parameter unused: the field takes the
    /// moment from the magnet state).
    pub fn outer(&self) -> Cylinder {
        Cylinder::with_moment(1.0, self.outer_diameter.si, self.height.si)
    }

    /// The hole, as a solid cylinder.
    pub fn inner(&self) -> Cylinder {
        Cylinder::with_moment(1.0, self.inner_diameter.si, self.height.si)
    }

    /// The moment scalings (s_o, s_i) = (V_outer, V_inner) / V that give both cylinders the
    /// ring's polarisation.
    #[inline]
    pub fn scalings(&self) -> (f64, f64) {
        let (ro, ri) = (self.outer_diameter.si / 2.0, self.inner_diameter.si / 2.0);
        let annulus = (ro - ri) * (ro + ri);
        (ro * ro / annulus, ri * ri / annulus)
    }

    /// Field of the ring with centre `magnet.position` and moment `magnet.moment` at `point`.
    #[inline]
    pub fn ring_field(&self, magnet: &MagnetState, point: &Vector3<f64>) -> Vector3<f64> {
        let (so, si) = self.scalings();
        let scaled = |s: f64| MagnetState {
            position: magnet.position,
            moment: magnet.moment * s,
        };
        self.outer().cylinder_field(&scaled(so), point)
            - self.inner().cylinder_field(&scaled(si), point)
    }

    /// Field and analytic Jacobian: the cylinders' differences, dB/dm chained through the scalings.
    #[inline]
    pub fn ring_field_and_jacobian(
        &self,
        magnet: &MagnetState,
        point: &Vector3<f64>,
    ) -> (Vector3<f64>, FieldJacobian) {
        let (so, si) = self.scalings();
        let scaled = |s: f64| MagnetState {
            position: magnet.position,
            moment: magnet.moment * s,
        };
        let (bo, jo) = self.outer().cylinder_field_and_jacobian(&scaled(so), point);
        let (bi, ji) = self.inner().cylinder_field_and_jacobian(&scaled(si), point);
        (
            bo - bi,
            FieldJacobian {
                d_position: jo.d_position - ji.d_position,
                d_moment: jo.d_moment * so - ji.d_moment * si,
            },
        )
    }
}

#[typetag::serde(name = "ring")]
impl FieldModel for Ring {
    fn moment(&self) -> f64 {
        strength::moment(self.moment, self.remanence, Some(self.volume()))
    }

    fn geometry(&self) -> Option<serde_json::Value> {
        Some(strength::geometry(
            "ring",
            &[
                ("outer_diameter", self.outer_diameter.si),
                ("inner_diameter", self.inner_diameter.si),
                ("height", self.height.si),
                ("volume", self.volume()),
            ],
            self.remanence,
        ))
    }

    fn validate(&self) -> Result<(), Invalid> {
        strength::positive("outer_diameter", Some(self.outer_diameter.si))?;
        strength::positive("inner_diameter", Some(self.inner_diameter.si))?;
        strength::positive("height", Some(self.height.si))?;
        if self.inner_diameter.si >= self.outer_diameter.si {
            return Err(Invalid::new(
                "inner_diameter",
                self.inner_diameter.si,
                format!(
                    "must be less than outer_diameter ({} m)",
                    self.outer_diameter.si
                ),
            ));
        }
        strength::check(
            self.moment,
            self.remanence,
            Some(self.volume()),
            "outer_diameter, inner_diameter and height",
        )
    }

    fn field(&self, magnet: &MagnetState, point: &Vector3<f64>) -> Vector3<f64> {
        self.ring_field(magnet, point)
    }

    fn field_and_jacobian(
        &self,
        magnet: &MagnetState,
        point: &Vector3<f64>,
    ) -> (Vector3<f64>, FieldJacobian) {
        self.ring_field_and_jacobian(magnet, point)
    }
}

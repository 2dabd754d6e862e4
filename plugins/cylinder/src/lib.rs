//! The exact field of a uniformly, axially magnetised cylinder (field model `cylinder`), outside
//! and inside, by the closed form of N. Derby and S. Olbert, "Cylindrical magnets and ideal
//! solenoids", Am. J. Phys. 78, 229 (2010), with Bulirsch's complete elliptic integral
//! [`cel`](cel::cel).
//!
//! The cylinder (radius R, height h) is centred at the magnet position with its axis along the
//! moment vector m; its polarisation is J = mu0 |m| / V (V = pi R^2 h), so the geometry stays fixed
//! and the field scales with |m|. In units of R, with the observer at (rho, z) in the cylinder's
//! frame, r = rho / R, zp = (z + h/2) / R, zm = (z - h/2) / R, and for each end
//! sq = sqrt(z_end^2 + (1 + r)^2), kc = sqrt((z_end^2 + (1 - r)^2) / (z_end^2 + (1 + r)^2)),
//! gamma = (1 - r) / (1 + r):
//!
//! B_rho = J / pi [cel(kc1, 1, 1, -1) / sq1 - cel(kc0, 1, 1, -1) / sq0],
//! B_z = J / (pi (1 + r)) [zp cel(kc1, gamma^2, 1, gamma) / sq1 - zm cel(kc0, gamma^2, 1, gamma) / sq0].
//!
//! The Jacobian is analytic. The magnet is a solenoid of surface current J / mu0 between the faces,
//! so dB/dz is J times the difference of the fields of unit current loops on the two rims (the loop
//! field in the stable cel form of Ortner et al. 2022 that magpylib uses, sharing kc with the field's
//! integrals); curl B = 0 gives dB_z/drho = dB_rho/dz, div B = 0 gives dB_rho/drho. With respect to
//! the moment vector, dB/dm = \[B u^T + (G \[r\]_x - \[B\]_x) \[u\]_x\] / |m| (u = m / |m|,
//! G = dB/dr, r = point - position): the scaling along u and the turning of the axis across it.
//!
//! Singular points. On the rims (rho = R and |z| = h/2, to 1e-15 relative, where B_rho diverges
//! logarithmically) the field and the Jacobian are returned as zero, as magpylib does. On the mantle
//! (rho = R exactly, |z| < h/2) B_z jumps by J: the value returned is the mean of the inside and
//! outside limits (magpylib returns the same). On the faces the field is continuous. A zero moment
//! gives a zero field and a zero Jacobian (the axis is undefined).

#![warn(missing_docs)]

pub mod cel;

use cel::{cel_lanes, CelState};
use magtrack_core::catalog::{KeyInfo, PluginKind};
use magtrack_core::units::{FluxDensity, Length, Moment};
use magtrack_core::{strength, FieldJacobian, FieldModel, Invalid, MagnetState, MU0};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_1_PI, PI};

/// Link anchor: `magtrack::plugins::link` references it so that a binary keeps this crate and its
/// plugin registrations. Never inlined, so the reference reaches this crate.
#[inline(never)]
pub fn link() {}

/// An axially magnetised cylinder. Give `diameter` and `height`, and `moment` or `remanence`
/// (m = Br V / mu0).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Cylinder {
    /// Moment magnitude, A m^2; exactly one of this and `remanence` is given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub moment: Option<Moment>,
    /// Remanence Br, T: gives the moment Br V / mu0 from the volume.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub remanence: Option<FluxDensity>,
    /// Diameter, m.
    pub diameter: Length,
    /// Height along the moment, m.
    pub height: Length,
}

magtrack_core::register_plugin! {
    kind: PluginKind::FieldModel,
    name: "cylinder",
    summary: "exact field of an axially magnetised cylinder (Derby-Olbert), inside and outside, analytic Jacobian",
    keys: &[
        KeyInfo { name: "moment", kind: "magnetic moment", default: "from remanence", doc: "moment magnitude" },
        KeyInfo { name: "remanence", kind: "flux density", default: "none", doc: "Br; gives m = Br V / mu0" },
        KeyInfo { name: "diameter", kind: "length", default: "required", doc: "cylinder diameter" },
        KeyInfo { name: "height", kind: "length", default: "required", doc: "cylinder height (along the moment)" },
    ],
    example: "remanence = \"1.45 T\", diameter = \"19.05 mm\", height = \"3.175 mm\"",
}

/// The field and the loop fields of one cylinder, in its frame (unit polarisation, lengths in R).
struct Local {
    /// B_rho, B_z for J = 1.
    b_rho: f64,
    b_z: f64,
}

/// Prepared lanes of one end (z_end = zp or zm) at radius r.
struct End {
    kc: f64,
    sq: f64,
    /// 4 r / x0 = 1 - kc^2, exact.
    k2: f64,
    x0: f64,
}

impl End {
    #[inline]
    fn new(r: f64, z: f64) -> End {
        let z2 = z * z;
        let x0 = z2 + (1.0 + r) * (1.0 + r);
        let kc = ((z2 + (1.0 - r) * (1.0 - r)) / x0).sqrt();
        End {
            kc,
            sq: x0.sqrt(),
            k2: 4.0 * r / x0,
            x0,
        }
    }

    /// cel(kc, 1, 1, -1) prepared: the first step gives c = 0, s = -2 (1 - kc), with 1 - kc from
    /// k2 / (1 + kc) (no cancellation near the axis).
    #[inline]
    fn radial(&self) -> CelState {
        CelState {
            qc: self.kc,
            p: 1.0 + self.kc,
            g: 1.0,
            c: 0.0,
            s: -2.0 * self.k2 / (1.0 + self.kc),
            em: 1.0 + self.kc,
            kk: self.kc,
        }
    }

    /// cel(kc, gamma^2, 1, gamma).
    #[inline]
    fn axial(&self, gamma: f64) -> CelState {
        CelState::new(self.kc, gamma * gamma, 1.0, gamma)
    }

    /// The loop's radial and axial integrals (Ortner et al. 2022, as in magpylib's circle): their
    /// prepared states after the first step.
    #[inline]
    fn loop_lanes(&self, z: f64) -> [CelState; 2] {
        let q = self.kc;
        let p = 1.0 + q;
        let state = |c: f64, s: f64| CelState {
            qc: q,
            p,
            g: 1.0,
            c,
            s,
            em: p,
            kk: q,
        };
        let cr = self.k2 * 4.0 * z / self.x0;
        let k4 = self.k2 * self.k2;
        let cz = k4 - (q * q + 1.0) * (4.0 / self.x0);
        [
            state(cr, 2.0 * cr * q / p),
            state(cz, 2.0 * q * (k4 / p - (4.0 / self.x0) * p)),
        ]
    }

    /// 1 / (4 pi sqrt(x0) kc^2): the loop's prefactor (unit current, R = 1).
    #[inline]
    fn loop_prefactor(&self) -> f64 {
        0.25 * FRAC_1_PI / (self.sq * self.kc * self.kc)
    }
}

/// The rim: rho = R and |z| = h/2 to 1e-15, where the field is singular (magpylib's test).
#[inline]
fn on_rim(r: f64, z: f64, z0: f64) -> bool {
    (r - 1.0).abs() <= 1e-15 && (z.abs() - z0).abs() <= 1e-15 * z0
}

#[inline]
fn local_field(r: f64, z: f64, z0: f64) -> Local {
    let (zp, zm) = (z + z0, z - z0);
    let (e1, e0) = (End::new(r, zp), End::new(r, zm));
    let gamma = (1.0 - r) / (1.0 + r);
    let [c1r, c0r, c1z, c0z] =
        cel_lanes([e1.radial(), e0.radial(), e1.axial(gamma), e0.axial(gamma)]);
    Local {
        b_rho: FRAC_1_PI * (c1r / e1.sq - c0r / e0.sq),
        b_z: FRAC_1_PI / (1.0 + r) * (zp * c1z / e1.sq - zm * c0z / e0.sq),
    }
}

/// Field (unit J) and the two independent gradient terms dB_z/dz, dB_rho/dz (per unit R).
#[inline]
fn local_field_and_gradient(r: f64, z: f64, z0: f64) -> (Local, f64, f64) {
    let (zp, zm) = (z + z0, z - z0);
    let (e1, e0) = (End::new(r, zp), End::new(r, zm));
    let gamma = (1.0 - r) / (1.0 + r);
    let [l1r, l1z] = e1.loop_lanes(zp);
    let [l0r, l0z] = e0.loop_lanes(zm);
    let [c1r, c0r, c1z, c0z, h1r, h1z, h0r, h0z] = cel_lanes([
        e1.radial(),
        e0.radial(),
        e1.axial(gamma),
        e0.axial(gamma),
        l1r,
        l1z,
        l0r,
        l0z,
    ]);
    let local = Local {
        b_rho: FRAC_1_PI * (c1r / e1.sq - c0r / e0.sq),
        b_z: FRAC_1_PI / (1.0 + r) * (zp * c1z / e1.sq - zm * c0z / e0.sq),
    };
    // dB/dz = J [H_loop(bottom rim) - H_loop(top rim)] with H_loop for unit current.
    let (f1, f0) = (e1.loop_prefactor(), e0.loop_prefactor());
    let d_rho_dz = f1 * h1r - f0 * h0r;
    let d_z_dz = -(f1 * h1z - f0 * h0z);
    (local, d_z_dz, d_rho_dz)
}

/// The cylinder frame of an offset `d` = point - centre for axis `u`: (z, rho, unit radial vector).
#[inline]
fn frame(d: &Vector3<f64>, u: &Vector3<f64>) -> (f64, f64, Vector3<f64>) {
    let z = d.dot(u);
    let radial = d - u * z;
    let rho = radial.norm();
    let e = if rho > 0.0 {
        radial / rho
    } else {
        Vector3::zeros()
    };
    (z, rho, e)
}

/// The cross-product matrix [v]_x (so [v]_x w = v x w).
#[inline]
fn cross_matrix(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

impl Cylinder {
    /// A cylinder of the given moment magnitude (A m^2), diameter and height (m).
    pub fn with_moment(moment: f64, diameter: f64, height: f64) -> Self {
        Cylinder {
            moment: Some(Moment::new(moment)),
            remanence: None,
            diameter: Length::new(diameter),
            height: Length::new(height),
        }
    }

    /// A cylinder of remanence `br` (T), diameter and height (m).
    pub fn with_remanence(br: f64, diameter: f64, height: f64) -> Self {
        Cylinder {
            moment: None,
            remanence: Some(FluxDensity::new(br)),
            diameter: Length::new(diameter),
            height: Length::new(height),
        }
    }

    /// Volume, m^3.
    pub fn volume(&self) -> f64 {
        PI * self.diameter.si * self.diameter.si / 4.0 * self.height.si
    }

    /// Polarisation (T) of the cylinder carrying moment magnitude `moment`.
    #[inline]
    fn polarisation(&self, moment: f64) -> f64 {
        MU0 * moment / self.volume()
    }

    /// Field of the cylinder with centre `magnet.position` and moment `magnet.moment` at `point`.
    #[inline]
    pub fn cylinder_field(&self, magnet: &MagnetState, point: &Vector3<f64>) -> Vector3<f64> {
        let strength = magnet.moment.norm();
        if strength == 0.0 {
            return Vector3::zeros();
        }
        let u = magnet.moment / strength;
        let radius = self.diameter.si / 2.0;
        let z0 = self.height.si / (2.0 * radius);
        let (z, rho, e) = frame(&(point - magnet.position), &u);
        let (r, z) = (rho / radius, z / radius);
        if on_rim(r, z, z0) {
            return Vector3::zeros();
        }
        let local = local_field(r, z, z0);
        (e * local.b_rho + u * local.b_z) * self.polarisation(strength)
    }

    /// Field and analytic Jacobian (see the crate docs).
    #[inline]
    pub fn cylinder_field_and_jacobian(
        &self,
        magnet: &MagnetState,
        point: &Vector3<f64>,
    ) -> (Vector3<f64>, FieldJacobian) {
        let zero = (
            Vector3::zeros(),
            FieldJacobian {
                d_position: Matrix3::zeros(),
                d_moment: Matrix3::zeros(),
            },
        );
        let strength = magnet.moment.norm();
        if strength == 0.0 {
            return zero;
        }
        let u = magnet.moment / strength;
        let radius = self.diameter.si / 2.0;
        let z0 = self.height.si / (2.0 * radius);
        let d = point - magnet.position;
        let (z, rho, e) = frame(&d, &u);
        let (r, zr) = (rho / radius, z / radius);
        if on_rim(r, zr, z0) {
            return zero;
        }
        let j = self.polarisation(strength);
        let (local, gzz, grz) = local_field_and_gradient(r, zr, z0);
        let field = (e * local.b_rho + u * local.b_z) * j;
        // B_rho / rho: on (or within 1e-9 R of) the axis its limit -dB_z/dz / 2.
        let b_rho_over_rho = if r > 1e-9 {
            local.b_rho / r
        } else {
            -0.5 * gzz
        };
        let uu = u * u.transpose();
        let ee = e * e.transpose();
        let g = (uu * gzz + (u * e.transpose() + e * u.transpose()) * grz - ee * gzz
            + (Matrix3::identity() - uu - ee * 2.0) * b_rho_over_rho)
            * (j / radius);
        let u_cross = cross_matrix(&u);
        let d_moment = (field * u.transpose()
            + (g * cross_matrix(&d) - cross_matrix(&field)) * u_cross)
            / strength;
        (
            field,
            FieldJacobian {
                d_position: -g,
                d_moment,
            },
        )
    }
}

#[typetag::serde(name = "cylinder")]
impl FieldModel for Cylinder {
    fn moment(&self) -> f64 {
        strength::moment(self.moment, self.remanence, Some(self.volume()))
    }

    fn geometry(&self) -> Option<serde_json::Value> {
        Some(strength::geometry(
            "cylinder",
            &[
                ("diameter", self.diameter.si),
                ("height", self.height.si),
                ("volume", self.volume()),
            ],
            self.remanence,
        ))
    }

    fn validate(&self) -> Result<(), Invalid> {
        strength::positive("diameter", Some(self.diameter.si))?;
        strength::positive("height", Some(self.height.si))?;
        strength::check(
            self.moment,
            self.remanence,
            Some(self.volume()),
            "diameter and height",
        )
    }

    fn field(&self, magnet: &MagnetState, point: &Vector3<f64>) -> Vector3<f64> {
        self.cylinder_field(magnet, point)
    }

    fn field_and_jacobian(
        &self,
        magnet: &MagnetState,
        point: &Vector3<f64>,
    ) -> (Vector3<f64>, FieldJacobian) {
        self.cylinder_field_and_jacobian(magnet, point)
    }
}

//! The keys both filters take in `[estimator]`.

use magtrack_core::catalog::KeyInfo;
use magtrack_core::units::{
    parse_quantity, AngleUnit, FluxDensityUnit, LengthUnit, MomentUnit, Unit,
};
use magtrack_core::{Invalid, Rig};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::fmt;
use std::marker::PhantomData;

/// How the state moves between frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MotionModel {
    /// Every state a random walk: x(t + dt) = x(t) + w, Var w = q^2 dt.
    ConstantPosition,
    /// Each position with a velocity driven by white acceleration of density q (the nearly
    /// constant velocity model, Bar-Shalom et al. 2001, Sec. 6.2.2); the other states random walks.
    #[default]
    ConstantVelocity,
}

/// How the filter starts and re-starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Initialise {
    /// From the frame-by-frame tracker's first supported pose (warm solve, else acquisition over
    /// the workspace) and its covariance; velocities zero with `initial_velocity` as 1-sigma.
    #[default]
    Acquisition,
}

/// A noise density or rate: a bare SI number, or a string `"<quantity>/s^<exponent>"` ("5 cm/s^0.5",
/// "2 deg/s^0.5", "50 cm/s"); `exponent` is the one the string gave (None for a bare number).
#[derive(Clone, Copy, PartialEq)]
pub struct Density<U> {
    /// The value in SI units of `U` per s^`exponent` (m/s^0.5, rad/s^0.5, A m^2/s^0.5, T/s^0.5,
    /// m/s...).
    pub si: f64,
    /// The power of the second the string gave; None for a bare number, which is taken as the
    /// key's own power.
    pub exponent: Option<f64>,
    unit: PhantomData<U>,
}

impl<U> Density<U> {
    /// A density of `si` SI units, as a bare number gives it (no power of the second stated).
    pub const fn new(si: f64) -> Self {
        Density {
            si,
            exponent: None,
            unit: PhantomData,
        }
    }

    /// Checks the value is finite and not negative, and a unit given is over s^`exponent`;
    /// `what` says why that power ("with this motion model it is", "a velocity is").
    fn check(&self, key: &str, unit: &str, exponent: f64, what: &str) -> Result<(), Invalid> {
        if !(self.si.is_finite() && self.si >= 0.0) {
            return Err(Invalid::new(
                key,
                format!("{}", self.si),
                "must be finite and not negative",
            ));
        }
        let per = |e: f64| {
            if e == 1.0 {
                "/s".to_string()
            } else {
                format!("/s^{e}")
            }
        };
        match self.exponent {
            Some(e) if (e - exponent).abs() > 1e-12 => Err(Invalid::new(
                key,
                format!("{} {unit}{}", self.si, per(e)),
                format!("{what} in {unit}{}", per(exponent)),
            )),
            _ => Ok(()),
        }
    }
}

impl<U> fmt::Debug for Density<U> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.si)
    }
}

impl<U> Serialize for Density<U> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_f64(self.si)
    }
}

/// "s", "s^0.5", "√s", "sqrt(s)", "s^1.5": the power of the second.
fn time_exponent(text: &str) -> Option<f64> {
    match text.trim() {
        "s" => Some(1.0),
        "√s" | "sqrt(s)" => Some(0.5),
        other => other
            .strip_prefix("s^")?
            .trim_matches(['(', ')'])
            .parse()
            .ok(),
    }
}

impl<'de, U: Unit> Deserialize<'de> for Density<U> {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct Visit<U>(PhantomData<U>);
        impl<U: Unit> serde::de::Visitor<'_> for Visit<U> {
            type Value = Density<U>;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write!(
                    f,
                    "an SI number or a string \"<{}>/s^<power>\" with a unit in {}",
                    U::DIMENSION.name(),
                    U::DIMENSION.units()
                )
            }
            fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<Self::Value, E> {
                Ok(Density::new(v))
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<Self::Value, E> {
                Ok(Density::new(v as f64))
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Self::Value, E> {
                let (quantity, per) = v.rsplit_once('/').ok_or_else(|| {
                    E::custom(format!("{v:?} has no \"/s^<power>\"; e.g. \"5 cm/s^0.5\""))
                })?;
                let exponent = time_exponent(per)
                    .ok_or_else(|| E::custom(format!("{v:?}: {per:?} is not s, s^0.5 or s^1.5")))?;
                // The whole value quoted: the quantity's own error quotes only its part.
                let si = parse_quantity(quantity, U::DIMENSION)
                    .map_err(|e| E::custom(format!("{v:?}: {e}")))?;
                Ok(Density {
                    si,
                    exponent: Some(exponent),
                    unit: PhantomData,
                })
            }
        }
        deserializer.deserialize_any(Visit(PhantomData))
    }
}

/// Process noise per state group: the density q of the white noise driving each (a random walk
/// grows by q sqrt(dt) in dt; under constant velocity, position's q drives the acceleration).
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProcessNoise {
    /// m/s^0.5 (constant position) or m/s^1.5 (constant velocity: acceleration density).
    #[serde(default)]
    pub position: Option<Density<LengthUnit>>,
    /// rad/s^0.5, along each tangent direction.
    #[serde(default = "defaults::direction")]
    pub direction: Density<AngleUnit>,
    /// A m^2/s^0.5.
    #[serde(default = "defaults::strength")]
    pub strength: Density<MomentUnit>,
    /// T/s^0.5, per component.
    #[serde(default = "defaults::background")]
    pub background: Density<FluxDensityUnit>,
}

impl Default for ProcessNoise {
    fn default() -> Self {
        ProcessNoise {
            position: None,
            direction: defaults::direction(),
            strength: defaults::strength(),
            background: defaults::background(),
        }
    }
}

impl ProcessNoise {
    /// Position's density, SI, for `motion` (its default when not given).
    pub fn position(&self, motion: MotionModel) -> f64 {
        self.position.map_or(
            match motion {
                MotionModel::ConstantPosition => defaults::RANDOM_WALK,
                MotionModel::ConstantVelocity => defaults::ACCELERATION,
            },
            |d| d.si,
        )
    }
}

/// `[estimator]` of `type = "ekf"` or `"ukf"`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KalmanConfig {
    /// How the state moves between frames (default: constant velocity).
    #[serde(default)]
    pub motion: MotionModel,
    /// The white-noise densities driving each state group between frames.
    #[serde(default)]
    pub process_noise: ProcessNoise,
    /// Innovation gate: a frame whose innovation's chi-square (nu^T S^-1 nu, 3 per reading degrees
    /// of freedom) exceeds the (1 - p) quantile is refused (gated). Default: the rig's
    /// `tracking.gate.p`.
    #[serde(default)]
    pub gate_p: Option<f64>,
    /// Gated frames in a row after which the filter re-acquires through the frame-by-frame
    /// tracker.
    #[serde(default = "defaults::reacquire_after")]
    pub reacquire_after: u32,
    /// How the filter starts, and re-starts after `reacquire_after` gated frames.
    #[serde(default)]
    pub initialise: Initialise,
    /// 1-sigma of each velocity component when the filter (re)starts, m/s.
    #[serde(default = "defaults::initial_velocity")]
    pub initial_velocity: Density<LengthUnit>,
}

impl Default for KalmanConfig {
    fn default() -> Self {
        KalmanConfig {
            motion: MotionModel::default(),
            process_noise: ProcessNoise::default(),
            gate_p: None,
            reacquire_after: defaults::reacquire_after(),
            initialise: Initialise::default(),
            initial_velocity: defaults::initial_velocity(),
        }
    }
}

mod defaults {
    use super::Density;
    use magtrack_core::units::*;
    /// Constant position: a step of 4.5 mm (1 sigma) per frame at 125 Hz.
    pub const RANDOM_WALK: f64 = 0.05;
    /// Constant velocity: 0.5 m/s^2 of acceleration over a second, as the simulator's
    /// Lissajous path reaches.
    pub const ACCELERATION: f64 = 0.5;
    pub fn direction() -> Density<AngleUnit> {
        Density::new(0.5)
    }
    pub fn strength() -> Density<MomentUnit> {
        Density::new(1e-4)
    }
    pub fn background() -> Density<FluxDensityUnit> {
        Density::new(1e-7)
    }
    pub fn reacquire_after() -> u32 {
        3
    }
    pub fn initial_velocity() -> Density<LengthUnit> {
        Density::new(0.3)
    }
}

/// Why direction, strength and background densities are over s^0.5.
const RANDOM_WALK: &str = "a random walk's density is";

impl KalmanConfig {
    /// Position's noise and the gate as the filter runs with them (their defaults depend on the
    /// motion model and the rig), for the resolved rig's JSON.
    pub fn resolve_defaults(&mut self, rig: &Rig) {
        let position = self.process_noise.position(self.motion);
        self.process_noise.position = Some(Density::new(position));
        self.gate_p = Some(self.gate_p.unwrap_or(rig.tracking.gate.p));
    }

    /// Checks the values (keys named within `[estimator]`).
    pub fn validate(&self, rig: &Rig) -> Result<(), Invalid> {
        let _ = rig;
        let position_exponent = match self.motion {
            MotionModel::ConstantPosition => 0.5,
            MotionModel::ConstantVelocity => 1.5,
        };
        if let Some(p) = &self.process_noise.position {
            p.check(
                "process_noise.position",
                "m",
                position_exponent,
                "with this motion model it is",
            )?;
        }
        self.process_noise
            .direction
            .check("process_noise.direction", "rad", 0.5, RANDOM_WALK)?;
        self.process_noise
            .strength
            .check("process_noise.strength", "A m^2", 0.5, RANDOM_WALK)?;
        self.process_noise
            .background
            .check("process_noise.background", "T", 0.5, RANDOM_WALK)?;
        self.initial_velocity
            .check("initial_velocity", "m", 1.0, "a velocity is")?;
        if let Some(p) = self.gate_p {
            if !(p > 0.0 && p < 1.0) {
                return Err(Invalid::new("gate_p", format!("{p}"), "must be in (0, 1)"));
            }
        }
        if self.reacquire_after == 0 {
            return Err(Invalid::new(
                "reacquire_after",
                "0",
                "must be at least 1 frame",
            ));
        }
        Ok(())
    }
}

/// The catalog's keys of both filters.
pub const KEYS: &[KeyInfo] = &[
    KeyInfo {
        name: "motion",
        kind: "constant-position | constant-velocity",
        default: "constant-velocity",
        doc: "random walk of every state, or a velocity per position driven by white acceleration",
    },
    KeyInfo {
        name: "process_noise.position",
        kind: "m/s^0.5 | m/s^1.5",
        default: "0.05 | 0.5",
        doc: "random-walk density (constant-position) or acceleration density (constant-velocity)",
    },
    KeyInfo {
        name: "process_noise.direction",
        kind: "rad/s^0.5",
        default: "0.5",
        doc: "random walk of the axis on the sphere, per tangent direction",
    },
    KeyInfo {
        name: "process_noise.strength",
        kind: "A m^2/s^0.5",
        default: "1e-4",
        doc: "random walk of the moment's magnitude",
    },
    KeyInfo {
        name: "process_noise.background",
        kind: "T/s^0.5",
        default: "1e-7",
        doc: "random walk of each background component",
    },
    KeyInfo {
        name: "gate_p",
        kind: "probability",
        default: "tracking.gate.p",
        doc: "innovation chi-square gate: a frame beyond the (1 - p) quantile is gated",
    },
    KeyInfo {
        name: "reacquire_after",
        kind: "frames",
        default: "3",
        doc: "gated frames in a row after which the filter re-acquires (frame-by-frame)",
    },
    KeyInfo {
        name: "initialise",
        kind: "acquisition",
        default: "acquisition",
        doc: "start from the frame-by-frame tracker's first supported pose and its covariance",
    },
    KeyInfo {
        name: "initial_velocity",
        kind: "m/s",
        default: "0.3",
        doc: "1-sigma of each velocity component when the filter starts",
    },
];

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<KalmanConfig, String> {
        toml::from_str(text).map_err(|e| e.to_string())
    }

    #[test]
    fn densities_take_a_unit_over_a_power_of_the_second() {
        let c = parse(
            "motion = \"constant-position\"\n[process_noise]\nposition = \"5 cm/s^0.5\"\ndirection = \"2 deg/√s\"\nbackground = 1e-8",
        )
        .unwrap();
        let p = c.process_noise.position.unwrap();
        assert!((p.si - 0.05).abs() < 1e-15 && p.exponent == Some(0.5));
        assert!((c.process_noise.direction.si - 2f64.to_radians()).abs() < 1e-15);
        assert_eq!(c.process_noise.background.exponent, None);
        assert_eq!(c.process_noise.position(c.motion), 0.05);
        assert_eq!(
            KalmanConfig::default()
                .process_noise
                .position(MotionModel::ConstantVelocity),
            0.5
        );
        let v = parse("initial_velocity = \"50 cm/s\"").unwrap();
        assert_eq!(
            (v.initial_velocity.si, v.initial_velocity.exponent),
            (0.5, Some(1.0))
        );
    }

    /// The key path is the section reader's (`magtrack_core::parse::parse_section`, tested in
    /// `tests/estimator_section.rs`); the value is quoted whole.
    #[test]
    fn an_error_quotes_the_whole_value() {
        let error = parse("initial_velocity = \"5 mG/s\"").unwrap_err();
        assert!(error.contains("\"5 mG/s\": "), "{error}");
        let error = parse("[process_noise]\nposition = \"5 mG/s^1.5\"").unwrap_err();
        assert!(error.contains("\"5 mG/s^1.5\": "), "{error}");
        // A unit over the wrong power: the value as given, in SI, not just its power.
        let c = parse("[process_noise]\nbackground = \"5 mG/s\"").unwrap();
        let invalid = c
            .process_noise
            .background
            .check("process_noise.background", "T", 0.5, RANDOM_WALK)
            .unwrap_err();
        let si: f64 = invalid.value.strip_suffix(" T/s").unwrap().parse().unwrap();
        assert!((si - 5e-7).abs() < 1e-20, "{}", invalid.value);
    }

    #[test]
    fn a_unit_of_the_wrong_power_or_dimension_is_refused() {
        assert!(parse("[process_noise]\nposition = \"5 cm\"")
            .unwrap_err()
            .contains("/s^"));
        assert!(parse("[process_noise]\nposition = \"5 G/s^0.5\"")
            .unwrap_err()
            .contains("length"));
        assert!(parse("motion = \"constant-acceleration\"").is_err());
        assert!(parse("gain = 1").unwrap_err().contains("unknown field"));
        // Constant velocity drives position by acceleration: m/s^1.5, not m/s^0.5.
        let c = parse("[process_noise]\nposition = \"5 cm/s^0.5\"").unwrap();
        let rig_free =
            c.process_noise
                .position
                .unwrap()
                .check("process_noise.position", "m", 1.5, "it is");
        assert!(rig_free.unwrap_err().message.contains("m/s^1.5"));
    }
}

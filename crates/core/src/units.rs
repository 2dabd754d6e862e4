//! Physical quantities at the edges: config values are SI numbers or strings with an explicit unit
//! ("3 mG", "1.2 uT", "4 cm", "5 deg"). Inside the program everything is SI.

use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::fmt;
use std::marker::PhantomData;

/// The physical dimension a value must have.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dimension {
    /// Length, m.
    Length,
    /// Magnetic flux density, T.
    FluxDensity,
    /// Plane angle, rad.
    Angle,
    /// Magnetic moment, A m^2.
    MagneticMoment,
    /// Volume, m^3.
    Volume,
    /// Time, s.
    Time,
    /// Frequency, Hz.
    Frequency,
    /// A dimensionless fraction (a relative error): bare numbers are fractions, 0.01 = "1 %".
    Ratio,
}

impl Dimension {
    /// The name with its article, for messages: "a length", "an angle".
    pub fn a_name(self) -> String {
        let name = self.name();
        let article = if name.starts_with(['a', 'e', 'i', 'o', 'u']) {
            "an"
        } else {
            "a"
        };
        format!("{article} {name}")
    }

    /// The name, for messages: "length", "magnetic flux density".
    pub fn name(self) -> &'static str {
        match self {
            Dimension::Length => "length",
            Dimension::FluxDensity => "magnetic flux density",
            Dimension::Angle => "angle",
            Dimension::MagneticMoment => "magnetic moment",
            Dimension::Volume => "volume",
            Dimension::Time => "time",
            Dimension::Frequency => "frequency",
            Dimension::Ratio => "ratio",
        }
    }

    /// The SI unit, and the units accepted, for messages and docs.
    pub fn units(self) -> &'static str {
        match self {
            Dimension::Length => "m (also km, cm, mm, um, in, ft)",
            Dimension::FluxDensity => "T (also mT, uT, nT, G, mG)",
            Dimension::Angle => "rad (also mrad, deg)",
            Dimension::MagneticMoment => "A m^2 (also mA m^2)",
            Dimension::Volume => "m^3 (also cm^3, mm^3)",
            Dimension::Time => "s (also ms, us, ns, min)",
            Dimension::Frequency => "Hz (also kHz)",
            Dimension::Ratio => "a fraction (also %, ppm)",
        }
    }
}

/// Unit symbols with their dimension and factor to SI. Spellings people type are all listed.
const UNITS: &[(&str, Dimension, f64)] = &[
    ("m", Dimension::Length, 1.0),
    ("km", Dimension::Length, 1e3),
    ("cm", Dimension::Length, 1e-2),
    ("mm", Dimension::Length, 1e-3),
    ("um", Dimension::Length, 1e-6),
    ("µm", Dimension::Length, 1e-6),
    ("in", Dimension::Length, 0.0254),
    ("ft", Dimension::Length, 0.3048),
    ("T", Dimension::FluxDensity, 1.0),
    ("mT", Dimension::FluxDensity, 1e-3),
    ("uT", Dimension::FluxDensity, 1e-6),
    ("µT", Dimension::FluxDensity, 1e-6),
    ("nT", Dimension::FluxDensity, 1e-9),
    ("G", Dimension::FluxDensity, 1e-4),
    ("mG", Dimension::FluxDensity, 1e-7),
    ("rad", Dimension::Angle, 1.0),
    ("mrad", Dimension::Angle, 1e-3),
    ("deg", Dimension::Angle, std::f64::consts::PI / 180.0),
    ("°", Dimension::Angle, std::f64::consts::PI / 180.0),
    ("Am^2", Dimension::MagneticMoment, 1.0),
    ("Am2", Dimension::MagneticMoment, 1.0),
    ("Am²", Dimension::MagneticMoment, 1.0),
    ("mAm^2", Dimension::MagneticMoment, 1e-3),
    ("m^3", Dimension::Volume, 1.0),
    ("cm^3", Dimension::Volume, 1e-6),
    ("mm^3", Dimension::Volume, 1e-9),
    ("s", Dimension::Time, 1.0),
    ("ms", Dimension::Time, 1e-3),
    ("us", Dimension::Time, 1e-6),
    ("ns", Dimension::Time, 1e-9),
    ("min", Dimension::Time, 60.0),
    ("Hz", Dimension::Frequency, 1.0),
    ("kHz", Dimension::Frequency, 1e3),
    ("%", Dimension::Ratio, 1e-2),
    ("ppm", Dimension::Ratio, 1e-6),
];

/// Why a quantity string was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum UnitError {
    #[error("{value:?} is not a number followed by a unit; expected {} in {}", expected.a_name(), expected.units())]
    /// The text does not start with a number ("cm", "--4").
    Malformed {
        /// The text as written.
        value: String,
        /// The dimension the value must have.
        expected: Dimension,
    },
    #[error("{value:?} has unknown unit {unit:?}; expected {} in {}", expected.a_name(), expected.units())]
    /// A unit symbol not in the table.
    UnknownUnit {
        /// The text as written.
        value: String,
        /// The unit as read, whitespace, `*` and `·` removed (`Am^2` for "A m^2").
        unit: String,
        /// The dimension the value must have.
        expected: Dimension,
    },
    #[error("{value:?} is {}, expected {} in {}", found.a_name(), expected.a_name(), expected.units())]
    /// A known unit of another dimension ("4 cm" for a flux density).
    WrongDimension {
        /// The text as written.
        value: String,
        /// The dimension of the unit written.
        found: Dimension,
        /// The dimension the value must have.
        expected: Dimension,
    },
    #[error("{value:?} is not finite")]
    /// A number that is not finite (NaN or infinite).
    NotFinite {
        /// The text as written.
        value: String,
    },
}

/// Parses "3 mG", "1.2uT", "-4 cm", "5 deg" or a bare SI number into the SI value of `expected`.
pub fn parse_quantity(text: &str, expected: Dimension) -> Result<f64, UnitError> {
    let trimmed = text.trim();
    let split = trimmed
        .char_indices()
        .find(|&(i, c)| {
            !(c.is_ascii_digit() || c == '.' || c == '+' || c == '-' || c == 'e' || c == 'E')
                || ((c == 'e' || c == 'E') && !starts_exponent(&trimmed[i..]))
        })
        .map(|(i, _)| i)
        .unwrap_or(trimmed.len());
    let (number, unit) = trimmed.split_at(split);
    let malformed = || UnitError::Malformed {
        value: text.to_string(),
        expected,
    };
    let number: f64 = number.trim().parse().map_err(|_| malformed())?;
    if !number.is_finite() {
        return Err(UnitError::NotFinite {
            value: text.to_string(),
        });
    }
    let unit: String = unit
        .chars()
        .filter(|c| !c.is_whitespace() && *c != '*' && *c != '·')
        .collect();
    if unit.is_empty() {
        return Ok(number);
    }
    let &(_, found, factor) = UNITS
        .iter()
        .find(|(symbol, _, _)| *symbol == unit)
        .ok_or_else(|| UnitError::UnknownUnit {
            value: text.to_string(),
            unit: unit.clone(),
            expected,
        })?;
    if found != expected {
        return Err(UnitError::WrongDimension {
            value: text.to_string(),
            found,
            expected,
        });
    }
    Ok(number * factor)
}

/// An 'e' starts an exponent only when digits (optionally signed) follow it.
fn starts_exponent(rest: &str) -> bool {
    let mut chars = rest.chars().skip(1);
    match chars.next() {
        Some('+') | Some('-') => chars.next().is_some_and(|c| c.is_ascii_digit()),
        Some(c) => c.is_ascii_digit(),
        None => false,
    }
}

/// Marker for the dimension of a [`Quantity`].
pub trait Unit {
    /// The dimension of the quantity: a string value must carry a unit of it.
    const DIMENSION: Dimension;
}

macro_rules! unit_marker {
    ($name:ident, $dim:ident) => {
        #[doc = concat!("Marks a [`Quantity`] of dimension [`Dimension::", stringify!($dim), "`].")]
        #[derive(Debug, Clone, Copy, PartialEq, Default)]
        pub struct $name;
        impl Unit for $name {
            const DIMENSION: Dimension = Dimension::$dim;
        }
    };
}
unit_marker!(LengthUnit, Length);
unit_marker!(FluxDensityUnit, FluxDensity);
unit_marker!(AngleUnit, Angle);
unit_marker!(MomentUnit, MagneticMoment);
unit_marker!(VolumeUnit, Volume);
unit_marker!(TimeUnit, Time);
unit_marker!(FrequencyUnit, Frequency);
unit_marker!(RatioUnit, Ratio);

/// An SI value that deserialises from a bare number (SI) or a string with a unit of dimension `U`.
#[derive(Clone, Copy, PartialEq, Default)]
pub struct Quantity<U> {
    /// The value in SI units: m, T, rad, A m^2, m^3, s, Hz, or a bare fraction.
    pub si: f64,
    unit: PhantomData<U>,
}

/// A length, m.
pub type Length = Quantity<LengthUnit>;
/// A magnetic flux density, T.
pub type FluxDensity = Quantity<FluxDensityUnit>;
/// An angle, rad.
pub type Angle = Quantity<AngleUnit>;
/// A magnetic moment, A m^2.
pub type Moment = Quantity<MomentUnit>;
/// A volume, m^3.
pub type Volume = Quantity<VolumeUnit>;
/// A time, s.
pub type Time = Quantity<TimeUnit>;
/// A frequency, Hz.
pub type Frequency = Quantity<FrequencyUnit>;
/// A dimensionless fraction: 0.01 = "1 %".
pub type Ratio = Quantity<RatioUnit>;

impl<U> Quantity<U> {
    /// The quantity whose SI value is `si`.
    pub const fn new(si: f64) -> Self {
        Quantity {
            si,
            unit: PhantomData,
        }
    }
}

impl<U> fmt::Debug for Quantity<U> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.si)
    }
}

impl<U> Serialize for Quantity<U> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_f64(self.si)
    }
}

impl<'de, U: Unit> Deserialize<'de> for Quantity<U> {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct Visit<U>(PhantomData<U>);
        impl<U: Unit> serde::de::Visitor<'_> for Visit<U> {
            type Value = Quantity<U>;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write!(
                    f,
                    "a {} as an SI number or a string with a unit in {}",
                    U::DIMENSION.name(),
                    U::DIMENSION.units()
                )
            }
            fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<Self::Value, E> {
                if v.is_finite() {
                    Ok(Quantity::new(v))
                } else {
                    Err(E::custom(format!("{v} is not finite")))
                }
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<Self::Value, E> {
                Ok(Quantity::new(v as f64))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<Self::Value, E> {
                Ok(Quantity::new(v as f64))
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Self::Value, E> {
                parse_quantity(v, U::DIMENSION)
                    .map(Quantity::new)
                    .map_err(E::custom)
            }
        }
        deserializer.deserialize_any(Visit(PhantomData))
    }
}

/// Three quantities, e.g. a position `["1 cm", "0 cm", "5 cm"]`, as an SI vector.
pub fn vector3<U>(values: &[Quantity<U>; 3]) -> nalgebra::Vector3<f64> {
    nalgebra::Vector3::new(values[0].si, values[1].si, values[2].si)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_units_people_use() {
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs().max(1e-30);
        assert!(close(
            parse_quantity("3 mG", Dimension::FluxDensity).unwrap(),
            3e-7
        ));
        assert!(close(
            parse_quantity("1.2 uT", Dimension::FluxDensity).unwrap(),
            1.2e-6
        ));
        assert!(close(
            parse_quantity("0.55G", Dimension::FluxDensity).unwrap(),
            5.5e-5
        ));
        assert!(close(
            parse_quantity("4 cm", Dimension::Length).unwrap(),
            0.04
        ));
        assert!(close(
            parse_quantity("-4cm", Dimension::Length).unwrap(),
            -0.04
        ));
        assert!(close(
            parse_quantity("0.75 in", Dimension::Length).unwrap(),
            0.01905
        ));
        assert!(close(
            parse_quantity("2.5 %", Dimension::Ratio).unwrap(),
            0.025
        ));
        assert!(close(
            parse_quantity("0.02", Dimension::Ratio).unwrap(),
            0.02
        ));
        assert!(parse_quantity("2 uT", Dimension::Ratio).is_err());
        assert!(close(
            parse_quantity("5 deg", Dimension::Angle).unwrap(),
            5.0_f64.to_radians()
        ));
        assert!(close(
            parse_quantity("1.04 A m^2", Dimension::MagneticMoment).unwrap(),
            1.04
        ));
        assert!(close(
            parse_quantity("1.5e-3 m", Dimension::Length).unwrap(),
            1.5e-3
        ));
        assert!(close(
            parse_quantity("2e2", Dimension::Length).unwrap(),
            200.0
        ));
        assert!(close(
            parse_quantity("0.01", Dimension::Length).unwrap(),
            0.01
        ));
    }

    #[test]
    fn refuses_wrong_dimension_unknown_unit_and_garbage() {
        assert!(matches!(
            parse_quantity("4 cm", Dimension::FluxDensity),
            Err(UnitError::WrongDimension {
                found: Dimension::Length,
                ..
            })
        ));
        assert!(matches!(
            parse_quantity("4 furlong", Dimension::Length),
            Err(UnitError::UnknownUnit { .. })
        ));
        assert!(matches!(
            parse_quantity("cm", Dimension::Length),
            Err(UnitError::Malformed { .. })
        ));
        assert!(parse_quantity("nan", Dimension::Length).is_err());
        assert!(parse_quantity("inf m", Dimension::Length).is_err());
        let message = parse_quantity("4 cm", Dimension::FluxDensity)
            .unwrap_err()
            .to_string();
        assert!(
            message.contains("\"4 cm\"") && message.contains("length"),
            "{message}"
        );
    }
}

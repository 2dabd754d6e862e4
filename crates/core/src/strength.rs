//! A magnet's strength as a field model's config gives it: its moment, or the remanence of its
//! material with the magnet's volume (m = Br V / mu0). Every model reads and checks the two keys
//! the same way; each knows its own volume.

pub use crate::error::positive;
use crate::error::Invalid;
use crate::units::{FluxDensity, Moment};
use crate::MU0;

/// The moment magnitude, A m^2: the given moment, else Br V / mu0; NaN when neither can be had
/// (a config that [`check`] refuses).
pub fn moment(moment: Option<Moment>, remanence: Option<FluxDensity>, volume: Option<f64>) -> f64 {
    match (moment, remanence, volume) {
        (Some(m), _, _) => m.si,
        (None, Some(br), Some(v)) => br.si * v / MU0,
        _ => f64::NAN,
    }
}

/// No permanent magnet material reaches this remanence (N52 neodymium: 1.45 T), T: above it the
/// value is in another unit (a bare number is tesla; 14500 meant gauss).
pub const MAX_REMANENCE: f64 = 2.0;
/// About a 1 m neodymium cube's moment, A m^2: above it the value is in another unit, and the
/// squared fields the tracker and the bound compute overflow.
pub const MAX_MOMENT: f64 = 1e6;

/// Checks that exactly one of `moment` and `remanence` is given, positive and within what a
/// permanent magnet can have, and that a remanence comes with a volume (`volume_hint` says which
/// keys give it, for the message).
pub fn check(
    moment: Option<Moment>,
    remanence: Option<FluxDensity>,
    volume: Option<f64>,
    volume_hint: &str,
) -> Result<(), Invalid> {
    positive("moment", moment.map(|q| q.si))?;
    positive("remanence", remanence.map(|q| q.si))?;
    if let Some(br) = remanence.filter(|br| br.si > MAX_REMANENCE) {
        return Err(Invalid::new(
            "remanence",
            format!("{} T", br.si),
            format!("is above {MAX_REMANENCE} T, more than any permanent magnet's (N52: 1.45 T): a value in G or mT given as tesla?"),
        ));
    }
    if let Some(m) = moment.filter(|m| m.si > MAX_MOMENT) {
        return Err(Invalid::new(
            "moment",
            format!("{:e} A m^2", m.si),
            format!("is above {MAX_MOMENT:e} A m^2, about a 1 m neodymium cube's: a value in another unit?"),
        ));
    }
    match (moment, remanence) {
        (Some(m), Some(_)) => Err(Invalid::new(
            "moment",
            m.si,
            "give either moment or remanence, not both",
        )),
        (None, None) => Err(Invalid::new(
            "moment",
            "missing",
            format!("give moment or remanence (with {volume_hint})"),
        )),
        (None, Some(_)) if volume.is_none() => Err(Invalid::new(
            "remanence",
            "without a volume",
            format!("a remanence needs the magnet's volume: give {volume_hint}"),
        )),
        _ => Ok(()),
    }
}

/// The `geometry` a model reports: its shape, its dimensions (SI) and volume, and the remanence
/// when the config gave one.
pub fn geometry(
    shape: &str,
    dimensions: &[(&str, f64)],
    remanence: Option<FluxDensity>,
) -> serde_json::Value {
    let mut g = serde_json::Map::new();
    g.insert("shape".into(), shape.into());
    for (key, value) in dimensions {
        g.insert((*key).into(), (*value).into());
    }
    if let Some(br) = remanence {
        g.insert("remanence".into(), br.si.into());
    }
    serde_json::Value::Object(g)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_moment_comes_from_the_remanence_and_volume_when_not_given() {
        let br = Some(FluxDensity::new(1.45));
        let m = moment(None, br, Some(1e-6));
        assert!((m - 1.45e-6 / MU0).abs() < 1e-15 * m);
        assert_eq!(moment(Some(Moment::new(0.5)), None, Some(1e-6)), 0.5);
        assert!(moment(None, br, None).is_nan());
    }

    #[test]
    fn exactly_one_positive_strength_with_a_volume_for_a_remanence() {
        let (m, br) = (Some(Moment::new(1.0)), Some(FluxDensity::new(1.4)));
        assert!(check(m, None, None, "diameter").is_ok());
        assert!(check(None, br, Some(1e-6), "diameter").is_ok());
        let both = check(m, br, Some(1e-6), "diameter").unwrap_err();
        assert!(both.message.contains("not both"), "{both:?}");
        let none = check(None, None, Some(1e-6), "diameter").unwrap_err();
        assert_eq!(none.key, "moment");
        let no_volume = check(None, br, None, "volume, or diameter and height").unwrap_err();
        assert_eq!(no_volume.key, "remanence");
        assert!(no_volume.message.contains("volume, or diameter and height"));
        let negative = check(Some(Moment::new(-1.0)), None, None, "").unwrap_err();
        assert_eq!(
            (negative.key.as_str(), negative.value.as_str()),
            ("moment", "-1")
        );
        assert!(positive("height", Some(f64::NAN)).is_err());
        assert!(positive("height", None).is_ok());
    }
}

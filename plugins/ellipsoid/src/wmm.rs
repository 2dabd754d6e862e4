//! The expected field magnitude F for a calibration, from the World Magnetic Model (NOAA/BGS,
//! through the `world_magnetic_model` crate: WMM2020 and WMM2025, valid 2020-01-01 to
//! 2029-12-31).
//!
//! The model gives the main (core) field only. Its global RMS uncertainty in F is about 140 nT
//! (WMM2025 report, 0.3 % of a 50 uT field); crustal anomalies, magnetic storms and above all steel
//! in buildings, benches and tables can move the local field by several percent. Where that
//! matters, measure F with a calibrated magnetometer at the place of the calibration. An error in
//! F scales the corrected readings (all axes alike) and changes nothing else.

use world_magnetic_model::time::{Date, Month};
use world_magnetic_model::uom::si::angle::degree;
use world_magnetic_model::uom::si::f32::{Angle, Length};
use world_magnetic_model::uom::si::length::meter;
use world_magnetic_model::uom::si::magnetic_flux_density::nanotesla;
use world_magnetic_model::GeomagneticField;

/// Lowest and highest altitude the model accepts, m above the WGS 84 ellipsoid.
pub const ALTITUDE_RANGE_M: (f64, f64) = (-1_000.0, 850_000.0);

/// Total intensity F (T) of the World Magnetic Model at a WGS 84 geodetic `latitude_deg` (north
/// positive, -90 to 90), `longitude_deg` (east positive; -180 to 180, or 0 to 360),
/// `altitude_m` above the WGS 84 ellipsoid (-1 km to 850 km) and a calendar `date`
/// (year, month 1-12, day), which must lie in the model's validity period.
pub fn wmm_magnitude(
    latitude_deg: f64,
    longitude_deg: f64,
    altitude_m: f64,
    date: (i32, u8, u8),
) -> Result<f64, String> {
    if !(latitude_deg.is_finite() && (-90.0..=90.0).contains(&latitude_deg)) {
        return Err(format!(
            "latitude {latitude_deg} deg is outside -90 to 90 (degrees, north positive)"
        ));
    }
    if !(longitude_deg.is_finite() && (-180.0..=360.0).contains(&longitude_deg)) {
        return Err(format!(
            "longitude {longitude_deg} deg is outside -180 to 360 (degrees, east positive)"
        ));
    }
    let longitude_deg = if longitude_deg > 180.0 {
        longitude_deg - 360.0
    } else {
        longitude_deg
    };
    let (low, high) = ALTITUDE_RANGE_M;
    if !(altitude_m.is_finite() && (low..=high).contains(&altitude_m)) {
        return Err(format!(
            "altitude {altitude_m} m is outside the model's range, {low} m to {high} m above the \
             WGS 84 ellipsoid"
        ));
    }
    let (year, month, day) = date;
    let calendar = Month::try_from(month)
        .ok()
        .and_then(|m| Date::from_calendar_date(year, m, day).ok())
        .ok_or_else(|| format!("{year}-{month:02}-{day:02} is not a valid date"))?;
    let field = GeomagneticField::new(
        Length::new::<meter>(altitude_m as f32),
        Angle::new::<degree>(latitude_deg as f32),
        Angle::new::<degree>(longitude_deg as f32),
        calendar,
    )
    .map_err(|e| format!("World Magnetic Model at {year}-{month:02}-{day:02}: {e}"))?;
    let f = f64::from(field.f().get::<nanotesla>()) * 1e-9;
    if !(f.is_finite() && f > 0.0) {
        return Err(format!("World Magnetic Model returned F = {f} T"));
    }
    Ok(f)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// NCEI's published WMM2025 test values (README of WMM2025COF.zip, December 2024; the same
    /// points as the WMM2025 technical report's Table 6): date, height above the ellipsoid, latitude,
    /// longitude, F (nT, printed to 0.1 nT) and its rate (nT/year).
    const NCEI: [(f64, f64, f64, f64, f64, f64); 4] = [
        (2025.0, 0.0, 80.0, 0.0, 55178.5, 30.1),
        (2025.0, 0.0, -80.0, 240.0, 54698.2, -89.6),
        (2027.5, 100.0, 80.0, 0.0, 53034.3, 27.8),
        (2027.5, 100.0, -80.0, 240.0, 51825.7, -83.7),
    ];

    #[test]
    fn matches_the_published_wmm2025_test_values() {
        let mut worst: f64 = 0.0;
        for (year, height_km, lat, lon, f_nt, rate) in NCEI {
            // 2025.0 is 1 January; 2027.5 falls between 2 and 3 July (day 183.5 of 365): take
            // 3 July, which the model places at 2027 + 183/365, half a day late, and move the
            // published value along the model's (linear) secular variation by that half day
            // (0.04 and 0.11 nT here; the rate's rounding adds 1e-4 nT).
            let (date, late_years) = if year == 2025.0 {
                ((2025, 1, 1), 0.0)
            } else {
                ((2027, 7, 3), 0.5 / 365.0)
            };
            let published = f_nt + rate * late_years;
            let f = wmm_magnitude(lat, lon, height_km * 1000.0, date).unwrap() * 1e9;
            // Half the printed digit, plus the crate's f32 arithmetic: one unit in the last place
            // of 55000 nT is 0.004 nT, 0.02 nT allows five.
            let tolerance = 0.05 + 0.02;
            println!(
                "WMM2025 {year} {height_km} km {lat} {lon}: F {f:.3} nT, published {f_nt} nT \
                 ({published:.3} nT on the day taken), difference {:.3} nT",
                f - published
            );
            assert!(
                (f - published).abs() <= tolerance,
                "{year} {lat} {lon}: {f} nT against {published} nT"
            );
            worst = worst.max((f - published).abs());
        }
        println!("largest difference {worst:.3} nT (tolerance 0.07 nT)");
    }

    #[test]
    fn kingston_ontario_is_about_53_microtesla() {
        let f = wmm_magnitude(44.23, -76.49, 93.0, (2026, 6, 1)).unwrap();
        println!("Kingston, Ontario, 2026-06-01: F = {:.3} uT", f * 1e6);
        assert!((52e-6..=55e-6).contains(&f), "{f}");
    }

    #[test]
    fn refuses_bad_inputs_with_a_reason() {
        let err = |r: Result<f64, String>| r.unwrap_err();
        assert!(err(wmm_magnitude(91.0, 0.0, 0.0, (2026, 1, 1))).contains("latitude"));
        assert!(err(wmm_magnitude(f64::NAN, 0.0, 0.0, (2026, 1, 1))).contains("latitude"));
        assert!(err(wmm_magnitude(0.0, 400.0, 0.0, (2026, 1, 1))).contains("longitude"));
        assert!(err(wmm_magnitude(0.0, 0.0, 1e7, (2026, 1, 1))).contains("altitude"));
        assert!(err(wmm_magnitude(0.0, 0.0, 0.0, (2026, 2, 30))).contains("not a valid date"));
        assert!(err(wmm_magnitude(0.0, 0.0, 0.0, (2026, 13, 1))).contains("not a valid date"));
        let outside = err(wmm_magnitude(0.0, 0.0, 0.0, (2031, 1, 1)));
        assert!(outside.contains("validity"), "{outside}");
        let before = err(wmm_magnitude(0.0, 0.0, 0.0, (2019, 12, 31)));
        assert!(before.contains("validity"), "{before}");
        // Both longitude conventions give the same field.
        assert_eq!(
            wmm_magnitude(-80.0, 240.0, 0.0, (2026, 1, 1)),
            wmm_magnitude(-80.0, -120.0, 0.0, (2026, 1, 1))
        );
    }
}

//! Every plot kind is written as SVG and, beside it, as PNG: the PNG decodes, has the plot's size,
//! is not blank, and its text is set in the embedded font (a render of the same SVG without any
//! font loses exactly that text).

use magtrack::plot;
use magtrack_core::{Pose, Termination};
use magtrack_sim::{PointResult, Report};
use nalgebra::Vector3;
use resvg::usvg::fontdb;
use std::path::Path;
use std::sync::Arc;

/// A decoded PNG, 8 bits per channel.
struct Image {
    width: u32,
    height: u32,
    channels: usize,
    data: Vec<u8>,
}

impl Image {
    fn decode(bytes: &[u8]) -> Image {
        let mut decoder = png::Decoder::new(std::io::Cursor::new(bytes));
        decoder.set_transformations(png::Transformations::normalize_to_color8());
        let mut reader = decoder.read_info().expect("a PNG header");
        let mut data = vec![0; reader.output_buffer_size().expect("a sane size")];
        let frame = reader.next_frame(&mut data).expect("PNG pixel data");
        data.truncate(frame.buffer_size());
        Image {
            width: frame.width,
            height: frame.height,
            channels: frame.color_type.samples(),
            data,
        }
    }

    fn open(path: &Path) -> Image {
        let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        Image::decode(&bytes)
    }

    /// Grey level of (x, y) on white: 255 white, 0 black (alpha composited over white).
    fn grey(&self, x: u32, y: u32) -> u8 {
        let i = (y * self.width + x) as usize * self.channels;
        let px = &self.data[i..i + self.channels];
        let colour = match px {
            [r, g, b, ..] if self.channels >= 3 => {
                (u32::from(*r) + u32::from(*g) + u32::from(*b)) / 3
            }
            _ => u32::from(px[0]),
        };
        // Grey + alpha and RGBA end in alpha; grey and RGB are opaque.
        let alpha = if matches!(self.channels, 2 | 4) {
            u32::from(px[self.channels - 1])
        } else {
            255
        };
        ((colour * alpha + 255 * (255 - alpha)) / 255) as u8
    }

    /// Pixels in the rectangle `x` by `y` at most `level` grey.
    fn count(&self, x: std::ops::Range<u32>, y: std::ops::Range<u32>, level: u8) -> usize {
        y.flat_map(|y| x.clone().map(move |x| (x, y)))
            .filter(|&(x, y)| self.grey(x, y) <= level)
            .count()
    }
}

/// Text is black: a pixel this dark in a text band is (part of) a glyph. A caption has some 500 such
/// pixels, an axis description some 100; with no font, none.
const INK: u8 = 96;

/// A region of the page that holds only text (a caption or an axis description).
struct TextBand {
    what: &'static str,
    x: std::ops::Range<u32>,
    y: std::ops::Range<u32>,
}

/// Checks the files `plot` wrote at `svg` (and the .png beside it) for a page of `size`.
fn check(svg: &Path, size: (u32, u32), title: &str, bands: &[TextBand]) {
    let text = std::fs::read_to_string(svg).unwrap();
    assert!(
        text.starts_with("<svg") && text.contains(title),
        "{}",
        svg.display()
    );

    let image = Image::open(&svg.with_extension("png"));
    assert_eq!(
        (image.width, image.height),
        size,
        "the PNG has the SVG's size"
    );
    let total = (size.0 * size.1) as usize;
    let drawn = image.count(0..size.0, 0..size.1, 240);
    assert!(
        drawn * 100 > total * 3,
        "{}: only {drawn} of {total} pixels are not background",
        svg.display()
    );

    // The same SVG rendered without any font: the text vanishes and nothing else changes.
    let bare = Image::decode(&plot::rasterise(&text, Arc::new(fontdb::Database::new())).unwrap());
    for band in bands {
        let inked = image.count(band.x.clone(), band.y.clone(), INK);
        let without = bare.count(band.x.clone(), band.y.clone(), INK);
        assert!(
            inked >= 50,
            "{}: the {} has only {inked} dark pixels: its text did not render",
            svg.display(),
            band.what
        );
        assert_eq!(
            without,
            0,
            "{}: the {} band holds more than text",
            svg.display(),
            band.what
        );
    }
    let (with, without) = (
        image.count(0..size.0, 0..size.1, INK),
        bare.count(0..size.0, 0..size.1, INK),
    );
    assert!(
        with > without + 1000,
        "{}: the text adds only {} dark pixels",
        svg.display(),
        with - without.min(with)
    );
}

fn points() -> Vec<PointResult> {
    (0..600u32)
        .map(|i| {
            let distance = 0.05 + 0.28 * f64::from(i) / 600.0;
            let spread = 0.5 + f64::from(i * 7 % 13) / 13.0;
            let error = 2e-5 * (distance / 0.05).powi(4) * spread;
            let truth = Vector3::new(distance, 0.0, 0.0);
            let mut pose = Pose::unsolved(0, 0, Termination::ConvergedStep);
            pose.position = truth + Vector3::new(error, 0.0, 0.0);
            pose.covariance = magtrack_core::StateCovariance::from_diagonal_element(error * error);
            pose.cost = 1.0;
            pose.iterations = 4;
            PointResult {
                trial: i % 3,
                index: i,
                truth,
                true_axis: Vector3::z(),
                true_strength: 1.0,
                pose,
                error,
                distance,
                crlb: error / (2.0 * spread),
                uncalibrated_error: None,
                angle_error: 0.0,
                angle_crlb: None,
                strength_crlb: None,
            }
        })
        .collect()
}

/// The caption sits in the top margin, centred over its panel.
fn caption(x: std::ops::Range<u32>) -> TextBand {
    TextBand {
        what: "caption",
        x,
        y: 12..36,
    }
}

/// The y axis description, rotated, at the left edge of a panel of `height`.
fn y_description(x0: u32, height: u32) -> TextBand {
    TextBand {
        what: "y axis description",
        x: x0 + 2..x0 + 28,
        y: height / 3..2 * height / 3,
    }
}

/// The x axis description, under the tick labels.
fn x_description(x: std::ops::Range<u32>, height: u32) -> TextBand {
    TextBand {
        what: "x axis description",
        x,
        y: height - 30..height - 5,
    }
}

#[test]
fn error_vs_distance_png_matches_its_svg_and_has_text() {
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("error_vs_distance.svg");
    let points = points();
    plot::error_vs_distance(&svg, "test-rig", &points, &Report::from_points(&points)).unwrap();
    check(
        &svg,
        (900, 600),
        "test-rig: position error vs distance",
        &[
            caption(330..570),
            y_description(0, 600),
            x_description(400..500, 600),
        ],
    );
}

#[test]
fn sweep_png_matches_its_svg_and_has_text() {
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("sweep.svg");
    let points = points();
    let report = Report::from_points(&points);
    let cases = vec![
        ("resolution 3 mG".to_string(), report.clone()),
        ("scale 2 %".to_string(), report),
    ];
    plot::sweep(&svg, "test-rig", &cases).unwrap();
    check(
        &svg,
        (900, 600),
        "test-rig: one error source at a time",
        &[
            caption(330..570),
            y_description(0, 600),
            x_description(400..500, 600),
        ],
    );
}

/// Two sweep cases with the same values would draw one line over the other: the legend says so,
/// and the one drawn over is dashed.
#[test]
fn a_sweep_line_over_another_says_so_in_the_legend() {
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("sweep.svg");
    let points = points();
    let report = Report::from_points(&points);
    let mut other = report.clone();
    for bin in &mut other.bins {
        bin.rms_error *= 3.0;
    }
    let cases = vec![
        ("sensor position 1 mm".to_string(), report.clone()),
        ("bias 5 mG".to_string(), other),
        ("magnet position 1 mm".to_string(), report),
    ];
    plot::sweep(&svg, "test-rig", &cases).unwrap();
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(
        text.contains("magnet position 1 mm (= sensor position 1 mm, drawn over it)"),
        "{text}"
    );
    assert!(!text.contains("bias 5 mG (="), "{text}");
    assert!(!text.contains("sensor position 1 mm (="), "{text}");
}

/// The design map's slice: its colour bar (the colours' scale in mm, the singular patch) and one
/// marker per sensor with the sensors' ids, sensors at one (x, y) sharing a label; the map
/// reaches a sensor outside the tracked volume.
#[test]
fn the_design_slice_has_a_colour_bar_and_its_sensors() {
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("slice.svg");
    let step = 0.05;
    let cells: Vec<([f64; 2], f64)> = (0..6)
        .flat_map(|i| (0..6).map(move |j| (i, j)))
        .map(|(i, j)| {
            let (x, y) = (-0.125 + step * f64::from(i), -0.125 + step * f64::from(j));
            let sigma = if i == 0 && j == 0 {
                f64::INFINITY
            } else {
                0.002 * f64::from(i + j)
            };
            ([x, y], sigma)
        })
        .collect();
    let sensors = [
        plot::SensorMark {
            id: "low",
            position: [0.2, 0.2, 0.0],
        },
        plot::SensorMark {
            id: "high",
            position: [0.2, 0.2, 0.4],
        },
        plot::SensorMark {
            id: "centre",
            position: [0.0, 0.0, 0.0],
        },
    ];
    plot::bound_slice(
        &svg,
        "test-rig: position sigma (CRLB) at z = 22.5 cm",
        &cells,
        [step, step],
        0.005,
        &sensors,
    )
    .unwrap();
    check(
        &svg,
        (900, 700),
        "test-rig: position sigma (CRLB) at z = 22.5 cm",
        &[caption(200..540)],
    );
    let text = std::fs::read_to_string(&svg).unwrap();
    for label in [
        "position",
        "sigma",
        "0 mm",
        "5.0 mm (target)",
        "&gt;= 10.0 mm",
        "singular",
        "blue triangles:",
        "\nlow, high\n",
        "\ncentre\n",
    ] {
        assert!(text.contains(label), "no {label:?} in:\n{text}");
    }
    let markers: Vec<&str> = text
        .split("<polygon")
        .skip(1)
        .map(|m| {
            m.split("points=\"")
                .nth(1)
                .unwrap()
                .split('"')
                .next()
                .unwrap()
        })
        .collect();
    assert_eq!(markers.len(), 3, "one marker per sensor");
    // Every marker inside the map's plotting area (left of the colour bar, within the axes),
    // the sensors at 20 cm too, beyond the cells' 15 cm.
    for point in markers.iter().flat_map(|m| m.split_whitespace()) {
        let (x, y) = point.split_once(',').unwrap();
        let (x, y): (f64, f64) = (x.parse().unwrap(), y.parse().unwrap());
        assert!(
            (60.0..730.0).contains(&x) && (30.0..650.0).contains(&y),
            "{point}"
        );
    }
}

#[test]
fn evaluation_error_png_matches_its_svg_and_has_text() {
    use magtrack::evaluation::{evaluate, Options, Tracked, Truth};
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("error.svg");
    // Heights from 10 to 290 mm, the error growing with the height and the sigma a little less.
    let (truth, poses): (Vec<Truth>, Vec<Tracked>) = (0..300u64)
        .map(|i| {
            let z = 0.01 + 0.28 * i as f64 / 300.0;
            let error = 2e-5 * (z / 0.01).powf(1.5) * (1.0 + (i * 7 % 5) as f64 / 5.0);
            let position = Vector3::new(0.0, 0.0, z);
            let truth = Truth {
                t_ns: i,
                magnet: 0,
                position,
                axis: None,
            };
            let pose = Tracked {
                t_ns: i,
                magnet: 0,
                position: position + Vector3::new(error, -error / 2.0, error / 3.0),
                direction: Vector3::z(),
                status: Termination::ConvergedStep,
                sigma: Vector3::from_element(0.6 * error),
                cost: 1.0,
                dof: 3,
            };
            (truth, pose)
        })
        .unzip();
    let evaluation = evaluate(&truth, &poses, &[Vector3::zeros()], &Options::default());
    plot::evaluation_error(
        &svg,
        "test-rig",
        "height above the sensors (mm)",
        &evaluation,
    )
    .unwrap();
    check(
        &svg,
        (900, 600),
        "test-rig: tracked poses against the truth",
        &[
            caption(330..570),
            y_description(0, 600),
            x_description(400..500, 600),
        ],
    );
}

#[test]
fn measured_vs_modelled_png_matches_its_svg_and_has_text() {
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("rig.svg");
    let fit = |scale: f64| -> Vec<[(f64, f64); 3]> {
        (1..200)
            .map(|i| {
                let b = 1e-7 * f64::from(i).powf(1.5);
                [(b * scale, b), (b, b / scale), (-b * scale, -b)]
            })
            .collect()
    };
    plot::measured_vs_modelled(&svg, "test-rig", &fit(1.3), &fit(1.0)).unwrap();
    check(
        &svg,
        (1200, 560),
        "test-rig: after calibration",
        &[
            caption(200..400),
            caption(800..1000),
            y_description(0, 560),
            y_description(600, 560),
            x_description(250..350, 560),
            x_description(850..950, 560),
        ],
    );
}

#[test]
fn every_font_family_resolves_to_the_embedded_face() {
    let svg = r#"<svg xmlns="http://www.w3.org/2000/svg" width="400" height="200" viewBox="0 0 400 200">
        <rect width="400" height="200" fill="white"/>
        <text x="10" y="40" font-family="sans-serif" font-size="24">sans-serif</text>
        <text x="10" y="90" font-family="serif" font-size="24">serif</text>
        <text x="10" y="140" font-family="No Such Face" font-size="24">unknown</text>
        <text x="10" y="190" font-size="24">unnamed</text>
    </svg>"#;
    let image = Image::decode(&plot::rasterise(svg, plot::fonts()).unwrap());
    assert_eq!((image.width, image.height), (400, 200));
    for (row, family) in ["sans-serif", "serif", "an unknown name", "no family"]
        .iter()
        .enumerate()
    {
        let top = 50 * row as u32 + 15;
        let inked = image.count(0..400, top..top + 30, INK);
        assert!(
            inked >= 80,
            "{family}: {inked} dark pixels, the text did not render"
        );
    }
}

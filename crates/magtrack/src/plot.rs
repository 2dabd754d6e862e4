//! Plots: error against distance, the sweep's RMS error per case, and measured against modelled
//! field. Each is drawn once as SVG and written with a PNG beside it (same stem, `.png`) that is
//! that SVG rendered with the font this crate carries, so the PNG looks the same on every machine,
//! fonts installed or not.

use crate::error::{CliError, Result};
use magtrack_sim::{PointResult, Report};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use resvg::tiny_skia;
use resvg::usvg::{self, fontdb};
use std::path::Path;
use std::sync::{Arc, OnceLock};

type DrawResult = std::result::Result<(), Box<dyn std::error::Error>>;

/// Liberation Sans 2.1.5 Regular (SIL OFL 1.1; see `assets/`), the only face PNGs are set in.
const FONT: &[u8] = include_bytes!("../assets/LiberationSans-Regular.ttf");

/// The family name inside `FONT`.
pub const FONT_FAMILY: &str = "Liberation Sans";

/// The font database PNGs are rendered with: the embedded face alone, set as every generic family.
/// Plots ask for `sans-serif`; a name the database lacks falls back to `serif` in usvg, which is
/// this face too. No system font is looked up.
pub fn fonts() -> Arc<fontdb::Database> {
    static FONTS: OnceLock<Arc<fontdb::Database>> = OnceLock::new();
    FONTS
        .get_or_init(|| {
            let mut db = fontdb::Database::new();
            db.load_font_source(fontdb::Source::Binary(Arc::new(FONT)));
            db.set_sans_serif_family(FONT_FAMILY);
            db.set_serif_family(FONT_FAMILY);
            db.set_monospace_family(FONT_FAMILY);
            db.set_cursive_family(FONT_FAMILY);
            db.set_fantasy_family(FONT_FAMILY);
            Arc::new(db)
        })
        .clone()
}

/// `svg` rendered to PNG bytes at its own size (one pixel per SVG unit), text set from `fonts`.
pub fn rasterise(svg: &str, fonts: Arc<fontdb::Database>) -> std::result::Result<Vec<u8>, String> {
    let options = usvg::Options {
        font_family: FONT_FAMILY.to_string(),
        fontdb: fonts,
        ..usvg::Options::default()
    };
    let tree = usvg::Tree::from_str(svg, &options).map_err(|e| e.to_string())?;
    let size = tree.size().to_int_size();
    let mut pixmap = tiny_skia::Pixmap::new(size.width(), size.height())
        .ok_or_else(|| format!("cannot hold a {}x{} page", size.width(), size.height()))?;
    resvg::render(&tree, tiny_skia::Transform::default(), &mut pixmap.as_mut());
    pixmap.encode_png().map_err(|e| e.to_string())
}

/// A plot of `size` drawn by `draw` on a white page, written to `path` (SVG) and beside it as PNG
/// (same stem); a failure names the file.
fn render(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<SVGBackend, Shift>) -> DrawResult,
) -> Result<()> {
    let fail = |file: &Path, what: &str, e: &dyn std::fmt::Display| {
        CliError::runtime(format!("{}: cannot {what} the plot: {e}", file.display()))
    };
    let mut svg = String::new();
    (|| -> DrawResult {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE)?;
        draw(&root)?;
        root.present()?;
        Ok(())
    })()
    .map_err(|e| fail(path, "draw", &e))?;
    std::fs::write(path, &svg).map_err(|e| fail(path, "write", &e))?;
    let png_path = path.with_extension("png");
    let png = rasterise(&svg, fonts()).map_err(|e| fail(&png_path, "render", &e))?;
    std::fs::write(&png_path, png).map_err(|e| fail(&png_path, "write", &e))
}

/// The error plots' axes: distance (cm) against RMS error (mm, logarithmic).
type ErrorChart<'a, 'b> =
    ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, LogCoord<f64>>>;

/// The 5 mm goal across an error plot, from 0 to `x_max` cm.
fn goal_line(chart: &mut ErrorChart, x_max: f64, colour: RGBColor) -> DrawResult {
    chart
        .draw_series(LineSeries::new(
            vec![(0.0, 5.0), (x_max, 5.0)],
            colour.stroke_width(1),
        ))?
        .label("5 mm goal")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
    Ok(())
}

/// The legend, as every plot here shows it: upper left on a translucent white box.
fn legend<'a, 'b: 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, SVGBackend<'b>, CT>,
) -> DrawResult {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

/// Most points drawn in a scatter; beyond that every k-th is drawn (the file stays small).
const MAX_SCATTER: usize = 6000;

fn bin_centre(lower: f64, upper: Option<f64>) -> f64 {
    upper.map_or(lower + 0.025, |u| (lower + u) / 2.0) * 100.0
}

/// The largest value an axis reaches, in its unit (mm, cm, mG): the tick code steps through the
/// range in floats, and over a span where a step is lost in rounding it never ends. Values
/// beyond are left off the plot.
const AXIS_MAX: f64 = 1e9;

fn y_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite() && *v > 0.0)
        .fold((f64::INFINITY, 0.0f64), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if hi <= 0.0 {
        return (1e-4, 1e3);
    }
    let hi = (hi * 2.0).clamp(10.0, AXIS_MAX);
    ((lo / 2.0).clamp(1e-6, hi / 10.0), hi)
}

/// The end of a linear axis from 0 showing `values` (at least `floor`), finite and at most
/// [`AXIS_MAX`].
fn x_max(values: impl Iterator<Item = f64>, floor: f64) -> f64 {
    values
        .filter(|v| v.is_finite())
        .fold(floor, f64::max)
        .min(AXIS_MAX)
        * 1.05
}

/// A linear axis's range, refused when it cannot be drawn (see [`AXIS_MAX`]).
fn span(lo: f64, hi: f64) -> std::result::Result<std::ops::Range<f64>, Box<dyn std::error::Error>> {
    if lo.is_finite() && hi.is_finite() && lo < hi && lo.abs().max(hi.abs()) <= AXIS_MAX {
        Ok(lo..hi)
    } else {
        Err(format!("the range {lo}..{hi} cannot be drawn").into())
    }
}

/// Scatter of position error (mm, log) against distance (cm), with RMS error, the bound (named by
/// its kind: a CRLB only with random noise) and the 5 mm goal.
pub fn error_vs_distance(
    path: &Path,
    title: &str,
    points: &[PointResult],
    report: &Report,
) -> Result<()> {
    render(path, (900, 600), |root| {
        let x_max = x_max(points.iter().map(|p| p.distance * 100.0), 30.0);
        let (y_lo, y_hi) = y_range(
            points
                .iter()
                .map(|p| p.error * 1e3)
                .chain(report.bins.iter().map(|b| b.crlb * 1e3)),
        );
        let mut chart = ChartBuilder::on(root)
            .caption(
                format!("{title}: position error vs distance"),
                ("sans-serif", 22),
            )
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(65)
            .build_cartesian_2d(0f64..x_max, (y_lo..y_hi).log_scale())?;
        chart
            .configure_mesh()
            .x_desc("sensor-to-magnet distance (cm)")
            .y_desc("position error (mm)")
            .draw()?;
        let stride = points.len().div_ceil(MAX_SCATTER).max(1);
        let scatter = |good: bool| {
            points
                .iter()
                .step_by(stride)
                .filter(move |p| p.error > 0.0 && p.status().is_success() == good)
                .map(|p| (p.distance * 100.0, (p.error * 1e3).clamp(y_lo, y_hi)))
        };
        chart
            .draw_series(scatter(true).map(|p| Circle::new(p, 1, BLUE.mix(0.25).filled())))?
            .label("poses reported good")
            .legend(|(x, y)| Circle::new((x + 10, y), 3, BLUE.filled()));
        // Refused poses are not tracked ones: drawn apart, out of the RMS line, with their share.
        let grey = RGBColor(128, 128, 128);
        chart
            .draw_series(scatter(false).map(|p| Cross::new(p, 2, grey.mix(0.5))))?
            .label(format!("refused ({:.1} %)", report.total.refused * 100.0))
            .legend(move |(x, y)| Cross::new((x + 10, y), 3, grey));
        let rms: Vec<(f64, f64)> = report
            .bins
            .iter()
            .filter(|b| b.rms_error.is_finite())
            .map(|b| (bin_centre(b.lower, b.upper), b.rms_error * 1e3))
            .collect();
        chart
            .draw_series(LineSeries::new(rms.clone(), RED.stroke_width(2)))?
            .label("RMS error per bin")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED.stroke_width(2)));
        chart.draw_series(rms.iter().map(|&p| Circle::new(p, 4, RED.filled())))?;
        let bound: Vec<(f64, f64)> = report
            .bins
            .iter()
            .filter(|b| b.crlb.is_finite())
            .map(|b| (bin_centre(b.lower, b.upper), b.crlb * 1e3))
            .collect();
        chart
            .draw_series(LineSeries::new(bound, BLACK.stroke_width(2)))?
            .label(report.bound.legend())
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2)));
        goal_line(&mut chart, x_max, GREEN)?;
        legend(&mut chart)
    })
}

/// RMS error per distance bin, one line per sweep case.
pub fn sweep(path: &Path, title: &str, cases: &[(String, Report)]) -> Result<()> {
    render(path, (900, 600), |root| {
        let (y_lo, y_hi) = y_range(
            cases
                .iter()
                .flat_map(|(_, r)| r.bins.iter().map(|b| b.rms_error * 1e3)),
        );
        let mut chart = ChartBuilder::on(root)
            .caption(
                format!("{title}: one error source at a time"),
                ("sans-serif", 22),
            )
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(65)
            .build_cartesian_2d(0f64..32f64, (y_lo..y_hi).log_scale())?;
        chart
            .configure_mesh()
            .x_desc("sensor-to-magnet distance, bin centre (cm)")
            .y_desc("RMS position error (mm)")
            .draw()?;
        let lines: Vec<Vec<(f64, f64)>> = cases
            .iter()
            .map(|(_, report)| {
                report
                    .bins
                    .iter()
                    .filter(|b| b.rms_error.is_finite() && b.rms_error > 0.0)
                    .map(|b| (bin_centre(b.lower, b.upper), b.rms_error * 1e3))
                    .collect()
            })
            .collect();
        for (i, (name, _)) in cases.iter().enumerate() {
            let colour = Palette99::pick(i).to_rgba();
            let line = &lines[i];
            // A line on an earlier one would hide it: dashed, so that the one under shows
            // through, and the legend says whose it covers.
            match (0..i).find(|&j| same_line(&lines[j], line)) {
                None => chart
                    .draw_series(LineSeries::new(line.clone(), colour.stroke_width(2)))?
                    .label(name.as_str())
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                    }),
                Some(j) => chart
                    .draw_series(DashedLineSeries::new(
                        line.clone(),
                        6,
                        6,
                        colour.stroke_width(2),
                    ))?
                    .label(format!("{name} (= {}, drawn over it)", cases[j].0))
                    .legend(move |(x, y)| {
                        DashedPathElement::new(
                            vec![(x, y), (x + 20, y)],
                            4,
                            4,
                            colour.stroke_width(2),
                        )
                    }),
            };
            chart.draw_series(line.iter().map(|&p| Circle::new(p, 3, colour.filled())))?;
        }
        goal_line(&mut chart, 32.0, BLACK)?;
        legend(&mut chart)
    })
}

/// Whether two lines of the sweep plot would hide one another: the same bins, every value within
/// 0.1 % (far less than a line's width on the log axis).
fn same_line(a: &[(f64, f64)], b: &[(f64, f64)]) -> bool {
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(p, q)| p.0 == q.0 && (p.1 - q.1).abs() <= 1e-3 * p.1.abs().max(q.1.abs()))
}

/// A cell's colour in the design map, for its position sigma against `target`: green at zero
/// through yellow at the target to red at twice it and beyond; black where the bound is
/// singular.
fn sigma_colour(sigma: f64, target: f64) -> RGBColor {
    if !sigma.is_finite() {
        return BLACK;
    }
    let t = (sigma / (2.0 * target)).clamp(0.0, 1.0);
    let (r, g) = if t < 0.5 {
        (2.0 * t, 1.0)
    } else {
        (1.0, 2.0 - 2.0 * t)
    };
    RGBColor((r * 230.0) as u8, (g * 200.0) as u8, 40)
}

/// A sensor drawn on the design map: its id and its position (m, rig frame).
pub struct SensorMark<'a> {
    /// The sensor's id in the rig, its label on the map.
    pub id: &'a str,
    /// The sensor's position, m, rig frame.
    pub position: [f64; 3],
}

/// The colour bar beside the design map, in `area`: sigma from 0 (bottom) to twice the target
/// (top) in the map's colours, labelled in mm, the singular patch under it, and the key to the
/// sensors' markers.
fn colour_bar(area: &DrawingArea<SVGBackend, Shift>, target: f64) -> DrawResult {
    let (top, bottom, left, width) = (90i32, 560i32, 10i32, 24i32);
    let font = ("sans-serif", 14).into_font();
    area.draw(&Text::new("position", (left, top - 42), font.clone()))?;
    area.draw(&Text::new("sigma", (left, top - 26), font.clone()))?;
    let strips = 94;
    let height = f64::from(bottom - top) / f64::from(strips);
    for k in 0..strips {
        let sigma = 2.0 * target * (f64::from(k) + 0.5) / f64::from(strips);
        let y0 = bottom - (f64::from(k + 1) * height).round() as i32;
        let y1 = bottom - (f64::from(k) * height).round() as i32;
        area.draw(&Rectangle::new(
            [(left, y0), (left + width, y1)],
            sigma_colour(sigma, target).filled(),
        ))?;
    }
    area.draw(&Rectangle::new(
        [(left, top), (left + width, bottom)],
        BLACK.stroke_width(1),
    ))?;
    let mm = |v: f64| format!("{:.1} mm", v * 1e3);
    for (sigma, label) in [
        (0.0, "0 mm".to_string()),
        (target, format!("{} (target)", mm(target))),
        (2.0 * target, format!(">= {}", mm(2.0 * target))),
    ] {
        let y = bottom - ((sigma / (2.0 * target)) * f64::from(bottom - top)).round() as i32;
        area.draw(&PathElement::new(
            vec![(left + width, y), (left + width + 5, y)],
            BLACK,
        ))?;
        area.draw(&Text::new(label, (left + width + 8, y - 7), font.clone()))?;
    }
    area.draw(&Rectangle::new(
        [(left, bottom + 20), (left + width, bottom + 44)],
        BLACK.filled(),
    ))?;
    area.draw(&Text::new(
        "singular",
        (left + width + 8, bottom + 25),
        font.clone(),
    ))?;
    area.draw(&Text::new(
        "blue triangles:",
        (left, bottom + 62),
        font.clone(),
    ))?;
    area.draw(&Text::new(
        "sensors, seen",
        (left, bottom + 78),
        font.clone(),
    ))?;
    area.draw(&Text::new("along z", (left, bottom + 94), font))?;
    Ok(())
}

/// One slice of the design map: each cell (x, y in m, its centre; `step` its size) coloured by
/// its position sigma against `target` (m) as `sigma_colour` says, with the colour bar beside
/// it and every sensor drawn at its (x, y), seen along z (a blue triangle, its id beside it;
/// sensors at one (x, y) share a label).
pub fn bound_slice(
    path: &Path,
    title: &str,
    cells: &[([f64; 2], f64)],
    step: [f64; 2],
    target: f64,
    sensors: &[SensorMark],
) -> Result<()> {
    render(path, (900, 700), |root| {
        let (map, bar) = root.split_horizontally(740);
        // The map reaches every sensor, 2 cm beyond it.
        let lo = |c: usize| {
            cells
                .iter()
                .map(|(p, _)| p[c] - step[c] / 2.0)
                .chain(sensors.iter().map(|s| s.position[c] - 0.02))
                .fold(f64::INFINITY, f64::min)
        };
        let hi = |c: usize| {
            cells
                .iter()
                .map(|(p, _)| p[c] + step[c] / 2.0)
                .chain(sensors.iter().map(|s| s.position[c] + 0.02))
                .fold(f64::NEG_INFINITY, f64::max)
        };
        let mut chart = ChartBuilder::on(&map)
            .caption(title, ("sans-serif", 20))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(55)
            .build_cartesian_2d(
                span(lo(0) * 1e2, hi(0) * 1e2)?,
                span(lo(1) * 1e2, hi(1) * 1e2)?,
            )?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("x (cm)")
            .y_desc("y (cm)")
            .draw()?;
        chart.draw_series(cells.iter().map(|([x, y], sigma)| {
            let (hx, hy) = (step[0] / 2.0, step[1] / 2.0);
            Rectangle::new(
                [
                    ((x - hx) * 1e2, (y - hy) * 1e2),
                    ((x + hx) * 1e2, (y + hy) * 1e2),
                ],
                sigma_colour(*sigma, target).filled(),
            )
        }))?;
        let at = |s: &SensorMark| (s.position[0] * 1e2, s.position[1] * 1e2);
        // Blue: no cell has it (green to red, black).
        chart.draw_series(
            sensors
                .iter()
                .map(|s| TriangleMarker::new(at(s), 9, BLUE.filled())),
        )?;
        // One label per place: the ids of the sensors there (a box rig's upper and lower
        // corners coincide seen along z).
        let mut places: Vec<((f64, f64), Vec<&str>)> = Vec::new();
        for s in sensors {
            let p = at(s);
            match places
                .iter_mut()
                .find(|(q, _)| (q.0 - p.0).abs() < 0.1 && (q.1 - p.1).abs() < 0.1)
            {
                Some((_, ids)) => ids.push(s.id),
                None => places.push((p, vec![s.id])),
            }
        }
        // Labels point inwards, off the colour bar and the page's edge.
        let middle = (lo(0) + hi(0)) / 2.0 * 1e2;
        let font = ("sans-serif", 14).into_font();
        chart.draw_series(places.into_iter().map(|(p, ids)| {
            let (h, dx) = if p.0 > middle {
                (HPos::Right, -10)
            } else {
                (HPos::Left, 10)
            };
            let style = font
                .clone()
                .into_text_style(&map)
                .pos(Pos::new(h, VPos::Center));
            EmptyElement::at(p) + Text::new(ids.join(", "), (dx, 0), style)
        }))?;
        colour_bar(&bar, target)
    })
}

/// One line of [`evaluation_error`]: the figure it draws per bin (m).
struct EvaluationLine {
    label: &'static str,
    colour: RGBColor,
    stroke: u32,
    dashed: bool,
    figure: fn(&crate::evaluation::BinStats) -> Option<f64>,
}

/// `magtrack evaluate`'s plot: per bin (at its centre, mm; an open bin drawn as wide as its
/// neighbour) the RMS position error in 3-D and per axis, and dashed the RMS of the 3-D sigma the
/// tracker reported, log scale (mm). Bins with no converged frame are left out.
pub fn evaluation_error(
    path: &Path,
    title: &str,
    x_description: &str,
    evaluation: &crate::evaluation::Evaluation,
) -> Result<()> {
    use crate::evaluation::{BinStats, DEFAULT_STEP};
    let bins = &evaluation.bins;
    let widths: Vec<f64> = evaluation.edges.windows(2).map(|w| w[1] - w[0]).collect();
    let first = widths.first().copied().unwrap_or(DEFAULT_STEP);
    let last = widths.last().copied().unwrap_or(DEFAULT_STEP);
    // A bin's edges as drawn, mm.
    let extent = |b: &BinStats| {
        let (lo, hi) = match (b.lower, b.upper) {
            (Some(lo), Some(hi)) => (lo, hi),
            (None, Some(hi)) => (hi - first, hi),
            (Some(lo), None) => (lo, lo + last),
            (None, None) => (0.0, first),
        };
        (lo * 1e3, hi * 1e3)
    };
    let centre = |b: &BinStats| {
        let (lo, hi) = extent(b);
        (lo + hi) / 2.0
    };
    let line = |label, colour, stroke, dashed, figure| EvaluationLine {
        label,
        colour,
        stroke,
        dashed,
        figure,
    };
    let lines = [
        line("RMS error, 3-D", RED, 3, false, |b| b.rms_error),
        line("RMS error, x", RGBColor(230, 140, 0), 1, false, |b| {
            b.rms_error_axes[0]
        }),
        line("RMS error, y", RGBColor(0, 150, 0), 1, false, |b| {
            b.rms_error_axes[1]
        }),
        line("RMS error, z", BLUE, 1, false, |b| b.rms_error_axes[2]),
        line("reported sigma (RMS, 3-D)", BLACK, 2, true, |b| b.rms_sigma),
    ];
    render(path, (900, 600), |root| {
        let (x_lo, x_hi) = bins
            .iter()
            .map(extent)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (l, h)| {
                (lo.min(l), hi.max(h))
            });
        let (x_lo, x_hi) = if x_lo < x_hi {
            (x_lo, x_hi)
        } else {
            (0.0, 30.0)
        };
        let (y_lo, y_hi) = y_range(bins.iter().flat_map(|b| {
            lines
                .iter()
                .map(move |l| (l.figure)(b).unwrap_or(f64::NAN) * 1e3)
        }));
        let mut chart = ChartBuilder::on(root)
            .caption(
                format!("{title}: tracked poses against the truth"),
                ("sans-serif", 22),
            )
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(65)
            .build_cartesian_2d(span(x_lo, x_hi)?, (y_lo..y_hi).log_scale())?;
        chart
            .configure_mesh()
            .x_desc(x_description)
            .y_desc("RMS position error (mm)")
            .draw()?;
        for line in &lines {
            let points: Vec<(f64, f64)> = bins
                .iter()
                .filter_map(|b| (line.figure)(b).map(|v| (centre(b), v * 1e3)))
                .filter(|(_, v)| v.is_finite() && *v > 0.0)
                .map(|(x, v)| (x, v.clamp(y_lo, y_hi)))
                .collect();
            let style = line.colour.stroke_width(line.stroke);
            let series = if line.dashed {
                chart.draw_series(DashedLineSeries::new(points.clone(), 8, 5, style))?
            } else {
                chart.draw_series(LineSeries::new(points.clone(), style))?
            };
            series
                .label(line.label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
            let (colour, radius) = (line.colour, line.stroke + 1);
            chart.draw_series(
                points
                    .into_iter()
                    .map(|p| Circle::new(p, radius, colour.filled())),
            )?;
        }
        legend(&mut chart)
    })
}

/// The seed study's Figure 3: measured against modelled field per axis, log-log (|B| in mG),
/// before and after calibration side by side. A perfect fit lies on the diagonal.
pub fn measured_vs_modelled(
    path: &Path,
    title: &str,
    before: &[[(f64, f64); 3]],
    after: &[[(f64, f64); 3]],
) -> Result<()> {
    render(path, (1200, 560), |root| {
        let mg = |v: f64| v.abs() * 1e7;
        let all = before
            .iter()
            .chain(after)
            .flat_map(|p| p.iter().flat_map(|&(a, b)| [mg(a), mg(b)]));
        let (lo, hi) = y_range(all);
        let panels = root.split_evenly((1, 2));
        let colours = [RED, GREEN, BLUE];
        for (panel, (label, data)) in panels
            .iter()
            .zip([("before calibration", before), ("after calibration", after)])
        {
            let mut chart = ChartBuilder::on(panel)
                .caption(format!("{title}: {label}"), ("sans-serif", 20))
                .margin(15)
                .x_label_area_size(45)
                .y_label_area_size(65)
                .build_cartesian_2d((lo..hi).log_scale(), (lo..hi).log_scale())?;
            chart
                .configure_mesh()
                .x_desc("modelled |B| per axis (mG)")
                .y_desc("measured |B| per axis (mG)")
                .draw()?;
            for (axis, colour) in colours.iter().enumerate() {
                chart
                    .draw_series(
                        data.iter()
                            .filter(|p| mg(p[axis].0) > 0.0 && mg(p[axis].1) > 0.0)
                            .map(|p| {
                                Circle::new(
                                    (mg(p[axis].1), mg(p[axis].0)),
                                    2,
                                    colour.mix(0.5).filled(),
                                )
                            }),
                    )?
                    .label(["x", "y", "z"][axis])
                    .legend(move |(x, y)| Circle::new((x + 10, y), 3, colour.filled()));
            }
            chart.draw_series(LineSeries::new(vec![(lo, lo), (hi, hi)], BLACK))?;
            legend(&mut chart)?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn huge_or_non_finite_values_give_drawable_axes() {
        let (lo, hi) = y_range([1e300, 1e-300, f64::INFINITY, f64::NAN, 3.0].into_iter());
        assert!(lo > 0.0 && lo < hi && hi <= AXIS_MAX, "{lo}..{hi}");
        let x = x_max([1e302, f64::INFINITY, 12.0].into_iter(), 30.0);
        assert!(x.is_finite() && x <= 1.05 * AXIS_MAX, "{x}");
        assert!(span(-1e302, 1e302).is_err() && span(0.0, f64::NAN).is_err());
        assert_eq!(span(-15.0, 15.0).unwrap(), -15.0..15.0);
    }

    #[test]
    fn the_embedded_face_is_every_generic_family() {
        let db = fonts();
        let faces: Vec<_> = db.faces().collect();
        assert_eq!(faces.len(), 1, "one embedded face, no system fonts");
        assert!(faces[0]
            .families
            .iter()
            .any(|(name, _)| name == FONT_FAMILY));
        for family in [
            fontdb::Family::SansSerif,
            fontdb::Family::Serif,
            fontdb::Family::Monospace,
            fontdb::Family::Cursive,
            fontdb::Family::Fantasy,
            fontdb::Family::Name(FONT_FAMILY),
        ] {
            let query = fontdb::Query {
                families: &[family],
                ..fontdb::Query::default()
            };
            assert_eq!(db.query(&query), Some(faces[0].id), "{family:?}");
        }
    }
}

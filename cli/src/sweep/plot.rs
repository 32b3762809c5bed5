//! The sweep's `[plot]`: one scatter of a summary value against a run column, a colour per
//! case with its fitted trend line, and a legend naming each case with its fit, as the paper's
//! Figure 11 draws peak I_col against initial separation. Drawn with the same fonts and PNG
//! path as `laneplay plot` (crate::plot::canvas), so text renders identically on a machine without
//! system fonts and the bytes depend only on the points.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::aggregate::{CasePoints, Fit};
use super::spec::{PlotSpec, Trend};
use crate::plot::canvas::{FONT, GlyphText, colour, encode_png, font, register_font};

const WIDTH: u32 = 1100;
const HEIGHT: u32 = 900;

/// PNG and SVG bytes of the figure.
pub(crate) fn render(spec: &PlotSpec, cases: &[CasePoints]) -> Result<(Vec<u8>, Vec<u8>), String> {
    register_font()?;
    let font = font()?;
    let mut rgb = vec![0u8; WIDTH as usize * HEIGHT as usize * 3];
    {
        let bitmap = BitMapBackend::with_buffer(&mut rgb, (WIDTH, HEIGHT));
        let root = GlyphText { inner: bitmap, font }.into_drawing_area();
        draw(&root, spec, cases).map_err(|e| format!("cannot draw the plot: {e}"))?;
        root.present().map_err(|e| format!("cannot draw the plot: {e}"))?;
    }
    let png = encode_png(&rgb, WIDTH, HEIGHT).map_err(|e| format!("PNG encoding: {e}"))?;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (WIDTH, HEIGHT)).into_drawing_area();
        draw(&root, spec, cases).map_err(|e| format!("cannot draw the plot: {e}"))?;
        root.present().map_err(|e| format!("cannot draw the plot: {e}"))?;
    }
    Ok((png, svg.into_bytes()))
}

/// Three significant digits, with a real minus sign.
fn sig(x: f64) -> String {
    let s = if x == 0.0 || !x.is_finite() {
        format!("{x}")
    } else if (1e-3..1e5).contains(&x.abs()) {
        let decimals = (2 - x.abs().log10().floor() as i64).clamp(0, 6) as usize;
        format!("{x:.decimals$}")
    } else {
        format!("{x:.2e}")
    };
    s.replace('-', "\u{2212}")
}

fn legend(c: &CasePoints, trend: Trend) -> String {
    let n = c.points.len();
    match &c.fit {
        Some(Fit { a, b, .. }) if trend == Trend::Exponential => {
            format!(
                "{} (n = {n}): y = {}\u{b7}e^({}\u{b7}x)",
                c.case,
                sig(*a),
                sig(*b)
            )
        }
        Some(Fit { a, b, .. }) => format!("{} (n = {n}): y = {} + {}\u{b7}x", c.case, sig(*a), sig(*b)),
        None if trend == Trend::None => format!("{} (n = {n})", c.case),
        None => format!("{} (n = {n}): too few points to fit", c.case),
    }
}

fn range(values: impl Iterator<Item = f64>, floor_zero: bool) -> std::ops::Range<f64> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return 0.0..1.0;
    }
    let lo = if floor_zero { lo.min(0.0) } else { lo };
    let span = if hi > lo { hi - lo } else { 1.0 };
    let pad = span * 0.05;
    (if floor_zero && lo >= 0.0 { lo } else { lo - pad })..hi + pad
}

fn x_span(c: &CasePoints) -> (f64, f64) {
    c.points
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p.0), b.max(p.0))
        })
}

/// The fitted curve over the case's x span, cut into the pieces that lie inside `y`: a fit
/// extrapolated to its ends can reach far past the data (an exponential fitted on ln I_col over
/// values down to 1e-11 does), and a curve leaving the frame would squash the points if the
/// axis were stretched to hold it.
fn curve_pieces(f: &Fit, (lo, hi): (f64, f64), y: &std::ops::Range<f64>) -> Vec<Vec<(f64, f64)>> {
    let mut pieces: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
    for k in 0..=200 {
        let xv = lo + (hi - lo) * k as f64 / 200.0;
        let yv = f.eval(xv);
        if yv.is_finite() && y.contains(&yv) {
            if let Some(p) = pieces.last_mut() {
                p.push((xv, yv));
            }
        } else if pieces.last().is_some_and(|p| !p.is_empty()) {
            pieces.push(Vec::new());
        }
    }
    pieces.retain(|p| p.len() > 1);
    pieces
}

type DrawResult<DB> = Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    spec: &PlotSpec,
    cases: &[CasePoints],
) -> DrawResult<DB> {
    root.fill(&WHITE)?;
    let root = root.titled(&spec.title, (FONT, 22))?;
    if spec.trend == Trend::Exponential {
        // An exponential is a straight line on a log axis, where a reader can judge the fit;
        // the linear panel shows the magnitudes (and the runs with y = 0, which a log axis
        // cannot).
        let (top, bottom) = root.split_vertically(root.dim_in_pixel().1 * 55 / 100);
        panel(&top, spec, cases, false, true)?;
        panel(&bottom, spec, cases, true, false)
    } else {
        panel(&root, spec, cases, false, true)
    }
}

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    spec: &PlotSpec,
    cases: &[CasePoints],
    log_y: bool,
    with_legend: bool,
) -> DrawResult<DB> {
    let all = || cases.iter().flat_map(|c| c.points.iter());
    let x = range(all().map(|p| p.0), false);
    let mut builder = ChartBuilder::on(area);
    builder
        .margin(12)
        .x_label_area_size(if log_y || spec.trend != Trend::Exponential {
            48
        } else {
            30
        })
        .y_label_area_size(78);
    if log_y {
        let positive = || all().map(|p| p.1).filter(|y| *y > 0.0 && y.is_finite());
        let lo = positive().fold(f64::INFINITY, f64::min);
        let hi = positive().fold(f64::NEG_INFINITY, f64::max);
        let (lo, hi) = if lo.is_finite() {
            (lo / 2.0, hi * 2.0)
        } else {
            (1e-3, 1.0)
        };
        let shown = positive().count();
        let total = all().count();
        builder.caption(
            format!("log scale: the {shown} of {total} points with y > 0"),
            (FONT, 15),
        );
        let mut chart = builder.build_cartesian_2d(x, (lo..hi).log_scale())?;
        chart
            .configure_mesh()
            .x_desc(&spec.x_label)
            .y_desc(&spec.y_label)
            .y_label_formatter(&|v| format!("{v:.0e}").replace('-', "\u{2212}"))
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 15))
            .bold_line_style(RGBColor(225, 225, 225))
            .light_line_style(RGBColor(244, 244, 244))
            .draw()?;
        for (i, c) in cases.iter().enumerate() {
            let col = colour(i);
            chart.draw_series(
                c.points
                    .iter()
                    .filter(|p| p.1 > 0.0)
                    .map(|&p| Circle::new(p, 3, col.mix(0.75).filled())),
            )?;
            if let Some(f) = &c.fit {
                for piece in curve_pieces(f, x_span(c), &(lo..hi)) {
                    chart.draw_series(LineSeries::new(piece, col.stroke_width(3)))?;
                }
            }
        }
        return Ok(());
    }
    // I_col and counts are non-negative: the axis starts at 0 so magnitudes compare by eye.
    let y = range(all().map(|p| p.1), true);
    let mut chart = builder.build_cartesian_2d(x, y.clone())?;
    let mut mesh = chart.configure_mesh();
    mesh.y_desc(&spec.y_label)
        .label_style((FONT, 13))
        .axis_desc_style((FONT, 15))
        .bold_line_style(RGBColor(225, 225, 225))
        .light_line_style(RGBColor(244, 244, 244));
    if spec.trend != Trend::Exponential {
        mesh.x_desc(&spec.x_label);
    }
    mesh.draw()?;
    for (i, c) in cases.iter().enumerate() {
        let col = colour(i);
        chart
            .draw_series(
                c.points
                    .iter()
                    .map(|&p| Circle::new(p, 4, col.mix(0.75).filled())),
            )?
            .label(legend(c, spec.trend))
            .legend(move |(lx, ly)| Circle::new((lx + 10, ly), 5, col.filled()));
        if let Some(f) = &c.fit {
            for piece in curve_pieces(f, x_span(c), &y) {
                chart.draw_series(LineSeries::new(piece, col.stroke_width(3)))?;
            }
        }
    }
    if with_legend {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font((FONT, 15))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .draw()?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn significant_digits() {
        assert_eq!(sig(0.91234), "0.912");
        assert_eq!(sig(-0.021345), "\u{2212}0.0213");
        assert_eq!(sig(123.456), "123");
        assert_eq!(sig(0.0), "0");
        assert_eq!(sig(1.5e-5), "1.50e\u{2212}5");
    }
}

//! The figure of `laneplay plot`: three panels on one time axis (lateral position in the
//! paper's convention, speed in km/h, I_col with the near-crash threshold dashed), one colour per
//! vehicle, and a legend column beside the panels.

use std::ops::Range;

use laneplay::physics::collision::NEAR_CRASH_ICOL;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::canvas::{FONT, GlyphText, THRESHOLD_COLOUR, colour, encode_png, font, register_font};
use super::series::Series;
use super::{Figure, Format, PlotError, VehicleSeries};

/// The figure as PNG or SVG bytes.
pub(super) fn render(figure: &Figure, format: Format, width: u32, height: u32) -> Result<Vec<u8>, PlotError> {
    register_font().map_err(PlotError::Draw)?;
    let draw_err = |e: String| PlotError::Draw(e);
    match format {
        Format::Png => {
            let font = font().map_err(draw_err)?;
            let mut rgb = vec![0u8; width as usize * height as usize * 3];
            {
                let bitmap = BitMapBackend::with_buffer(&mut rgb, (width, height));
                let root = GlyphText { inner: bitmap, font }.into_drawing_area();
                draw(&root, figure).map_err(|e| draw_err(e.to_string()))?;
                root.present().map_err(|e| draw_err(e.to_string()))?;
            }
            encode_png(&rgb, width, height).map_err(|e| draw_err(format!("PNG encoding: {e}")))
        }
        Format::Svg => {
            let mut svg = String::new();
            {
                let root = SVGBackend::with_string(&mut svg, (width, height)).into_drawing_area();
                draw(&root, figure).map_err(|e| draw_err(e.to_string()))?;
                root.present().map_err(|e| draw_err(e.to_string()))?;
            }
            Ok(svg.into_bytes())
        }
    }
}

type DrawResult<DB> = Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, figure: &Figure) -> DrawResult<DB> {
    root.fill(&WHITE)?;
    let root = root.titled(&figure.title, (FONT, 24))?;

    let label_style: TextStyle = (FONT, 14).into();
    let (width, _) = root.dim_in_pixel();
    let legend_w = figure
        .vehicles
        .iter()
        .map(|v| v.id.as_str())
        .chain(["near-crash", "I_col = 0.5"])
        .map(|s| root.estimate_text_size(s, &label_style).map(|(w, _)| w))
        .try_fold(0u32, |acc, w| w.map(|w| acc.max(w)))?
        .saturating_add(56)
        .min(width / 3);
    let (plots, legend) = root.split_horizontally(width.saturating_sub(legend_w));
    let panels = plots.split_evenly((3, 1));

    let (t0, t1) = figure
        .vehicles
        .iter()
        .filter_map(|v| v.lateral.time_range())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), (lo, hi)| {
            (a.min(lo), b.max(hi))
        });
    let t = if t1 > t0 { t0..t1 } else { t0 - 0.5..t0 + 0.5 };

    let w = figure.lane_width;
    let mut lateral = span(figure.vehicles.iter().map(|v| &v.lateral), w, 0.08);
    if let Some(n) = figure.lanes {
        // The whole road, edge to edge, so a lane change reads against the lanes it crosses.
        lateral = lateral.start.min(-w / 2.0)..lateral.end.max((f64::from(n) - 0.5) * w);
    }
    let speed = span(figure.vehicles.iter().map(|v| &v.speed), 10.0, 0.08);
    let icol = 0.0..1.05;

    panel(
        &panels[0],
        &format!("Lateral position (lane 1 centre = 0 m, lane k at (k\u{2212}1)\u{b7}{w} m)"),
        "lateral position \u{2212}y (m)",
        None,
        (t.clone(), lateral),
        figure,
        |v| &v.lateral,
        None,
    )?;
    panel(
        &panels[1],
        "Speed",
        "speed (km/h)",
        None,
        (t.clone(), speed),
        figure,
        |v| &v.speed,
        None,
    )?;
    panel(
        &panels[2],
        "Collision possibility index",
        "I_col (0..1)",
        Some("time t (s)"),
        (t, icol),
        figure,
        |v| &v.icol,
        Some(NEAR_CRASH_ICOL),
    )?;

    let (_, panel_h) = panels[0].dim_in_pixel();
    draw_legend(&legend, figure, panel_h as i32, &label_style)
}

/// The value range of some series, widened to at least `min_span` and padded by `pad` of
/// its width on each side, so flat traces do not lie on the frame.
fn span<'a>(series: impl Iterator<Item = &'a Series>, min_span: f64, pad: f64) -> Range<f64> {
    let (lo, hi) = series
        .filter_map(Series::value_range)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), (lo, hi)| {
            (a.min(lo), b.max(hi))
        });
    if !(lo.is_finite() && hi.is_finite()) {
        return 0.0..1.0;
    }
    let extra = ((min_span - (hi - lo)) / 2.0).max(0.0);
    let (lo, hi) = (lo - extra, hi + extra);
    let pad = (hi - lo) * pad;
    lo - pad..hi + pad
}

#[allow(clippy::too_many_arguments)]
fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    caption: &str,
    y_desc: &str,
    x_desc: Option<&str>,
    (t, y): (Range<f64>, Range<f64>),
    figure: &Figure,
    pick: impl Fn(&VehicleSeries) -> &Series,
    threshold: Option<f64>,
) -> DrawResult<DB> {
    let t_range = t.clone();
    let mut chart = ChartBuilder::on(area)
        .caption(caption, (FONT, 16))
        .margin_top(4)
        .margin_bottom(4)
        .margin_left(8)
        .margin_right(12)
        .x_label_area_size(if x_desc.is_some() { 44 } else { 26 })
        .y_label_area_size(62)
        .build_cartesian_2d(t, y)?;
    let mut mesh = chart.configure_mesh();
    mesh.y_desc(y_desc)
        .label_style((FONT, 13))
        .axis_desc_style((FONT, 14))
        .bold_line_style(RGBColor(225, 225, 225))
        .light_line_style(RGBColor(244, 244, 244))
        .x_labels(12)
        .y_labels(6);
    if let Some(d) = x_desc {
        mesh.x_desc(d);
    }
    mesh.draw()?;
    let n = figure.vehicles.len();
    for (i, v) in figure.vehicles.iter().enumerate() {
        // A pair's I_col is the same for both of its vehicles, so traces often coincide: with
        // few vehicles the earlier ones are drawn wider, beneath, and stay visible.
        let width = if n <= 3 { 2 + 2 * (n - 1 - i) as u32 } else { 2 };
        chart.draw_series(LineSeries::new(pick(v).points(), colour(i).stroke_width(width)))?;
    }
    if let Some(level) = threshold {
        chart.draw_series(DashedLineSeries::new(
            [(t_range.start, level), (t_range.end, level)],
            10,
            6,
            THRESHOLD_COLOUR.stroke_width(2),
        ))?;
    }
    Ok(())
}

/// The legend sits in its own column right of the panels rather than inside one, where it
/// would hide the traces it names.
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    figure: &Figure,
    panel_h: i32,
    style: &TextStyle,
) -> DrawResult<DB> {
    const ROW: i32 = 22;
    let left = style.pos(Pos::new(HPos::Left, VPos::Center));
    let sample = |y: i32, c: RGBColor| PathElement::new(vec![(4, y), (32, y)], c.stroke_width(3));
    let top = 34;
    // Vehicles may fill the column down to where the threshold's entry begins.
    let rows = ((2 * panel_h + 20 - top) / ROW).max(1) as usize;
    let n = figure.vehicles.len();
    let shown = if n > rows { rows - 1 } else { n };
    for (i, v) in figure.vehicles.iter().take(shown).enumerate() {
        let y = top + i as i32 * ROW;
        area.draw(&sample(y, colour(i)))?;
        area.draw_text(&v.id, &left, (40, y))?;
    }
    if shown < n {
        area.draw_text(
            &format!("+{} more", n - shown),
            &left,
            (8, top + shown as i32 * ROW),
        )?;
    }
    let y = 2 * panel_h + 40;
    for x in [4, 15, 26] {
        area.draw(&PathElement::new(
            vec![(x, y), (x + 7, y)],
            THRESHOLD_COLOUR.stroke_width(2),
        ))?;
    }
    area.draw_text("near-crash", &left, (40, y))?;
    area.draw_text(&format!("I_col = {NEAR_CRASH_ICOL}"), &left, (40, y + ROW - 4))?;
    Ok(())
}

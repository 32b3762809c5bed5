//! `populations.png` / `populations.svg`: the layout of the paper's Figures 13-14 for any sweep
//! with two or more cases. Panel (a) draws crashes and near crashes per MVMT per population as
//! grouped bars with their 95 % bootstrap intervals as whiskers, against the NHTSA 100-Car
//! rates as dashed reference lines; panel (b) draws cumulative collision possibility per
//! vehicle. Panel (a) is on a log axis: simulated rates and the naturalistic reference can be
//! orders of magnitude apart, and a linear axis would flatten one or the other to nothing.
//! Drawn with the same fonts and PNG path as the sweep's `[plot]`, from `summary.json`'s
//! populations only, so a sweep and a merge of its shards draw the same bytes.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::aggregate::Population;
use crate::plot::canvas::{FONT, GlyphText, colour, encode_png, font, register_font};

/// NHTSA 100-Car study (DOT HS 810 593): 82 crashes and 761 near crashes over about 2 million
/// vehicle miles (docs/model.md, "Metrics").
pub const NHTSA_CRASHES_PER_MVMT: f64 = 41.0;
pub const NHTSA_NEAR_CRASHES_PER_MVMT: f64 = 380.5;

const WIDTH: u32 = 1500;
const HEIGHT: u32 = 720;
/// Height of the population-name area under each panel (up to three wrapped lines).
const NAME_AREA: u32 = 70;
const LINE_H: i32 = 17;

/// PNG and SVG bytes of the figure.
pub(crate) fn render(title: &str, pops: &[Population]) -> Result<(Vec<u8>, Vec<u8>), String> {
    register_font()?;
    let font = font()?;
    let err = |e: String| format!("cannot draw populations.png: {e}");
    let mut rgb = vec![0u8; WIDTH as usize * HEIGHT as usize * 3];
    {
        let bitmap = BitMapBackend::with_buffer(&mut rgb, (WIDTH, HEIGHT));
        let root = GlyphText { inner: bitmap, font }.into_drawing_area();
        draw(&root, title, pops).map_err(|e| err(e.to_string()))?;
        root.present().map_err(|e| err(e.to_string()))?;
    }
    let png = encode_png(&rgb, WIDTH, HEIGHT).map_err(|e| format!("PNG encoding: {e}"))?;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (WIDTH, HEIGHT)).into_drawing_area();
        draw(&root, title, pops).map_err(|e| err(e.to_string()))?;
        root.present().map_err(|e| err(e.to_string()))?;
    }
    Ok((png, svg.into_bytes()))
}

type DrawResult<DB> = Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

/// One bar: its value and 95 % interval.
#[derive(Clone, Copy)]
struct Bar {
    value: Option<f64>,
    ci: Option<[f64; 2]>,
}

fn bar(p: &Population, value: Option<f64>, key: &str) -> Bar {
    Bar {
        value: value.filter(|v| v.is_finite()),
        ci: p.ci95.get(key).copied().flatten(),
    }
}

/// `name` cut after `-`, `_` or `.` into lines of at most `max` characters (a part longer than
/// that stays whole).
fn wrap(name: &str, max: usize) -> Vec<String> {
    let mut parts: Vec<String> = Vec::new();
    let mut cur = String::new();
    for c in name.chars() {
        cur.push(c);
        if matches!(c, '-' | '_' | '.') {
            parts.push(std::mem::take(&mut cur));
        }
    }
    if !cur.is_empty() {
        parts.push(cur);
    }
    let mut lines: Vec<String> = Vec::new();
    for part in parts {
        match lines.last_mut() {
            Some(l) if l.chars().count() + part.chars().count() <= max => l.push_str(&part),
            _ => lines.push(part),
        }
    }
    lines
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    pops: &[Population],
) -> DrawResult<DB> {
    root.fill(&WHITE)?;
    let area = root.titled(title, (FONT, 24))?;
    let (left, right) = area.split_horizontally(area.dim_in_pixel().0 * 56 / 100);
    let rates: Vec<[Bar; 2]> = pops
        .iter()
        .map(|p| {
            [
                bar(p, p.crashes_per_mvmt, "crashes_per_mvmt"),
                bar(p, p.near_crashes_per_mvmt, "near_crashes_per_mvmt"),
            ]
        })
        .collect();
    let ccp: Vec<[Bar; 1]> = pops
        .iter()
        .map(|p| [bar(p, p.ccp_per_vehicle, "ccp_per_vehicle")])
        .collect();
    let names: Vec<&str> = pops.iter().map(|p| p.name.as_str()).collect();
    rates_panel(root, &left, &names, &rates)?;
    ccp_panel(root, &right, &names, &ccp)
}

const CRASH: usize = 0;
const NEAR: usize = 3;

/// The bars of each group, side by side in the middle 76 % of the group's slot, with whiskers.
fn draw_bars<DB: DrawingBackend, const K: usize, Y>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<plotters::coord::types::RangedCoordf64, Y>>,
    groups: &[[Bar; K]],
    colours: [RGBColor; K],
    floor: f64,
    labels: [&str; K],
) -> DrawResult<DB>
where
    Y: Ranged<ValueType = f64>,
{
    let width = 0.76 / K as f64;
    for k in 0..K {
        let col = colours[k];
        let rects = groups.iter().enumerate().filter_map(|(i, g)| {
            let x0 = i as f64 + 0.12 + width * k as f64;
            g[k].value.filter(|v| *v > floor).map(|v| {
                Rectangle::new(
                    [(x0 + 0.01, floor), (x0 + width - 0.01, v)],
                    col.mix(0.85).filled(),
                )
            })
        });
        let label = labels[k].to_string();
        chart
            .draw_series(rects)?
            .label(label)
            .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 16, y + 6)], col.mix(0.85).filled()));
        for (i, g) in groups.iter().enumerate() {
            let Some([lo, hi]) = g[k].ci else { continue };
            let (lo, hi) = (lo.max(floor), hi.max(floor));
            let xc = i as f64 + 0.12 + width * (k as f64 + 0.5);
            let cap = width * 0.2;
            let ink = RGBColor(30, 30, 30).stroke_width(2);
            chart.draw_series([
                PathElement::new(vec![(xc, lo), (xc, hi)], ink),
                PathElement::new(vec![(xc - cap, lo), (xc + cap, lo)], ink),
                PathElement::new(vec![(xc - cap, hi), (xc + cap, hi)], ink),
            ])?;
        }
    }
    Ok(())
}

/// The population names under the plotting area, centred under each group and wrapped.
fn draw_names<DB: DrawingBackend, Y>(
    root: &DrawingArea<DB, Shift>,
    chart: &ChartContext<'_, DB, Cartesian2d<plotters::coord::types::RangedCoordf64, Y>>,
    names: &[&str],
    y_floor: f64,
) -> DrawResult<DB>
where
    Y: Ranged<ValueType = f64>,
{
    let left = chart.backend_coord(&(0.0, y_floor));
    let right = chart.backend_coord(&(1.0, y_floor));
    let slot = (right.0 - left.0).max(1) as usize;
    // Noto Sans at 14 px averages about 7.5 px a character.
    let max_chars = (slot * 10 / 75).saturating_sub(1).max(6);
    let style =
        TextStyle::from((FONT, 14).into_font())
            .color(&BLACK)
            .pos(plotters::style::text_anchor::Pos::new(
                plotters::style::text_anchor::HPos::Center,
                plotters::style::text_anchor::VPos::Top,
            ));
    for (i, name) in names.iter().enumerate() {
        let (x, y) = chart.backend_coord(&(i as f64 + 0.5, y_floor));
        for (l, line) in wrap(name, max_chars).iter().take(3).enumerate() {
            root.draw(&Text::new(
                line.clone(),
                (x, y + 8 + LINE_H * l as i32),
                style.clone(),
            ))?;
        }
    }
    Ok(())
}

fn rates_panel<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    area: &DrawingArea<DB, Shift>,
    names: &[&str],
    groups: &[[Bar; 2]],
) -> DrawResult<DB> {
    let refs = [NHTSA_CRASHES_PER_MVMT, NHTSA_NEAR_CRASHES_PER_MVMT];
    let values = groups
        .iter()
        .flat_map(|g| g.iter())
        .flat_map(|b| b.value.into_iter().chain(b.ci.into_iter().flatten()))
        .chain(refs)
        .filter(|v| *v > 0.0 && v.is_finite());
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    // Room above the tallest whisker for the legend.
    let (lo, hi) = (lo / 3.0, hi * 40.0);
    let n = groups.len() as f64;
    let mut chart = ChartBuilder::on(area)
        .caption("(a) crashes and near crashes per MVMT (log scale)", (FONT, 18))
        .margin(14)
        .margin_right(24)
        .x_label_area_size(NAME_AREA)
        .y_label_area_size(84)
        .build_cartesian_2d(0.0..n, (lo..hi).log_scale())?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(0)
        .y_desc("events per million vehicle miles travelled")
        .y_label_formatter(&|v| {
            if *v >= 1.0 {
                format!("{v:.0}")
            } else {
                format!("{v:.1e}").replace('-', "\u{2212}")
            }
        })
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 15))
        .bold_line_style(RGBColor(225, 225, 225))
        .light_line_style(RGBColor(244, 244, 244))
        .draw()?;
    let colours = [colour(CRASH), colour(NEAR)];
    draw_bars(
        &mut chart,
        groups,
        colours,
        lo,
        ["crashes per MVMT", "near crashes per MVMT"],
    )?;
    for (k, (r, what)) in refs.iter().zip(["crashes", "near crashes"]).enumerate() {
        let col = colours[k];
        chart
            .draw_series(DashedLineSeries::new(
                [(0.0, *r), (n, *r)],
                10,
                6,
                col.stroke_width(2),
            ))?
            .label(format!("NHTSA 100-Car: {r:.0} {what} per MVMT"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], col.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .label_font((FONT, 14))
        .background_style(WHITE.mix(0.9))
        .border_style(RGBColor(160, 160, 160))
        .draw()?;
    draw_names(root, &chart, names, lo)
}

fn ccp_panel<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    area: &DrawingArea<DB, Shift>,
    names: &[&str],
    groups: &[[Bar; 1]],
) -> DrawResult<DB> {
    let hi = groups
        .iter()
        .flat_map(|g| g[0].value.into_iter().chain(g[0].ci.into_iter().flatten()))
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max);
    let hi = if hi > 0.0 { hi * 1.25 } else { 1.0 };
    let n = groups.len() as f64;
    let mut chart = ChartBuilder::on(area)
        .caption("(b) cumulative collision possibility per vehicle", (FONT, 18))
        .margin(14)
        .margin_right(24)
        .x_label_area_size(NAME_AREA)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..n, 0.0..hi)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(0)
        .y_desc("CCP per vehicle (sum of peak I_col / vehicles)")
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 15))
        .bold_line_style(RGBColor(225, 225, 225))
        .light_line_style(RGBColor(244, 244, 244))
        .draw()?;
    draw_bars(&mut chart, groups, [colour(2)], 0.0, ["CCP per vehicle"])?;
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font((FONT, 14))
        .background_style(WHITE.mix(0.9))
        .border_style(RGBColor(160, 160, 160))
        .draw()?;
    draw_names(root, &chart, names, 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_wrap_after_separators() {
        assert_eq!(wrap("aggressive-aggressive", 14), ["aggressive-", "aggressive"]);
        assert_eq!(wrap("normal-normal", 14), ["normal-normal"]);
        assert_eq!(wrap("inattentive", 6), ["inattentive"]);
    }
}

//! Drawing: line and point charts with error bars, legends, log axes and an inset; colour maps
//! with a colour bar; disks with force lines. PNG (plotters' bitmap backend) or SVG, with an
//! embedded font (DejaVu Sans) so no system font is needed.

use crate::{AnalysisError, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Registers the embedded font as `sans-serif` (once).
pub fn init_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// Colours of successive series.
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
    RGBColor(140, 86, 75),
    RGBColor(127, 127, 127),
];

/// How a series is drawn.
#[derive(Clone, Copy, PartialEq)]
pub enum Style {
    /// Markers, with vertical error bars where given.
    Points,
    /// A solid line.
    Line,
    /// A dashed line.
    Dashed,
}

/// One series: (x, y, y error) points.
#[derive(Clone)]
pub struct Series {
    /// Legend text ("" for none).
    pub name: String,
    /// Points (x, y, error of y; NaN error for none).
    pub pts: Vec<(f64, f64, f64)>,
    /// Style.
    pub style: Style,
    /// Colour index into [`PALETTE`] (or black when ≥ 8).
    pub color: usize,
}

/// An x–y chart.
#[derive(Clone, Default)]
pub struct Xy {
    /// Title.
    pub title: String,
    /// Axis labels, with units.
    pub x_label: String,
    /// Y axis label.
    pub y_label: String,
    /// The series.
    pub series: Vec<Series>,
    /// Logarithmic y.
    pub log_y: bool,
    /// Logarithmic x.
    pub log_x: bool,
    /// x range (None: from the data).
    pub x_range: Option<(f64, f64)>,
}

/// Output format.
#[derive(Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// PNG.
    Png,
    /// SVG.
    Svg,
}

/// Converts a drawing error to ours.
pub fn de<E: std::fmt::Debug>(path: &Path) -> impl Fn(E) -> AnalysisError + '_ {
    move |e| AnalysisError::File {
        path: path.display().to_string(),
        message: format!("drawing failed: {e:?}"),
    }
}

/// A compact tick label: 0.25, 1500, 2.5e5.
pub fn tick(v: f64) -> String {
    tick_on(v, v.abs())
}

/// A tick label on an axis whose largest magnitude is `axis_max`: where that needs the
/// exponent form (≥ 1e5), every label of the axis has it (8e4, 1e5, 1.2e5; not 80000, 1e5).
pub fn tick_on(v: f64, axis_max: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if !(1e-3..1e5).contains(&a) || axis_max >= 1e5 {
        let s = format!("{v:.2e}");
        let (m, e) = s.split_once('e').unwrap_or((&s, "0"));
        let m = if m.contains('.') {
            m.trim_end_matches('0').trim_end_matches('.')
        } else {
            m
        };
        format!("{m}e{e}")
    } else {
        let s = format!("{v:.4}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

fn color(i: usize) -> RGBColor {
    if i < PALETTE.len() { PALETTE[i] } else { BLACK }
}

fn range(v: impl Iterator<Item = f64>, log: bool) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for x in v.filter(|x| x.is_finite() && (!log || *x > 0.0)) {
        lo = lo.min(x);
        hi = hi.max(x);
    }
    if !lo.is_finite() {
        return if log { (0.1, 10.0) } else { (0.0, 1.0) };
    }
    if log {
        return (lo / 1.5, hi * 1.5);
    }
    if hi - lo < 1e-12 * hi.abs().max(1e-300) {
        let d = lo.abs().max(1.0) * 0.1;
        return (lo - d, hi + d);
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

/// The legend's corner: the one whose box (estimated from the named series' count and longest
/// name) covers the fewest data points, upper left on a tie.
fn legend_corner(
    xy: &Xy,
    (w, h): (u32, u32),
    font: u32,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
) -> SeriesLabelPosition {
    let named: Vec<&Series> = xy.series.iter().filter(|s| !s.name.is_empty()).collect();
    if named.is_empty() {
        return SeriesLabelPosition::UpperLeft;
    }
    let longest = named
        .iter()
        .map(|s| s.name.chars().count())
        .max()
        .unwrap_or(0);
    // The plotting area is about the image less the label areas and margins.
    let (pw, ph) = (
        w.saturating_sub(font * 4 + 40).max(1) as f64,
        h.saturating_sub(font * 6 + 40).max(1) as f64,
    );
    let fw = ((longest as f64 * 0.6 * font as f64 + 50.0) / pw).min(1.0);
    let fh = ((named.len() as f64 * (font as f64 + 6.0) + 12.0) / ph).min(1.0);
    let frac = |v: f64, lo: f64, hi: f64, log: bool| {
        if log {
            (v.max(1e-300).ln() - lo.max(1e-300).ln()) / (hi.max(1e-300).ln() - lo.max(1e-300).ln())
        } else {
            (v - lo) / (hi - lo)
        }
    };
    let pts: Vec<(f64, f64)> = xy
        .series
        .iter()
        .flat_map(|s| s.pts.iter())
        .filter(|p| p.0.is_finite() && p.1.is_finite())
        .map(|p| (frac(p.0, x0, x1, xy.log_x), frac(p.1, y0, y1, xy.log_y)))
        .collect();
    let count = |left: bool, top: bool| {
        pts.iter()
            .filter(|&&(u, v)| {
                (if left { u <= fw } else { u >= 1.0 - fw })
                    && (if top { v >= 1.0 - fh } else { v <= fh })
            })
            .count()
    };
    [
        (SeriesLabelPosition::UpperLeft, count(true, true)),
        (SeriesLabelPosition::UpperRight, count(false, true)),
        (SeriesLabelPosition::LowerRight, count(false, false)),
        (SeriesLabelPosition::LowerLeft, count(true, false)),
    ]
    .into_iter()
    .min_by_key(|c| c.1)
    .map(|c| c.0)
    .unwrap_or(SeriesLabelPosition::UpperLeft)
}

/// Draws `xy` on `area`.
pub fn draw_xy<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    xy: &Xy,
    font: u32,
) -> std::result::Result<(), String> {
    let all = || xy.series.iter().flat_map(|s| s.pts.iter());
    let (x0, x1) = xy
        .x_range
        .unwrap_or_else(|| range(all().map(|p| p.0), xy.log_x));
    let (y0, y1) = range(
        all().flat_map(|p| {
            let e = if p.2.is_finite() { p.2 } else { 0.0 };
            [p.1 - e, p.1 + e]
        }),
        xy.log_y,
    );
    let corner = legend_corner(xy, area.dim_in_pixel(), font, (x0, x1), (y0, y1));
    let mut b = ChartBuilder::on(area);
    b.caption(&xy.title, ("sans-serif", font + 4))
        .margin(12)
        .x_label_area_size(font * 3)
        .y_label_area_size(font * 4 + 10);
    let e = |e: plotters::drawing::DrawingAreaErrorKind<DB::ErrorType>| format!("{e:?}");
    macro_rules! body {
        ($chart:expr) => {{
            let mut chart = $chart;
            chart
                .configure_mesh()
                .x_desc(&xy.x_label)
                .y_desc(&xy.y_label)
                .label_style(("sans-serif", font))
                .axis_desc_style(("sans-serif", font + 2))
                .light_line_style(WHITE.mix(0.0))
                .x_label_formatter(&|v| tick_on(*v, x0.abs().max(x1.abs())))
                .y_label_formatter(&|v| tick_on(*v, y0.abs().max(y1.abs())))
                .draw()
                .map_err(e)?;
            let mut legend = false;
            for s in &xy.series {
                let c = color(s.color);
                let pts: Vec<(f64, f64)> = s
                    .pts
                    .iter()
                    .filter(|p| {
                        p.0.is_finite()
                            && p.1.is_finite()
                            && (!xy.log_y || p.1 > 0.0)
                            && (!xy.log_x || p.0 > 0.0)
                    })
                    .map(|p| (p.0, p.1))
                    .collect();
                let anno = match s.style {
                    Style::Points => {
                        chart
                            .draw_series(
                                s.pts
                                    .iter()
                                    .filter(|p| p.2.is_finite() && p.2 > 0.0 && p.1.is_finite())
                                    .map(|p| {
                                        let lo = if xy.log_y {
                                            (p.1 - p.2).max(p.1 * 0.01)
                                        } else {
                                            p.1 - p.2
                                        };
                                        ErrorBar::new_vertical(
                                            p.0,
                                            lo,
                                            p.1,
                                            p.1 + p.2,
                                            c.stroke_width(1),
                                            6,
                                        )
                                    }),
                            )
                            .map_err(e)?;
                        chart
                            .draw_series(pts.iter().map(|&p| Circle::new(p, 3, c.filled())))
                            .map_err(e)?
                    }
                    Style::Line => chart
                        .draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))
                        .map_err(e)?,
                    Style::Dashed => chart
                        .draw_series(DashedLineSeries::new(pts.clone(), 8, 5, c.stroke_width(2)))
                        .map_err(e)?,
                };
                if !s.name.is_empty() {
                    legend = true;
                    let st = s.style;
                    anno.label(&s.name).legend(
                        move |(x, y)| -> DynElement<'static, DB, (i32, i32)> {
                            if st == Style::Points {
                                Circle::new((x + 10, y), 3, c.filled()).into_dyn()
                            } else if st == Style::Dashed {
                                plotters::element::DashedPathElement::new(
                                    vec![(x, y), (x + 20, y)].into_iter(),
                                    6,
                                    4,
                                    c.stroke_width(2),
                                )
                                .into_dyn()
                            } else {
                                PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                                    .into_dyn()
                            }
                        },
                    );
                }
            }
            if legend {
                chart
                    .configure_series_labels()
                    .label_font(("sans-serif", font))
                    .background_style(WHITE.mix(0.85))
                    .border_style(BLACK.mix(0.5))
                    .position(corner)
                    .draw()
                    .map_err(e)?;
            }
        }};
    }
    match (xy.log_x, xy.log_y) {
        (false, false) => body!(b.build_cartesian_2d(x0..x1, y0..y1).map_err(e)?),
        (false, true) => body!(
            b.build_cartesian_2d(x0..x1, (y0..y1).log_scale())
                .map_err(e)?
        ),
        (true, false) => body!(
            b.build_cartesian_2d((x0..x1).log_scale(), y0..y1)
                .map_err(e)?
        ),
        (true, true) => body!(
            b.build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
                .map_err(e)?
        ),
    }
    Ok(())
}

/// Draws `main` on `area` and `inset` over it, in the part of `area` left by `margins`
/// (top, right, bottom, left) [px], on a light grey ground.
pub fn draw_with_inset<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    main: &Xy,
    inset: &Xy,
    margins: (i32, i32, i32, i32),
) -> std::result::Result<(), String> {
    draw_xy(area, main, 16)?;
    let ins = area.margin(margins.0, margins.1, margins.2, margins.3);
    ins.fill(&RGBColor(248, 248, 248))
        .map_err(|e| format!("{e:?}"))?;
    draw_xy(&ins, inset, 12)
}

/// Margins (top, bottom, left, right) [px] for an inset over the right half of `main` drawn on
/// a canvas of `size` pixels: in the tallest horizontal band that no point, error bar or line
/// segment of `main` in that half crosses, so that the inset hides no data (up to half the plot
/// tall, centred in the band); where no band is 30 % of the plot tall, the upper right quarter.
pub fn inset_margins(main: &Xy, size: (u32, u32)) -> (i32, i32, i32, i32) {
    let (w, h) = (size.0 as i32, size.1 as i32);
    // The plot area of draw_xy at font 16: caption above, x labels below [px, approximate].
    let (top, bottom) = (40, 60);
    let fallback = (top, h / 2, w / 2, 30);
    let plot_h = f64::from((h - top - bottom).max(1));
    let all = || main.series.iter().flat_map(|s| s.pts.iter());
    let (x0, x1) = main
        .x_range
        .unwrap_or_else(|| range(all().map(|p| p.0), main.log_x));
    let err = |p: &(f64, f64, f64)| if p.2.is_finite() { p.2 } else { 0.0 };
    let (y0, y1) = range(all().flat_map(|p| [p.1 - err(p), p.1 + err(p)]), main.log_y);
    let axis = |v: f64, lo: f64, hi: f64, log: bool| {
        if log {
            (v.max(f64::MIN_POSITIVE).ln() - lo.ln()) / (hi.ln() - lo.ln())
        } else {
            (v - lo) / (hi - lo)
        }
    };
    let fy = |v: f64| axis(v, y0, y1, main.log_y).clamp(0.0, 1.0);
    let right = |x: f64| axis(x, x0, x1, main.log_x) >= 0.5;
    // Occupied y intervals (fractions of the axis) in the right half.
    let mut used: Vec<(f64, f64)> = Vec::new();
    for s in &main.series {
        let pts: Vec<&(f64, f64, f64)> = s
            .pts
            .iter()
            .filter(|p| p.0.is_finite() && p.1.is_finite())
            .collect();
        for (k, p) in pts.iter().enumerate() {
            if right(p.0) {
                used.push((fy(p.1 - err(p)), fy(p.1 + err(p))));
            }
            if s.style != Style::Points
                && let Some(q) = pts.get(k + 1)
                && (right(p.0) || right(q.0))
            {
                used.push((fy(p.1.min(q.1)), fy(p.1.max(q.1))));
            }
        }
    }
    used.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (mut best, mut reach) = ((0.0, 0.0), 0.0_f64);
    for &(a, b) in used.iter().chain(std::iter::once(&(1.0, 1.0))) {
        if a - reach > best.1 - best.0 {
            best = (reach, a);
        }
        reach = reach.max(b);
    }
    let pad = 0.03;
    let room = best.1 - best.0 - 2.0 * pad;
    if room < 0.3 {
        return fallback;
    }
    let (mid, half) = (0.5 * (best.0 + best.1), 0.5 * room.min(0.5));
    let px = |f: f64| top + ((1.0 - f) * plot_h).round() as i32;
    (px(mid + half), h - px(mid - half), w / 2, 30)
}

/// Draws on a PNG canvas.
pub type PngDraw<'a> =
    dyn Fn(&DrawingArea<BitMapBackend, Shift>) -> std::result::Result<(), String> + 'a;
/// Draws on an SVG canvas.
pub type SvgDraw<'a> =
    dyn Fn(&DrawingArea<SVGBackend, Shift>) -> std::result::Result<(), String> + 'a;

/// Renders with `f` to `path` (PNG or SVG) of `size` pixels.
pub fn render(path: &Path, size: (u32, u32), fmt: Format, f: &PngDraw, g: &SvgDraw) -> Result<()> {
    init_font();
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).map_err(|e| AnalysisError::File {
            path: d.display().to_string(),
            message: e.to_string(),
        })?;
    }
    let fail = |m: String| AnalysisError::File {
        path: path.display().to_string(),
        message: format!("drawing failed: {m}"),
    };
    match fmt {
        Format::Png => {
            let root = BitMapBackend::new(path, size).into_drawing_area();
            root.fill(&WHITE).map_err(|e| fail(format!("{e:?}")))?;
            f(&root).map_err(fail)?;
            root.present().map_err(|e| fail(format!("{e:?}")))?;
        }
        Format::Svg => {
            let root = SVGBackend::new(path, size).into_drawing_area();
            root.fill(&WHITE).map_err(|e| fail(format!("{e:?}")))?;
            g(&root).map_err(fail)?;
            root.present().map_err(|e| fail(format!("{e:?}")))?;
        }
    }
    Ok(())
}

/// A perceptual colour map (viridis, 5 anchors, linear in between) at t ∈ [0, 1].
pub fn viridis(t: f64) -> RGBColor {
    const A: [(f64, f64, f64); 5] = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (94.0, 201.0, 98.0),
        (253.0, 231.0, 37.0),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    } * 4.0;
    let k = (t.floor() as usize).min(3);
    let f = t - k as f64;
    let (a, b) = (A[k], A[k + 1]);
    let m = |x: f64, y: f64| (x + (y - x) * f).round() as u8;
    RGBColor(m(a.0, b.0), m(a.1, b.1), m(a.2, b.2))
}

/// A diverging colour map (blue–white–red) at t ∈ [−1, 1].
pub fn diverging(t: f64) -> RGBColor {
    let t = if t.is_finite() {
        t.clamp(-1.0, 1.0)
    } else {
        0.0
    };
    let w = |c: f64, x: f64| (255.0 + (c - 255.0) * x).round() as u8;
    if t >= 0.0 {
        RGBColor(w(178.0, t), w(24.0, t), w(43.0, t))
    } else {
        RGBColor(w(33.0, -t), w(102.0, -t), w(172.0, -t))
    }
}

/// A cell map: `cells` (x0, x1, z0, z1, value) coloured by `cmap(value)`, with a colour bar.
pub struct CellMap {
    /// Title.
    pub title: String,
    /// Cells.
    pub cells: Vec<(f64, f64, f64, f64, f64)>,
    /// Value range of the colour bar.
    pub range: (f64, f64),
    /// Diverging (symmetric around 0) instead of viridis.
    pub diverging: bool,
}

/// Draws a [`CellMap`] on `area`.
pub fn draw_cells<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    m: &CellMap,
    font: u32,
) -> std::result::Result<(), String> {
    let e = |e: plotters::drawing::DrawingAreaErrorKind<DB::ErrorType>| format!("{e:?}");
    let (w, _) = area.dim_in_pixel();
    // The title on its own band across the whole image, one line per '\n' (so that a long
    // title is never cut by the narrow map), then the map and a narrow colour bar.
    let lines: Vec<&str> = m.title.lines().collect();
    let line_h = font + 8;
    let (top, rest) = area.split_vertically(line_h * lines.len() as u32 + 8);
    for (i, l) in lines.iter().enumerate() {
        top.draw_text(
            l,
            &("sans-serif", font + 2)
                .into_text_style(&top)
                .pos(Pos::new(HPos::Center, VPos::Top)),
            ((w / 2) as i32, 6 + (i as u32 * line_h) as i32),
        )
        .map_err(e)?;
    }
    let (main, bar) = rest.split_horizontally(w.saturating_sub(font * 6));
    let (x0, x1) = range(m.cells.iter().flat_map(|c| [c.0, c.1]), false);
    let (z0, z1) = range(m.cells.iter().flat_map(|c| [c.2, c.3]), false);
    // As many x ticks as fit: a label every 4.5 font sizes of the map's width at most.
    let (mw, _) = main.dim_in_pixel();
    let nx = ((mw.saturating_sub(font * 4) / (font * 9 / 2)) as usize).clamp(2, 10);
    let fmt = |v: &f64| {
        if (x1 - x0) >= 10.0 {
            format!("{v:.0}")
        } else {
            format!("{v:.1}")
        }
    };
    let zfmt = |v: &f64| {
        if (z1 - z0) >= 10.0 {
            format!("{v:.0}")
        } else {
            format!("{v:.1}")
        }
    };
    let mut chart = ChartBuilder::on(&main)
        .margin(8)
        .x_label_area_size(font * 3)
        .y_label_area_size(font * 4)
        .build_cartesian_2d(x0..x1, z0..z1)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc("x [cm]")
        .y_desc("z [cm]")
        .x_labels(nx)
        .x_label_formatter(&fmt)
        .y_label_formatter(&zfmt)
        .label_style(("sans-serif", font))
        .disable_mesh()
        .draw()
        .map_err(e)?;
    let (lo, hi) = m.range;
    let to_t = |v: f64| {
        if m.diverging {
            v / hi.abs().max(lo.abs()).max(1e-300)
        } else {
            (v - lo) / (hi - lo).max(1e-300)
        }
    };
    let cmap = |v: f64| {
        if m.diverging {
            diverging(to_t(v))
        } else {
            viridis(to_t(v))
        }
    };
    chart
        .draw_series(
            m.cells
                .iter()
                .map(|c| Rectangle::new([(c.0, c.2), (c.1, c.3)], cmap(c.4).filled())),
        )
        .map_err(e)?;
    // The strip with its tick labels on the right (the title says what is shown).
    let mut cb = ChartBuilder::on(&bar)
        .margin_top(8)
        .margin_bottom(font * 3 + 8)
        .margin_left(font / 2)
        .margin_right(4)
        .right_y_label_area_size(font * 3)
        .build_cartesian_2d(0.0..1.0, lo..hi)
        .map_err(e)?;
    cb.configure_mesh()
        .disable_x_axis()
        .disable_mesh()
        .label_style(("sans-serif", font - 2))
        .draw()
        .map_err(e)?;
    let n = 100;
    cb.draw_series((0..n).map(|k| {
        let a = lo + (hi - lo) * k as f64 / n as f64;
        let b = lo + (hi - lo) * (k + 1) as f64 / n as f64;
        Rectangle::new([(0.0, a), (1.0, b)], cmap(0.5 * (a + b)).filled())
    }))
    .map_err(e)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(y: impl Fn(f64) -> f64) -> Series {
        Series {
            name: String::new(),
            pts: (0..=100)
                .map(|i| (f64::from(i), y(f64::from(i)), f64::NAN))
                .collect(),
            style: Style::Line,
            color: 0,
        }
    }

    /// The legend goes to the corner its box leaves free of data: a curve falling from the upper
    /// left sends it upper right; a rising one (upper right and lower left taken) upper left.
    #[test]
    fn legend_avoids_the_data() {
        let mut xy = Xy {
            series: vec![line(|x| 100.0 - x)],
            ..Default::default()
        };
        xy.series[0].name = "falling".into();
        let r = ((0.0, 100.0), (0.0, 100.0));
        assert!(matches!(
            legend_corner(&xy, (1000, 700), 16, r.0, r.1),
            SeriesLabelPosition::UpperRight | SeriesLabelPosition::LowerLeft
        ));
        xy.series[0] = line(|x| x);
        xy.series[0].name = "rising".into();
        assert!(matches!(
            legend_corner(&xy, (1000, 700), 16, r.0, r.1),
            SeriesLabelPosition::UpperLeft
        ));
    }

    /// Pixel rows [top, bottom) of the inset for `margins` on a canvas `h` tall.
    fn rows(m: (i32, i32, i32, i32), h: i32) -> (i32, i32) {
        (m.0, h - m.1)
    }

    /// Between two flat lines (at 10 % and 90 % of the data) the inset sits in the empty band:
    /// its rows lie strictly between the lines' rows; a line that sweeps the whole range in the
    /// right half leaves no band, so the inset takes the upper right quarter.
    #[test]
    fn inset_avoids_the_data() {
        let (w, h) = (1000, 700);
        let xy = Xy {
            series: vec![line(|_| 1.0), line(|_| 9.0)],
            ..Default::default()
        };
        let (t, b) = rows(inset_margins(&xy, (w, h)), h as i32);
        // y range 1…9 padded by 5 %: 0.6…9.4; plot rows 40…640.
        let row = |y: f64| 40.0 + (1.0 - (y - 0.6) / 8.8) * 600.0;
        assert!(
            f64::from(t) > row(9.0) && f64::from(b) < row(1.0),
            "{t}..{b}"
        );
        assert!(b - t >= 170, "{t}..{b}"); // at least 30 % of the 600-row plot
        // The same, with a spike in the left half only: the right half is what counts.
        let spiky = Xy {
            series: vec![line(|x| if x == 20.0 { 9.0 } else { 1.0 }), line(|_| 9.0)],
            ..Default::default()
        };
        assert_eq!(inset_margins(&spiky, (w, h)), inset_margins(&xy, (w, h)));
        let full = Xy {
            series: vec![line(|x| if x as i64 % 2 == 0 { 1.0 } else { 9.0 })],
            ..Default::default()
        };
        assert_eq!(inset_margins(&full, (w, h)), (40, 350, 500, 30));
    }

    /// One label style per axis: an axis that reaches 1e5 labels every tick with an exponent;
    /// below it, plain numbers; tiny values keep the exponent either way.
    #[test]
    fn ticks_share_a_style_per_axis() {
        assert_eq!(tick(80000.0), "80000");
        assert_eq!(tick(150000.0), "1.5e5");
        assert_eq!(tick_on(80000.0, 1.5e5), "8e4");
        assert_eq!(tick_on(100000.0, 1.5e5), "1e5");
        assert_eq!(tick_on(125000.0, 1.5e5), "1.25e5");
        assert_eq!(tick_on(0.0, 1.5e5), "0");
        assert_eq!(tick_on(0.25, 1.0), "0.25");
        assert_eq!(tick_on(1500.0, 4000.0), "1500");
        assert_eq!(tick_on(2e-5, 1.0), "2e-5");
    }
}

//! A line chart laid out as a [`Figure`]: margins sized from the text they
//! hold, ticks that do not collide, and a legend where no data is.

use crate::font;

use super::axis::{self, Tick};
use super::figure::{Anchor, Figure, Shape};
use super::legend::{self, Entry, Layout, Mark};

/// Distinct colours for up to ten series (then they repeat).
pub const PALETTE: [[u8; 3]; 10] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
    [188, 189, 34],
    [23, 190, 207],
];
const AXIS_RGB: [u8; 3] = [40, 40, 40];
const GRID_RGB: [u8; 3] = [228, 228, 228];
const MARKER_KEY_RGB: [u8; 3] = [90, 90, 90];

/// One polyline, with optional start/end markers.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend label; an empty label keeps the series out of the legend.
    pub label: String,
    /// Line colour.
    pub rgb: [u8; 3],
    /// `(x, y)` in data units; a non-finite point breaks the line.
    pub points: Vec<(f64, f64)>,
    /// Mark the first point with a circle and the last with a cross.
    pub mark_ends: bool,
}

/// A vertical error bar from `lo` to `hi` at `x` (data units), with short
/// caps; `lo == hi` draws a dash that marks a value.
#[derive(Clone, Debug)]
pub struct ErrorBar {
    /// Position on the x axis.
    pub x: f64,
    /// Lower end.
    pub lo: f64,
    /// Upper end.
    pub hi: f64,
    /// Colour.
    pub rgb: [u8; 3],
}

/// Where a chart's legend goes.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum Legend {
    /// Inside the plot, in the first corner (top right, top left, bottom
    /// right, bottom left) where no line or marker is under it; below the
    /// plot if there is no such corner.
    #[default]
    Auto,
    /// Right of the plot, one column.
    Right,
    /// Below the plot, in as many columns as fit.
    Below,
    /// No legend (e.g. panels of a grid that shares one).
    Hidden,
}

/// Type sizes in points (1/72 in) and the series' line width.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Style {
    /// Title.
    pub title_pt: f64,
    /// Axis labels.
    pub label_pt: f64,
    /// Tick labels.
    pub tick_pt: f64,
    /// Legend entries.
    pub legend_pt: f64,
    /// Series lines.
    pub line_pt: f64,
}

impl Default for Style {
    /// Sizes that read in a printed paper: 10 pt titles, 9 pt axis labels,
    /// 8 pt ticks and legends.
    fn default() -> Self {
        Style {
            title_pt: 10.0,
            label_pt: 9.0,
            tick_pt: 8.0,
            legend_pt: 8.0,
            line_pt: 1.0,
        }
    }
}

/// A chart description.
#[derive(Clone, Debug)]
pub struct Chart {
    /// Title above the plot (may be empty).
    pub title: String,
    /// Label under the x axis.
    pub x_label: String,
    /// Label beside the y axis, reading upwards.
    pub y_label: String,
    /// Logarithmic y axis.
    pub log_y: bool,
    /// Same units per pixel on both axes (for trajectories).
    pub equal_axes: bool,
    /// A fixed y range instead of the data's (e.g. 0..1 for rates, which
    /// would otherwise be drawn on an arbitrary unit range when constant).
    pub y_range: Option<(f64, f64)>,
    /// The lines.
    pub series: Vec<Series>,
    /// Drawn over the lines; their ends count in the data's range.
    pub error_bars: Vec<ErrorBar>,
    /// Width, pixels.
    pub width_px: u32,
    /// Height, pixels.
    pub height_px: u32,
    /// Pixels per inch in print; type sizes in points scale with it.
    pub dpi: f64,
    /// Where the legend goes.
    pub legend: Legend,
    /// Type sizes and line width.
    pub style: Style,
}

/// The print resolution of figures.
pub const DPI: f64 = 300.0;
/// Width of one column of a two-column paper, inches.
pub const COLUMN_IN: f64 = 3.4;
/// Width of a two-column paper's text, inches.
pub const TEXT_WIDTH_IN: f64 = 7.0;

impl Chart {
    /// An empty chart one paper column wide (3.4 x 2.4 in at 300 dpi).
    pub fn new(title: &str, x_label: &str, y_label: &str) -> Self {
        let mut c = Chart {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            log_y: false,
            equal_axes: false,
            y_range: None,
            series: Vec::new(),
            error_bars: Vec::new(),
            width_px: 0,
            height_px: 0,
            dpi: DPI,
            legend: Legend::Auto,
            style: Style::default(),
        };
        c.set_size_in(COLUMN_IN, 2.4);
        c
    }

    /// Set the printed size, inches, at the chart's resolution.
    pub fn set_size_in(&mut self, width_in: f64, height_in: f64) {
        self.width_px = (width_in * self.dpi()).round().max(1.0) as u32;
        self.height_px = (height_in * self.dpi()).round().max(1.0) as u32;
    }

    fn dpi(&self) -> f64 {
        if self.dpi.is_finite() && self.dpi > 0.0 {
            self.dpi
        } else {
            DPI
        }
    }

    /// The legend's entries: labelled series, then the start and end
    /// markers' meaning if any series marks its ends.
    pub fn legend_entries(&self) -> Vec<Entry> {
        let mut v: Vec<Entry> = self
            .series
            .iter()
            .filter(|s| !s.label.is_empty())
            .map(|s| Entry {
                label: s.label.clone(),
                rgb: s.rgb,
                mark: Mark::Line,
            })
            .collect();
        if self.series.iter().any(|s| s.mark_ends) {
            for (label, mark) in [("start", Mark::Circle), ("end", Mark::Cross)] {
                v.push(Entry {
                    label: label.into(),
                    rgb: MARKER_KEY_RGB,
                    mark,
                });
            }
        }
        v
    }
}

/// Text sizes in pixels per em, and other lengths in pixels.
struct Metrics {
    title: f64,
    label: f64,
    tick: f64,
    legend: f64,
    line: f64,
    pad: f64,
    gap: f64,
    tick_len: f64,
}

/// How far a line of text reaches above and below its baseline, in ems.
const ABOVE_EM: f64 = 0.8;
const BELOW_EM: f64 = 0.24;

fn text_w(text: &str, size: f64) -> f64 {
    f64::from(font::text_width_px(text, size as f32))
}

fn cap(size: f64) -> f64 {
    f64::from(font::cap_height_em()) * size
}

/// Where a legend is drawn relative to the plot.
#[derive(Clone, Copy, PartialEq)]
enum Placement {
    None,
    Inside,
    Right,
    Below,
}

/// A series' first and last point, each if it is inside the frame.
type Ends = (Option<(f64, f64)>, Option<(f64, f64)>);

/// The plot's frame, axis ranges and ticks, and the series mapped to
/// pixels and cut to the frame.
struct Plan {
    frame: (f64, f64, f64, f64),
    x_ticks: Vec<Tick>,
    y_ticks: Vec<Tick>,
    x_range: (f64, f64),
    y_range: (f64, f64),
    /// Per series: the pieces of its line inside the frame.
    pieces: Vec<Vec<Vec<(f64, f64)>>>,
    /// Per series: its first and last point, if inside the frame.
    ends: Vec<Ends>,
    legend: Option<Layout>,
}

fn data_ranges(chart: &Chart) -> ((f64, f64), (f64, f64)) {
    let ty = |y: f64| if chart.log_y { y.max(1e-12).log10() } else { y };
    let (mut x_lo, mut x_hi, mut y_lo, mut y_hi) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    let bar_ends = chart
        .error_bars
        .iter()
        .flat_map(|b| [(b.x, b.lo), (b.x, b.hi)]);
    for (x, y) in chart
        .series
        .iter()
        .flat_map(|s| s.points.iter().copied())
        .chain(bar_ends)
    {
        if x.is_finite() && y.is_finite() {
            x_lo = x_lo.min(x);
            x_hi = x_hi.max(x);
            y_lo = y_lo.min(ty(y));
            y_hi = y_hi.max(ty(y));
        }
    }
    if !x_lo.is_finite() {
        (x_lo, x_hi, y_lo, y_hi) = (0.0, 1.0, 0.0, 1.0);
    }
    if let Some((lo, hi)) = chart.y_range.filter(|r| r.0.is_finite() && r.1 > r.0) {
        (y_lo, y_hi) = (ty(lo), ty(hi));
    }
    if x_hi - x_lo < 1e-12 {
        (x_lo, x_hi) = (x_lo - 0.5, x_hi + 0.5);
    }
    if y_hi - y_lo < 1e-12 {
        (y_lo, y_hi) = (y_lo - 0.5, y_hi + 0.5);
    }
    if !chart.equal_axes {
        let pad = 0.04 * (y_hi - y_lo);
        (y_lo, y_hi) = (y_lo - pad, y_hi + pad);
    }
    ((x_lo, x_hi), (y_lo, y_hi))
}

/// Widen the ranges so that a unit is as long on both axes, and the data
/// keeps a margin from the frame.
fn equalise(x: (f64, f64), y: (f64, f64), w: f64, h: f64) -> ((f64, f64), (f64, f64)) {
    let s = ((x.1 - x.0) / w).max((y.1 - y.0) / h) * 1.08;
    let (cx, cy) = ((x.0 + x.1) / 2.0, (y.0 + y.1) / 2.0);
    (
        (cx - s * w / 2.0, cx + s * w / 2.0),
        (cy - s * h / 2.0, cy + s * h / 2.0),
    )
}

fn y_ticks(chart: &Chart, y: (f64, f64), plot_h: f64, m: &Metrics) -> Vec<Tick> {
    let max = ((plot_h / (2.4 * m.tick)) as usize).clamp(2, 8);
    if chart.log_y {
        axis::log(y.0, y.1, max)
    } else {
        axis::linear(y.0, y.1, max)
    }
}

/// The most x ticks whose labels keep a gap of a third of an em.
fn x_ticks(x: (f64, f64), plot_w: f64, m: &Metrics) -> Vec<Tick> {
    for max in (2..=10).rev() {
        let ticks = axis::linear(x.0, x.1, max);
        let px = |t: &Tick| (t.at - x.0) / (x.1 - x.0) * plot_w;
        let fits = ticks.windows(2).all(|p| {
            let need = (text_w(&p[0].label, m.tick) + text_w(&p[1].label, m.tick)) / 2.0;
            px(&p[1]) - px(&p[0]) >= need + 0.8 * m.tick
        });
        if fits {
            return ticks;
        }
    }
    axis::linear(x.0, x.1, 1)
}

/// The part of segment `a`-`b` inside the rectangle (Liang-Barsky).
fn clip(
    a: (f64, f64),
    b: (f64, f64),
    (x0, y0, x1, y1): (f64, f64, f64, f64),
) -> Option<((f64, f64), (f64, f64))> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [
        (-dx, a.0 - x0),
        (dx, x1 - a.0),
        (-dy, a.1 - y0),
        (dy, y1 - a.1),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
        }
    }
    if t0 > t1 {
        return None;
    }
    let at = |t: f64| (a.0 + t * dx, a.1 + t * dy);
    Some((if t0 == 0.0 { a } else { at(t0) }, at(t1)))
}

fn inside(p: (f64, f64), (x0, y0, x1, y1): (f64, f64, f64, f64)) -> bool {
    p.0 >= x0 && p.0 <= x1 && p.1 >= y0 && p.1 <= y1
}

fn plan(chart: &Chart, m: &Metrics, placement: Placement) -> Plan {
    let (w, h) = (
        f64::from(chart.width_px.max(200)),
        f64::from(chart.height_px.max(150)),
    );
    let entries = chart.legend_entries();
    let legend = match placement {
        Placement::None => None,
        Placement::Inside | Placement::Right => Some(Layout::new(entries, 1, m.legend)),
        Placement::Below => Some(Layout::fitting(entries, w - 2.0 * m.pad, m.legend)),
    };
    let text_h = |size: f64| (ABOVE_EM + BELOW_EM) * size;
    let top = m.pad
        + if chart.title.is_empty() {
            0.5 * m.tick
        } else {
            text_h(m.title) + m.gap
        };
    let mut bottom = m.tick_len + m.gap + text_h(m.tick) + m.pad;
    if !chart.x_label.is_empty() {
        bottom += m.gap + text_h(m.label);
    }
    let mut right = m.pad;
    match (&legend, placement) {
        (Some(l), Placement::Below) => bottom += 2.0 * m.gap + l.height(),
        (Some(l), Placement::Right) => right += 2.0 * m.gap + l.width(),
        _ => {}
    }
    let left_fixed = m.pad
        + m.gap
        + m.tick_len
        + if chart.y_label.is_empty() {
            0.0
        } else {
            text_h(m.label) + m.gap
        };
    let (py0, py1) = (top, (h - bottom).max(top + 10.0));
    let (x_data, y_data) = data_ranges(chart);
    let (mut x_range, mut y_range) = (x_data, y_data);
    let mut left = left_fixed;
    let mut x_ticks_v = Vec::new();
    // The left margin depends on the y labels, the ranges of equal axes on
    // the margins, the labels on the ranges: two rounds settle it.
    for _ in 0..2 {
        let (px0, px1) = (left, (w - right).max(left + 10.0));
        if chart.equal_axes {
            (x_range, y_range) = equalise(x_data, y_data, px1 - px0, py1 - py0);
        }
        let yt = y_ticks(chart, y_range, py1 - py0, m);
        left = left_fixed
            + yt.iter()
                .map(|t| text_w(&t.label, m.tick))
                .fold(0.0, f64::max);
        x_ticks_v = x_ticks(x_range, px1 - px0, m);
        // A label centred on the right end must not leave the figure.
        if let Some(t) = x_ticks_v.last()
            && (t.at - x_range.1).abs() < 1e-9 * (x_range.1 - x_range.0).abs().max(1.0)
        {
            right = right.max(m.pad + text_w(&t.label, m.tick) / 2.0);
        }
    }
    let frame = (left, py0, (w - right).max(left + 10.0), py1);
    if chart.equal_axes {
        (x_range, y_range) = equalise(x_data, y_data, frame.2 - frame.0, py1 - py0);
    }
    let y_ticks_v = y_ticks(chart, y_range, py1 - py0, m);
    let x_ticks_v = if chart.equal_axes {
        x_ticks(x_range, frame.2 - frame.0, m)
    } else {
        x_ticks_v
    };
    let map = |x: f64, y: f64| {
        let ty = if chart.log_y { y.max(1e-12).log10() } else { y };
        (
            frame.0 + (x - x_range.0) / (x_range.1 - x_range.0) * (frame.2 - frame.0),
            frame.3 - (ty - y_range.0) / (y_range.1 - y_range.0) * (frame.3 - frame.1),
        )
    };
    let mut pieces = Vec::new();
    let mut ends = Vec::new();
    for s in &chart.series {
        let mut mine: Vec<Vec<(f64, f64)>> = Vec::new();
        let mapped: Vec<Option<(f64, f64)>> = s
            .points
            .iter()
            .map(|&(x, y)| (x.is_finite() && y.is_finite()).then(|| map(x, y)))
            .collect();
        for pair in mapped.windows(2) {
            let (Some(a), Some(b)) = (pair[0], pair[1]) else {
                continue;
            };
            let Some((c, d)) = clip(a, b, frame) else {
                continue;
            };
            match mine.last_mut() {
                Some(p) if p.last() == Some(&c) => p.push(d),
                _ => mine.push(vec![c, d]),
            }
        }
        let finite: Vec<(f64, f64)> = mapped.iter().flatten().copied().collect();
        if finite.len() == 1 && inside(finite[0], frame) {
            mine.push(vec![finite[0], finite[0]]);
        }
        let keep = |p: Option<&(f64, f64)>| p.copied().filter(|&p| inside(p, frame));
        ends.push(if s.mark_ends {
            (keep(finite.first()), keep(finite.last()))
        } else {
            (None, None)
        });
        pieces.push(mine);
    }
    Plan {
        frame,
        x_ticks: x_ticks_v,
        y_ticks: y_ticks_v,
        x_range,
        y_range,
        pieces,
        ends,
        legend,
    }
}

/// How many segments and markers of the plan touch the rectangle.
fn hits(
    plan_pieces: &[Vec<Vec<(f64, f64)>>],
    marks: &[(f64, f64)],
    r: (f64, f64, f64, f64),
) -> usize {
    let segs = plan_pieces
        .iter()
        .flatten()
        .flat_map(|p| p.windows(2))
        .filter(|s| clip(s[0], s[1], r).is_some())
        .count();
    segs + marks.iter().filter(|&&p| inside(p, r)).count()
}

/// The top-left corner of the first empty corner box for `l`, if any.
fn empty_corner(plan: &Plan, l: &Layout, m: &Metrics) -> Option<(f64, f64)> {
    let (x0, y0, x1, y1) = plan.frame;
    let inset = 0.5 * m.tick;
    let (lw, lh) = (l.width(), l.height());
    if lw + 2.0 * inset > x1 - x0 || lh + 2.0 * inset > y1 - y0 {
        return None;
    }
    let marks: Vec<(f64, f64)> = plan
        .ends
        .iter()
        .flat_map(|(a, b)| [*a, *b])
        .flatten()
        .collect();
    // Markers and line widths reach past their points.
    let reach = 0.35 * m.legend + m.line;
    [
        (x1 - inset - lw, y0 + inset),
        (x0 + inset, y0 + inset),
        (x1 - inset - lw, y1 - inset - lh),
        (x0 + inset, y1 - inset - lh),
    ]
    .into_iter()
    .find(|&(x, y)| {
        let r = (x - reach, y - reach, x + lw + reach, y + lh + reach);
        hits(&plan.pieces, &marks, r) == 0
    })
}

fn paint(chart: &Chart, plan: &Plan, m: &Metrics, legend_at: Option<(f64, f64, bool)>) -> Figure {
    let (w, h) = (
        f64::from(chart.width_px.max(200)),
        f64::from(chart.height_px.max(150)),
    );
    let mut fig = Figure::new(w, h, chart.dpi());
    let (x0, y0, x1, y1) = plan.frame;
    let px = |v: f64| x0 + (v - plan.x_range.0) / (plan.x_range.1 - plan.x_range.0) * (x1 - x0);
    let py = |v: f64| y1 - (v - plan.y_range.0) / (plan.y_range.1 - plan.y_range.0) * (y1 - y0);
    let thin = 0.5 * m.line;
    let axis_w = 0.8 * m.line;
    for t in &plan.x_ticks {
        let x = px(t.at);
        fig.line(vec![(x, y0), (x, y1)], GRID_RGB, thin);
        fig.line(vec![(x, y1), (x, y1 + m.tick_len)], AXIS_RGB, axis_w);
        let base = y1 + m.tick_len + m.gap + ABOVE_EM * m.tick;
        fig.text(x, base, &t.label, m.tick, AXIS_RGB, Anchor::Middle);
    }
    for t in &plan.y_ticks {
        let y = py(t.at);
        fig.line(vec![(x0, y), (x1, y)], GRID_RGB, thin);
        fig.line(vec![(x0 - m.tick_len, y), (x0, y)], AXIS_RGB, axis_w);
        let base = y + cap(m.tick) / 2.0;
        fig.text(
            x0 - m.tick_len - m.gap,
            base,
            &t.label,
            m.tick,
            AXIS_RGB,
            Anchor::End,
        );
    }
    fig.line(vec![(x0, y0), (x0, y1), (x1, y1)], AXIS_RGB, axis_w);
    for (s, pieces) in chart.series.iter().zip(&plan.pieces) {
        for p in pieces {
            fig.shapes.push(Shape::Line {
                points: p.clone(),
                rgb: s.rgb,
                width: m.line,
            });
        }
    }
    let ty = |y: f64| if chart.log_y { y.max(1e-12).log10() } else { y };
    let cap_half = 0.25 * m.legend;
    for b in &chart.error_bars {
        if !(b.x.is_finite() && b.lo.is_finite() && b.hi.is_finite()) {
            continue;
        }
        let x = px(b.x);
        let (ya, yb) = (py(ty(b.lo)), py(ty(b.hi)));
        if x < x0 || x > x1 {
            continue;
        }
        let clamp = |y: f64| y.clamp(y0, y1);
        if ya != yb {
            fig.line(vec![(x, clamp(ya)), (x, clamp(yb))], b.rgb, m.line);
        }
        for y in [ya, yb] {
            if (y0..=y1).contains(&y) {
                fig.line(vec![(x - cap_half, y), (x + cap_half, y)], b.rgb, m.line);
            }
        }
    }
    for (s, (a, b)) in chart.series.iter().zip(&plan.ends) {
        if let Some(a) = a {
            fig.shapes.push(Shape::Circle {
                cx: a.0,
                cy: a.1,
                r: 0.3 * m.legend,
                rgb: s.rgb,
                width: m.line,
            });
        }
        if let Some(b) = b {
            legend::cross(&mut fig, *b, 0.3 * m.legend, s.rgb, m.line);
        }
    }
    if !chart.title.is_empty() {
        let base = m.pad + ABOVE_EM * m.title;
        fig.text(
            (x0 + x1) / 2.0,
            base,
            &chart.title,
            m.title,
            AXIS_RGB,
            Anchor::Middle,
        );
    }
    if !chart.x_label.is_empty() {
        let base =
            y1 + m.tick_len + 2.0 * m.gap + (ABOVE_EM + BELOW_EM) * m.tick + ABOVE_EM * m.label;
        fig.text(
            (x0 + x1) / 2.0,
            base,
            &chart.x_label,
            m.label,
            AXIS_RGB,
            Anchor::Middle,
        );
    }
    if !chart.y_label.is_empty() {
        fig.shapes.push(Shape::Text {
            x: m.pad + ABOVE_EM * m.label,
            y: (y0 + y1) / 2.0,
            text: chart.y_label.clone(),
            size: m.label,
            rgb: AXIS_RGB,
            anchor: Anchor::Middle,
            vertical: true,
        });
    }
    if let (Some(l), Some((x, y, framed))) = (&plan.legend, legend_at) {
        l.draw(&mut fig, x, y, m.line, framed);
    }
    fig
}

/// Lay the chart out as a figure.
pub fn figure(chart: &Chart) -> Figure {
    let k = chart.dpi() / 72.0;
    let st = &chart.style;
    let m = Metrics {
        title: st.title_pt * k,
        label: st.label_pt * k,
        tick: st.tick_pt * k,
        legend: st.legend_pt * k,
        line: st.line_pt * k,
        pad: 0.35 * st.tick_pt * k,
        gap: 0.3 * st.tick_pt * k,
        tick_len: 3.0 * k,
    };
    let has_entries = !chart.legend_entries().is_empty();
    let outside = |placement: Placement| {
        let p = plan(chart, &m, placement);
        let at = p.legend.as_ref().map(|l| {
            let (w, h) = (
                f64::from(chart.width_px.max(200)),
                f64::from(chart.height_px.max(150)),
            );
            match placement {
                Placement::Right => (w - m.pad - l.width(), p.frame.1, false),
                _ => ((w - l.width()) / 2.0, h - m.pad - l.height(), false),
            }
        });
        paint(chart, &p, &m, at)
    };
    match chart.legend {
        _ if !has_entries => paint(chart, &plan(chart, &m, Placement::None), &m, None),
        Legend::Hidden => paint(chart, &plan(chart, &m, Placement::None), &m, None),
        Legend::Right => outside(Placement::Right),
        Legend::Below => outside(Placement::Below),
        Legend::Auto => {
            let p = plan(chart, &m, Placement::Inside);
            match p.legend.as_ref().and_then(|l| empty_corner(&p, l, &m)) {
                Some((x, y)) => paint(chart, &p, &m, Some((x, y, true))),
                None => outside(Placement::Below),
            }
        }
    }
}

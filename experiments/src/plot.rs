//! Line charts drawn straight into RGB images (PNG figures with no system
//! dependencies): axes with ticks, a title, a legend, optional log scale.

use mpcvs_env::RgbImage;

use crate::font::{HEIGHT_PX, draw_text, put, text_width};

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
const MARGIN_LEFT_PX: i64 = 70;
const MARGIN_RIGHT_PX: i64 = 16;
const MARGIN_TOP_PX: i64 = 30;
const MARGIN_BOTTOM_PX: i64 = 44;
const TICKS: usize = 5;
const AXIS_RGB: [u8; 3] = [40, 40, 40];
const GRID_RGB: [u8; 3] = [225, 225, 225];

/// One polyline, with optional start/end markers.
#[derive(Clone, Debug)]
pub struct Series {
    pub label: String,
    pub rgb: [u8; 3],
    pub points: Vec<(f64, f64)>,
    /// Mark the first point with a circle and the last with a cross.
    pub mark_ends: bool,
}

/// A vertical error bar from `lo` to `hi` at `x`, with short caps.
#[derive(Clone, Debug)]
pub struct ErrorBar {
    pub x: f64,
    pub lo: f64,
    pub hi: f64,
    pub rgb: [u8; 3],
}

/// A chart description.
#[derive(Clone, Debug)]
pub struct Chart {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub log_y: bool,
    /// Same units per pixel on both axes (for trajectories).
    pub equal_axes: bool,
    /// A fixed y range instead of the data's (e.g. 0..1 for rates, which
    /// would otherwise be drawn on an arbitrary unit range when constant).
    pub y_range: Option<(f64, f64)>,
    pub series: Vec<Series>,
    /// Drawn over the series; their ends count in the data's range.
    pub error_bars: Vec<ErrorBar>,
    pub width_px: u32,
    pub height_px: u32,
}

impl Chart {
    pub fn new(title: &str, x_label: &str, y_label: &str) -> Self {
        Chart {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            log_y: false,
            equal_axes: false,
            y_range: None,
            series: Vec::new(),
            error_bars: Vec::new(),
            width_px: 640,
            height_px: 420,
        }
    }
}

fn nice_step(range: f64) -> f64 {
    let raw = range / TICKS as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let n = raw / mag;
    mag * if n < 1.5 {
        1.0
    } else if n < 3.5 {
        2.0
    } else if n < 7.5 {
        5.0
    } else {
        10.0
    }
}

fn format_tick(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if !(1e-3..1e5).contains(&a) {
        format!("{v:.0e}")
    } else if a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 1.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.3}")
    }
}

fn line(img: &mut RgbImage, (x0, y0): (f64, f64), (x1, y1): (f64, f64), rgb: [u8; 3]) {
    let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).clamp(1, 10_000);
    for k in 0..=n {
        let t = k as f64 / n as f64;
        let (x, y) = (x0 + t * (x1 - x0), y0 + t * (y1 - y0));
        put(img, x.round() as i64, y.round() as i64, rgb);
        put(img, x.round() as i64 + 1, y.round() as i64, rgb);
    }
}

/// Render the chart.
pub fn render(chart: &Chart) -> RgbImage {
    let (w, h) = (chart.width_px.max(200), chart.height_px.max(150));
    let mut img = RgbImage {
        width: w,
        height: h,
        rgb: vec![255; w as usize * h as usize * 3],
    };
    let ty = |y: f64| if chart.log_y { y.max(1e-12).log10() } else { y };
    let bar_ends: Vec<(f64, f64)> = chart
        .error_bars
        .iter()
        .flat_map(|b| [(b.x, b.lo), (b.x, b.hi)])
        .collect();
    let pts = chart
        .series
        .iter()
        .flat_map(|s| s.points.iter())
        .chain(bar_ends.iter())
        .filter(|p| p.0.is_finite() && p.1.is_finite());
    let (mut x_lo, mut x_hi, mut y_lo, mut y_hi) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for &(x, y) in pts {
        x_lo = x_lo.min(x);
        x_hi = x_hi.max(x);
        y_lo = y_lo.min(ty(y));
        y_hi = y_hi.max(ty(y));
    }
    if !x_lo.is_finite() {
        (x_lo, x_hi, y_lo, y_hi) = (0.0, 1.0, 0.0, 1.0);
    }
    if let Some((lo, hi)) = chart.y_range.filter(|r| r.0.is_finite() && r.1 > r.0) {
        (y_lo, y_hi) = (ty(lo), ty(hi));
    }
    if x_hi - x_lo < 1e-12 {
        x_hi = x_lo + 1.0;
    }
    if y_hi - y_lo < 1e-12 {
        y_hi = y_lo + 1.0;
    }
    let (px0, px1) = (MARGIN_LEFT_PX as f64, f64::from(w) - MARGIN_RIGHT_PX as f64);
    let (py0, py1) = (MARGIN_TOP_PX as f64, f64::from(h) - MARGIN_BOTTOM_PX as f64);
    if chart.equal_axes {
        let sx = (x_hi - x_lo) / (px1 - px0);
        let sy = (y_hi - y_lo) / (py1 - py0);
        let s = sx.max(sy);
        let (cx, cy) = ((x_lo + x_hi) / 2.0, (y_lo + y_hi) / 2.0);
        x_lo = cx - s * (px1 - px0) / 2.0;
        x_hi = cx + s * (px1 - px0) / 2.0;
        y_lo = cy - s * (py1 - py0) / 2.0;
        y_hi = cy + s * (py1 - py0) / 2.0;
    } else {
        let pad = 0.04 * (y_hi - y_lo);
        y_lo -= pad;
        y_hi += pad;
    }
    let map = |x: f64, y: f64| {
        (
            px0 + (x - x_lo) / (x_hi - x_lo) * (px1 - px0),
            py1 - (ty(y) - y_lo) / (y_hi - y_lo) * (py1 - py0),
        )
    };
    // Grid and ticks.
    let xs = nice_step(x_hi - x_lo);
    let mut xt = (x_lo / xs).ceil() * xs;
    while xt <= x_hi + 1e-9 {
        let (x, _) = map(xt, 0.0);
        line(&mut img, (x, py0), (x, py1), GRID_RGB);
        let label = format_tick(xt);
        draw_text(
            &mut img,
            x as i64 - i64::from(text_width(&label, 1)) / 2,
            py1 as i64 + 6,
            &label,
            1,
            AXIS_RGB,
        );
        xt += xs;
    }
    let ys = nice_step(y_hi - y_lo);
    let mut yt = (y_lo / ys).ceil() * ys;
    while yt <= y_hi + 1e-9 {
        let y = py1 - (yt - y_lo) / (y_hi - y_lo) * (py1 - py0);
        line(&mut img, (px0, y), (px1, y), GRID_RGB);
        let label = if chart.log_y {
            format_tick(10f64.powf(yt))
        } else {
            format_tick(yt)
        };
        draw_text(
            &mut img,
            px0 as i64 - 6 - i64::from(text_width(&label, 1)),
            y as i64 - 3,
            &label,
            1,
            AXIS_RGB,
        );
        yt += ys;
    }
    line(&mut img, (px0, py1), (px1, py1), AXIS_RGB);
    line(&mut img, (px0, py0), (px0, py1), AXIS_RGB);
    // Series.
    for s in &chart.series {
        let mapped: Vec<(f64, f64)> = s
            .points
            .iter()
            .filter(|p| p.0.is_finite() && p.1.is_finite())
            .map(|&(x, y)| map(x, y))
            .collect();
        for pair in mapped.windows(2) {
            line(&mut img, pair[0], pair[1], s.rgb);
        }
        if s.mark_ends
            && let (Some(a), Some(b)) = (mapped.first(), mapped.last())
        {
            for t in 0..32 {
                let ang = f64::from(t) / 32.0 * std::f64::consts::TAU;
                put(
                    &mut img,
                    (a.0 + 5.0 * ang.cos()) as i64,
                    (a.1 + 5.0 * ang.sin()) as i64,
                    s.rgb,
                );
            }
            line(
                &mut img,
                (b.0 - 5.0, b.1 - 5.0),
                (b.0 + 5.0, b.1 + 5.0),
                s.rgb,
            );
            line(
                &mut img,
                (b.0 - 5.0, b.1 + 5.0),
                (b.0 + 5.0, b.1 - 5.0),
                s.rgb,
            );
        }
    }
    for b in &chart.error_bars {
        if !(b.x.is_finite() && b.lo.is_finite() && b.hi.is_finite()) {
            continue;
        }
        let (x, y_lo) = map(b.x, b.lo);
        let (_, y_hi) = map(b.x, b.hi);
        line(&mut img, (x, y_lo), (x, y_hi), b.rgb);
        for y in [y_lo, y_hi] {
            line(&mut img, (x - 4.0, y), (x + 4.0, y), b.rgb);
        }
    }
    // Labels and legend.
    draw_text(
        &mut img,
        (i64::from(w) - i64::from(text_width(&chart.title, 2))) / 2,
        6,
        &chart.title,
        2,
        AXIS_RGB,
    );
    draw_text(
        &mut img,
        (px0 + px1) as i64 / 2 - i64::from(text_width(&chart.x_label, 1)) / 2,
        i64::from(h) - 14,
        &chart.x_label,
        1,
        AXIS_RGB,
    );
    draw_text(&mut img, 4, MARGIN_TOP_PX - 12, &chart.y_label, 1, AXIS_RGB);
    let mut ly = py0 as i64 + 6;
    for s in chart.series.iter().filter(|s| !s.label.is_empty()) {
        let lx = px1 as i64 - i64::from(text_width(&s.label, 1)) - 24;
        line(
            &mut img,
            (lx as f64, ly as f64 + 3.0),
            (lx as f64 + 14.0, ly as f64 + 3.0),
            s.rgb,
        );
        draw_text(&mut img, lx + 18, ly, &s.label, 1, AXIS_RGB);
        ly += i64::from(HEIGHT_PX) + 5;
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chart_draws_series_in_their_colours() {
        let mut c = Chart::new("TEST", "X", "Y");
        c.series.push(Series {
            label: "A".into(),
            rgb: PALETTE[3],
            points: vec![(0.0, 1.0), (1.0, 10.0), (2.0, 100.0)],
            mark_ends: true,
        });
        c.log_y = true;
        let img = render(&c);
        let red = img.rgb.chunks_exact(3).filter(|p| p == &PALETTE[3]).count();
        assert!(red > 100, "{red} pixels of the series colour");
    }

    #[test]
    fn error_bars_are_drawn_and_widen_the_range() {
        let mut c = Chart::new("BARS", "X", "Y");
        c.series.push(Series {
            label: String::new(),
            rgb: PALETTE[0],
            points: vec![(0.0, 0.5), (1.0, 0.5)],
            mark_ends: false,
        });
        let column = |img: &RgbImage, rgb: [u8; 3]| {
            let w = img.width as usize;
            // The rows of the bar's column (x = 1 maps to the right edge).
            let x = w - MARGIN_RIGHT_PX as usize;
            (0..img.height as usize)
                .filter(|&y| img.rgb[3 * (y * w + x)..3 * (y * w + x) + 3] == rgb)
                .count()
        };
        let before = column(&render(&c), PALETTE[2]);
        c.error_bars.push(ErrorBar {
            x: 1.0,
            lo: 0.0,
            hi: 1.0,
            rgb: PALETTE[2],
        });
        let img = render(&c);
        assert_eq!(before, 0);
        // The bar spans the plot's height: the range grew from 0.5 to 0..1.
        assert!(
            column(&img, PALETTE[2]) > 250,
            "{}",
            column(&img, PALETTE[2])
        );
    }
}

//! Text for figures and frames: DejaVu Sans, compiled into the binary from
//! the `dejavu` crate (Bitstream Vera licence, DejaVu changes in the public
//! domain), rasterised with `ab_glyph`. No system font, font library or
//! fontconfig is needed at run time.
//!
//! Sizes are in pixels per em (a CSS `font-size`): at `dpi`, a `pt`-point
//! font is `pt * dpi / 72` pixels per em. The fixed-scale functions
//! [`draw_text`] and [`text_width`] keep the metrics of the 5x7 bitmap font
//! they replace (capitals [`HEIGHT_PX`] tall per unit of scale).

use std::sync::OnceLock;

use ab_glyph::{Font, FontRef, GlyphId, OutlineCurve, PxScale, ScaleFont, point};
use mpcvs_env::RgbImage;

/// Capital height in pixels at scale 1 of [`draw_text`].
pub const HEIGHT_PX: u32 = 7;

/// The parsed face, or `None` if the embedded bytes do not parse (a unit
/// test shows they do; text is then left out rather than failing a run).
fn face() -> Option<&'static FontRef<'static>> {
    static FACE: OnceLock<Option<FontRef<'static>>> = OnceLock::new();
    FACE.get_or_init(|| FontRef::try_from_slice(dejavu::sans::regular()).ok())
        .as_ref()
}

/// Font units per em (2048 for DejaVu Sans).
pub fn units_per_em() -> f32 {
    face().and_then(|f| f.units_per_em()).unwrap_or(2048.0)
}

/// ab_glyph scales by the height from descender to ascender, not by the em.
fn px_scale(f: &FontRef<'static>, size_px: f32) -> PxScale {
    PxScale::from(size_px * f.height_unscaled() / units_per_em())
}

/// One glyph of a laid-out line: its id and its pen position from the
/// line's start, pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlacedGlyph {
    /// The glyph in the embedded face.
    pub id: GlyphId,
    /// Pen position of the glyph's origin from the line's start, pixels.
    pub x: f32,
}

/// Lay out one line at `size_px` pixels per em: advances and kerning.
pub fn layout(text: &str, size_px: f32) -> Vec<PlacedGlyph> {
    let Some(f) = face() else {
        return Vec::new();
    };
    let sf = f.as_scaled(px_scale(f, size_px));
    let mut pen = 0.0;
    let mut prev: Option<GlyphId> = None;
    let mut out = Vec::with_capacity(text.len());
    for c in text.chars() {
        let id = f.glyph_id(c);
        if let Some(p) = prev {
            pen += sf.kern(p, id);
        }
        out.push(PlacedGlyph { id, x: pen });
        pen += sf.h_advance(id);
        prev = Some(id);
    }
    out
}

/// Width of one line of `text` at `size_px` pixels per em.
pub fn text_width_px(text: &str, size_px: f32) -> f32 {
    let Some(f) = face() else {
        return 0.0;
    };
    let sf = f.as_scaled(px_scale(f, size_px));
    layout(text, size_px)
        .last()
        .map_or(0.0, |g| g.x + sf.h_advance(g.id))
}

/// Ascender height above the baseline at `size_px`, pixels.
pub fn ascent_px(size_px: f32) -> f32 {
    face().map_or(0.76 * size_px, |f| {
        f.ascent_unscaled() / units_per_em() * size_px
    })
}

/// Descender depth below the baseline at `size_px`, pixels (positive).
pub fn descent_px(size_px: f32) -> f32 {
    face().map_or(0.24 * size_px, |f| {
        -f.descent_unscaled() / units_per_em() * size_px
    })
}

/// Height of a capital (the top of `H`) above the baseline, in ems.
pub fn cap_height_em() -> f32 {
    static CAP: OnceLock<f32> = OnceLock::new();
    *CAP.get_or_init(|| {
        let top = face()
            .and_then(|f| f.outline(f.glyph_id('H')))
            .map(|o| {
                o.curves
                    .iter()
                    .flat_map(curve_points)
                    .fold(0.0f32, |m, p| m.max(p.1))
            })
            .unwrap_or(0.0);
        if top > 0.0 {
            top / units_per_em()
        } else {
            0.73
        }
    })
}

fn curve_points(c: &OutlineCurve) -> Vec<(f32, f32)> {
    match c {
        OutlineCurve::Line(a, b) => vec![(a.x, a.y), (b.x, b.y)],
        OutlineCurve::Quad(a, b, c) => vec![(a.x, a.y), (b.x, b.y), (c.x, c.y)],
        OutlineCurve::Cubic(a, b, c, d) => {
            vec![(a.x, a.y), (b.x, b.y), (c.x, c.y), (d.x, d.y)]
        }
    }
}

/// The outline of glyph `id` as SVG path data in font units, y up (flip it
/// with `scale(k, -k)`); empty for a blank glyph such as a space.
pub fn glyph_svg_path(id: GlyphId) -> String {
    let Some(outline) = face().and_then(|f| f.outline(id)) else {
        return String::new();
    };
    let mut d = String::new();
    let mut last: Option<(f32, f32)> = None;
    let num = |v: f32| format!("{}", (v * 10.0).round() / 10.0);
    for c in &outline.curves {
        let pts = curve_points(c);
        let start = pts[0];
        // ab_glyph lists segments with their start point: a new contour
        // starts where a segment does not continue the previous one.
        if last != Some(start) {
            if last.is_some() {
                d.push('Z');
            }
            d.push_str(&format!("M{} {}", num(start.0), num(start.1)));
        }
        let cmd = match c {
            OutlineCurve::Line(..) => 'L',
            OutlineCurve::Quad(..) => 'Q',
            OutlineCurve::Cubic(..) => 'C',
        };
        d.push(cmd);
        let rest: Vec<String> = pts[1..]
            .iter()
            .map(|p| format!("{} {}", num(p.0), num(p.1)))
            .collect();
        d.push_str(&rest.join(" "));
        last = pts.last().copied();
    }
    if last.is_some() {
        d.push('Z');
    }
    d
}

/// A line of text as coverage (0..1) on a pixel grid: `width x height`,
/// row-major, with the baseline `baseline` rows from the top and the line's
/// start at column 0 (plus the sub-pixel offset it was laid out at).
pub struct Coverage {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Row of the baseline from the top.
    pub baseline: usize,
    /// `width * height` coverages.
    pub data: Vec<f32>,
}

/// Rasterise one line of `text` at `size_px`, its start `x_frac` (0..1)
/// pixels right of column 0 so that positions keep their sub-pixel part.
pub fn coverage(text: &str, size_px: f32, x_frac: f32) -> Coverage {
    let pad = 2usize;
    let width = (text_width_px(text, size_px) + x_frac).ceil() as usize + 2 * pad;
    let up = ascent_px(size_px).ceil() as usize + pad;
    let height = up + descent_px(size_px).ceil() as usize + pad;
    let mut cov = Coverage {
        width,
        height,
        baseline: up,
        data: vec![0.0; width * height],
    };
    let Some(f) = face() else {
        return cov;
    };
    let scale = px_scale(f, size_px);
    for g in layout(text, size_px) {
        let glyph =
            g.id.with_scale_and_position(scale, point(pad as f32 + x_frac + g.x, up as f32));
        let Some(o) = f.outline_glyph(glyph) else {
            continue;
        };
        let b = o.px_bounds();
        o.draw(|x, y, c| {
            let (cx, cy) = (b.min.x as i64 + i64::from(x), b.min.y as i64 + i64::from(y));
            if cx >= 0 && cy >= 0 && (cx as usize) < width && (cy as usize) < height {
                let v = &mut cov.data[cy as usize * width + cx as usize];
                *v = (*v + c).min(1.0);
            }
        });
    }
    cov
}

/// Mix `rgb` into the pixel at `(x, y)` with weight `alpha` (0..1), if the
/// pixel is inside the image.
pub fn blend(img: &mut RgbImage, x: i64, y: i64, rgb: [u8; 3], alpha: f32) {
    if alpha <= 0.0 || x < 0 || y < 0 || x >= i64::from(img.width) || y >= i64::from(img.height) {
        return;
    }
    let a = alpha.min(1.0);
    let i = (y as usize * img.width as usize + x as usize) * 3;
    for (d, s) in img.rgb[i..i + 3].iter_mut().zip(rgb) {
        *d = (f32::from(*d) + (f32::from(s) - f32::from(*d)) * a).round() as u8;
    }
}

/// Draw one line of `text` at `size_px` pixels per em with its start at `x`
/// and its baseline at `y`; `upright == false` turns it a quarter anticlockwise
/// (reading upwards, for a y-axis label), `(x, y)` then being where the
/// baseline starts.
pub fn draw_text_px(
    img: &mut RgbImage,
    x: f32,
    y: f32,
    text: &str,
    size_px: f32,
    rgb: [u8; 3],
    upright: bool,
) {
    let along = if upright { x } else { y };
    let frac = if upright {
        along - along.floor()
    } else {
        along.ceil() - along
    };
    let cov = coverage(text, size_px, frac);
    let pad = 2i64;
    for r in 0..cov.height {
        for c in 0..cov.width {
            let a = cov.data[r * cov.width + c];
            if a <= 0.0 {
                continue;
            }
            let (u, v) = (c as i64 - pad, r as i64 - cov.baseline as i64);
            let (px, py) = if upright {
                (x.floor() as i64 + u, y.round() as i64 + v)
            } else {
                (x.round() as i64 + v, y.ceil() as i64 - u - 1)
            };
            blend(img, px, py, rgb, a);
        }
    }
}

/// Pixels per em of the fixed-scale API: capitals `HEIGHT_PX * scale` tall.
fn legacy_size_px(scale: u32) -> f32 {
    HEIGHT_PX as f32 * scale.max(1) as f32 / cap_height_em()
}

/// Width of `text` at `scale` (see [`draw_text`]), pixels, rounded up.
pub fn text_width(text: &str, scale: u32) -> u32 {
    text_width_px(text, legacy_size_px(scale)).ceil() as u32
}

/// Draw `text` with the top of its capitals at `(x, y)`, capitals
/// `HEIGHT_PX * scale` pixels tall (descenders reach below).
pub fn draw_text(img: &mut RgbImage, x: i64, y: i64, text: &str, scale: u32, rgb: [u8; 3]) {
    let baseline = y as f32 + (HEIGHT_PX * scale.max(1)) as f32;
    draw_text_px(
        img,
        x as f32,
        baseline,
        text,
        legacy_size_px(scale),
        rgb,
        true,
    );
}

/// Set one pixel if it is inside the image.
pub fn put(img: &mut RgbImage, x: i64, y: i64, rgb: [u8; 3]) {
    blend(img, x, y, rgb, 1.0);
}

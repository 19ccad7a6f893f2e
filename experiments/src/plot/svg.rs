//! Figures as SVG: vector lines, text as the embedded font's glyph outlines
//! (defined once, then placed with `<use>`, so the file renders the same
//! with no font installed), raster panels as embedded PNG.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use crate::error::CliError;
use crate::font;

use super::figure::{Figure, Shape, text_start};

fn hex(rgb: [u8; 3]) -> String {
    format!("#{:02x}{:02x}{:02x}", rgb[0], rgb[1], rgb[2])
}

/// A coordinate with at most two decimals.
fn n(v: f64) -> String {
    let r = (v * 100.0).round() / 100.0;
    if r == 0.0 { "0".into() } else { format!("{r}") }
}

/// Text content or attribute value with the XML specials escaped.
pub fn escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&apos;"),
            c if (c as u32) < 0x20 && !matches!(c, '\t' | '\n' | '\r') => {}
            c => o.push(c),
        }
    }
    o
}

/// Standard base64 with padding.
pub fn base64(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut o = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            chunk.get(1).copied().unwrap_or(0),
            chunk.get(2).copied().unwrap_or(0),
        ];
        let v = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for k in 0..4 {
            if k <= chunk.len() {
                o.push(char::from(A[((v >> (18 - 6 * k)) & 63) as usize]));
            } else {
                o.push('=');
            }
        }
    }
    o
}

/// The figure as an SVG document, printing at `width / dpi` inches.
pub fn to_svg(fig: &Figure) -> Result<String, CliError> {
    let mut glyphs: BTreeMap<u16, String> = BTreeMap::new();
    let mut body = String::new();
    let upm = f64::from(font::units_per_em());
    for s in &fig.shapes {
        match s {
            Shape::Line { points, rgb, width } => {
                let pts: Vec<String> = points
                    .iter()
                    .map(|p| format!("{},{}", n(p.0), n(p.1)))
                    .collect();
                let _ = writeln!(
                    body,
                    r#"<polyline points="{}" fill="none" stroke="{}" stroke-width="{}" stroke-linejoin="round" stroke-linecap="round"/>"#,
                    pts.join(" "),
                    hex(*rgb),
                    n(*width)
                );
            }
            Shape::Rect {
                x,
                y,
                w,
                h,
                fill,
                stroke,
            } => {
                let fill = fill.map_or("none".into(), hex);
                let stroke = stroke.map_or(String::new(), |(rgb, w)| {
                    format!(r#" stroke="{}" stroke-width="{}""#, hex(rgb), n(w))
                });
                let _ = writeln!(
                    body,
                    r#"<rect x="{}" y="{}" width="{}" height="{}" fill="{fill}"{stroke}/>"#,
                    n(*x),
                    n(*y),
                    n(*w),
                    n(*h)
                );
            }
            Shape::Circle {
                cx,
                cy,
                r,
                rgb,
                width,
            } => {
                let _ = writeln!(
                    body,
                    r#"<circle cx="{}" cy="{}" r="{}" fill="none" stroke="{}" stroke-width="{}"/>"#,
                    n(*cx),
                    n(*cy),
                    n(*r),
                    hex(*rgb),
                    n(*width)
                );
            }
            Shape::Text {
                x,
                y,
                text,
                size,
                rgb,
                anchor,
                vertical,
            } => {
                let (tx, ty, rot) = if *vertical {
                    (
                        *x,
                        2.0 * y - text_start(*y, text, *size, *anchor),
                        " rotate(-90)",
                    )
                } else {
                    (text_start(*x, text, *size, *anchor), *y, "")
                };
                let k = size / upm;
                let _ = write!(
                    body,
                    r#"<g aria-label="{}" fill="{}" transform="translate({} {}){rot} scale({} {})">"#,
                    escape(text),
                    hex(*rgb),
                    n(tx),
                    n(ty),
                    k,
                    -k
                );
                for g in font::layout(text, *size as f32) {
                    let d = glyphs
                        .entry(g.id.0)
                        .or_insert_with(|| font::glyph_svg_path(g.id));
                    if d.is_empty() {
                        continue;
                    }
                    let _ = write!(
                        body,
                        r##"<use xlink:href="#g{}" x="{}"/>"##,
                        g.id.0,
                        n(f64::from(g.x) / k)
                    );
                }
                body.push_str("</g>\n");
            }
            Shape::Image { x, y, w, h, img } => {
                let png = super::png_bytes(img)?;
                let _ = writeln!(
                    body,
                    r#"<image x="{}" y="{}" width="{}" height="{}" preserveAspectRatio="none" xlink:href="data:image/png;base64,{}"/>"#,
                    n(*x),
                    n(*y),
                    n(*w),
                    n(*h),
                    base64(&png)
                );
            }
        }
    }
    let mut svg = String::new();
    let dpi = if fig.dpi > 0.0 { fig.dpi } else { 300.0 };
    // Whole pixels, as the PNG has.
    let (w, h) = (fig.width.ceil().max(1.0), fig.height.ceil().max(1.0));
    let _ = writeln!(svg, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    let _ = writeln!(
        svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" xmlns:xlink="http://www.w3.org/1999/xlink" version="1.1" width="{}in" height="{}in" viewBox="0 0 {} {}">"#,
        (w / dpi * 1e4).round() / 1e4,
        (h / dpi * 1e4).round() / 1e4,
        n(w),
        n(h)
    );
    svg.push_str("<!-- Text is drawn with the glyph outlines of DejaVu Sans (Bitstream Vera licence). -->\n<defs>\n");
    for (id, d) in glyphs.iter().filter(|(_, d)| !d.is_empty()) {
        let _ = writeln!(svg, r#"<path id="g{id}" d="{d}"/>"#);
    }
    svg.push_str("</defs>\n");
    let _ = writeln!(
        svg,
        r##"<rect width="{}" height="{}" fill="#ffffff"/>"##,
        n(w),
        n(h)
    );
    svg.push_str(&body);
    svg.push_str("</svg>\n");
    Ok(svg)
}

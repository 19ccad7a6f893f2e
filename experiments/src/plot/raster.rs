//! Figures drawn into RGB images, anti-aliased: lines by their distance to
//! each pixel centre, text by the font's coverage.

use mpcvs_env::RgbImage;

use crate::font;

use super::figure::{Figure, Shape, text_start};

/// Coverage of one shape over a pixel rectangle, composited once so that
/// overlapping segments of a polyline do not darken its joins.
struct Mask {
    x0: i64,
    y0: i64,
    w: usize,
    h: usize,
    a: Vec<f32>,
}

impl Mask {
    fn around(b: (f64, f64, f64, f64), img: &RgbImage) -> Option<Mask> {
        let x0 = (b.0.floor() as i64).max(0);
        let y0 = (b.1.floor() as i64).max(0);
        let x1 = (b.2.ceil() as i64).min(i64::from(img.width));
        let y1 = (b.3.ceil() as i64).min(i64::from(img.height));
        if x1 <= x0 || y1 <= y0 {
            return None;
        }
        let (w, h) = ((x1 - x0) as usize, (y1 - y0) as usize);
        Some(Mask {
            x0,
            y0,
            w,
            h,
            a: vec![0.0; w * h],
        })
    }

    /// Raise the coverage of pixels in `b` to `f(pixel centre)`.
    fn cover(&mut self, b: (f64, f64, f64, f64), f: impl Fn(f64, f64) -> f32) {
        let xa = (b.0.floor() as i64 - self.x0).max(0) as usize;
        let ya = (b.1.floor() as i64 - self.y0).max(0) as usize;
        let xb = ((b.2.ceil() as i64 - self.x0).max(0) as usize).min(self.w);
        let yb = ((b.3.ceil() as i64 - self.y0).max(0) as usize).min(self.h);
        for y in ya..yb {
            let cy = (self.y0 + y as i64) as f64 + 0.5;
            for x in xa..xb {
                let cx = (self.x0 + x as i64) as f64 + 0.5;
                let v = f(cx, cy);
                let d = &mut self.a[y * self.w + x];
                if v > *d {
                    *d = v;
                }
            }
        }
    }

    fn paint(&self, img: &mut RgbImage, rgb: [u8; 3]) {
        for y in 0..self.h {
            for x in 0..self.w {
                let a = self.a[y * self.w + x];
                font::blend(img, self.x0 + x as i64, self.y0 + y as i64, rgb, a);
            }
        }
    }
}

/// Distance from `p` to the segment `a`-`b`.
fn seg_dist(p: (f64, f64), a: (f64, f64), b: (f64, f64)) -> f64 {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((p.0 - a.0) * dx + (p.1 - a.1) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (qx, qy) = (a.0 + t * dx - p.0, a.1 + t * dy - p.1);
    (qx * qx + qy * qy).sqrt()
}

/// Coverage of a pixel whose centre is `d` from a stroke's middle line.
fn stroke_cover(d: f64, width: f64) -> f32 {
    // Hairlines keep a pixel's worth of ink, fainter.
    let w = width.max(1.0);
    let faint = (width / w).clamp(0.2, 1.0);
    ((w / 2.0 + 0.5 - d).clamp(0.0, 1.0) * faint) as f32
}

fn polyline(img: &mut RgbImage, points: &[(f64, f64)], rgb: [u8; 3], width: f64) {
    let r = width.max(1.0) / 2.0 + 1.0;
    let b = points.iter().fold(
        (
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ),
        |b, p| {
            (
                b.0.min(p.0 - r),
                b.1.min(p.1 - r),
                b.2.max(p.0 + r),
                b.3.max(p.1 + r),
            )
        },
    );
    let Some(mut mask) = Mask::around(b, img) else {
        return;
    };
    let segs: Vec<((f64, f64), (f64, f64))> = if points.len() == 1 {
        vec![(points[0], points[0])]
    } else {
        points.windows(2).map(|s| (s[0], s[1])).collect()
    };
    for (a, c) in segs {
        let sb = (
            a.0.min(c.0) - r,
            a.1.min(c.1) - r,
            a.0.max(c.0) + r,
            a.1.max(c.1) + r,
        );
        mask.cover(sb, |x, y| stroke_cover(seg_dist((x, y), a, c), width));
    }
    mask.paint(img, rgb);
}

/// Overlap of the pixel `[p, p+1)` with `[lo, hi)`.
fn overlap(p: f64, lo: f64, hi: f64) -> f64 {
    ((p + 1.0).min(hi) - p.max(lo)).clamp(0.0, 1.0)
}

fn fill_rect(img: &mut RgbImage, (x, y, w, h): (f64, f64, f64, f64), rgb: [u8; 3]) {
    let Some(mut mask) = Mask::around((x, y, x + w, y + h), img) else {
        return;
    };
    mask.cover((x, y, x + w, y + h), |cx, cy| {
        (overlap(cx - 0.5, x, x + w) * overlap(cy - 0.5, y, y + h)) as f32
    });
    mask.paint(img, rgb);
}

fn circle(img: &mut RgbImage, c: (f64, f64), r: f64, rgb: [u8; 3], width: f64) {
    let reach = r + width / 2.0 + 1.0;
    let b = (c.0 - reach, c.1 - reach, c.0 + reach, c.1 + reach);
    let Some(mut mask) = Mask::around(b, img) else {
        return;
    };
    mask.cover(b, |x, y| {
        let d = ((x - c.0).powi(2) + (y - c.1).powi(2)).sqrt();
        stroke_cover((d - r).abs(), width)
    });
    mask.paint(img, rgb);
}

/// Nearest-pixel scaling of `src` into the rectangle.
fn image(img: &mut RgbImage, (x, y, w, h): (f64, f64, f64, f64), src: &RgbImage) {
    if src.width == 0 || src.height == 0 || w <= 0.0 || h <= 0.0 {
        return;
    }
    let (x0, y0) = (x.round() as i64, y.round() as i64);
    let (dw, dh) = (w.round() as i64, h.round() as i64);
    for dy in 0..dh {
        let sy = ((dy as f64 + 0.5) / dh as f64 * f64::from(src.height)) as usize;
        for dx in 0..dw {
            let sx = ((dx as f64 + 0.5) / dw as f64 * f64::from(src.width)) as usize;
            let i = (sy.min(src.height as usize - 1) * src.width as usize
                + sx.min(src.width as usize - 1))
                * 3;
            let px = [src.rgb[i], src.rgb[i + 1], src.rgb[i + 2]];
            font::blend(img, x0 + dx, y0 + dy, px, 1.0);
        }
    }
}

/// Draw the figure on white.
pub fn rasterise(fig: &Figure) -> RgbImage {
    let (w, h) = (
        fig.width.ceil().max(1.0) as u32,
        fig.height.ceil().max(1.0) as u32,
    );
    let mut img = RgbImage {
        width: w,
        height: h,
        rgb: vec![255; w as usize * h as usize * 3],
    };
    for s in &fig.shapes {
        match s {
            Shape::Line { points, rgb, width } => polyline(&mut img, points, *rgb, *width),
            Shape::Rect {
                x,
                y,
                w,
                h,
                fill,
                stroke,
            } => {
                if let Some(rgb) = fill {
                    fill_rect(&mut img, (*x, *y, *w, *h), *rgb);
                }
                if let Some((rgb, width)) = stroke {
                    let (x1, y1) = (x + w, y + h);
                    let ring = [(*x, *y), (x1, *y), (x1, y1), (*x, y1), (*x, *y)];
                    polyline(&mut img, &ring, *rgb, *width);
                }
            }
            Shape::Circle {
                cx,
                cy,
                r,
                rgb,
                width,
            } => circle(&mut img, (*cx, *cy), *r, *rgb, *width),
            Shape::Text {
                x,
                y,
                text,
                size,
                rgb,
                anchor,
                vertical,
            } => {
                if *vertical {
                    // Reading upwards: the line starts below the anchor.
                    let start = 2.0 * y - text_start(*y, text, *size, *anchor);
                    font::draw_text_px(
                        &mut img,
                        *x as f32,
                        start as f32,
                        text,
                        *size as f32,
                        *rgb,
                        false,
                    );
                } else {
                    let start = text_start(*x, text, *size, *anchor);
                    font::draw_text_px(
                        &mut img,
                        start as f32,
                        *y as f32,
                        text,
                        *size as f32,
                        *rgb,
                        true,
                    );
                }
            }
            Shape::Image {
                x,
                y,
                w,
                h,
                img: src,
            } => image(&mut img, (*x, *y, *w, *h), src),
        }
    }
    img
}

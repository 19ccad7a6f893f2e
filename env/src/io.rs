//! Files a researcher opens: PNG, PFM depth, Middlebury `.flo` flow, and
//! colour maps for depth and flow.

use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::Path;

use crate::{DepthImage, EnvError, FlowField, RgbImage};

/// Magic number that opens a Middlebury `.flo` file (the float 202021.25, "PIEH").
const FLO_MAGIC: f32 = 202_021.25;
/// Middlebury marks unknown flow with components above 1e9; we write this.
pub const FLO_UNKNOWN: f32 = 1e10;
/// Readers treat components above this as unknown.
const FLO_UNKNOWN_THRESHOLD: f32 = 1e9;
/// Largest side accepted when reading `.flo`/PFM headers (guards allocations).
const MAX_SIDE_PX: usize = 16_384;

fn write_error(path: &Path, e: impl std::fmt::Display) -> EnvError {
    EnvError::Write {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

fn read_error(path: &Path, message: impl Into<String>) -> EnvError {
    EnvError::Write {
        path: path.display().to_string(),
        message: message.into(),
    }
}

/// Save an RGB image as PNG.
pub fn save_png(path: &Path, img: &RgbImage) -> Result<(), EnvError> {
    image::save_buffer(
        path,
        &img.rgb,
        img.width,
        img.height,
        image::ColorType::Rgb8,
    )
    .map_err(|e| write_error(path, e))
}

/// Save a mask as a black/white PNG (white = true).
pub fn save_mask_png(path: &Path, width: u32, height: u32, mask: &[bool]) -> Result<(), EnvError> {
    let bytes: Vec<u8> = mask.iter().map(|&m| if m { 255 } else { 0 }).collect();
    image::save_buffer(path, &bytes, width, height, image::ColorType::L8)
        .map_err(|e| write_error(path, e))
}

/// Load a PNG (any colour type) as RGB8.
pub fn load_png(path: &Path) -> Result<RgbImage, EnvError> {
    let img = image::open(path)
        .map_err(|e| read_error(path, e.to_string()))?
        .to_rgb8();
    Ok(RgbImage {
        width: img.width(),
        height: img.height(),
        rgb: img.into_raw(),
    })
}

/// Write depth in metres as a little-endian greyscale PFM (bottom row first, as
/// the format wants). Invalid pixels are written as 0.
pub fn write_pfm(path: &Path, depth: &DepthImage) -> Result<(), EnvError> {
    let f = File::create(path).map_err(|e| write_error(path, e))?;
    let mut w = BufWriter::new(f);
    let (wd, ht) = (depth.width as usize, depth.height as usize);
    let mut bytes = format!("Pf\n{} {}\n-1.0\n", wd, ht).into_bytes();
    bytes.reserve(wd * ht * 4);
    for row in (0..ht).rev() {
        for col in 0..wd {
            let i = row * wd + col;
            let d = if depth.valid[i] {
                depth.depth_m[i]
            } else {
                0.0
            };
            bytes.extend_from_slice(&d.to_le_bytes());
        }
    }
    w.write_all(&bytes).map_err(|e| write_error(path, e))?;
    w.flush().map_err(|e| write_error(path, e))
}

/// Read a greyscale PFM written by [`write_pfm`] (or any `Pf` file); zeros and
/// non-finite values are marked invalid.
pub fn read_pfm(path: &Path) -> Result<DepthImage, EnvError> {
    let mut data = Vec::new();
    File::open(path)
        .and_then(|f| BufReader::new(f).read_to_end(&mut data))
        .map_err(|e| read_error(path, e.to_string()))?;
    // Header: three whitespace-separated lines.
    let mut fields = Vec::new();
    let mut pos = 0;
    while fields.len() < 4 && pos < data.len() {
        while pos < data.len() && data[pos].is_ascii_whitespace() {
            pos += 1;
        }
        let start = pos;
        while pos < data.len() && !data[pos].is_ascii_whitespace() {
            pos += 1;
        }
        fields.push(String::from_utf8_lossy(&data[start..pos]).to_string());
    }
    pos += 1; // the single whitespace byte that ends the header
    if fields.len() < 4 || fields[0] != "Pf" {
        return Err(read_error(
            path,
            "not a greyscale PFM (expected `Pf` header)",
        ));
    }
    let parse = |s: &str| {
        s.parse::<usize>()
            .ok()
            .filter(|&v| v > 0 && v <= MAX_SIDE_PX)
    };
    let (Some(wd), Some(ht)) = (parse(&fields[1]), parse(&fields[2])) else {
        return Err(read_error(path, "bad PFM size"));
    };
    let scale: f32 = fields[3]
        .parse()
        .map_err(|_| read_error(path, "bad PFM scale"))?;
    let body = data.get(pos..).unwrap_or(&[]);
    if body.len() < wd * ht * 4 {
        return Err(read_error(path, "truncated PFM"));
    }
    let mut depth_m = vec![0.0f32; wd * ht];
    for (k, chunk) in body.chunks_exact(4).take(wd * ht).enumerate() {
        let b = [chunk[0], chunk[1], chunk[2], chunk[3]];
        let v = if scale < 0.0 {
            f32::from_le_bytes(b)
        } else {
            f32::from_be_bytes(b)
        };
        let (row, col) = (ht - 1 - k / wd, k % wd);
        depth_m[row * wd + col] = v;
    }
    let valid = depth_m.iter().map(|d| d.is_finite() && *d > 0.0).collect();
    Ok(DepthImage {
        width: wd as u32,
        height: ht as u32,
        depth_m,
        valid,
    })
}

/// Write flow in the Middlebury `.flo` format; invalid pixels get [`FLO_UNKNOWN`].
pub fn write_flo(path: &Path, flow: &FlowField) -> Result<(), EnvError> {
    let f = File::create(path).map_err(|e| write_error(path, e))?;
    let mut w = BufWriter::new(f);
    let mut bytes = Vec::with_capacity(12 + flow.flow_px.len() * 8);
    bytes.extend_from_slice(&FLO_MAGIC.to_le_bytes());
    bytes.extend_from_slice(&(flow.width as i32).to_le_bytes());
    bytes.extend_from_slice(&(flow.height as i32).to_le_bytes());
    for (f, &ok) in flow.flow_px.iter().zip(flow.valid.iter()) {
        let [u, v] = if ok { *f } else { [FLO_UNKNOWN; 2] };
        bytes.extend_from_slice(&u.to_le_bytes());
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    w.write_all(&bytes).map_err(|e| write_error(path, e))?;
    w.flush().map_err(|e| write_error(path, e))
}

/// Read a Middlebury `.flo` file.
pub fn read_flo(path: &Path) -> Result<FlowField, EnvError> {
    let mut data = Vec::new();
    File::open(path)
        .and_then(|f| BufReader::new(f).read_to_end(&mut data))
        .map_err(|e| read_error(path, e.to_string()))?;
    let word = |k: usize| -> Option<[u8; 4]> {
        data.get(4 * k..4 * k + 4).map(|s| [s[0], s[1], s[2], s[3]])
    };
    let (Some(m), Some(w), Some(h)) = (word(0), word(1), word(2)) else {
        return Err(read_error(path, "truncated .flo header"));
    };
    if f32::from_le_bytes(m) != FLO_MAGIC {
        return Err(read_error(path, "not a .flo file (bad magic)"));
    }
    let (w, h) = (i32::from_le_bytes(w), i32::from_le_bytes(h));
    if w <= 0 || h <= 0 || w as usize > MAX_SIDE_PX || h as usize > MAX_SIDE_PX {
        return Err(read_error(path, format!("bad .flo size {w}x{h}")));
    }
    let n = w as usize * h as usize;
    if data.len() < 12 + n * 8 {
        return Err(read_error(path, "truncated .flo data"));
    }
    let mut flow_px = Vec::with_capacity(n);
    let mut valid = Vec::with_capacity(n);
    for k in 0..n {
        let get = |j: usize| {
            word(3 + 2 * k + j)
                .map(f32::from_le_bytes)
                .unwrap_or(f32::NAN)
        };
        let (u, v) = (get(0), get(1));
        let ok = u.is_finite()
            && v.is_finite()
            && u.abs() < FLO_UNKNOWN_THRESHOLD
            && v.abs() < FLO_UNKNOWN_THRESHOLD;
        flow_px.push(if ok { [u, v] } else { [0.0; 2] });
        valid.push(ok);
    }
    Ok(FlowField {
        width: w as u32,
        height: h as u32,
        flow_px,
        valid,
    })
}

/// The standard optical-flow colour wheel: hue is direction, saturation is
/// magnitude relative to `max_px` (the largest valid magnitude if `None`);
/// invalid pixels are black.
pub fn flow_to_color(flow: &FlowField, max_px: Option<f32>) -> RgbImage {
    let wheel = color_wheel();
    let max = max_px.unwrap_or_else(|| {
        flow.flow_px
            .iter()
            .zip(flow.valid.iter())
            .filter(|(_, ok)| **ok)
            .map(|(f, _)| (f[0] * f[0] + f[1] * f[1]).sqrt())
            .fold(0.0f32, f32::max)
    });
    let max = if max > 0.0 { max } else { 1.0 };
    let mut out = RgbImage::new(flow.width, flow.height);
    let n = wheel.len() as f32;
    for (i, (f, &ok)) in flow.flow_px.iter().zip(flow.valid.iter()).enumerate() {
        if !ok {
            continue;
        }
        let (u, v) = (f[0] / max, f[1] / max);
        let rad = (u * u + v * v).sqrt();
        let angle = (-v).atan2(-u) / std::f32::consts::PI; // in [-1, 1]
        let fk = (angle + 1.0) / 2.0 * (n - 1.0);
        let k0 = fk.floor() as usize % wheel.len();
        let k1 = (k0 + 1) % wheel.len();
        let t = fk - fk.floor();
        let (a, b) = (wheel[k0], wheel[k1]);
        for (c, (ca, cb)) in a.iter().zip(b.iter()).enumerate() {
            let col = ((1.0 - t) * ca + t * cb) / 255.0;
            let col = if rad <= 1.0 {
                1.0 - rad * (1.0 - col)
            } else {
                col * 0.75
            };
            out.rgb[3 * i + c] = (255.0 * col).round().clamp(0.0, 255.0) as u8;
        }
    }
    out
}

/// The Middlebury wheel: red-yellow-green-cyan-blue-magenta, with segment
/// lengths chosen for perceptual balance.
fn color_wheel() -> Vec<[f32; 3]> {
    const SEGMENTS: [(usize, [f32; 3], [f32; 3]); 6] = [
        (15, [255.0, 0.0, 0.0], [255.0, 255.0, 0.0]),
        (6, [255.0, 255.0, 0.0], [0.0, 255.0, 0.0]),
        (4, [0.0, 255.0, 0.0], [0.0, 255.0, 255.0]),
        (11, [0.0, 255.0, 255.0], [0.0, 0.0, 255.0]),
        (13, [0.0, 0.0, 255.0], [255.0, 0.0, 255.0]),
        (6, [255.0, 0.0, 255.0], [255.0, 0.0, 0.0]),
    ];
    let mut wheel = Vec::new();
    for (len, from, to) in SEGMENTS {
        for k in 0..len {
            let t = k as f32 / len as f32;
            wheel.push([
                from[0] + t * (to[0] - from[0]),
                from[1] + t * (to[1] - from[1]),
                from[2] + t * (to[2] - from[2]),
            ]);
        }
    }
    wheel
}

/// Depth as a colour image (near = yellow, far = dark blue; invalid = black),
/// scaled between the 2nd and 98th percentile of valid depths.
pub fn depth_to_color(depth: &DepthImage) -> RgbImage {
    const ANCHORS: [[f32; 3]; 5] = [
        [253.0, 231.0, 37.0],
        [94.0, 201.0, 98.0],
        [33.0, 145.0, 140.0],
        [59.0, 82.0, 139.0],
        [68.0, 1.0, 84.0],
    ];
    let mut vals: Vec<f32> = depth
        .depth_m
        .iter()
        .zip(depth.valid.iter())
        .filter(|(_, ok)| **ok)
        .map(|(d, _)| *d)
        .collect();
    let mut out = RgbImage::new(depth.width, depth.height);
    if vals.is_empty() {
        return out;
    }
    vals.sort_by(f32::total_cmp);
    let lo = vals[vals.len() * 2 / 100];
    let hi = vals[(vals.len() * 98 / 100).min(vals.len() - 1)].max(lo + 1e-6);
    for (i, (d, &ok)) in depth.depth_m.iter().zip(depth.valid.iter()).enumerate() {
        if !ok {
            continue;
        }
        let t = ((d - lo) / (hi - lo)).clamp(0.0, 1.0) * (ANCHORS.len() - 1) as f32;
        let k = (t.floor() as usize).min(ANCHORS.len() - 2);
        let s = t - k as f32;
        for (c, (ca, cb)) in ANCHORS[k].iter().zip(ANCHORS[k + 1].iter()).enumerate() {
            out.rgb[3 * i + c] = ((1.0 - s) * ca + s * cb).round() as u8;
        }
    }
    out
}

/// Per-pixel absolute difference of two equally sized images.
pub fn abs_diff(a: &RgbImage, b: &RgbImage) -> Result<RgbImage, EnvError> {
    if a.width != b.width || a.height != b.height {
        return Err(EnvError::Size(format!(
            "{}x{} vs {}x{}",
            a.width, a.height, b.width, b.height
        )));
    }
    Ok(RgbImage {
        width: a.width,
        height: a.height,
        rgb: a
            .rgb
            .iter()
            .zip(b.rgb.iter())
            .map(|(x, y)| x.abs_diff(*y))
            .collect(),
    })
}

/// Tile images left to right in `columns` columns, `gap_px` of white between.
/// Images of different sizes are placed top-left in cells of the largest size.
pub fn image_grid(images: &[&RgbImage], columns: usize, gap_px: u32) -> RgbImage {
    let columns = columns.max(1);
    let cell_w = images.iter().map(|i| i.width).max().unwrap_or(1);
    let cell_h = images.iter().map(|i| i.height).max().unwrap_or(1);
    let rows = images.len().div_ceil(columns).max(1);
    let width = columns as u32 * cell_w + (columns as u32 - 1) * gap_px;
    let height = rows as u32 * cell_h + (rows as u32 - 1) * gap_px;
    let mut out = RgbImage {
        width,
        height,
        rgb: vec![255; width as usize * height as usize * 3],
    };
    for (k, img) in images.iter().enumerate() {
        let x0 = (k % columns) as u32 * (cell_w + gap_px);
        let y0 = (k / columns) as u32 * (cell_h + gap_px);
        for y in 0..img.height {
            let src = (y * img.width * 3) as usize;
            let dst = (((y0 + y) * width + x0) * 3) as usize;
            let len = (img.width * 3) as usize;
            out.rgb[dst..dst + len].copy_from_slice(&img.rgb[src..src + len]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flo_and_pfm_round_trip() {
        let dir = std::env::temp_dir().join(format!("mpcvs-io-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let flow = FlowField {
            width: 3,
            height: 2,
            flow_px: vec![
                [1.0, -2.0],
                [0.5, 0.25],
                [0.0; 2],
                [3.0, 4.0],
                [-1.0, 0.0],
                [7.0, 7.0],
            ],
            valid: vec![true, true, false, true, true, true],
        };
        let p = dir.join("f.flo");
        write_flo(&p, &flow).unwrap();
        assert_eq!(read_flo(&p).unwrap(), flow);
        let depth = DepthImage {
            width: 3,
            height: 2,
            depth_m: vec![1.0, 2.0, 0.0, 4.5, 5.0, 6.0],
            valid: vec![true, true, false, true, true, true],
        };
        let p = dir.join("d.pfm");
        write_pfm(&p, &depth).unwrap();
        assert_eq!(read_pfm(&p).unwrap(), depth);
        // Truncated and garbage files are errors.
        std::fs::write(&p, b"Pf\n3 2\n-1.0\n\0\0").unwrap();
        assert!(read_pfm(&p).is_err());
        std::fs::write(&p, b"garbage").unwrap();
        assert!(read_flo(&p).is_err() && read_pfm(&p).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn color_wheel_is_red_for_rightward_flow() {
        // Middlebury: flow pointing right (+u) is red at full saturation.
        let flow = FlowField {
            width: 1,
            height: 1,
            flow_px: vec![[1.0, 0.0]],
            valid: vec![true],
        };
        let c = flow_to_color(&flow, Some(1.0));
        assert_eq!(c.rgb, vec![255, 0, 0]);
    }
}

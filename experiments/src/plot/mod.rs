//! Figures for papers: line charts and image panels described once as a
//! [`Figure`] and written as a PNG (300 dpi, the resolution recorded in the
//! file) and an SVG beside it with the same content, both sized for print
//! (a chart is one 3.4 in paper column wide by default, 8-10 pt type).

pub mod axis;
mod chart;
mod figure;
mod legend;
mod raster;
mod svg;

use std::path::Path;

use mpcvs_env::RgbImage;

use crate::error::CliError;
use crate::runner::write_atomic;

pub use chart::{
    COLUMN_IN, Chart, DPI, ErrorBar, Legend, PALETTE, Series, Style, TEXT_WIDTH_IN, figure,
};
pub use figure::{Anchor, Figure, Shape, grid};
pub use legend::{Entry, Mark};
pub use raster::rasterise;
pub use svg::to_svg;

/// Render the chart as an image.
pub fn render(chart: &Chart) -> RgbImage {
    rasterise(&figure(chart))
}

/// A panel holding only a legend, centred, in as many columns as fit.
pub fn legend_panel(entries: Vec<Entry>, width: f64, height: f64, dpi: f64) -> Figure {
    let size = Style::default().legend_pt * dpi / 72.0;
    let l = legend::Layout::fitting(entries, 0.9 * width, size);
    let mut fig = Figure::new(width, height.max(l.height()), dpi);
    let (x, y) = ((width - l.width()) / 2.0, (fig.height - l.height()) / 2.0);
    l.draw(&mut fig, x, y, Style::default().line_pt * dpi / 72.0, false);
    fig
}

/// Panels in a grid with one legend for all of them: in the last row's
/// first empty cell, or under the grid if the last row is full.
pub fn grid_with_legend(
    panels: Vec<Figure>,
    columns: usize,
    gap: f64,
    entries: Vec<Entry>,
) -> Figure {
    let columns = columns.max(1);
    let cell_w = panels.iter().map(|p| p.width).fold(1.0, f64::max);
    let cell_h = panels.iter().map(|p| p.height).fold(1.0, f64::max);
    let dpi = panels.first().map_or(DPI, |p| p.dpi);
    if entries.is_empty() {
        return grid(panels, columns, gap);
    }
    if !panels.len().is_multiple_of(columns) {
        let mut panels = panels;
        panels.push(legend_panel(entries, cell_w, cell_h, dpi));
        return grid(panels, columns, gap);
    }
    let g = grid(panels, columns, gap);
    let strip = legend_panel(entries, g.width, 0.0, dpi);
    let mut fig = Figure::new(g.width, g.height + gap + strip.height, dpi);
    let top = g.height + gap;
    fig.place(g, 0.0, 0.0);
    fig.place(strip, 0.0, top);
    fig
}

/// CRC-32 (IEEE) as PNG chunks use it.
fn crc32(bytes: &[u8]) -> u32 {
    let mut c = 0xffff_ffffu32;
    for &b in bytes {
        c ^= u32::from(b);
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xedb8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// `img` encoded as PNG; with `dpi`, a pHYs chunk records the resolution
/// so that documents place it at its print size.
fn png_at(img: &RgbImage, dpi: Option<f64>) -> Result<Vec<u8>, CliError> {
    use image::ImageEncoder;
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(
            &img.rgb,
            img.width,
            img.height,
            image::ExtendedColorType::Rgb8,
        )
        .map_err(|e| CliError::encode(format!("a {}x{} PNG", img.width, img.height), e))?;
    // Signature (8 bytes), then IHDR: length, type, 13 bytes, CRC.
    const AFTER_IHDR: usize = 8 + 4 + 4 + 13 + 4;
    if let Some(dpi) = dpi.filter(|d| d.is_finite() && *d > 0.0)
        && out.len() > AFTER_IHDR
    {
        let per_metre = (dpi / 0.0254).round() as u32;
        let mut chunk = b"pHYs".to_vec();
        chunk.extend_from_slice(&per_metre.to_be_bytes());
        chunk.extend_from_slice(&per_metre.to_be_bytes());
        chunk.push(1);
        let mut phys = 9u32.to_be_bytes().to_vec();
        phys.extend_from_slice(&chunk);
        phys.extend_from_slice(&crc32(&chunk).to_be_bytes());
        let tail = out.split_off(AFTER_IHDR);
        out.extend(phys);
        out.extend(tail);
    }
    Ok(out)
}

/// `img` encoded as PNG.
fn png_bytes(img: &RgbImage) -> Result<Vec<u8>, CliError> {
    png_at(img, None)
}

/// Write `<stem>.png` and `<stem>.svg` (each atomically) from one figure.
pub fn save_figure(stem: &Path, fig: &Figure) -> Result<(), CliError> {
    let with = |ext: &str| {
        let mut name = stem.as_os_str().to_owned();
        name.push(ext);
        std::path::PathBuf::from(name)
    };
    let png = png_at(&rasterise(fig), Some(fig.dpi))?;
    write_atomic(&with(".png"), &png)?;
    write_atomic(&with(".svg"), to_svg(fig)?.as_bytes())
}

/// An image panel: `images` in rows of `columns`, each scaled to `cell_w`
/// pixels wide, with optional column headers (upright, or turned to read
/// upwards when `vertical_headers`) and row labels on the left.
pub fn image_panel(
    images: &[RgbImage],
    columns: usize,
    cell_w: f64,
    headers: &[String],
    vertical_headers: bool,
    row_labels: &[String],
    dpi: f64,
) -> Figure {
    let columns = columns.max(1);
    let size = Style::default().legend_pt * dpi / 72.0;
    let gap = 0.25 * size;
    let aspect = images
        .iter()
        .filter(|i| i.width > 1)
        .map(|i| f64::from(i.height) / f64::from(i.width))
        .next()
        .unwrap_or(0.75);
    let cell_h = cell_w * aspect;
    let text_w = |t: &String| f64::from(crate::font::text_width_px(t, size as f32));
    let left = row_labels.iter().map(text_w).fold(0.0, f64::max);
    let left = if left > 0.0 { left + 2.0 * gap } else { 0.0 };
    let head = match (headers.is_empty(), vertical_headers) {
        (true, _) => 0.0,
        (false, false) => 1.3 * size,
        (false, true) => headers.iter().map(text_w).fold(0.0, f64::max) + gap,
    };
    let rows = images.len().div_ceil(columns).max(1);
    let mut fig = Figure::new(
        left + columns as f64 * (cell_w + gap) - gap,
        head + rows as f64 * (cell_h + gap) - gap,
        dpi,
    );
    let ink = [40, 40, 40];
    for (c, h) in headers.iter().enumerate().take(columns) {
        let mid = left + c as f64 * (cell_w + gap) + cell_w / 2.0;
        if vertical_headers {
            let x = mid + 0.3 * size;
            fig.shapes.push(Shape::Text {
                x,
                y: head - gap,
                text: h.clone(),
                size,
                rgb: ink,
                anchor: Anchor::Start,
                vertical: true,
            });
        } else {
            fig.text(mid, 0.95 * size, h, size, ink, Anchor::Middle);
        }
    }
    for (k, img) in images.iter().enumerate() {
        let (x, y) = (
            left + (k % columns) as f64 * (cell_w + gap),
            head + (k / columns) as f64 * (cell_h + gap),
        );
        if img.width > 1 {
            fig.shapes.push(Shape::Image {
                x,
                y,
                w: cell_w,
                h: cell_h,
                img: img.clone(),
            });
        }
    }
    for (r, label) in row_labels.iter().enumerate().take(rows) {
        let mid = head + r as f64 * (cell_h + gap) + cell_h / 2.0;
        let cap = f64::from(crate::font::cap_height_em()) * size;
        fig.text(
            left - 2.0 * gap,
            mid + cap / 2.0,
            label,
            size,
            ink,
            Anchor::End,
        );
    }
    fig
}

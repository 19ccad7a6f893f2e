//! Texture previews for eyeballing (ignored tests that write PNGs under /tmp).

use super::textures::*;

/// Side of one thumbnail on a contact sheet, px.
const THUMB_PX: usize = 256;
const SHEET_COLUMNS: usize = 4;

/// CPU time of the calling thread, ns (Linux schedstat; the machine is shared,
/// so wall time says little).
pub(super) fn thread_cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|v| v.parse().ok()))
        .unwrap_or(0)
}

/// Bake on one thread and report the CPU time, ms.
pub(super) fn bake_timed(t: &ProceduralTexture) -> ((u32, u32, Vec<u8>), f64) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    pool.install(|| {
        let start = thread_cpu_ns();
        let out = t.bake();
        (out, (thread_cpu_ns() - start) as f64 * 1e-6)
    })
}

pub(super) fn save(
    dir: &std::path::Path,
    name: &str,
    t: &ProceduralTexture,
) -> (u32, u32, Vec<u8>) {
    let ((w, h, rgb), ms) = bake_timed(t);
    println!(
        "{name}: {w}x{h} in {ms:.1} ms CPU ({:.0} ns/texel)",
        ms * 1e6 / f64::from(w * h)
    );
    image::save_buffer(
        dir.join(format!("{name}.png")),
        &rgb,
        w,
        h,
        image::ColorType::Rgb8,
    )
    .unwrap();
    (w, h, rgb)
}

/// Write a grid of thumbnails (each image squeezed to THUMB_PX square).
pub(super) fn contact_sheet(path: &std::path::Path, images: &[(u32, u32, Vec<u8>)]) {
    let rows = images.len().div_ceil(SHEET_COLUMNS);
    let sw = SHEET_COLUMNS * THUMB_PX;
    let sh = rows * THUMB_PX;
    let mut sheet = vec![0u8; sw * sh * 3];
    for (i, (w, h, rgb)) in images.iter().enumerate() {
        let (ox, oy) = (
            (i % SHEET_COLUMNS) * THUMB_PX,
            (i / SHEET_COLUMNS) * THUMB_PX,
        );
        for y in 0..THUMB_PX {
            for x in 0..THUMB_PX {
                let sx = x * *w as usize / THUMB_PX;
                let sy = y * *h as usize / THUMB_PX;
                let s = (sy * *w as usize + sx) * 3;
                let d = ((oy + y) * sw + ox + x) * 3;
                sheet[d..d + 3].copy_from_slice(&rgb[s..s + 3]);
            }
        }
    }
    image::save_buffer(path, &sheet, sw as u32, sh as u32, image::ColorType::Rgb8).unwrap();
}

/// `cargo test -p mpcvs-scenes --release gallery -- --ignored --nocapture`
#[test]
#[ignore]
fn gallery() {
    let dir = std::path::Path::new("/tmp/mpcvs-textures/gallery");
    std::fs::create_dir_all(dir).unwrap();
    let t = |w, h, kind| ProceduralTexture {
        width_px: w,
        height_px: h,
        seed: 42,
        kind,
    };
    let items = [
        (
            "plaster",
            t(
                1024,
                512,
                TextureKind::Plaster {
                    base: [226, 218, 200],
                    contrast: 0.1,
                },
            ),
        ),
        (
            "painted",
            t(
                256,
                256,
                TextureKind::Painted {
                    base: [236, 236, 230],
                    contrast: 0.08,
                },
            ),
        ),
        (
            "wallpaper-stripes",
            t(
                1024,
                512,
                TextureKind::Wallpaper {
                    base: [220, 210, 180],
                    accent: [150, 170, 150],
                    motif: Motif::Stripes { count: 16 },
                },
            ),
        ),
        (
            "wallpaper-diamonds",
            t(
                1024,
                512,
                TextureKind::Wallpaper {
                    base: [200, 210, 220],
                    accent: [120, 130, 160],
                    motif: Motif::Diamonds { count: 16 },
                },
            ),
        ),
        (
            "wood-floor",
            t(
                1024,
                1024,
                TextureKind::Wood {
                    light: [196, 150, 100],
                    dark: [120, 80, 48],
                    plank_rows: 20,
                    planks_per_row: 3,
                },
            ),
        ),
        (
            "wood-board",
            t(
                512,
                512,
                TextureKind::Wood {
                    light: [120, 80, 50],
                    dark: [60, 36, 22],
                    plank_rows: 0,
                    planks_per_row: 0,
                },
            ),
        ),
        (
            "tiles",
            t(
                1024,
                1024,
                TextureKind::Tiles {
                    tile: [230, 228, 220],
                    alt: [60, 62, 70],
                    grout: [170, 170, 165],
                    tiles_x: 10,
                    tiles_y: 10,
                },
            ),
        ),
        (
            "carpet",
            t(
                512,
                512,
                TextureKind::Carpet {
                    base: [120, 110, 100],
                    accent: [80, 70, 60],
                    rug_border: false,
                },
            ),
        ),
        (
            "rug",
            t(
                512,
                512,
                TextureKind::Carpet {
                    base: [150, 40, 40],
                    accent: [220, 190, 130],
                    rug_border: true,
                },
            ),
        ),
        (
            "fabric",
            t(
                512,
                512,
                TextureKind::Fabric {
                    base: [70, 90, 130],
                    accent: [150, 160, 180],
                    thread_px: 4.0,
                    checks: 0,
                },
            ),
        ),
        (
            "fabric-check",
            t(
                512,
                512,
                TextureKind::Fabric {
                    base: [200, 190, 170],
                    accent: [120, 50, 50],
                    thread_px: 4.0,
                    checks: 6,
                },
            ),
        ),
        (
            "marble",
            t(
                512,
                512,
                TextureKind::Marble {
                    base: [232, 230, 225],
                    vein: [110, 110, 120],
                },
            ),
        ),
        (
            "painting-abstract",
            t(
                512,
                512,
                TextureKind::Painting {
                    palette: [
                        [240, 220, 180],
                        [200, 90, 60],
                        [40, 80, 140],
                        [250, 200, 60],
                        [30, 30, 40],
                    ],
                    style: PaintingStyle::Abstract,
                },
            ),
        ),
        (
            "painting-landscape",
            t(
                512,
                512,
                TextureKind::Painting {
                    palette: [
                        [120, 170, 220],
                        [250, 220, 180],
                        [90, 130, 80],
                        [60, 100, 70],
                        [250, 230, 150],
                    ],
                    style: PaintingStyle::Landscape,
                },
            ),
        ),
        (
            "painting-blocks",
            t(
                512,
                512,
                TextureKind::Painting {
                    palette: [
                        [220, 40, 30],
                        [30, 60, 160],
                        [240, 200, 30],
                        [240, 240, 235],
                        [20, 20, 20],
                    ],
                    style: PaintingStyle::Blocks,
                },
            ),
        ),
        (
            "books",
            t(
                512,
                512,
                TextureKind::BookSpines {
                    cells_x: 8,
                    cells_y: 8,
                },
            ),
        ),
        (
            "atlas",
            t(
                256,
                256,
                TextureKind::ColourAtlas {
                    cells_x: 8,
                    cells_y: 8,
                },
            ),
        ),
        (
            "metal",
            t(
                256,
                256,
                TextureKind::Metal {
                    base: [150, 152, 158],
                },
            ),
        ),
        (
            "leaves",
            t(
                256,
                256,
                TextureKind::Leaves {
                    light: [110, 170, 80],
                    dark: [30, 70, 30],
                },
            ),
        ),
        (
            "outside",
            t(
                512,
                512,
                TextureKind::OutsideView {
                    sky: [130, 180, 235],
                    ground: [110, 160, 80],
                },
            ),
        ),
        (
            "screen",
            t(256, 256, TextureKind::Screen { tint: [30, 34, 42] }),
        ),
    ];
    let baked: Vec<_> = items
        .iter()
        .map(|(name, tex)| save(dir, name, tex))
        .collect();
    contact_sheet(&dir.join("sheet.png"), &baked);
}

//! A figure as a list of shapes in pixel coordinates (y down) at a print
//! resolution: the one description both the PNG and the SVG are drawn from.

use mpcvs_env::RgbImage;

use crate::font;

/// Where a text's anchor point is along its line.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Anchor {
    /// The anchor is where the line starts.
    Start,
    /// The anchor is the line's middle.
    Middle,
    /// The anchor is where the line ends.
    End,
}

/// One drawing primitive; lengths in pixels.
#[derive(Clone, Debug)]
pub enum Shape {
    /// An open polyline with round joins and caps.
    Line {
        /// Vertices.
        points: Vec<(f64, f64)>,
        /// Stroke colour.
        rgb: [u8; 3],
        /// Stroke width.
        width: f64,
    },
    /// An axis-aligned rectangle, filled and/or outlined.
    Rect {
        /// Left edge.
        x: f64,
        /// Top edge.
        y: f64,
        /// Width.
        w: f64,
        /// Height.
        h: f64,
        /// Fill colour, if filled.
        fill: Option<[u8; 3]>,
        /// Outline colour and width, if outlined.
        stroke: Option<([u8; 3], f64)>,
    },
    /// A circle's outline.
    Circle {
        /// Centre, x.
        cx: f64,
        /// Centre, y.
        cy: f64,
        /// Radius.
        r: f64,
        /// Stroke colour.
        rgb: [u8; 3],
        /// Stroke width.
        width: f64,
    },
    /// One line of text in the embedded font.
    Text {
        /// Anchor, x (for upright text).
        x: f64,
        /// Baseline, y (for upright text).
        y: f64,
        /// The text.
        text: String,
        /// Pixels per em.
        size: f64,
        /// Colour.
        rgb: [u8; 3],
        /// Which point of the line `(x, y)` is.
        anchor: Anchor,
        /// Turned a quarter anticlockwise (reads upwards) about `(x, y)`.
        vertical: bool,
    },
    /// A raster image scaled into a rectangle.
    Image {
        /// Left edge.
        x: f64,
        /// Top edge.
        y: f64,
        /// Displayed width.
        w: f64,
        /// Displayed height.
        h: f64,
        /// The pixels.
        img: RgbImage,
    },
}

impl Shape {
    fn translate(&mut self, dx: f64, dy: f64) {
        match self {
            Shape::Line { points, .. } => {
                for p in points {
                    p.0 += dx;
                    p.1 += dy;
                }
            }
            Shape::Rect { x, y, .. }
            | Shape::Text { x, y, .. }
            | Shape::Image { x, y, .. }
            | Shape::Circle { cx: x, cy: y, .. } => {
                *x += dx;
                *y += dy;
            }
        }
    }
}

/// Text's start along its line, given its anchor.
pub fn text_start(x: f64, text: &str, size: f64, anchor: Anchor) -> f64 {
    let w = f64::from(font::text_width_px(text, size as f32));
    match anchor {
        Anchor::Start => x,
        Anchor::Middle => x - w / 2.0,
        Anchor::End => x - w,
    }
}

/// A figure: its size in pixels, the resolution it prints at, its shapes
/// in drawing order on a white ground.
#[derive(Clone, Debug)]
pub struct Figure {
    /// Width, pixels.
    pub width: f64,
    /// Height, pixels.
    pub height: f64,
    /// Pixels per inch when printed.
    pub dpi: f64,
    /// Shapes, drawn in order.
    pub shapes: Vec<Shape>,
}

impl Figure {
    /// An empty figure.
    pub fn new(width: f64, height: f64, dpi: f64) -> Self {
        Figure {
            width,
            height,
            dpi,
            shapes: Vec::new(),
        }
    }

    /// Add `other`'s shapes with its top-left corner at `(x, y)`.
    pub fn place(&mut self, other: Figure, x: f64, y: f64) {
        for mut s in other.shapes {
            s.translate(x, y);
            self.shapes.push(s);
        }
    }

    /// Add a line of text.
    pub fn text(&mut self, x: f64, y: f64, text: &str, size: f64, rgb: [u8; 3], anchor: Anchor) {
        self.shapes.push(Shape::Text {
            x,
            y,
            text: text.into(),
            size,
            rgb,
            anchor,
            vertical: false,
        });
    }

    /// Add a polyline.
    pub fn line(&mut self, points: Vec<(f64, f64)>, rgb: [u8; 3], width: f64) {
        if points.len() >= 2 {
            self.shapes.push(Shape::Line { points, rgb, width });
        }
    }
}

/// Panels in rows of `columns`, each in a cell as large as the largest
/// panel, `gap` pixels apart; the resolution is the first panel's.
pub fn grid(panels: Vec<Figure>, columns: usize, gap: f64) -> Figure {
    let columns = columns.max(1);
    let cell_w = panels.iter().map(|p| p.width).fold(1.0, f64::max);
    let cell_h = panels.iter().map(|p| p.height).fold(1.0, f64::max);
    let rows = panels.len().div_ceil(columns).max(1);
    let cols = columns.min(panels.len()).max(1);
    let dpi = panels.first().map_or(300.0, |p| p.dpi);
    let mut fig = Figure::new(
        cols as f64 * cell_w + (cols - 1) as f64 * gap,
        rows as f64 * cell_h + (rows - 1) as f64 * gap,
        dpi,
    );
    for (k, p) in panels.into_iter().enumerate() {
        let (x, y) = (
            (k % columns) as f64 * (cell_w + gap),
            (k / columns) as f64 * (cell_h + gap),
        );
        fig.place(p, x, y);
    }
    fig
}

//! Legends: entries in rows and columns, drawn in a box inside a plot,
//! beside it or as a panel of their own.

use crate::font;

use super::figure::{Anchor, Figure, Shape};

/// What an entry shows before its label.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Mark {
    /// A short stretch of line (a series).
    Line,
    /// A circle (a trajectory's start).
    Circle,
    /// A cross (a trajectory's end).
    Cross,
}

/// One legend entry.
#[derive(Clone, Debug, PartialEq)]
pub struct Entry {
    /// Label text.
    pub label: String,
    /// Colour of the mark.
    pub rgb: [u8; 3],
    /// The mark.
    pub mark: Mark,
}

/// Entries laid out in `columns` columns at font size `size` (pixels per
/// em), with the widths that gives.
#[derive(Clone, Debug)]
pub struct Layout {
    /// The entries, filling rows first.
    pub entries: Vec<Entry>,
    /// Columns.
    pub columns: usize,
    /// Font size, pixels per em.
    pub size: f64,
    column_widths: Vec<f64>,
}

const TEXT_RGB: [u8; 3] = [40, 40, 40];

impl Layout {
    /// Lay out `entries` in `columns` columns.
    pub fn new(entries: Vec<Entry>, columns: usize, size: f64) -> Self {
        let columns = columns.clamp(1, entries.len().max(1));
        let mut column_widths = vec![0.0f64; columns];
        for (k, e) in entries.iter().enumerate() {
            let w = Self::sample(size)
                + 0.4 * size
                + f64::from(font::text_width_px(&e.label, size as f32));
            column_widths[k % columns] = column_widths[k % columns].max(w);
        }
        Layout {
            entries,
            columns,
            size,
            column_widths,
        }
    }

    /// As many columns as fit in `max_width` (at least one).
    pub fn fitting(entries: Vec<Entry>, max_width: f64, size: f64) -> Self {
        let mut best = Self::new(entries.clone(), 1, size);
        for c in 2..=entries.len() {
            let l = Self::new(entries.clone(), c, size);
            if l.width() > max_width {
                break;
            }
            best = l;
        }
        best
    }

    fn sample(size: f64) -> f64 {
        1.8 * size
    }

    fn pad(&self) -> f64 {
        0.45 * self.size
    }

    fn row_height(&self) -> f64 {
        1.3 * self.size
    }

    fn rows(&self) -> usize {
        self.entries.len().div_ceil(self.columns)
    }

    /// Width of the box, padding included.
    pub fn width(&self) -> f64 {
        let gaps = (self.columns.saturating_sub(1)) as f64 * 1.0 * self.size;
        self.column_widths.iter().sum::<f64>() + gaps + 2.0 * self.pad()
    }

    /// Height of the box, padding included.
    pub fn height(&self) -> f64 {
        self.rows() as f64 * self.row_height() + 2.0 * self.pad()
    }

    /// Draw the entries with the box's top-left corner at `(x, y)`; a white
    /// box with a thin frame if `framed` (over a plot's grid).
    pub fn draw(&self, fig: &mut Figure, x: f64, y: f64, line_width: f64, framed: bool) {
        if framed {
            fig.shapes.push(Shape::Rect {
                x,
                y,
                w: self.width(),
                h: self.height(),
                fill: Some([255, 255, 255]),
                stroke: Some(([200, 200, 200], 0.5 * line_width)),
            });
        }
        let s = self.size;
        let cap = f64::from(font::cap_height_em()) * s;
        for (k, e) in self.entries.iter().enumerate() {
            let col = k % self.columns;
            let row = k / self.columns;
            let x0 = x
                + self.pad()
                + self.column_widths[..col].iter().sum::<f64>()
                + col as f64 * 1.0 * s;
            let mid = y + self.pad() + (row as f64 + 0.5) * self.row_height();
            let sample = Self::sample(s);
            let c = (x0 + sample / 2.0, mid);
            match e.mark {
                Mark::Line => fig.line(vec![(x0, mid), (x0 + sample, mid)], e.rgb, line_width),
                Mark::Circle => fig.shapes.push(Shape::Circle {
                    cx: c.0,
                    cy: c.1,
                    r: 0.3 * s,
                    rgb: e.rgb,
                    width: line_width,
                }),
                Mark::Cross => cross(fig, c, 0.3 * s, e.rgb, line_width),
            }
            fig.text(
                x0 + sample + 0.4 * s,
                mid + cap / 2.0,
                &e.label,
                s,
                TEXT_RGB,
                Anchor::Start,
            );
        }
    }
}

/// An x-shaped cross of half-size `r` centred on `c`.
pub fn cross(fig: &mut Figure, c: (f64, f64), r: f64, rgb: [u8; 3], width: f64) {
    fig.line(vec![(c.0 - r, c.1 - r), (c.0 + r, c.1 + r)], rgb, width);
    fig.line(vec![(c.0 - r, c.1 + r), (c.0 + r, c.1 - r)], rgb, width);
}

//! Figures: the embedded font draws lower case, ticks and legends keep
//! clear of each other and of the data, and every figure's SVG is
//! well-formed and carries the glyphs it uses.

use mpcvs_env::RgbImage;
use mpcvs_experiments::font;
use mpcvs_experiments::plot::{
    Anchor, Chart, Entry, Figure, Legend, Mark, PALETTE, Series, Shape, axis, figure, grid,
    grid_with_legend, render, save_figure, to_svg,
};

/// Whether segment `a`-`b` comes within the rectangle (sampled every
/// half pixel).
fn touches(a: (f64, f64), b: (f64, f64), r: (f64, f64, f64, f64)) -> bool {
    let n = ((b.0 - a.0).hypot(b.1 - a.1) * 2.0).ceil().max(1.0) as usize;
    (0..=n).any(|i| {
        let t = i as f64 / n as f64;
        let (x, y) = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
        x >= r.0 && x <= r.2 && y >= r.1 && y <= r.3
    })
}

fn base64_decode(s: &str) -> Vec<u8> {
    const A: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let vals: Vec<u32> = s
        .bytes()
        .filter(|&c| c != b'=')
        .map(|c| A.iter().position(|&a| a == c).unwrap() as u32)
        .collect();
    let mut out = Vec::new();
    for chunk in vals.chunks(4) {
        let v = chunk
            .iter()
            .enumerate()
            .fold(0u32, |v, (i, &c)| v | (c << (18 - 6 * i)));
        for k in 0..chunk.len() - 1 {
            out.push((v >> (16 - 8 * k)) as u8);
        }
    }
    out
}

fn series(label: &str, k: usize, points: Vec<(f64, f64)>) -> Series {
    Series {
        label: label.into(),
        rgb: PALETTE[k],
        points,
        mark_ends: false,
    }
}

/// The framed legend box of a figure (the only filled rectangle a chart
/// draws).
fn legend_box(fig: &Figure) -> Option<(f64, f64, f64, f64)> {
    fig.shapes.iter().find_map(|s| match s {
        Shape::Rect {
            x,
            y,
            w,
            h,
            fill: Some(_),
            ..
        } => Some((*x, *y, x + w, y + h)),
        _ => None,
    })
}

/// Polylines drawn in `rgb` before the legend (whose first entry is
/// labelled `first_label`; its sample line is drawn just before the label).
fn lines_in(fig: &Figure, rgb: [u8; 3], first_label: &str) -> Vec<Vec<(f64, f64)>> {
    let legend_at = fig
        .shapes
        .iter()
        .position(|s| matches!(s, Shape::Text { text, .. } if text == first_label))
        .map_or(fig.shapes.len(), |i| i - 1);
    fig.shapes[..legend_at]
        .iter()
        .filter_map(|s| match s {
            Shape::Line { points, rgb: c, .. } if *c == rgb => Some(points.clone()),
            _ => None,
        })
        .collect()
}

fn texts(fig: &Figure) -> Vec<(f64, f64, String, f64, Anchor)> {
    fig.shapes
        .iter()
        .filter_map(|s| match s {
            Shape::Text {
                x,
                y,
                text,
                size,
                anchor,
                vertical: false,
                ..
            } => Some((*x, *y, text.clone(), *size, *anchor)),
            _ => None,
        })
        .collect()
}

#[test]
fn chart_draws_series_in_their_colours() {
    let mut c = Chart::new("test", "x", "y");
    c.series
        .push(series("a", 3, vec![(0.0, 1.0), (1.0, 10.0), (2.0, 100.0)]));
    c.series[0].mark_ends = true;
    c.log_y = true;
    let img = render(&c);
    assert_eq!(
        (img.width, img.height),
        (1020, 720),
        "3.4 x 2.4 in at 300 dpi"
    );
    let red = img.rgb.chunks_exact(3).filter(|p| p == &PALETTE[3]).count();
    assert!(red > 1000, "{red} pixels of the series colour");
}

#[test]
fn titles_are_drawn_in_lower_case() {
    let draw = |t: &str| render(&Chart::new(t, "", ""));
    let (lower, upper) = (draw("abc"), draw("ABC"));
    let top = |i: &RgbImage| i.rgb[..i.width as usize * 3 * 60].to_vec();
    assert_ne!(top(&lower), top(&upper));
    let ink = |i: &RgbImage| top(i).chunks_exact(3).filter(|p| p[0] < 128).count();
    assert!(ink(&lower) > 100, "the lower-case title has ink");
}

#[test]
fn the_legend_avoids_the_data_inside_or_goes_below() {
    // A line through the top right: the legend takes another corner.
    let mut c = Chart::new("", "x", "y");
    c.series
        .push(series("rising", 0, vec![(0.0, 0.0), (1.0, 1.0)]));
    c.series
        .push(series("near the top", 1, vec![(0.5, 0.95), (1.0, 0.95)]));
    let fig = figure(&c);
    let b = legend_box(&fig).expect("a legend inside the plot");
    for k in 0..2 {
        for p in lines_in(&fig, PALETTE[k], "rising") {
            for s in p.windows(2) {
                assert!(!touches(s[0], s[1], b), "series {k} under the legend");
            }
        }
    }
    // Lines through every corner: the legend goes below the plot.
    let mut c = Chart::new("", "x", "y");
    c.series
        .push(series("one", 0, vec![(0.0, 0.0), (1.0, 1.0)]));
    c.series
        .push(series("two", 1, vec![(0.0, 1.0), (1.0, 0.0)]));
    c.series
        .push(series("flat", 2, vec![(0.0, 0.5), (1.0, 0.5)]));
    let fig = figure(&c);
    assert!(legend_box(&fig).is_none(), "no framed box inside the plot");
    let lowest_data = (0..3)
        .flat_map(|k| lines_in(&fig, PALETTE[k], "one"))
        .flatten()
        .fold(0.0f64, |m, p| m.max(p.1));
    let label = texts(&fig)
        .into_iter()
        .find(|t| t.2 == "flat")
        .expect("the legend's label");
    assert!(
        label.1 - label.3 > lowest_data,
        "the legend is under the plot"
    );
}

#[test]
fn a_legend_asked_for_on_the_right_is_right_of_every_line() {
    let mut c = Chart::new("", "x", "y");
    c.series
        .push(series("one", 0, vec![(0.0, 0.0), (1.0, 1.0)]));
    c.legend = Legend::Right;
    let fig = figure(&c);
    let rightmost = lines_in(&fig, PALETTE[0], "one")
        .into_iter()
        .flatten()
        .fold(0.0f64, |m, p| m.max(p.0));
    let label = texts(&fig).into_iter().find(|t| t.2 == "one").unwrap();
    assert!(label.0 > rightmost, "{} <= {rightmost}", label.0);
}

#[test]
fn tick_labels_do_not_overlap_in_a_narrow_panel() {
    let mut c = Chart::new("narrow", "iteration", "error");
    c.set_size_in(1.6, 1.4);
    c.series.push(series(
        "",
        0,
        (0..1500)
            .map(|i| (i as f64, 1e4 / (1.0 + i as f64)))
            .collect(),
    ));
    c.log_y = true;
    let fig = figure(&c);
    let mut rows: std::collections::BTreeMap<i64, Vec<(f64, f64)>> = Default::default();
    for (x, y, t, size, anchor) in texts(&fig) {
        let w = f64::from(font::text_width_px(&t, size as f32));
        let x0 = match anchor {
            Anchor::Start => x,
            Anchor::Middle => x - w / 2.0,
            Anchor::End => x - w,
        };
        assert!(
            x0 >= 0.0 && x0 + w <= fig.width + 0.5,
            "`{t}` leaves the figure"
        );
        rows.entry(y.round() as i64).or_default().push((x0, x0 + w));
    }
    for spans in rows.values_mut() {
        spans.sort_by(|a, b| a.0.total_cmp(&b.0));
        for p in spans.windows(2) {
            assert!(p[0].1 < p[1].0, "labels overlap: {spans:?}");
        }
    }
}

#[test]
fn the_svg_is_well_formed_and_carries_its_glyphs() {
    let mut c = Chart::new("photometric error", "iteration", "E");
    c.series
        .push(series("dfvs", 0, vec![(0.0, 3.0), (1.0, 2.0), (2.0, 2.5)]));
    let fig = grid(vec![figure(&c), figure(&c)], 2, 10.0);
    let svg = to_svg(&fig).unwrap();
    let doc = roxmltree::Document::parse(&svg).unwrap();
    let root = doc.root_element();
    assert_eq!(root.tag_name().name(), "svg");
    assert_eq!(root.attribute("width"), Some("6.8333in"));
    let ids: Vec<&str> = doc
        .descendants()
        .filter(|n| n.has_tag_name("path"))
        .filter_map(|n| n.attribute("id"))
        .collect();
    assert!(ids.len() > 10, "glyph outlines are defined: {ids:?}");
    let xlink = "http://www.w3.org/1999/xlink";
    let uses: Vec<&str> = doc
        .descendants()
        .filter(|n| n.has_tag_name("use"))
        .filter_map(|n| n.attribute((xlink, "href")))
        .collect();
    assert!(
        uses.iter().all(|u| ids.contains(&&u[1..])),
        "every glyph use is defined"
    );
    let labels: Vec<&str> = doc
        .descendants()
        .filter_map(|n| n.attribute("aria-label"))
        .collect();
    assert_eq!(
        labels.len(),
        texts(&fig).len() + 2,
        "every text, the y labels too"
    );
    assert!(labels.contains(&"photometric error"));
    let polylines = doc
        .descendants()
        .filter(|n| n.has_tag_name("polyline"))
        .count();
    let lines = fig
        .shapes
        .iter()
        .filter(|s| matches!(s, Shape::Line { .. }))
        .count();
    assert_eq!(polylines, lines, "the same lines as the PNG");
}

#[test]
fn save_figure_writes_a_png_and_an_svg_with_the_same_size() {
    let dir = std::env::temp_dir().join(format!("mpcvs-figure-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut c = Chart::new("t", "x", "y");
    c.series.push(series("a", 0, vec![(0.0, 0.0), (1.0, 1.0)]));
    let mut fig = figure(&c);
    fig.shapes.push(Shape::Image {
        x: 0.0,
        y: 0.0,
        w: 8.0,
        h: 4.0,
        img: RgbImage::new(4, 2),
    });
    save_figure(&dir.join("fig"), &fig).unwrap();
    let png = mpcvs_env::io::load_png(&dir.join("fig.png")).unwrap();
    assert_eq!((png.width, png.height), (1020, 720));
    let bytes = std::fs::read(dir.join("fig.png")).unwrap();
    assert!(
        bytes.windows(4).any(|w| w == b"pHYs"),
        "the PNG records its dpi"
    );
    let svg = std::fs::read_to_string(dir.join("fig.svg")).unwrap();
    let doc = roxmltree::Document::parse(&svg).unwrap();
    assert_eq!(
        doc.root_element().attribute("viewBox"),
        Some("0 0 1020 720")
    );
    let href = doc
        .descendants()
        .find(|n| n.has_tag_name("image"))
        .and_then(|n| n.attribute(("http://www.w3.org/1999/xlink", "href")))
        .expect("the panel is embedded");
    let png = base64_decode(href.strip_prefix("data:image/png;base64,").unwrap());
    let panel = image::load_from_memory(&png).unwrap().to_rgb8();
    assert_eq!(panel.dimensions(), (4, 2));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_shared_legend_fills_the_empty_cell_or_a_strip_below() {
    let c = Chart::new("p", "x", "y");
    let entries = vec![Entry {
        label: "only".into(),
        rgb: PALETTE[0],
        mark: Mark::Line,
    }];
    let one = figure(&c);
    let three = grid_with_legend(
        vec![one.clone(), one.clone(), one.clone()],
        2,
        10.0,
        entries.clone(),
    );
    assert_eq!(three.height, 2.0 * one.height + 10.0, "in the fourth cell");
    let two = grid_with_legend(vec![one.clone(), one.clone()], 2, 10.0, entries);
    assert!(two.height > one.height + 10.0, "a strip below");
    assert!(
        texts(&two)
            .iter()
            .any(|t| t.2 == "only" && t.1 > one.height)
    );
}

fn dark_pixels(img: &RgbImage) -> Vec<bool> {
    img.rgb.chunks_exact(3).map(|p| p[0] < 128).collect()
}

#[test]
fn the_embedded_face_parses_and_has_lower_case() {
    let ids = |t: &str| {
        font::layout(t, 20.0)
            .iter()
            .map(|g| g.id)
            .collect::<Vec<_>>()
    };
    assert_ne!(ids("a"), ids("A"));
    assert!(
        ids("a¹−").iter().all(|g| g.0 != 0),
        "no .notdef: lower case, superscripts, minus"
    );
    assert!((0.6..0.8).contains(&font::cap_height_em()));
}

#[test]
fn lower_case_draws_other_pixels_than_upper_case() {
    let draw = |t: &str| {
        let mut img = RgbImage {
            width: 80,
            height: 30,
            rgb: vec![255; 80 * 30 * 3],
        };
        font::draw_text(&mut img, 2, 4, t, 2, [0, 0, 0]);
        img
    };
    let (lower, upper) = (draw("abc"), draw("ABC"));
    let ink = |i: &RgbImage| dark_pixels(i).iter().filter(|&&d| d).count();
    assert!(ink(&lower) > 20 && ink(&upper) > 20);
    assert_ne!(dark_pixels(&lower), dark_pixels(&upper));
    // Letters without ascenders are x-height tall: no ink in the top
    // rows of the capitals.
    let top_ink = |i: &RgbImage| {
        dark_pixels(i)[4 * 80..7 * 80]
            .iter()
            .filter(|&&d| d)
            .count()
    };
    assert!(top_ink(&draw("ACE")) > 10);
    assert_eq!(top_ink(&draw("ace")), 0);
}

#[test]
fn proportional_widths_and_legacy_heights() {
    assert!(font::text_width_px("iiii", 20.0) < 0.6 * font::text_width_px("MMMM", 20.0));
    assert!(font::text_width("MPC", 2) > font::text_width("MPC", 1));
    let mut img = RgbImage {
        width: 60,
        height: 30,
        rgb: vec![255; 60 * 30 * 3],
    };
    font::draw_text(&mut img, 0, 5, "H", 1, [0, 0, 0]);
    let rows: Vec<usize> = (0..30)
        .filter(|&r| dark_pixels(&img)[r * 60..(r + 1) * 60].iter().any(|&d| d))
        .collect();
    assert_eq!(rows.first(), Some(&5));
    assert_eq!(rows.last(), Some(&(5 + font::HEIGHT_PX as usize - 1)));
}

#[test]
fn glyph_paths_are_closed_outlines() {
    let glyph = |c: &str| font::glyph_svg_path(font::layout(c, 10.0)[0].id);
    let d = glyph("o");
    assert!(d.starts_with('M') && d.ends_with('Z'), "{d}");
    assert_eq!(d.matches('M').count(), 2, "o has two contours: {d}");
    assert!(glyph(" ").is_empty());
}

#[test]
fn steps_and_labels_are_round() {
    assert_eq!(axis::nice_step(0.3), 0.5);
    assert_eq!(axis::nice_step(120.0), 200.0);
    let t = axis::linear(0.0, 1.0, 5);
    let labels: Vec<&str> = t.iter().map(|t| t.label.as_str()).collect();
    assert_eq!(labels, ["0.0", "0.2", "0.4", "0.6", "0.8", "1.0"]);
    let t = axis::linear(-0.1, 0.1, 4);
    assert_eq!(t[0].label, "\u{2212}0.10");
    assert_eq!(axis::linear(0.0, 1500.0, 4).last().unwrap().label, "1500");
}

#[test]
fn log_axes_label_decades_or_round_values() {
    let t = axis::log(-3.2, 2.5, 8);
    assert_eq!(t.first().unwrap().label, "10⁻³");
    assert_eq!(t.len(), 6);
    let t = axis::log(300f64.log10(), 15000f64.log10(), 8);
    let labels: Vec<&str> = t.iter().map(|t| t.label.as_str()).collect();
    assert_eq!(labels, ["500", "1000", "2000", "5000", "10000"]);
    assert!(axis::log(2.1f64.log10(), 4.9f64.log10(), 6).len() >= 2);
}

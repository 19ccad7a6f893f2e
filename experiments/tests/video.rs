//! `episode.gif` as a user meets it: `run --video` and `reproduce --videos`
//! write a GIF that decodes, with a frame every K steps plus the last, text
//! on every frame, and an episode that is the same with and without it.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use mpcvs_experiments::video::frame_size_px;

mod common;

const SCENE: &str = "test-kitchen-b";
const SIZE: (u32, u32) = (128, 96);
/// At 128x96 the text has scale 1: a status line and a label line, each
/// 10 px with room for descenders, then the panels (see `video.rs`).
const HEADER_PX: u32 = 32;
const STATUS_ROWS: std::ops::Range<u32> = 4..14;
const LABEL_ROWS: std::ops::Range<u32> = 18..28;
const PANEL_STRIDE_PX: u32 = 128 + 4;

fn mpcvs(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mpcvs"))
        .args(args)
        .output()
        .expect("run mpcvs")
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("mpcvs-video-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `mpcvs run` of `agent` for at most `max_steps` steps at 128x96 into `out`.
fn run(agent: &[&str], max_steps: usize, out: &Path, extra: &[&str]) {
    let steps = max_steps.to_string();
    let mut args = vec!["run"];
    args.extend_from_slice(agent);
    args.extend_from_slice(&[
        "--scene",
        SCENE,
        "--size",
        "128x96",
        "--max-steps",
        &steps,
        "--out",
        out.to_str().unwrap(),
    ]);
    args.extend_from_slice(extra);
    let o = mpcvs(&args);
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

const DFVS_EXACT: &[&str] = &["--agent", "dfvs", "--flow", "exact", "--depth", "exact"];

struct Gif {
    width: u32,
    height: u32,
    /// Delay (1/100 s) and RGBA pixels of each frame.
    frames: Vec<(u16, Vec<u8>)>,
}

impl Gif {
    fn pixel(&self, frame: usize, x: u32, y: u32) -> [u8; 3] {
        let i = ((y * self.width + x) * 4) as usize;
        let p = &self.frames[frame].1;
        [p[i], p[i + 1], p[i + 2]]
    }

    /// The pixels of `frame` in columns `xs` and rows `ys`.
    fn region(
        &self,
        frame: usize,
        xs: std::ops::Range<u32>,
        ys: std::ops::Range<u32>,
    ) -> Vec<[u8; 3]> {
        ys.flat_map(|y| xs.clone().map(move |x| (x, y)))
            .map(|(x, y)| self.pixel(frame, x, y))
            .collect()
    }

    /// The fraction of the flow panel (the fourth) of `frame` that is the
    /// grey of the placeholder.
    fn grey_flow_fraction(&self, frame: usize) -> f64 {
        let x0 = 3 * PANEL_STRIDE_PX;
        let px = self.region(frame, x0..x0 + SIZE.0, HEADER_PX..HEADER_PX + SIZE.1);
        let grey = px
            .iter()
            .filter(|p| p.iter().all(|&c| c.abs_diff(128) <= 8))
            .count();
        grey as f64 / px.len() as f64
    }
}

fn decode(path: &Path) -> Gif {
    let mut options = gif::DecodeOptions::new();
    options.set_color_output(gif::ColorOutput::RGBA);
    let file = std::fs::File::open(path).unwrap();
    let mut d = options.read_info(std::io::BufReader::new(file)).unwrap();
    let (width, height) = (u32::from(d.width()), u32::from(d.height()));
    let mut frames = Vec::new();
    while let Some(f) = d.read_next_frame().unwrap() {
        // Every frame covers the whole picture: pixels need no compositing.
        assert_eq!((f.left, f.top), (0, 0));
        assert_eq!((u32::from(f.width), u32::from(f.height)), (width, height));
        frames.push((f.delay, f.buffer.to_vec()));
    }
    Gif {
        width,
        height,
        frames,
    }
}

fn iterations(dir: &Path) -> usize {
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    s["iterations"].as_u64().unwrap() as usize
}

/// A frame at each step before the last that is a multiple of `k`, and one
/// of the last observation.
fn expected_frames(iterations: usize, k: usize) -> usize {
    iterations.div_ceil(k) + 1
}

#[test]
fn video_has_a_frame_every_k_steps_and_holds_the_last() {
    let dir = temp_dir("frames");
    run(DFVS_EXACT, 30, &dir, &["--video-every", "7"]);
    let gif = decode(&dir.join("episode.gif"));
    let n = iterations(&dir);
    assert_eq!(n, 30, "30 steps are too few to converge");
    assert_eq!(gif.frames.len(), expected_frames(n, 7));
    assert_eq!((gif.width, gif.height), frame_size_px(SIZE.0, SIZE.1));
    assert_eq!((gif.width, gif.height), (4 * 128 + 12, HEADER_PX + 96));
    let delays: Vec<u16> = gif.frames.iter().map(|f| f.0).collect();
    let middle = delays[1];
    assert!(delays[1..delays.len() - 1].iter().all(|&d| d == middle));
    assert!(delays[0] > middle, "{delays:?}");
    assert!(*delays.last().unwrap() > delays[0], "{delays:?}");
    // dfvs on exact flow: every frame, the last included, shows it.
    for f in 0..gif.frames.len() {
        assert!(gif.grey_flow_fraction(f) < 0.5, "frame {f}");
    }
}

#[test]
fn frames_carry_the_step_and_errors_as_text() {
    let dir = temp_dir("text");
    run(DFVS_EXACT, 12, &dir, &["--video-every", "4"]);
    let gif = decode(&dir.join("episode.gif"));
    assert_eq!(gif.frames.len(), 4);
    // Light text on the dark header: a status line and the panel labels.
    let text_px = |f: usize, rows| {
        let px = gif.region(f, 0..gif.width, rows);
        px.iter().filter(|p| p.iter().all(|&c| c > 120)).count()
    };
    for f in 0..gif.frames.len() {
        let (status, labels) = (text_px(f, STATUS_ROWS), text_px(f, LABEL_ROWS));
        assert!(
            status > 200,
            "frame {f}: {status} text pixels in the status line"
        );
        assert!(
            labels > 150,
            "frame {f}: {labels} text pixels in the labels"
        );
    }
    // The status lines differ (another step, other errors) ...
    for f in 1..gif.frames.len() {
        assert_ne!(
            gif.region(f - 1, 0..gif.width, STATUS_ROWS),
            gif.region(f, 0..gif.width, STATUS_ROWS),
            "frames {} and {f}",
            f - 1
        );
    }
    // ... and the margin between the lines, where no text reaches, stays
    // background.
    let gap = gif.region(1, 0..gif.width, STATUS_ROWS.end..LABEL_ROWS.start - 1);
    assert!(gap.iter().all(|p| p.iter().all(|&c| c < 40)));
}

/// steps.csv without the timing columns (`*_ms`), which differ between any
/// two runs.
fn steps_without_timings(dir: &Path) -> Vec<Vec<String>> {
    let rows = common::csv_without_columns(&dir.join("steps.csv"), |h| h.ends_with("_ms"));
    assert!(rows[0].len() > 10, "kept columns: {:?}", rows[0]);
    rows
}

#[test]
fn recording_leaves_the_episode_unchanged_and_repeats_bit_for_bit() {
    let dir = temp_dir("same");
    let (plain, video_a, video_b) = (dir.join("plain"), dir.join("a"), dir.join("b"));
    // The default controller estimates its flow: the video shows that flow.
    let agent = &["--agent", "dfvs"];
    run(agent, 20, &plain, &[]);
    run(agent, 20, &video_a, &["--video", "--video-every", "3"]);
    run(agent, 20, &video_b, &["--video-every", "3"]);
    assert!(!plain.join("episode.gif").exists());
    assert_eq!(
        steps_without_timings(&plain),
        steps_without_timings(&video_a)
    );
    let bytes = |d: &Path| std::fs::read(d.join("episode.gif")).unwrap();
    assert_eq!(bytes(&video_a), bytes(&video_b), "same episode, same bytes");
    let gif = decode(&video_a.join("episode.gif"));
    assert_eq!(gif.frames.len(), expected_frames(iterations(&video_a), 3));
    // The agent's flow while it acts; none for the last view, which it
    // never saw.
    assert!(gif.grey_flow_fraction(0) < 0.5);
    assert!(gif.grey_flow_fraction(gif.frames.len() - 1) > 0.9);
    // A run without a video into the same directory removes the old one.
    run(agent, 20, &video_a, &[]);
    assert!(!video_a.join("episode.gif").exists());
}

#[test]
fn a_controller_without_flow_gets_a_grey_flow_panel() {
    let dir = temp_dir("photovs");
    run(&["--agent", "photovs"], 4, &dir, &["--video-every", "2"]);
    let gif = decode(&dir.join("episode.gif"));
    assert_eq!(gif.frames.len(), expected_frames(iterations(&dir), 2));
    for f in 0..gif.frames.len() {
        assert!(gif.grey_flow_fraction(f) > 0.9, "frame {f}");
    }
}

#[test]
fn reproduce_videos_writes_one_per_episode() {
    let dir = temp_dir("reproduce");
    let o = mpcvs(&[
        "reproduce",
        "--quick",
        "--agents",
        "dfvs",
        "--scenes",
        SCENE,
        "--videos",
        "--video-every",
        "10",
        "--no-progress",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let episode = dir.join("runs").join("dfvs").join(SCENE);
    let gif = decode(&episode.join("episode.gif"));
    assert_eq!(gif.frames.len(), expected_frames(iterations(&episode), 10));
}

#[test]
fn a_frame_every_zero_steps_is_refused_with_a_message() {
    let dir = temp_dir("zero");
    let d = dir.to_str().unwrap();
    for args in [
        vec![
            "run",
            "--agent",
            "dfvs",
            "--scene",
            SCENE,
            "--out",
            d,
            "--video-every",
            "0",
        ],
        vec![
            "reproduce",
            "--quick",
            "--out",
            d,
            "--videos",
            "--video-every",
            "0",
        ],
        vec![
            "run",
            "--agent",
            "dfvs",
            "--scene",
            SCENE,
            "--out",
            d,
            "--video-every",
            "often",
        ],
    ] {
        let o = mpcvs(&args);
        assert!(!o.status.success(), "{args:?} should fail");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("--video-every"), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
    let o = mpcvs(&[
        "run",
        "--agent",
        "dfvs",
        "--scene",
        SCENE,
        "--out",
        d,
        "--video-every",
        "0",
    ]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("at least 1"));
    assert!(!dir.join("steps.csv").exists(), "nothing ran");
}

//! Episode videos: `episode.gif` beside an episode's `steps.csv`.
//!
//! Each frame shows, side by side, the current view, the goal view,
//! |current - goal| and the flow to the goal as the colour wheel, under a
//! line with the step, the photometric error and the pose error. The flow is
//! the exact flow the environment computed for the observation when the
//! controller reads it, else the flow the controller perceived (agents with
//! a flow estimator), else a grey panel marked `none`.
//!
//! Frames are composed at reduced size and encoded as they come; only the
//! newest frame is kept, to give the last one its longer delay, so a long
//! episode never holds its views in memory. Each frame gets its own
//! 256-colour palette (NeuQuant, deterministic): the same episode gives the
//! same bytes.

use clap::Args;
use mpcvs_env::{FlowField, Info, Observation, RgbImage};

use crate::error::CliError;
use crate::font::{HEIGHT_PX, draw_text, text_width};

/// The file an episode's video is written to, in the episode's directory.
pub const VIDEO_FILE: &str = "episode.gif";
/// The default `--video-every`: a 1500-step episode at 512x384 then has 76
/// frames, about 7.9 MB (see docs/videos.md).
pub const DEFAULT_VIDEO_EVERY_STEPS: usize = 20;

/// Panels are shrunk by the smallest integer factor that makes them at most
/// this wide (512x384 views become 256x192 panels).
const MAX_PANEL_WIDTH_PX: u32 = 256;
/// Panels this wide get text at scale 1; twice as wide, scale 2.
const TEXT_SCALE_WIDTH_PX: u32 = 128;
const GAP_PX: u32 = 4;
const MARGIN_PX: u32 = 4;
/// A text line's height per unit of scale: the capitals and room for the
/// descenders below them.
const LINE_PX: u32 = HEIGHT_PX + 3;
/// Labels start this far into their panel's column.
const LABEL_INSET_PX: u32 = 2;
const PANELS: u32 = 4;
const BACKGROUND_RGB: [u8; 3] = [24, 24, 24];
const STATUS_RGB: [u8; 3] = [255, 255, 255];
const LABEL_RGB: [u8; 3] = [190, 190, 190];
const PLACEHOLDER_RGB: [u8; 3] = [128, 128, 128];
/// NeuQuant's sampling factor: 10 is the gif crate's suggested balance of
/// speed and quality.
const QUANTISER_SPEED: i32 = 10;
/// The first frame is held 1 s, the last 3 s, so that start and outcome
/// can be read.
const FIRST_FRAME_DELAY_CS: u16 = 100;
const LAST_FRAME_DELAY_CS: u16 = 300;
/// The other frames play at about real time, but no faster than 25 frames
/// per second (viewers slow shorter delays down) and no slower than 2.
const MIN_FRAME_DELAY_CS: u16 = 4;
const MAX_FRAME_DELAY_CS: u16 = 50;
/// The flow colours are scaled to this quantile of the first flow's
/// magnitudes, so that the panel fades to white as the flow shrinks and a
/// few outliers of an estimate do not wash it out.
const FLOW_SCALE_QUANTILE: f64 = 0.95;

/// The video flags of `mpcvs run` and `mpcvs reproduce`.
#[derive(Args, Clone, Debug, Default)]
pub struct VideoArgs {
    /// Write an animated episode.gif into each episode's directory: current
    /// view, goal, |current - goal| and flow to the goal, with the step and
    /// the errors.
    #[arg(long = "video", visible_alias = "videos")]
    pub video: bool,
    /// A video frame every K steps, besides the first and the last (implies
    /// --video) [default: 20].
    #[arg(long, value_name = "K", value_parser = parse_video_every)]
    pub video_every: Option<usize>,
}

impl VideoArgs {
    /// Steps between frames, if a video is asked for.
    pub fn every_steps(&self) -> Option<usize> {
        match (self.video, self.video_every) {
            (_, Some(k)) => Some(k),
            (true, None) => Some(DEFAULT_VIDEO_EVERY_STEPS),
            (false, None) => None,
        }
    }
}

fn parse_video_every(s: &str) -> Result<usize, String> {
    let k = s
        .parse::<usize>()
        .map_err(|_| format!("`{s}` is not a whole number of steps"))?;
    check_every_steps(k).map_err(|e| e.to_string())
}

/// Refuse a frame interval of 0 steps.
pub fn check_every_steps(every_steps: usize) -> Result<usize, CliError> {
    if every_steps == 0 {
        return Err(CliError::Usage(
            "--video-every must be at least 1 (a frame every K steps), not 0".into(),
        ));
    }
    Ok(every_steps)
}

/// The integer factor views of `width_px` are shrunk by.
fn shrink_factor(width_px: u32) -> u32 {
    width_px.div_ceil(MAX_PANEL_WIDTH_PX).max(1)
}

/// The text scale of a frame whose panels are `panel_width_px` wide.
fn text_scale(panel_width_px: u32) -> u32 {
    (panel_width_px / TEXT_SCALE_WIDTH_PX).max(1)
}

/// The header above the panels: a status line and a line of panel labels.
fn header_height_px(scale: u32) -> u32 {
    3 * MARGIN_PX + 2 * LINE_PX * scale
}

/// Width and height of the frames of an episode whose views are
/// `width_px` x `height_px`.
pub fn frame_size_px(width_px: u32, height_px: u32) -> (u32, u32) {
    let f = shrink_factor(width_px);
    let (pw, ph) = (width_px / f, height_px / f);
    (
        PANELS * pw + (PANELS - 1) * GAP_PX,
        header_height_px(text_scale(pw)) + ph,
    )
}

/// Records an episode as an animated GIF, encoding a frame every
/// `every_steps` steps as the episode runs (see the module docs).
pub struct EpisodeVideo {
    every_steps: usize,
    image_px: (u32, u32),
    shrink: u32,
    panel_px: (u32, u32),
    frame_px: (u16, u16),
    scale: u32,
    delay_cs: u16,
    goal_panel: Option<RgbImage>,
    flow_scale_px: Option<f32>,
    /// The newest composed frame, not yet encoded: its delay depends on
    /// whether another follows.
    pending: Option<(RgbImage, u16)>,
    encoder: gif::Encoder<Vec<u8>>,
}

impl EpisodeVideo {
    /// A video of an episode whose views are `width_px` x `height_px` and
    /// whose control period is `dt_s`, a frame every `every_steps` steps.
    pub fn new(
        every_steps: usize,
        width_px: u32,
        height_px: u32,
        dt_s: f64,
    ) -> Result<Self, CliError> {
        let every_steps = check_every_steps(every_steps)?;
        let shrink = shrink_factor(width_px);
        let panel_px = (width_px / shrink, height_px / shrink);
        let (w, h) = frame_size_px(width_px, height_px);
        let frame_px = match (u16::try_from(w), u16::try_from(h)) {
            (Ok(w), Ok(h)) if panel_px.0 > 0 && panel_px.1 > 0 => (w, h),
            _ => {
                return Err(CliError::Usage(format!(
                    "cannot make a video of {width_px}x{height_px} views: its {w}x{h} frames \
                     do not fit a GIF"
                )));
            }
        };
        // `as` saturates, and maps a NaN period to 0 (then the minimum).
        let real_time_cs = (every_steps as f64 * dt_s * 100.0).round() as u16;
        let delay_cs = real_time_cs.clamp(MIN_FRAME_DELAY_CS, MAX_FRAME_DELAY_CS);
        let mut encoder =
            gif::Encoder::new(Vec::new(), frame_px.0, frame_px.1, &[]).map_err(gif_error)?;
        encoder
            .set_repeat(gif::Repeat::Infinite)
            .map_err(gif_error)?;
        Ok(EpisodeVideo {
            every_steps,
            image_px: (width_px, height_px),
            shrink,
            panel_px,
            frame_px,
            scale: text_scale(panel_px.0),
            delay_cs,
            goal_panel: None,
            flow_scale_px: None,
            pending: None,
            encoder,
        })
    }

    /// Record `obs` (with its `info`) if its step is a multiple of the frame
    /// interval. `perceived` is the flow to the goal the controller
    /// perceived in `obs`, shown if the observation carries no exact one.
    pub fn observe(
        &mut self,
        obs: &Observation,
        info: &Info,
        perceived: Option<&FlowField>,
    ) -> Result<(), CliError> {
        if !obs.step.is_multiple_of(self.every_steps) {
            return Ok(());
        }
        let frame = self.compose(obs, info, perceived, None)?;
        self.push(frame)
    }

    /// Record the episode's last observation, marked with why the episode
    /// ended, and return the GIF's bytes.
    pub fn finish(
        mut self,
        obs: &Observation,
        info: &Info,
        reason: &str,
    ) -> Result<Vec<u8>, CliError> {
        // The controller never acted on the last observation: only an exact
        // flow belongs to it.
        let frame = self.compose(obs, info, None, Some(reason))?;
        self.push(frame)?;
        if let Some((frame, _)) = self.pending.take() {
            self.encode(&frame, LAST_FRAME_DELAY_CS)?;
        }
        self.encoder.into_inner().map_err(gif_error)
    }

    fn push(&mut self, frame: RgbImage) -> Result<(), CliError> {
        let delay = match self.pending.take() {
            Some((previous, delay)) => {
                self.encode(&previous, delay)?;
                self.delay_cs
            }
            None => FIRST_FRAME_DELAY_CS,
        };
        self.pending = Some((frame, delay));
        Ok(())
    }

    fn encode(&mut self, frame: &RgbImage, delay_cs: u16) -> Result<(), CliError> {
        let (w, h) = self.frame_px;
        let mut f = gif::Frame::from_rgb_speed(w, h, &frame.rgb, QUANTISER_SPEED);
        f.delay = delay_cs;
        self.encoder.write_frame(&f).map_err(gif_error)
    }

    fn compose(
        &mut self,
        obs: &Observation,
        info: &Info,
        perceived: Option<&FlowField>,
        reason: Option<&str>,
    ) -> Result<RgbImage, CliError> {
        let (w0, h0) = self.image_px;
        for img in [&obs.rgb, &*obs.goal_rgb] {
            if (img.width, img.height) != self.image_px {
                let (w, h) = (img.width, img.height);
                let e = format!("video: a {w}x{h} view in an episode of {w0}x{h0} views");
                return Err(CliError::Usage(e));
            }
        }
        let (pw, ph) = self.panel_px;
        let f = self.shrink;
        let current = shrink(&obs.rgb, f, pw, ph);
        let goal = self
            .goal_panel
            .get_or_insert_with(|| shrink(&obs.goal_rgb, f, pw, ph))
            .clone();
        let diff = shrink(
            &mpcvs_env::io::abs_diff(&obs.rgb, &obs.goal_rgb)?,
            f,
            pw,
            ph,
        );
        let (flow_label, flow) = match (&obs.privileged.flow_to_goal, perceived) {
            (Some(exact), _) => ("flow to goal (exact)", Some(exact)),
            (None, Some(p)) => ("flow to goal (agent)", Some(p)),
            (None, None) => ("flow to goal", None),
        };
        let flow_panel = match flow.filter(|fl| (fl.width, fl.height) == self.image_px) {
            Some(fl) => {
                let scale = *self
                    .flow_scale_px
                    .get_or_insert_with(|| robust_max_px(fl, FLOW_SCALE_QUANTILE));
                shrink(&mpcvs_env::io::flow_to_color(fl, Some(scale)), f, pw, ph)
            }
            None => self.placeholder("none"),
        };

        let (w, h) = (u32::from(self.frame_px.0), u32::from(self.frame_px.1));
        let mut canvas = RgbImage {
            width: w,
            height: h,
            rgb: BACKGROUND_RGB.repeat((w * h) as usize),
        };
        let s = self.scale;
        let top = header_height_px(s);
        // The end's kind only (`agent-error`): its message is in summary.json.
        let end = reason.and_then(|r| r.split(':').next()).unwrap_or("");
        let status = format!(
            "step {}  photometric error {:.1}  t {:.3} m  r {:.2} deg  {end}",
            info.step, info.photometric_error, info.t_error_m, info.r_error_deg
        );
        let (m, room) = (i64::from(MARGIN_PX), w - 2 * MARGIN_PX);
        let status_scale = fitting_scale(status.trim_end(), s, room);
        draw_text(&mut canvas, m, m, &status, status_scale, STATUS_RGB);
        let labels = ["current", "goal", "|current - goal|", flow_label];
        let panels = [&current, &goal, &diff, &flow_panel];
        for (i, (label, panel)) in labels.iter().zip(panels).enumerate() {
            let x = i as u32 * (pw + GAP_PX);
            blit(&mut canvas, panel, x, top);
            draw_text(
                &mut canvas,
                i64::from(x + LABEL_INSET_PX),
                i64::from(2 * MARGIN_PX + LINE_PX * s),
                label,
                fitting_scale(label, s, pw.saturating_sub(LABEL_INSET_PX)),
                LABEL_RGB,
            );
        }
        Ok(canvas)
    }

    /// A grey panel with `text` in its middle.
    fn placeholder(&self, text: &str) -> RgbImage {
        let (pw, ph) = self.panel_px;
        let mut p = RgbImage {
            width: pw,
            height: ph,
            rgb: PLACEHOLDER_RGB.repeat((pw * ph) as usize),
        };
        let s = fitting_scale(text, self.scale, pw);
        let x = i64::from(pw) / 2 - i64::from(text_width(text, s)) / 2;
        let y = i64::from(ph) / 2 - i64::from(HEIGHT_PX * s) / 2;
        draw_text(&mut p, x, y, text, s, STATUS_RGB);
        p
    }
}

fn gif_error(e: gif::EncodingError) -> CliError {
    CliError::encode("the episode video", e)
}

/// The largest scale up to `nominal` at which `text` fits in `room_px`
/// (scale 1 if none does: the font clips what overflows).
fn fitting_scale(text: &str, nominal: u32, room_px: u32) -> u32 {
    let mut s = nominal.max(1);
    while s > 1 && text_width(text, s) > room_px {
        s -= 1;
    }
    s
}

/// `img` shrunk to `w` x `h` by averaging `factor` x `factor` blocks; the
/// caller guarantees `w * factor <= img.width` and likewise for the height.
fn shrink(img: &RgbImage, factor: u32, w: u32, h: u32) -> RgbImage {
    if factor == 1 && (img.width, img.height) == (w, h) {
        return img.clone();
    }
    let f = factor as usize;
    let (src_w, w, h) = (img.width as usize, w as usize, h as usize);
    let mut rgb = Vec::with_capacity(w * h * 3);
    let half = (f * f / 2) as u32;
    for y in 0..h {
        for x in 0..w {
            let mut sum = [0u32; 3];
            for dy in 0..f {
                let row = (y * f + dy) * src_w;
                for dx in 0..f {
                    let i = (row + x * f + dx) * 3;
                    for c in 0..3 {
                        sum[c] += u32::from(img.rgb[i + c]);
                    }
                }
            }
            let n = (f * f) as u32;
            rgb.extend(sum.iter().map(|v| ((v + half) / n) as u8));
        }
    }
    RgbImage {
        width: w as u32,
        height: h as u32,
        rgb,
    }
}

/// Copy `panel` into `canvas` with its top-left corner at `(x, y)`, clipped
/// to the canvas.
fn blit(canvas: &mut RgbImage, panel: &RgbImage, x: u32, y: u32) {
    let cw = canvas.width as usize;
    let len = (panel.width.min(canvas.width.saturating_sub(x)) * 3) as usize;
    let rows = panel.height.min(canvas.height.saturating_sub(y));
    for r in 0..rows {
        let src = (r * panel.width * 3) as usize;
        let dst = ((y + r) as usize * cw + x as usize) * 3;
        canvas.rgb[dst..dst + len].copy_from_slice(&panel.rgb[src..src + len]);
    }
}

/// The `quantile` of the valid flow magnitudes, pixels (1 without any).
fn robust_max_px(flow: &FlowField, quantile: f64) -> f32 {
    let mut m: Vec<f32> = flow
        .flow_px
        .iter()
        .zip(&flow.valid)
        .filter(|(_, ok)| **ok)
        .map(|(v, _)| v[0].hypot(v[1]))
        .filter(|v| v.is_finite())
        .collect();
    if m.is_empty() {
        return 1.0;
    }
    let k = ((m.len() - 1) as f64 * quantile).round() as usize;
    let (_, v, _) = m.select_nth_unstable_by(k, f32::total_cmp);
    if *v > 0.0 { *v } else { 1.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn views_shrink_to_panels_at_most_256_wide() {
        assert_eq!(frame_size_px(512, 384), (4 * 256 + 12, 52 + 192));
        assert_eq!(frame_size_px(640, 480).0, 4 * 213 + 12);
    }

    #[test]
    fn shrinking_averages_blocks() {
        let img = RgbImage {
            width: 2,
            height: 2,
            rgb: vec![0, 0, 0, 10, 10, 10, 20, 20, 20, 31, 31, 31],
        };
        let s = shrink(&img, 2, 1, 1);
        assert_eq!(s.rgb, vec![15, 15, 15]);
    }

    #[test]
    fn the_flow_scale_ignores_outliers() {
        let mut flow_px = vec![[3.0f32, 4.0]; 99];
        flow_px.push([1000.0, 0.0]);
        let flow = FlowField {
            width: 100,
            height: 1,
            flow_px,
            valid: vec![true; 100],
        };
        assert_eq!(robust_max_px(&flow, FLOW_SCALE_QUANTILE), 5.0);
    }
}

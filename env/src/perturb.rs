//! Perturbations of the loop that a controller does not model: of the
//! actuation (temporally correlated noise, gain and bias errors, latency), of
//! the images the agent sees (sensor noise, a brightness and contrast change)
//! and of the calibration it is given. The i.i.d. actuation noise is
//! [`crate::EnvConfig::noise_sigma`].
//!
//! Every perturbation is off by default, and off means bit for bit the
//! unperturbed episode: nothing is drawn and nothing is computed. Each one
//! draws from its own ChaCha12 stream of the episode's seed, so the same seed
//! gives the same episode whatever the thread count, and switching one
//! perturbation on leaves the draws of the others as they were.
//!
//! None of them is visible to the agent as such: `Observation::executed` is
//! the command the agent gave (after the actuator limits), the images are
//! the perturbed ones, and the intrinsics are the miscalibrated ones. The
//! environment's own photometric error, which decides convergence and the
//! reward, compares the clean rendered views, so the task and its threshold
//! stay those of the unperturbed benchmark.

use std::collections::VecDeque;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha12Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::{EnvError, Intrinsics, RgbImage, Twist};

/// Default time constant of the Ornstein-Uhlenbeck actuation noise, seconds:
/// a drift that persists for about a tenth of a typical episode, long next
/// to the 1/240 s control period, so that it does not average out.
pub const DEFAULT_OU_TIME_CONSTANT_S: f64 = 0.5;
/// The largest calibration error accepted: a stress test, not a calibration
/// anyone has (a focal length a tenth of the true one), yet every parameter
/// stays positive and inside the image.
pub const MAX_CALIBRATION_ERROR: f64 = 0.9;
/// The largest contrast gain accepted (a factor 4 already saturates most of
/// an image).
pub const MAX_CONTRAST_GAIN: f64 = 4.0;
/// Mid-grey, the level a contrast change leaves unchanged.
const MID_GREY: f64 = 127.5;

// One stream of the episode's seed per perturbation (stream 0 is the i.i.d.
// noise's).
const STREAM_OU: u64 = 1;
const STREAM_GAIN_BIAS: u64 = 2;
const STREAM_IMAGE: u64 = 3;
const STREAM_CALIBRATION: u64 = 4;

/// The perturbations of an environment (the `[env.perturb]` table). All are
/// off by default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PerturbConfig {
    /// Stationary standard deviation of an Ornstein-Uhlenbeck process added
    /// to each of the six twist components after the actuator limits (m/s
    /// for the linear, rad/s for the angular ones): temporally correlated
    /// actuation noise. Default 0 (off).
    pub ou_sigma: f64,
    /// Time constant of the Ornstein-Uhlenbeck noise (its autocorrelation
    /// decays as `exp(-t / tau)`), seconds. Default
    /// [`DEFAULT_OU_TIME_CONSTANT_S`] (0.5 s).
    pub ou_time_constant_s: f64,
    /// Relative standard deviation of a multiplicative gain error per twist
    /// component, drawn once per episode: the actuator flies
    /// `(1 + gain_std * z) * command` with `z ~ N(0, 1)`. A gain below zero
    /// (negligibly rare below 0.3) reverses the axis. Unitless, in [0, 1].
    /// Default 0 (off).
    pub gain_std: f64,
    /// Standard deviation of an additive bias per twist component, drawn once
    /// per episode, as a fraction of that component's actuator limit
    /// (`linear_limit_mps` or `angular_limit_radps`). Unitless, in [0, 1].
    /// Default 0 (off).
    pub bias_std_frac: f64,
    /// Latency of the actuation, in control periods: the command given at
    /// step `t` is flown at step `t + latency_steps`; during the first
    /// `latency_steps` periods of an episode the camera is commanded zero
    /// (it starts at rest). Default 0 (off).
    pub latency_steps: usize,
    /// Standard deviation of Gaussian sensor noise added to every channel of
    /// every pixel of the images the agent sees, grey levels (0..255; the
    /// result is rounded and clipped). The goal image gets its noise once per
    /// episode, each current view afresh. Default 0 (off).
    pub image_noise_std_grey: f64,
    /// Contrast of the current views relative to the goal image: intensities
    /// are scaled by this factor about mid-grey (127.5). In (0,
    /// [`MAX_CONTRAST_GAIN`]]. Default 1 (unchanged).
    pub image_contrast_gain: f64,
    /// Brightness of the current views relative to the goal image: an offset
    /// added after the contrast change, grey levels, in [-255, 255].
    /// Default 0 (unchanged).
    pub image_brightness_offset_grey: f64,
    /// Relative error of the intrinsics given to the agent, drawn once per
    /// episode: each of fx, fy, cx and cy is multiplied by `1 + s *
    /// calibration_error`, with an independent random sign `s` per parameter
    /// (so the principal point moves by `calibration_error * W / 2` and `*
    /// H / 2`). The images are still rendered with the true camera. In [0,
    /// [`MAX_CALIBRATION_ERROR`]]. Default 0 (off).
    pub calibration_error: f64,
}

impl Default for PerturbConfig {
    fn default() -> Self {
        PerturbConfig {
            ou_sigma: 0.0,
            ou_time_constant_s: DEFAULT_OU_TIME_CONSTANT_S,
            gain_std: 0.0,
            bias_std_frac: 0.0,
            latency_steps: 0,
            image_noise_std_grey: 0.0,
            image_contrast_gain: 1.0,
            image_brightness_offset_grey: 0.0,
            calibration_error: 0.0,
        }
    }
}

impl PerturbConfig {
    /// True if nothing is perturbed (every field at its default).
    pub fn is_default(&self) -> bool {
        *self == PerturbConfig::default()
    }

    /// True if the images the agent sees differ from the rendered ones.
    pub fn perturbs_images(&self) -> bool {
        self.image_noise_std_grey > 0.0 || self.perturbs_photometry()
    }

    fn perturbs_photometry(&self) -> bool {
        self.image_contrast_gain != 1.0 || self.image_brightness_offset_grey != 0.0
    }

    /// Reject values no experiment can mean; errors name the field as
    /// `perturb.<field>`.
    pub fn validate(&self) -> Result<(), EnvError> {
        let check = |field: &str, v: f64, lo: f64, hi: f64, open_lo: bool| {
            let ok = v.is_finite() && v <= hi && if open_lo { v > lo } else { v >= lo };
            if ok {
                return Ok(());
            }
            let open = if open_lo { "(" } else { "[" };
            let close = if hi.is_finite() {
                format!("{hi}]")
            } else {
                "inf)".into()
            };
            Err(EnvError::Config {
                field: format!("perturb.{field}"),
                message: format!("{v} must be finite and in {open}{lo}, {close}"),
            })
        };
        check("ou_sigma", self.ou_sigma, 0.0, f64::INFINITY, false)?;
        // An hour is far beyond any episode: the process is a random walk.
        check(
            "ou_time_constant_s",
            self.ou_time_constant_s,
            0.0,
            3600.0,
            true,
        )?;
        check("gain_std", self.gain_std, 0.0, 1.0, false)?;
        check("bias_std_frac", self.bias_std_frac, 0.0, 1.0, false)?;
        check(
            "image_noise_std_grey",
            self.image_noise_std_grey,
            0.0,
            255.0,
            false,
        )?;
        check(
            "image_contrast_gain",
            self.image_contrast_gain,
            0.0,
            MAX_CONTRAST_GAIN,
            true,
        )?;
        check(
            "image_brightness_offset_grey",
            self.image_brightness_offset_grey,
            -255.0,
            255.0,
            false,
        )?;
        check(
            "calibration_error",
            self.calibration_error,
            0.0,
            MAX_CALIBRATION_ERROR,
            false,
        )
    }
}

fn stream(seed: u64, stream: u64) -> ChaCha12Rng {
    let mut rng = ChaCha12Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

fn normal(rng: &mut ChaCha12Rng) -> f64 {
    StandardNormal.sample(rng)
}

/// The state of an episode's perturbations: what was drawn at reset and what
/// evolves with the steps.
pub(crate) struct Perturbation {
    config: PerturbConfig,
    /// `exp(-dt / tau)`: the OU state's decay over one control period.
    ou_decay: f64,
    ou_state: [f64; 6],
    ou_rng: ChaCha12Rng,
    gain: [f64; 6],
    bias: [f64; 6],
    /// Commands given but not flown yet, oldest first.
    pending: VecDeque<Twist>,
    image_rng: ChaCha12Rng,
    /// The camera as the agent is told it is.
    seen_intrinsics: Intrinsics,
}

impl Perturbation {
    /// The perturbations of `config`; `dt_s` is the control period.
    pub(crate) fn new(config: &PerturbConfig, dt_s: f64, intrinsics: &Intrinsics) -> Self {
        Perturbation {
            config: config.clone(),
            ou_decay: (-dt_s / config.ou_time_constant_s).exp(),
            ou_state: [0.0; 6],
            ou_rng: stream(0, STREAM_OU),
            gain: [1.0; 6],
            bias: [0.0; 6],
            pending: VecDeque::new(),
            image_rng: stream(0, STREAM_IMAGE),
            seen_intrinsics: *intrinsics,
        }
    }

    /// Draw the episode's perturbations from `seed`. `limits` are the six
    /// actuator limits; `intrinsics` the true camera.
    pub(crate) fn reset(&mut self, seed: u64, limits: [f64; 6], intrinsics: &Intrinsics) {
        let c = &self.config;
        self.pending.clear();
        self.ou_rng = stream(seed, STREAM_OU);
        self.ou_state = [0.0; 6];
        if c.ou_sigma > 0.0 {
            // Start in the stationary distribution: no transient at reset.
            for x in self.ou_state.iter_mut() {
                *x = c.ou_sigma * normal(&mut self.ou_rng);
            }
        }
        self.gain = [1.0; 6];
        self.bias = [0.0; 6];
        if c.gain_std > 0.0 || c.bias_std_frac > 0.0 {
            let mut rng = stream(seed, STREAM_GAIN_BIAS);
            for k in 0..6 {
                // Both drawn whatever is on, so that one does not shift the other.
                let (zg, zb) = (normal(&mut rng), normal(&mut rng));
                self.gain[k] = 1.0 + c.gain_std * zg;
                self.bias[k] = c.bias_std_frac * limits[k] * zb;
            }
        }
        self.image_rng = stream(seed, STREAM_IMAGE);
        self.seen_intrinsics = *intrinsics;
        if c.calibration_error > 0.0 {
            let mut rng = stream(seed, STREAM_CALIBRATION);
            let mut off = |v: f64| {
                let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
                v * (1.0 + sign * c.calibration_error)
            };
            let k = intrinsics;
            self.seen_intrinsics = Intrinsics {
                fx: off(k.fx),
                fy: off(k.fy),
                cx: off(k.cx),
                cy: off(k.cy),
                ..*k
            };
        }
    }

    /// What the actuator flies for the (limited) command `limited`: delayed,
    /// with its gain and bias errors and the correlated noise. Without those
    /// perturbations, `limited` itself.
    pub(crate) fn actuate(&mut self, limited: Twist) -> Twist {
        let c = &self.config;
        let mut flown = limited;
        if c.latency_steps > 0 {
            self.pending.push_back(limited);
            flown = if self.pending.len() > c.latency_steps {
                self.pending.pop_front().unwrap_or(Twist::ZERO)
            } else {
                Twist::ZERO
            };
        }
        if c.gain_std > 0.0 || c.bias_std_frac > 0.0 {
            let mut a = flown.to_array();
            for k in 0..6 {
                a[k] = self.gain[k] * a[k] + self.bias[k];
            }
            flown = Twist::from_array(a);
        }
        if c.ou_sigma > 0.0 {
            let mut a = flown.to_array();
            let kick = c.ou_sigma * (1.0 - self.ou_decay * self.ou_decay).sqrt();
            for k in 0..6 {
                a[k] += self.ou_state[k];
                // Exact discretisation of the OU process over one period.
                self.ou_state[k] =
                    self.ou_decay * self.ou_state[k] + kick * normal(&mut self.ou_rng);
            }
            flown = Twist::from_array(a);
        }
        flown
    }

    /// True if the images the agent sees are perturbed.
    pub(crate) fn perturbs_images(&self) -> bool {
        self.config.perturbs_images()
    }

    /// The goal image as the agent sees it: with sensor noise only (the
    /// brightness and contrast change is between the goal and the current
    /// views). Call once per episode, before the first view.
    pub(crate) fn goal_image(&mut self, clean: &RgbImage) -> RgbImage {
        self.perturb_image(clean, false)
    }

    /// A current view as the agent sees it.
    pub(crate) fn view(&mut self, clean: &RgbImage) -> RgbImage {
        self.perturb_image(clean, true)
    }

    fn perturb_image(&mut self, clean: &RgbImage, photometric: bool) -> RgbImage {
        let c = &self.config;
        let (gain, offset) = if photometric {
            (c.image_contrast_gain, c.image_brightness_offset_grey)
        } else {
            (1.0, 0.0)
        };
        let lut: Vec<f64> = (0..256)
            .map(|v| MID_GREY + gain * (f64::from(v) - MID_GREY) + offset)
            .collect();
        let std = c.image_noise_std_grey;
        let rng = &mut self.image_rng;
        let rgb = clean
            .rgb
            .iter()
            .map(|&v| {
                let mut y = lut[usize::from(v)];
                if std > 0.0 {
                    y += std * normal(rng);
                }
                y.round().clamp(0.0, 255.0) as u8
            })
            .collect();
        RgbImage {
            width: clean.width,
            height: clean.height,
            rgb,
        }
    }

    /// The camera as the agent is told it is.
    pub(crate) fn seen_intrinsics(&self) -> Intrinsics {
        self.seen_intrinsics
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMITS: [f64; 6] = [1.0, 1.0, 1.0, 0.5, 0.5, 0.5];

    fn perturbation(c: &PerturbConfig, seed: u64) -> Perturbation {
        let k = Intrinsics::default();
        let mut p = Perturbation::new(c, 1.0 / 240.0, &k);
        p.reset(seed, LIMITS, &k);
        p
    }

    #[test]
    fn defaults_perturb_nothing() {
        let c = PerturbConfig::default();
        assert!(c.is_default() && !c.perturbs_images());
        c.validate().unwrap();
        let mut p = perturbation(&c, 3);
        let cmd = Twist::from_array([0.1, -0.2, 0.3, -0.4, 0.5, -0.6]);
        for _ in 0..10 {
            assert_eq!(p.actuate(cmd), cmd);
        }
        assert_eq!(p.seen_intrinsics(), Intrinsics::default());
    }

    #[test]
    fn latency_flies_zero_then_the_commands_in_order() {
        let c = PerturbConfig {
            latency_steps: 3,
            ..PerturbConfig::default()
        };
        let mut p = perturbation(&c, 0);
        let cmd = |k: usize| Twist::from_array([k as f64, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let flown: Vec<Twist> = (1..=6).map(|k| p.actuate(cmd(k))).collect();
        assert_eq!(flown[..3], [Twist::ZERO; 3]);
        assert_eq!(flown[3..], [cmd(1), cmd(2), cmd(3)]);
        // A new episode starts at rest again.
        p.reset(0, LIMITS, &Intrinsics::default());
        assert_eq!(p.actuate(cmd(9)), Twist::ZERO);
    }

    #[test]
    fn ou_noise_has_the_stationary_std_and_time_constant() {
        let c = PerturbConfig {
            ou_sigma: 0.2,
            ..PerturbConfig::default()
        };
        let dt = 1.0 / 240.0;
        let (mut sum2, mut lag, mut n) = (0.0, 0.0, 0.0);
        // Many short episodes: each starts stationary.
        for seed in 0..200 {
            let mut p = perturbation(&c, seed);
            let lag_steps = (c.ou_time_constant_s / dt) as usize;
            let xs: Vec<f64> = (0..2000)
                .map(|_| p.actuate(Twist::ZERO).to_array()[0])
                .collect();
            for t in 0..xs.len() - lag_steps {
                sum2 += xs[t] * xs[t];
                lag += xs[t] * xs[t + lag_steps];
                n += 1.0;
            }
        }
        let std = (sum2 / n).sqrt();
        assert!((std - 0.2).abs() < 0.02, "stationary std {std}");
        // One time constant apart the correlation is exp(-1).
        let rho = lag / sum2;
        assert!((rho - (-1.0f64).exp()).abs() < 0.08, "correlation {rho}");
    }

    #[test]
    fn gain_and_bias_are_drawn_once_per_episode_from_the_seed() {
        let c = PerturbConfig {
            gain_std: 0.2,
            bias_std_frac: 0.1,
            ..PerturbConfig::default()
        };
        let mut p = perturbation(&c, 5);
        let cmd = Twist::from_array([0.5; 6]);
        let first = p.actuate(cmd);
        assert_ne!(first, cmd);
        assert_eq!(p.actuate(cmd), first, "constant over the episode");
        assert_eq!(perturbation(&c, 5).actuate(cmd), first, "same seed");
        assert_ne!(perturbation(&c, 6).actuate(cmd), first, "other seed");
        // A zero command flies the bias alone, within a few std of the limit's fraction.
        let bias = perturbation(&c, 5).actuate(Twist::ZERO).to_array();
        for k in 0..6 {
            assert!(bias[k] != 0.0 && bias[k].abs() < 5.0 * 0.1 * LIMITS[k]);
        }
    }

    #[test]
    fn calibration_moves_every_intrinsic_by_the_relative_error() {
        let c = PerturbConfig {
            calibration_error: 0.1,
            ..PerturbConfig::default()
        };
        let k = Intrinsics::default();
        let seen = perturbation(&c, 1).seen_intrinsics();
        for (s, t) in [
            (seen.fx, k.fx),
            (seen.fy, k.fy),
            (seen.cx, k.cx),
            (seen.cy, k.cy),
        ] {
            assert!(((s / t - 1.0).abs() - 0.1).abs() < 1e-12, "{s} vs {t}");
        }
        assert_eq!((seen.width, seen.height), (k.width, k.height));
        let signs = |seed| {
            let s = perturbation(&c, seed).seen_intrinsics();
            [s.fx > k.fx, s.fy > k.fy, s.cx > k.cx, s.cy > k.cy]
        };
        assert!(
            (0..16).any(|seed| signs(seed) != signs(0)),
            "signs vary with the seed"
        );
    }

    #[test]
    fn image_noise_and_photometric_change() {
        let clean = RgbImage {
            width: 64,
            height: 64,
            rgb: vec![100; 64 * 64 * 3],
        };
        let c = PerturbConfig {
            image_noise_std_grey: 5.0,
            image_contrast_gain: 1.2,
            image_brightness_offset_grey: 10.0,
            ..PerturbConfig::default()
        };
        let mut p = perturbation(&c, 2);
        let mean = |img: &RgbImage| {
            img.rgb.iter().map(|&v| f64::from(v)).sum::<f64>() / img.rgb.len() as f64
        };
        let goal = p.goal_image(&clean);
        let view = p.view(&clean);
        // The goal has noise only; the view 127.5 + 1.2 (100 - 127.5) + 10 = 104.5.
        assert!((mean(&goal) - 100.0).abs() < 0.2, "{}", mean(&goal));
        assert!((mean(&view) - 104.5).abs() < 0.2, "{}", mean(&view));
        let var = view
            .rgb
            .iter()
            .map(|&v| (f64::from(v) - 104.5).powi(2))
            .sum::<f64>()
            / view.rgb.len() as f64;
        assert!((var.sqrt() - 5.0).abs() < 0.3, "noise std {}", var.sqrt());
        assert_ne!(p.view(&clean), view, "fresh noise per view");
    }

    #[test]
    fn bad_values_name_their_field() {
        let cases = [
            PerturbConfig {
                ou_sigma: f64::NAN,
                ..PerturbConfig::default()
            },
            PerturbConfig {
                ou_time_constant_s: 0.0,
                ..PerturbConfig::default()
            },
            PerturbConfig {
                gain_std: -0.1,
                ..PerturbConfig::default()
            },
            PerturbConfig {
                bias_std_frac: 2.0,
                ..PerturbConfig::default()
            },
            PerturbConfig {
                image_noise_std_grey: f64::INFINITY,
                ..PerturbConfig::default()
            },
            PerturbConfig {
                image_contrast_gain: 0.0,
                ..PerturbConfig::default()
            },
            PerturbConfig {
                image_brightness_offset_grey: 300.0,
                ..PerturbConfig::default()
            },
            PerturbConfig {
                calibration_error: 0.95,
                ..PerturbConfig::default()
            },
        ];
        let fields = [
            "perturb.ou_sigma",
            "perturb.ou_time_constant_s",
            "perturb.gain_std",
            "perturb.bias_std_frac",
            "perturb.image_noise_std_grey",
            "perturb.image_contrast_gain",
            "perturb.image_brightness_offset_grey",
            "perturb.calibration_error",
        ];
        for (c, want) in cases.iter().zip(fields) {
            match c.validate() {
                Err(EnvError::Config { field, .. }) => assert_eq!(field, want),
                other => panic!("{want}: {other:?}"),
            }
        }
    }
}

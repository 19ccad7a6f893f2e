//! The perturbation models of the robustness sweep and how one level of
//! each maps onto the environment's configuration.

use crate::config::ExperimentConfig;
use crate::error::CliError;

/// The bias standard deviation of `gain-bias` per unit of level, as a
/// fraction of the actuator limit: level 0.2 draws gains of relative std 0.2
/// and biases of std 0.02 m/s and 0.02 rad/s (at the 1 m/s, 1 rad/s limits).
pub const BIAS_FRAC_PER_LEVEL: f64 = 0.1;
/// The contrast gain of `image` per unit of level: level 10 scales the
/// current views' contrast by 1.1 about mid-grey.
pub const CONTRAST_PER_LEVEL: f64 = 0.01;
/// The brightness offset of `image` per unit of level, grey levels: level
/// 10 brightens the current views by 10.
pub const BRIGHTNESS_GREY_PER_LEVEL: f64 = 1.0;
/// The largest latency level accepted, control periods (a minute at 240 Hz).
const MAX_LATENCY_STEPS: f64 = 14_400.0;
/// The flow and depth every agent perceives with under `image`: exact flow
/// and depth come from the renderer and would not see the images.
pub const IMAGE_PIPELINE: (&str, &str) = ("dis", "flow-depth");

/// A perturbation model of the sweep; a level of it is one number.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Model {
    /// i.i.d. Gaussian actuation noise; level: its std (m/s, rad/s).
    Iid,
    /// Ornstein-Uhlenbeck actuation noise; level: its stationary std.
    Ou,
    /// Per-episode gain and bias errors; level: the gains' relative std.
    GainBias,
    /// Actuation latency; level: the delay in control periods.
    Latency,
    /// Sensor noise and a brightness and contrast change; level: the noise
    /// std in grey levels.
    Image,
    /// Miscalibrated intrinsics; level: their relative error.
    Calibration,
}

impl Model {
    /// Every model, in the order of the tables.
    pub const ALL: [Model; 6] = [
        Model::Iid,
        Model::Ou,
        Model::GainBias,
        Model::Latency,
        Model::Image,
        Model::Calibration,
    ];

    /// The name on the command line and in directory names.
    pub fn name(self) -> &'static str {
        match self {
            Model::Iid => "iid",
            Model::Ou => "ou",
            Model::GainBias => "gain-bias",
            Model::Latency => "latency",
            Model::Image => "image",
            Model::Calibration => "calibration",
        }
    }

    /// The model named `name`.
    pub fn parse(name: &str) -> Result<Model, CliError> {
        Model::ALL
            .into_iter()
            .find(|m| m.name() == name)
            .ok_or_else(|| {
                let known: Vec<&str> = Model::ALL.iter().map(|m| m.name()).collect();
                CliError::Usage(format!(
                    "--model: unknown model `{name}`; expected one of {}",
                    known.join(", ")
                ))
            })
    }

    /// What a level of the model measures, for tables and axes.
    pub fn level_meaning(self) -> &'static str {
        match self {
            Model::Iid => "noise std per step, m/s and rad/s",
            Model::Ou => "stationary std, m/s and rad/s",
            Model::GainBias => "relative std of the gains",
            Model::Latency => "delay, control periods",
            Model::Image => "noise std, grey levels",
            Model::Calibration => "relative error of fx, fy, cx, cy",
        }
    }

    /// The level's axis label in the figure, short enough for a panel a
    /// third of a paper's text wide.
    pub fn axis_label(self) -> &'static str {
        match self {
            Model::Iid => "std per step (m/s, rad/s)",
            Model::Ou => "stationary std (m/s, rad/s)",
            Model::GainBias => "gain std (relative)",
            Model::Latency => "delay (control periods)",
            Model::Image => "noise std (grey levels)",
            Model::Calibration => "intrinsics error (relative)",
        }
    }

    /// The flow and depth the agents perceive with under this model, if the
    /// model imposes them.
    pub fn pipeline(self) -> Option<(&'static str, &'static str)> {
        (self == Model::Image).then_some(IMAGE_PIPELINE)
    }

    /// The cell directory name of `level`: `<model>-<level>`.
    pub fn cell_name(self, level: f64) -> String {
        format!("{}-{level}", self.name())
    }

    /// The model and level of a cell directory name, if it is one.
    pub fn parse_cell_name(dir: &str) -> Option<(Model, f64)> {
        Model::ALL.into_iter().find_map(|m| {
            let level = dir.strip_prefix(m.name())?.strip_prefix('-')?;
            let level: f64 = level.parse().ok()?;
            level.is_finite().then_some((m, level))
        })
    }

    /// Set this model's perturbation to `level` in `c`'s environment (and,
    /// for `image`, its pipeline), leaving every other setting as it is.
    /// Level 0 sets every field the model touches to its default, so the
    /// episode is the unperturbed one. Errors name the model and the level.
    pub fn apply(self, level: f64, c: &mut ExperimentConfig) -> Result<(), CliError> {
        let bad = |why: String| {
            CliError::Usage(format!("--levels: `{}` level {level}: {why}", self.name()))
        };
        if !(level.is_finite() && level >= 0.0) {
            return Err(bad("a level must be finite and >= 0".into()));
        }
        let p = &mut c.env.perturb;
        match self {
            Model::Iid => c.env.noise_sigma = level,
            Model::Ou => p.ou_sigma = level,
            Model::GainBias => {
                p.gain_std = level;
                p.bias_std_frac = BIAS_FRAC_PER_LEVEL * level;
            }
            Model::Latency => {
                if level.fract() != 0.0 || level > MAX_LATENCY_STEPS {
                    return Err(bad(format!(
                        "a latency is a whole number of control periods, at most {MAX_LATENCY_STEPS}"
                    )));
                }
                p.latency_steps = level as usize;
            }
            Model::Image => {
                p.image_noise_std_grey = level;
                p.image_contrast_gain = 1.0 + CONTRAST_PER_LEVEL * level;
                p.image_brightness_offset_grey = BRIGHTNESS_GREY_PER_LEVEL * level;
                let (flow, depth) = IMAGE_PIPELINE;
                c.flow = flow.into();
                c.depth = depth.into();
            }
            Model::Calibration => p.calibration_error = level,
        }
        c.env.validate().map_err(|e| bad(e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_cell_directories_round_trip() {
        for m in Model::ALL {
            assert_eq!(Model::parse(m.name()).unwrap(), m);
            for level in [0.0, 0.05, 1.0, 12.0] {
                assert_eq!(
                    Model::parse_cell_name(&m.cell_name(level)),
                    Some((m, level))
                );
            }
        }
        assert_eq!(Model::GainBias.cell_name(0.2), "gain-bias-0.2");
        assert_eq!(Model::parse_cell_name("seed-0"), None);
        assert_eq!(Model::parse_cell_name("ou-x"), None);
        let e = Model::parse("gaussian").unwrap_err().to_string();
        assert!(e.contains("`gaussian`") && e.contains("gain-bias"), "{e}");
    }

    #[test]
    fn level_zero_is_the_default_configuration() {
        for m in Model::ALL {
            let mut c = ExperimentConfig::default();
            m.apply(0.0, &mut c).unwrap();
            assert_eq!(c.env, ExperimentConfig::default().env, "{}", m.name());
        }
    }

    #[test]
    fn levels_map_onto_the_documented_fields() {
        let mut c = ExperimentConfig::default();
        Model::GainBias.apply(0.2, &mut c).unwrap();
        assert_eq!(c.env.perturb.gain_std, 0.2);
        assert!((c.env.perturb.bias_std_frac - 0.02).abs() < 1e-15);
        let mut c = ExperimentConfig::default();
        Model::Image.apply(10.0, &mut c).unwrap();
        let p = &c.env.perturb;
        assert_eq!(
            (p.image_noise_std_grey, p.image_brightness_offset_grey),
            (10.0, 10.0)
        );
        assert!((p.image_contrast_gain - 1.1).abs() < 1e-12);
        assert_eq!((c.flow.as_str(), c.depth.as_str()), IMAGE_PIPELINE);
        let mut c = ExperimentConfig::default();
        Model::Latency.apply(12.0, &mut c).unwrap();
        assert_eq!(c.env.perturb.latency_steps, 12);
    }

    #[test]
    fn bad_levels_are_clear_errors() {
        let cases: [(Model, f64, &str); 6] = [
            (Model::Iid, -0.1, "finite and >= 0"),
            (Model::Ou, f64::NAN, "finite and >= 0"),
            (Model::Latency, 1.5, "whole number"),
            (Model::Calibration, 0.95, "perturb.calibration_error"),
            (Model::GainBias, 2.0, "perturb.gain_std"),
            (Model::Image, 300.0, "perturb.image_noise_std_grey"),
        ];
        for (m, level, want) in cases {
            let e = m
                .apply(level, &mut ExperimentConfig::default())
                .unwrap_err()
                .to_string();
            assert!(e.contains(want) && e.contains(m.name()), "{e}");
        }
    }
}

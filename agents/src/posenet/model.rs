//! The pose-regression CNN: five strided 3x3/5x5 convolutions with group
//! normalisation and ReLU, then two fully connected layers.
//!
//! The network is odd in the odd input channels `d` (the difference and its
//! gradient products, see [`super`]) by construction, `m` being the even ones:
//! `f(d, m) = h(d, m) - h(-d, m)` for the trunk `h`, so swapping current and
//! goal negates the predicted twist exactly and identical images predict
//! exactly zero (the servo's fixed point is the goal, whatever the scene).
//! Both halves run as one batch of `2n`.
//!
//! Group normalisation instead of batch normalisation: training batches are
//! small, and the network behaves the same in training and inference (no
//! running statistics to switch).
//!
//! Shapes for the 128x96 input: 11x96x128 -> 16x48x64 -> 32x24x32 -> 64x12x16
//! -> 96x6x8 -> 128x3x4 -> 1536 -> 256 -> 6 (about 0.59 M parameters, 2.3 MB
//! in f32). The spatial map is flattened rather than pooled: where things are
//! in the image is what carries the pose.

use std::path::Path;

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{GroupNorm, GroupNormConfig, Linear, LinearConfig, PaddingConfig2d};
use burn::store::ModuleRecord;
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};

use super::{
    EVEN_CHANNELS, INPUT_CHANNELS, INPUT_HEIGHT, INPUT_WIDTH, ODD_CHANNELS, OUTPUT_LEN,
    PoseNetError,
};

/// Output channels of each convolution.
const CONV_CHANNELS: [usize; 5] = [16, 32, 64, 96, 128];
/// Kernel size of each convolution (the first sees the raw image: larger).
const CONV_KERNELS: [usize; 5] = [5, 3, 3, 3, 3];
/// Every convolution halves the resolution.
const CONV_STRIDE: usize = 2;
/// Channels per group in the group normalisation.
const CHANNELS_PER_GROUP: usize = 8;
/// Width of the hidden fully connected layer.
const HIDDEN: usize = 256;

/// One strided convolution, group norm and ReLU.
#[derive(Module, Debug)]
pub struct ConvBlock {
    conv: Conv2d,
    norm: GroupNorm,
}

impl ConvBlock {
    fn new(input: usize, output: usize, kernel: usize, device: &Device) -> Self {
        ConvBlock {
            conv: Conv2dConfig::new([input, output], [kernel, kernel])
                .with_stride([CONV_STRIDE, CONV_STRIDE])
                .with_padding(PaddingConfig2d::Explicit(
                    kernel / 2,
                    kernel / 2,
                    kernel / 2,
                    kernel / 2,
                ))
                .init(device),
            norm: GroupNormConfig::new((output / CHANNELS_PER_GROUP).max(1), output).init(device),
        }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        relu(self.norm.forward(self.conv.forward(x)))
    }
}

/// The pose-regression network (see the module docs for the shapes).
#[derive(Module, Debug)]
pub struct PoseNet {
    blocks: Vec<ConvBlock>,
    hidden: Linear,
    output: Linear,
}

/// Spatial size after one stride-2 convolution with "same" padding.
const fn halve(n: usize) -> usize {
    n.div_ceil(2)
}

/// Values in the flattened feature map after the convolutions.
pub const FEATURES: usize = {
    let mut w = INPUT_WIDTH;
    let mut h = INPUT_HEIGHT;
    let mut i = 0;
    while i < CONV_CHANNELS.len() {
        w = halve(w);
        h = halve(h);
        i += 1;
    }
    w * h * CONV_CHANNELS[CONV_CHANNELS.len() - 1]
};

impl PoseNet {
    /// A freshly initialised network on `device`. Call `device.seed(s)` first
    /// for reproducible weights.
    pub fn new(device: &Device) -> Self {
        let mut blocks = Vec::with_capacity(CONV_CHANNELS.len());
        let mut input = INPUT_CHANNELS;
        for (&output, &kernel) in CONV_CHANNELS.iter().zip(CONV_KERNELS.iter()) {
            blocks.push(ConvBlock::new(input, output, kernel, device));
            input = output;
        }
        PoseNet {
            blocks,
            hidden: LinearConfig::new(FEATURES, HIDDEN).init(device),
            output: LinearConfig::new(HIDDEN, OUTPUT_LEN).init(device),
        }
    }

    /// `[n, 11, H, W]` pair inputs (odd channels first) to `[n, 6]`
    /// normalised twists, odd in the odd channels (module docs).
    pub fn forward(&self, input: Tensor<4>) -> Tensor<2> {
        let n = input.dims()[0];
        let diff = input.clone().narrow(1, 0, ODD_CHANNELS);
        let mean = input.clone().narrow(1, ODD_CHANNELS, EVEN_CHANNELS);
        let swapped = Tensor::cat(vec![diff.neg(), mean], 1);
        let y = self.trunk(Tensor::cat(vec![input, swapped], 0));
        y.clone().narrow(0, 0, n) - y.narrow(0, n, n)
    }

    /// The unconstrained network `h`.
    fn trunk(&self, input: Tensor<4>) -> Tensor<2> {
        let mut x = input;
        for b in &self.blocks {
            x = b.forward(x);
        }
        let n = x.dims()[0];
        let flat: Tensor<2> = x.reshape([n, FEATURES]);
        self.output.forward(relu(self.hidden.forward(flat)))
    }

    /// Load weights saved with [`PoseNet::save`] (burnpack format) onto `device`.
    pub fn load(path: &Path, device: &Device) -> Result<Self, PoseNetError> {
        let err = |message: String| PoseNetError::Weights {
            path: path.display().to_string(),
            message,
        };
        if !path.is_file() {
            return Err(err("no such file".into()));
        }
        let record = ModuleRecord::load(path).map_err(|e| err(e.to_string()))?;
        PoseNet::new(device)
            .try_load_record(record)
            .map_err(|e| err(e.to_string()))
    }

    /// Save the weights (burnpack format).
    pub fn save(&self, path: &Path) -> Result<(), PoseNetError> {
        self.clone()
            .into_record()
            .save(path)
            .map_err(|e| PoseNetError::Weights {
                path: path.display().to_string(),
                message: e.to_string(),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::posenet::cpu_device;
    use burn::tensor::Distribution;

    #[test]
    fn forward_has_the_documented_shapes() {
        let device = cpu_device();
        device.seed(1);
        let net = PoseNet::new(&device);
        let x = Tensor::<4>::random(
            [2, INPUT_CHANNELS, INPUT_HEIGHT, INPUT_WIDTH],
            Distribution::Normal(0.0, 1.0),
            &device,
        );
        let y = net.forward(x);
        assert_eq!(y.dims(), [2, OUTPUT_LEN]);
        assert_eq!(FEATURES, 128 * 3 * 4);
        let params = net.num_params();
        assert!(
            params * 4 < 10_000_000,
            "{params} parameters exceed 10 MB in f32"
        );
    }

    #[test]
    fn the_output_is_odd_in_the_difference_channels() {
        let device = cpu_device();
        device.seed(4);
        let net = PoseNet::new(&device);
        let x = Tensor::<4>::random(
            [2, INPUT_CHANNELS, INPUT_HEIGHT, INPUT_WIDTH],
            Distribution::Normal(0.0, 1.0),
            &device,
        );
        let (odd, even) = (ODD_CHANNELS, EVEN_CHANNELS);
        let flipped = Tensor::cat(
            vec![
                x.clone().narrow(1, 0, odd).neg(),
                x.clone().narrow(1, odd, even),
            ],
            1,
        );
        let a = net
            .forward(x.clone())
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let b = net
            .forward(flipped)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert!(
            a.iter().zip(&b).all(|(p, q)| (p + q).abs() < 1e-4),
            "{a:?} {b:?}"
        );
        let zero_diff = Tensor::cat(
            vec![
                x.clone().narrow(1, 0, odd).zeros_like(),
                x.narrow(1, odd, even),
            ],
            1,
        );
        let z = net
            .forward(zero_diff)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert!(z.iter().all(|v| v.abs() < 1e-6), "{z:?}");
    }

    #[test]
    fn save_then_load_gives_the_same_outputs() {
        let device = cpu_device();
        device.seed(2);
        let net = PoseNet::new(&device);
        let dir = std::env::temp_dir().join(format!("posenet-roundtrip-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("model.bpk");
        net.save(&path).unwrap();
        device.seed(3);
        let loaded = PoseNet::load(&path, &device).unwrap();
        let x = Tensor::<4>::random(
            [1, INPUT_CHANNELS, INPUT_HEIGHT, INPUT_WIDTH],
            Distribution::Normal(0.0, 1.0),
            &device,
        );
        let a = net
            .forward(x.clone())
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let b = loaded.forward(x).into_data().try_to_vec::<f32>().unwrap();
        assert_eq!(a, b);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn missing_or_corrupt_weights_are_errors() {
        let device = cpu_device();
        let dir = std::env::temp_dir().join(format!("posenet-corrupt-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        assert!(PoseNet::load(&dir.join("absent.bpk"), &device).is_err());
        let bad = dir.join("bad.bpk");
        std::fs::write(&bad, b"not a burnpack file").unwrap();
        assert!(PoseNet::load(&bad, &device).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }
}

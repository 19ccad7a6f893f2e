//! Supervised training of [`PoseNet`] with Adam on the CPU, within a wall-time
//! budget, and its evaluation on held-out pairs.

use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Tensor, TensorData};
use nalgebra::Isometry3;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};

use super::data::{Pair, PairData};
use super::{
    OUTPUT_LEN, PoseNet, PoseNetError, batch_tensor, cpu_device, decode_pose, push_pair_input,
};

/// Validation pairs evaluated at each checkpoint of the curve (all of them at the end).
const CURVE_VALIDATION_PAIRS: usize = 192;
/// Pairs per evaluation batch (inference only).
const EVAL_BATCH: usize = 32;
/// Smoothing of the running training loss shown in the curve.
const TRAIN_LOSS_EMA: f64 = 0.05;
/// Pairs whose true translation is below this count as near the goal.
pub const NEAR_GOAL_TRANSLATION_M: f64 = 0.2;

/// Training hyper-parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Wall-time budget of the optimisation loop, seconds.
    pub budget_s: f64,
    pub batch: usize,
    /// Adam learning rate at the start...
    pub learning_rate: f64,
    /// ...decaying exponentially in wall time to this at the end of the budget.
    pub final_learning_rate: f64,
    /// Seconds between validation checkpoints of the loss curve.
    pub eval_every_s: f64,
    /// Randomly swap current and goal (the target becomes the inverse pose).
    pub swap_augmentation: bool,
    /// Stop after this many iterations even if time remains (0: no limit).
    pub max_iterations: usize,
    pub seed: u64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            budget_s: 20.0 * 60.0,
            batch: 16,
            learning_rate: 1e-3,
            final_learning_rate: 5e-5,
            eval_every_s: 30.0,
            swap_augmentation: true,
            max_iterations: 0,
            seed: 0,
        }
    }
}

/// One point of the loss curves.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    pub iteration: usize,
    pub elapsed_s: f64,
    /// Smoothed training loss (normalised MSE).
    pub train_loss: f64,
    /// Validation loss on a fixed subset (normalised MSE).
    pub val_loss: f64,
}

/// Errors of predicted relative poses against the truth.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseErrors {
    pub pairs: usize,
    /// Normalised MSE (the training loss).
    pub loss: f64,
    pub mean_translation_error_m: f64,
    pub median_translation_error_m: f64,
    pub mean_rotation_error_deg: f64,
    pub median_rotation_error_deg: f64,
    /// Mean true translation of the pairs (the error of predicting identity).
    pub mean_true_translation_m: f64,
    pub mean_true_rotation_deg: f64,
}

/// What a training run did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainReport {
    pub iterations: usize,
    pub samples_seen: usize,
    pub train_seconds: f64,
    pub curve: Vec<CurvePoint>,
    pub final_train_loss: f64,
    pub validation: PoseErrors,
    /// Validation pairs whose true translation is below [`NEAR_GOAL_TRANSLATION_M`].
    pub validation_near_goal: PoseErrors,
}

/// Fill a batch of inputs and targets for `pairs`.
fn assemble(data: &PairData, pairs: &[(Pair, bool)]) -> (Vec<f32>, Vec<f32>) {
    let mut inputs = Vec::with_capacity(pairs.len() * 2 * super::IMAGE_LEN);
    let mut targets = Vec::with_capacity(pairs.len() * OUTPUT_LEN);
    for &(p, swap) in pairs {
        let Some((a, b, rel)) = data.pair(p) else {
            continue;
        };
        let (cur, goal, rel) = if swap {
            (b, a, rel.inverse())
        } else {
            (a, b, rel)
        };
        push_pair_input(cur, goal, &mut inputs);
        targets.extend_from_slice(&super::encode_pose(&rel));
    }
    (inputs, targets)
}

fn mse(pred: Tensor<2>, target: Tensor<2>) -> Tensor<1> {
    let d = pred - target;
    (d.clone() * d).mean()
}

/// Predicted normalised outputs for `pairs` (inference, no gradients).
pub fn predict_pairs(
    model: &PoseNet,
    data: &PairData,
    pairs: &[Pair],
    device: &Device,
) -> Result<Vec<[f32; OUTPUT_LEN]>, PoseNetError> {
    let mut out = Vec::with_capacity(pairs.len());
    for chunk in pairs.chunks(EVAL_BATCH) {
        let tagged: Vec<(Pair, bool)> = chunk.iter().map(|&p| (p, false)).collect();
        let (inputs, _) = assemble(data, &tagged);
        let n = inputs.len() / (2 * super::IMAGE_LEN);
        let y = model.forward(batch_tensor(inputs, n, device));
        let values = y
            .try_into_data()
            .map_err(|e| PoseNetError::Training(format!("reading predictions: {e:?}")))?
            .try_to_vec::<f32>()
            .map_err(|e| PoseNetError::Training(format!("reading predictions: {e:?}")))?;
        for v in values.chunks_exact(OUTPUT_LEN) {
            let mut a = [0.0f32; OUTPUT_LEN];
            a.copy_from_slice(v);
            out.push(a);
        }
    }
    Ok(out)
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Pose errors of `model` on `pairs`.
pub fn evaluate(
    model: &PoseNet,
    data: &PairData,
    pairs: &[Pair],
    device: &Device,
) -> Result<PoseErrors, PoseNetError> {
    let preds = predict_pairs(model, data, pairs, device)?;
    let mut t_err = Vec::with_capacity(pairs.len());
    let mut r_err = Vec::with_capacity(pairs.len());
    let mut loss = 0.0;
    let mut true_t = 0.0;
    let mut true_r = 0.0;
    for (p, pred) in pairs.iter().zip(preds.iter()) {
        let (Some((_, _, truth)), Some(target)) = (data.pair(*p), data.target(*p)) else {
            continue;
        };
        let est: Isometry3<f64> = decode_pose(pred);
        t_err.push((est.translation.vector - truth.translation.vector).norm());
        r_err.push(est.rotation.angle_to(&truth.rotation).to_degrees());
        loss += pred
            .iter()
            .zip(target.iter())
            .map(|(a, b)| f64::from(a - b).powi(2))
            .sum::<f64>()
            / OUTPUT_LEN as f64;
        true_t += truth.translation.vector.norm();
        true_r += truth.rotation.angle().to_degrees();
    }
    let n = t_err.len().max(1) as f64;
    Ok(PoseErrors {
        pairs: t_err.len(),
        loss: loss / n,
        mean_translation_error_m: t_err.iter().sum::<f64>() / n,
        median_translation_error_m: median(&mut t_err),
        mean_rotation_error_deg: r_err.iter().sum::<f64>() / n,
        median_rotation_error_deg: median(&mut r_err),
        mean_true_translation_m: true_t / n,
        mean_true_rotation_deg: true_r / n,
    })
}

/// Train a fresh network on `train` and evaluate on `validation`.
/// `progress` receives a line at every checkpoint.
pub fn train(
    train: &PairData,
    validation: &PairData,
    config: &TrainConfig,
    progress: &mut dyn FnMut(&str),
) -> Result<(PoseNet, TrainReport), PoseNetError> {
    if config.batch == 0 || !(config.budget_s.is_finite() && config.budget_s > 0.0) {
        return Err(PoseNetError::Training(
            "batch and budget must be positive".into(),
        ));
    }
    let device = cpu_device().autodiff();
    device.seed(config.seed);
    let mut model = PoseNet::new(&device);
    let mut optim = AdamConfig::new().init();
    let mut rng = StdRng::seed_from_u64(config.seed ^ 0x7A11);
    let val_pairs_all = validation.goal_pairs();
    // A fixed, evenly spread subset for the curve.
    let stride = (val_pairs_all.len() / CURVE_VALIDATION_PAIRS).max(1);
    let val_curve: Vec<Pair> = val_pairs_all.iter().step_by(stride).copied().collect();
    let plain = cpu_device();

    let start = Instant::now();
    let mut curve = Vec::new();
    let mut ema: Option<f64> = None;
    let mut iteration = 0usize;
    let mut next_eval_s = 0.0;
    let lr_ratio = (config.final_learning_rate / config.learning_rate).max(1e-12);
    loop {
        let elapsed = start.elapsed().as_secs_f64();
        let done = elapsed >= config.budget_s
            || (config.max_iterations > 0 && iteration >= config.max_iterations);
        if elapsed >= next_eval_s || done {
            let val_loss = if val_curve.is_empty() {
                f64::NAN
            } else {
                evaluate(&model.valid(), validation, &val_curve, &plain)?.loss
            };
            let train_loss = ema.unwrap_or(f64::NAN);
            curve.push(CurvePoint {
                iteration,
                elapsed_s: elapsed,
                train_loss,
                val_loss,
            });
            progress(&format!(
                "[{:6.0} s] iter {iteration:6}  train {train_loss:.4}  val {val_loss:.4}  lr {:.2e}",
                elapsed,
                config.learning_rate * lr_ratio.powf((elapsed / config.budget_s).min(1.0))
            ));
            next_eval_s = elapsed + config.eval_every_s;
        }
        if done {
            break;
        }
        let batch: Vec<(Pair, bool)> = (0..config.batch)
            .filter_map(|_| {
                train
                    .sample(&mut rng)
                    .map(|p| (p, config.swap_augmentation && rng.random_bool(0.5)))
            })
            .collect();
        if batch.is_empty() {
            return Err(PoseNetError::Training("no cluster has two views".into()));
        }
        let (inputs, targets) = assemble(train, &batch);
        let n = targets.len() / OUTPUT_LEN;
        let x = batch_tensor(inputs, n, &device);
        let y = Tensor::<2>::from_data(TensorData::new(targets, [n, OUTPUT_LEN]), &device);
        let loss = mse(model.forward(x), y);
        let value: f64 = loss
            .clone()
            .try_into_scalar::<f32>()
            .map(f64::from)
            .map_err(|e| PoseNetError::Training(format!("reading the loss: {e:?}")))?;
        if !value.is_finite() {
            return Err(PoseNetError::Training(format!(
                "non-finite loss at iteration {iteration}"
            )));
        }
        ema = Some(match ema {
            None => value,
            Some(e) => e + TRAIN_LOSS_EMA * (value - e),
        });
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        let lr = config.learning_rate * lr_ratio.powf((elapsed / config.budget_s).min(1.0));
        model = optim.step(lr, model, grads);
        iteration += 1;
    }
    let train_seconds = start.elapsed().as_secs_f64();
    let inference = model.valid();
    let validation_errors = evaluate(&inference, validation, &val_pairs_all, &plain)?;
    let near: Vec<Pair> = val_pairs_all
        .iter()
        .copied()
        .filter(|p| {
            validation
                .pair(*p)
                .is_some_and(|(_, _, rel)| rel.translation.vector.norm() < NEAR_GOAL_TRANSLATION_M)
        })
        .collect();
    let near_errors = evaluate(&inference, validation, &near, &plain)?;
    let report = TrainReport {
        iterations: iteration,
        samples_seen: iteration * config.batch,
        train_seconds,
        final_train_loss: ema.unwrap_or(f64::NAN),
        curve,
        validation: validation_errors,
        validation_near_goal: near_errors,
    };
    Ok((inference, report))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::posenet::data::synthetic_clusters;

    #[test]
    fn a_short_run_on_synthetic_data_reduces_the_loss() {
        let data = synthetic_clusters(3, 6, 11);
        let config = TrainConfig {
            budget_s: 600.0,
            max_iterations: 40,
            batch: 8,
            learning_rate: 1e-3,
            final_learning_rate: 1e-3,
            eval_every_s: 1e9,
            swap_augmentation: true,
            seed: 5,
        };
        let pairs = data.goal_pairs();
        let device = cpu_device();
        device.seed(5);
        let before = evaluate(&PoseNet::new(&device), &data, &pairs, &device).unwrap();
        let (model, report) = train(&data, &data, &config, &mut |_| {}).unwrap();
        let after = evaluate(&model, &data, &pairs, &device).unwrap();
        assert_eq!(report.iterations, 40);
        assert!(
            after.loss < 0.5 * before.loss,
            "loss {} -> {}",
            before.loss,
            after.loss
        );
    }
}

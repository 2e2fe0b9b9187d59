//! The networks of the NGU baseline (Badia et al. 2020, "Never Give Up", arXiv 2002.06038):
//! what `--method ngu` trains beside the policy and broadcasts with it.
//!
//! - **Embedding** f(x) ∈ R^32 of the observation stack: a conv block like the policy's, but
//!   narrower (16, 16, 32, 32 channels; it runs as the same fused op on the CPU), and a linear
//!   layer from its 288 values to 32, with no activation. It is trained by inverse dynamics
//!   only: an MLP over `[f(x_t), f(x_{t+1})]` (64 → 128, ReLU, → 3 logits) predicts the action
//!   taken between them.
//! - **RND** (Burda et al. 2018): a fixed, random target network and a trained predictor of the
//!   same trunk, on the newest frame of the stack (its 4 planes R, G, B, D, as RND's networks
//!   take the last frame only), normalised per pixel by the running mean and standard deviation
//!   of the frames the learner has trained on and clipped to ±5. The trunk is three 3×3
//!   stride-2 convs (4 → 16 → 32 → 32 channels, 42 → 21 → 11 → 6) with leaky ReLUs; the target
//!   maps its 1,152 values linearly to 64, the predictor through a hidden layer of 128 (the
//!   predictor is the deeper one, as in RND).
//!
//! Every layer starts from PyTorch's default initialisation, as the policy's do, drawn from a
//! stream of its own (the policy of a seed is the same with and without NGU). The flat weights
//! of [`Ngu::export_flat`] are the trained parameters, then the target's and the
//! normalisation's (which only the learner changes).

use candle_core::{DType, Device, Module, Result, Tensor};
use candle_nn::{Init, Linear};
use proto::{FRAME_BYTES, FRAME_CHANNELS, NUM_ACTIONS, OBS_HEIGHT, OBS_WIDTH, STACK_BYTES};
use proto::{PLANE_BYTES, STACK_CHANNELS};

use crate::conv::{ConvLayer, conv_block};
use crate::init::SeededInit;
use crate::policy::Registry;

/// Width of the embedding f(x).
pub const EMBEDDING: usize = 32;
/// Output channels of the embedding's four conv layers.
pub const EMBED_CHANNELS: [usize; 4] = [16, 16, 32, 32];
/// Hidden width of the inverse-dynamics MLP.
pub const INVERSE_HIDDEN: usize = 128;
/// Output channels of the RND trunk's three conv layers.
pub const RND_CHANNELS: [usize; 3] = [16, 32, 32];
/// Width of the RND networks' output.
pub const RND_OUT: usize = 64;
/// Hidden width of the RND predictor's head.
pub const RND_HIDDEN: usize = 128;
/// Normalised frame values are clipped to ±this (RND's 5).
pub const OBS_CLIP: f64 = 5.0;
/// Slope of the RND trunk's leaky ReLUs (PyTorch's default).
const LEAKY_SLOPE: f64 = 0.01;
/// Added to the variance before its square root, so a pixel that never changes divides by
/// 1e-4, not 0.
const VAR_EPS: f64 = 1e-8;
/// Values in one frame (`[4, 42, 42]`).
pub const FRAME_VALUES: usize = FRAME_BYTES;

/// The first value of the stream the NGU networks are drawn from, apart from the policy's.
const STREAM: u64 = 0x4e47_5500_0000_0000;

/// An RND network: the conv trunk and its head.
#[derive(Debug, Clone)]
struct Rnd {
    convs: Vec<(Tensor, Tensor)>,
    head: Vec<Linear>,
}

impl Rnd {
    fn new(reg: &mut Registry, prefix: &str, hidden: Option<usize>) -> Result<Rnd> {
        let mut convs = Vec::new();
        let mut c_in = FRAME_CHANNELS;
        for (i, &c_out) in RND_CHANNELS.iter().enumerate() {
            let name = format!("{prefix}.conv{}", i + 1);
            let init = Registry::fan_in(c_in * 9);
            let w = reg.get(&name, "weight", &[c_out, c_in, 3, 3], init)?;
            let b = reg.get(&name, "bias", &[c_out], init)?;
            convs.push((w, b));
            c_in = c_out;
        }
        let flat = rnd_flat();
        let head = match hidden {
            None => vec![reg.linear(&format!("{prefix}.out"), flat, RND_OUT)?],
            Some(h) => vec![
                reg.linear(&format!("{prefix}.hidden"), flat, h)?,
                reg.linear(&format!("{prefix}.out"), h, RND_OUT)?,
            ],
        };
        Ok(Rnd { convs, head })
    }

    /// `[N, 4, 42, 42]` normalised frames → `[N, 64]`.
    fn forward(&self, frames: &Tensor) -> Result<Tensor> {
        let mut x = frames.clone();
        for (w, b) in &self.convs {
            let y = x
                .conv2d(w, 1, 2, 1, 1)?
                .broadcast_add(&b.reshape((1, (), 1, 1))?)?;
            x = y.maximum(&(&y * LEAKY_SLOPE)?)?;
        }
        let mut x = x.flatten_from(1)?;
        for (i, layer) in self.head.iter().enumerate() {
            if i > 0 {
                x = x.relu()?;
            }
            x = layer.forward(&x)?;
        }
        Ok(x)
    }
}

/// Values the RND trunk's last conv layer gives (32 · 6 · 6 = 1,152).
fn rnd_flat() -> usize {
    let side = (0..RND_CHANNELS.len()).fold(OBS_HEIGHT, |s, _| (s - 1) / 2 + 1);
    RND_CHANNELS[RND_CHANNELS.len() - 1] * side * side
}

/// The embedding, the inverse-dynamics head, the RND predictor (trained) and the RND target
/// with the frame normalisation (fixed, or set by the learner).
#[derive(Debug, Clone)]
pub struct Ngu {
    convs: Vec<ConvLayer>,
    fc: Linear,
    inverse1: Linear,
    inverse2: Linear,
    predictor: Rnd,
    target: Rnd,
    obs_mean: Tensor,
    obs_std: Tensor,
    trained: Vec<(String, Tensor)>,
    fixed: Vec<(String, Tensor)>,
}

impl Ngu {
    /// The networks for run seed `seed` on `device`; `trainable`: the learner's (its trained
    /// parameters are variables), else an actor's read-only copy. The target is the same
    /// either way.
    pub fn new(seed: u64, device: &Device, trainable: bool) -> Result<Ngu> {
        let stream = seed ^ STREAM;
        let vb = if trainable {
            SeededInit::var_builder(stream, device)
        } else {
            SeededInit::inference_builder(stream, device)
        };
        let mut reg = Registry::new(vb);
        let mut convs = Vec::with_capacity(4);
        let mut c_in = STACK_CHANNELS;
        for (i, &c_out) in EMBED_CHANNELS.iter().enumerate() {
            let init = Registry::fan_in(c_in * 9);
            let weight = reg.get(
                &format!("ngu.embed.conv{}", i + 1),
                "weight",
                &[c_out, c_in, 3, 3],
                init,
            )?;
            let norm = format!("ngu.embed.norm{}", i + 1);
            let gamma = reg.get(&norm, "weight", &[c_out], Init::Const(1.0))?;
            let beta = reg.get(&norm, "bias", &[c_out], Init::Const(0.0))?;
            convs.push(ConvLayer {
                weight,
                gamma,
                beta,
            });
            c_in = c_out;
        }
        let side = (0..4).fold(OBS_HEIGHT, |s, _| (s - 1) / 2 + 1);
        let fc = reg.linear("ngu.embed.fc", EMBED_CHANNELS[3] * side * side, EMBEDDING)?;
        let inverse1 = reg.linear("ngu.inverse1", 2 * EMBEDDING, INVERSE_HIDDEN)?;
        let inverse2 = reg.linear("ngu.inverse2", INVERSE_HIDDEN, NUM_ACTIONS)?;
        let predictor = Rnd::new(&mut reg, "ngu.rnd_predictor", Some(RND_HIDDEN))?;
        let trained = std::mem::take(&mut reg.params);

        let mut fixed_reg = Registry::new(SeededInit::inference_builder(stream ^ 1, device));
        let target = Rnd::new(&mut fixed_reg, "ngu.rnd_target", None)?;
        let shape = (1, FRAME_CHANNELS, OBS_HEIGHT, OBS_WIDTH);
        let obs_mean = Tensor::zeros(shape, DType::F32, device)?;
        let obs_std = Tensor::ones(shape, DType::F32, device)?;
        let mut fixed = fixed_reg.params;
        fixed.push(("ngu.obs.mean".to_string(), obs_mean.clone()));
        fixed.push(("ngu.obs.std".to_string(), obs_std.clone()));
        Ok(Ngu {
            convs,
            fc,
            inverse1,
            inverse2,
            predictor,
            target,
            obs_mean,
            obs_std,
            trained,
            fixed,
        })
    }

    /// The trained parameters with their names, in flat-weights order.
    pub fn trained(&self) -> &[(String, Tensor)] {
        &self.trained
    }

    /// The RND target's parameters and the frame normalisation, after the trained ones.
    pub fn fixed(&self) -> &[(String, Tensor)] {
        &self.fixed
    }

    /// Number of values in the flat weights (trained and fixed).
    pub fn n_values(&self) -> usize {
        self.all().map(|(_, t)| t.elem_count()).sum()
    }

    fn all(&self) -> impl Iterator<Item = &(String, Tensor)> + Clone {
        self.trained.iter().chain(&self.fixed)
    }

    /// Trained, then fixed values, flat.
    pub fn export_flat(&self) -> Result<Vec<f32>> {
        crate::tensor_ops::export_flat(self.all().map(|(_, t)| t))
    }

    /// Overwrites every value, in place, from [`Ngu::export_flat`]'s layout.
    pub fn import_flat(&self, flat: &[f32]) -> Result<()> {
        crate::tensor_ops::import_flat(self.all().map(|(_, t)| t), flat, "NGU weights")
    }

    /// Sets the frame normalisation: per-value mean and standard deviation of the newest
    /// frames scaled to [0, 1] (`[4, 42, 42]` each, R, G, B, D planes).
    pub fn set_normalisation(&self, mean: &[f32], std: &[f32]) -> Result<()> {
        crate::tensor_ops::overwrite(&self.obs_mean, mean)?;
        crate::tensor_ops::overwrite(&self.obs_std, std)
    }

    /// f(x): `[N, 16, 42, 42]` `u8` stacks → `[N, 32]`.
    pub fn embed(&self, stacks: &Tensor) -> Result<Tensor> {
        self.fc.forward(&conv_block(stacks, &self.convs)?)
    }

    /// The inverse-dynamics logits of the action taken between embeddings `from` and `to`
    /// (`[N, 32]` each) → `[N, 3]`.
    pub fn inverse_logits(&self, from: &Tensor, to: &Tensor) -> Result<Tensor> {
        let x = Tensor::cat(&[from, to], 1)?;
        self.inverse2.forward(&self.inverse1.forward(&x)?.relu()?)
    }

    /// The newest frame of each stack, normalised and clipped: `[N, 16, 42, 42]` `u8` →
    /// `[N, 4, 42, 42]` `f32`.
    pub fn normalised_frames(&self, stacks: &Tensor) -> Result<Tensor> {
        let newest = stacks.narrow(1, STACK_CHANNELS - FRAME_CHANNELS, FRAME_CHANNELS)?;
        let x = (newest.to_dtype(DType::F32)? / 255.0)?;
        x.broadcast_sub(&self.obs_mean)?
            .broadcast_div(&self.obs_std)?
            .clamp(-OBS_CLIP, OBS_CLIP)
    }

    /// RND's error per stack, `‖predictor(x) − target(x)‖² / 64` → `[N]`; the graph runs
    /// through the predictor only.
    pub fn rnd_errors(&self, stacks: &Tensor) -> Result<Tensor> {
        let frames = self.normalised_frames(stacks)?;
        let target = self.target.forward(&frames)?.detach();
        let predicted = self.predictor.forward(&frames)?;
        (predicted - target)?.sqr()?.mean(1)
    }
}

/// The running per-value mean and variance of the newest frames the learner has seen (scaled
/// to [0, 1]), merged batch by batch (Chan et al.'s parallel algorithm, as RND's
/// `RunningMeanStd`), in f64.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameStats {
    /// Frames merged so far.
    pub count: u64,
    /// Per-value mean, `[4, 42, 42]`.
    pub mean: Vec<f64>,
    /// Per-value (population) variance, `[4, 42, 42]`.
    pub var: Vec<f64>,
}

impl Default for FrameStats {
    fn default() -> Self {
        FrameStats {
            count: 0,
            mean: vec![0.0; FRAME_VALUES],
            var: vec![1.0; FRAME_VALUES],
        }
    }
}

impl FrameStats {
    /// Merges the newest frames of `stacks` (whole stacks of [`STACK_BYTES`] each, back to
    /// back).
    pub fn update(&mut self, stacks: &[u8]) {
        assert!(
            stacks.len().is_multiple_of(STACK_BYTES),
            "whole stacks only"
        );
        let n = stacks.len() / STACK_BYTES;
        if n == 0 {
            return;
        }
        let offset = (STACK_CHANNELS - FRAME_CHANNELS) * PLANE_BYTES;
        let frame = |k: usize| &stacks[k * STACK_BYTES + offset..(k + 1) * STACK_BYTES];
        let (total, nb) = (self.count as f64 + n as f64, n as f64);
        for i in 0..FRAME_VALUES {
            let values = (0..n).map(|k| f64::from(frame(k)[i]) / 255.0);
            let batch_mean = values.clone().sum::<f64>() / nb;
            let batch_var = values.map(|v| (v - batch_mean).powi(2)).sum::<f64>() / nb;
            if self.count == 0 {
                self.mean[i] = batch_mean;
                self.var[i] = batch_var;
                continue;
            }
            let delta = batch_mean - self.mean[i];
            let m2 = self.var[i] * self.count as f64
                + batch_var * nb
                + delta * delta * self.count as f64 * nb / total;
            self.mean[i] += delta * nb / total;
            self.var[i] = m2 / total;
        }
        self.count += n as u64;
    }

    /// The mean and the standard deviation `sqrt(var + 1e-8)`, as f32, for
    /// [`Ngu::set_normalisation`].
    pub fn normalisation(&self) -> (Vec<f32>, Vec<f32>) {
        let mean = self.mean.iter().map(|&m| m as f32).collect();
        let std = self
            .var
            .iter()
            .map(|&v| (v + VAR_EPS).sqrt() as f32)
            .collect();
        (mean, std)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{max_abs_diff, random_stacks};

    fn flat(t: &Tensor) -> Vec<f32> {
        t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
    }

    /// Layer by layer: embedding convs 16·16·9 + 16·16·9 + 16·32·9 + 32·32·9 = 18,432, norms
    /// 2·(16+16+32+32) = 192, fc 288·32 + 32 = 9,248; inverse 64·128 + 128 + 128·3 + 3 = 8,707;
    /// predictor convs 4·16·9 + 16 + 16·32·9 + 32 + 32·32·9 + 32 = 14,480, head
    /// 1,152·128 + 128 + 128·64 + 64 = 155,840. Trained: 206,899. Target convs 14,480, out
    /// 1,152·64 + 64 = 73,792; normalisation 2·7,056 = 14,112. Fixed: 102,384.
    #[test]
    fn the_networks_have_the_parameters_of_their_layers() {
        let ngu = Ngu::new(1, &Device::Cpu, true).unwrap();
        let count = |p: &[(String, Tensor)]| p.iter().map(|(_, t)| t.elem_count()).sum::<usize>();
        assert_eq!(count(ngu.trained()), 206_899);
        assert_eq!(count(ngu.fixed()), 102_384);
        assert_eq!(ngu.n_values(), 206_899 + 102_384);
        assert_eq!(ngu.trained()[0].0, "ngu.embed.conv1.weight");
        assert_eq!(ngu.fixed().last().unwrap().0, "ngu.obs.std");
    }

    #[test]
    fn the_target_is_the_same_for_the_learner_and_an_actor_and_flat_weights_round_trip() {
        let learner = Ngu::new(3, &Device::Cpu, true).unwrap();
        let actor = Ngu::new(3, &Device::Cpu, false).unwrap();
        assert_eq!(
            flat(&learner.fixed()[0].1),
            flat(&actor.fixed()[0].1),
            "the target's first layer"
        );
        let other = Ngu::new(4, &Device::Cpu, false).unwrap();
        let weights = learner.export_flat().unwrap();
        assert_ne!(other.export_flat().unwrap(), weights);
        other.import_flat(&weights).unwrap();
        assert_eq!(other.export_flat().unwrap(), weights);
        assert!(other.import_flat(&weights[1..]).is_err());
    }

    /// The shapes through each network, and the embedding's fused conv block against candle's
    /// stock ops.
    #[test]
    fn the_forward_passes_have_their_shapes_and_the_fused_embedding_matches_stock_ops() {
        let ngu = Ngu::new(5, &Device::Cpu, false).unwrap();
        let stacks = random_stacks(3, 7);
        let f = ngu.embed(&stacks).unwrap();
        assert_eq!(f.dims(), [3, EMBEDDING]);
        let stock = ngu
            .fc
            .forward(&crate::conv::conv_block_stock(&stacks, &ngu.convs).unwrap())
            .unwrap();
        assert!(max_abs_diff(&flat(&f), &flat(&stock)) < 1e-4);
        let logits = ngu
            .inverse_logits(&f.narrow(0, 0, 2).unwrap(), &f.narrow(0, 1, 2).unwrap())
            .unwrap();
        assert_eq!(logits.dims(), [2, NUM_ACTIONS]);
        let errors = ngu.rnd_errors(&stacks).unwrap();
        assert_eq!(errors.dims(), [3]);
        assert!(flat(&errors).iter().all(|e| e.is_finite() && *e > 0.0));
    }

    /// The newest frame only, normalised with the set statistics and clipped at ±5: a stack
    /// whose newest frame is all 255 under mean 0.5 and std 0.1 gives (1 − 0.5) / 0.1 = 5 …
    /// and under std 0.05 gives 10, clipped to 5; its older frames do not matter.
    #[test]
    fn frames_are_the_newest_normalised_and_clipped() {
        let ngu = Ngu::new(6, &Device::Cpu, false).unwrap();
        let mut bytes = vec![0u8; STACK_BYTES];
        bytes[(STACK_CHANNELS - FRAME_CHANNELS) * PLANE_BYTES..].fill(255);
        let stacks = Tensor::from_vec(bytes, (1, 16, 42, 42), &Device::Cpu).unwrap();
        let mut std = vec![0.1f32; FRAME_VALUES];
        std[0] = 0.05;
        ngu.set_normalisation(&vec![0.5; FRAME_VALUES], &std)
            .unwrap();
        let frames = flat(&ngu.normalised_frames(&stacks).unwrap());
        assert_eq!(frames.len(), FRAME_VALUES);
        assert_eq!(frames[0], 5.0, "clipped");
        assert!(frames[1..].iter().all(|&v| (v - 5.0).abs() < 1e-5));
    }

    /// The frame statistics merged in two batches equal those of all frames at once, worked in
    /// f64 from the values: frames whose newest first value is 0, 51, 102 (then 255): mean of
    /// (0, 0.2, 0.4, 1.0) = 0.4, variance (0.16 + 0.04 + 0 + 0.36) / 4 = 0.14.
    #[test]
    fn frame_statistics_merge_batches_exactly() {
        let stack = |v: u8| {
            let mut s = vec![7u8; STACK_BYTES];
            s[(STACK_CHANNELS - FRAME_CHANNELS) * PLANE_BYTES] = v;
            s
        };
        let mut stats = FrameStats::default();
        stats.update(&[stack(0), stack(51), stack(102)].concat());
        stats.update(&stack(255));
        assert_eq!(stats.count, 4);
        assert!((stats.mean[0] - 0.4).abs() < 1e-12, "{}", stats.mean[0]);
        assert!((stats.var[0] - 0.14).abs() < 1e-12, "{}", stats.var[0]);
        // Every other value is 7 in every frame: variance 0.
        assert!((stats.mean[1] - 7.0 / 255.0).abs() < 1e-12);
        assert!(stats.var[1].abs() < 1e-15);
        let (mean, std) = stats.normalisation();
        assert!((std[0] - 0.14f32.sqrt()).abs() < 1e-6 && (mean[0] - 0.4).abs() < 1e-6);
        assert!(
            (std[1] - 1e-4).abs() < 1e-7,
            "a constant value divides by 1e-4"
        );
    }
}

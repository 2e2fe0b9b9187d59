//! The paper's policy network (SPEC §4).
//!
//! A 16×42×42 `u8` observation stack, scaled to [0, 1], goes through four 3×3 stride-2 convs
//! (32, 32, 64, 64 channels; 42 → 21 → 11 → 6 → 3), each followed by per-sample, per-channel
//! normalisation with a learned scale and shift, and ReLU; the 576 values are mapped by a linear
//! layer and ReLU to 256 features (the feature extractor, also what SupCon sees). The
//! instruction's embedding (25) goes through a linear layer and a sigmoid to a 256-wide gate
//! that multiplies the features; an LSTM cell (256) follows, then a policy head (256 → 128 → 3
//! logits) and a value head (256 → 128 → 1), each with a ReLU between its layers.
//!
//! The convolutions have no bias: a per-channel bias right before a per-channel normalisation
//! cancels exactly, so it could never learn anything.

use candle_core::{D, DType, Device, Module, Result, Tensor};
use candle_nn::{Init, Linear, VarBuilder};
use proto::{NUM_ACTIONS, OBS_HEIGHT, STACK_CHANNELS};

use crate::conv::{ConvLayer, conv_block};
use crate::lstm::LstmSequenceOp;

/// Output channels of the four conv layers.
pub const CONV_CHANNELS: [usize; 4] = [32, 32, 64, 64];

/// The shape of the network; [`ModelConfig::paper`] is SPEC §4.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ModelConfig {
    /// Instructions (targets) of the map: rows of the embedding.
    pub n_targets: usize,
    /// Output channels of each conv layer.
    pub conv_channels: [usize; 4],
    /// Width of the feature extractor's output (and of the gate).
    pub features: usize,
    /// Width of the instruction embedding.
    pub embedding: usize,
    /// Hidden size of the LSTM cell.
    pub lstm: usize,
    /// Hidden width of the policy and value heads.
    pub head_hidden: usize,
}

impl ModelConfig {
    /// SPEC §4's network for a map with `n_targets` targets.
    pub fn paper(n_targets: usize) -> ModelConfig {
        ModelConfig {
            n_targets,
            conv_channels: CONV_CHANNELS,
            features: 256,
            embedding: 25,
            lstm: 256,
            head_hidden: 128,
        }
    }

    /// Side of the last conv layer's output (42 → 21 → 11 → 6 → 3).
    pub fn conv_out_side(&self) -> usize {
        (0..4).fold(OBS_HEIGHT, |side, _| (side - 1) / 2 + 1)
    }

    /// Values entering the feature extractor's linear layer (576 for the paper's network).
    pub fn flat_features(&self) -> usize {
        let side = self.conv_out_side();
        self.conv_channels[3] * side * side
    }
}

/// The LSTM's hidden and cell state for a batch: `h` and `c` are `[B, lstm]`.
#[derive(Debug, Clone)]
pub struct LstmState {
    /// Hidden state, `[B, lstm]`.
    pub h: Tensor,
    /// Cell state, `[B, lstm]`.
    pub c: Tensor,
}

impl LstmState {
    /// The zero state an episode starts from.
    pub fn zeros(batch: usize, config: &ModelConfig, device: &Device) -> Result<LstmState> {
        let h = Tensor::zeros((batch, config.lstm), DType::F32, device)?;
        Ok(LstmState { c: h.clone(), h })
    }
}

/// What one acting step produces.
#[derive(Debug, Clone)]
pub struct StepOutput {
    /// Action logits, `[B, 3]`.
    pub logits: Tensor,
    /// State values, `[B]`.
    pub value: Tensor,
    /// The LSTM state after this step.
    pub state: LstmState,
}

/// What an episode's forward pass produces, one row per step.
#[derive(Debug, Clone)]
pub struct EpisodeOutput {
    /// Action logits, `[T, 3]`.
    pub logits: Tensor,
    /// State values, `[T]`.
    pub values: Tensor,
    /// The LSTM state after the last step.
    pub state: LstmState,
}

/// The policy network. Its parameters are listed, in a fixed order, by [`Policy::params`].
#[derive(Debug, Clone)]
pub struct Policy {
    config: ModelConfig,
    convs: Vec<ConvLayer>,
    fc: Linear,
    embedding: Tensor,
    gate: Linear,
    w_ih: Tensor,
    w_hh: Tensor,
    b_ih: Tensor,
    b_hh: Tensor,
    policy1: Linear,
    policy2: Linear,
    value1: Linear,
    value2: Linear,
    params: Vec<(String, Tensor)>,
}

/// Collects every parameter a network takes from its `VarBuilder`, in order, with its name.
pub(crate) struct Registry<'a> {
    pub(crate) vb: VarBuilder<'a>,
    pub(crate) params: Vec<(String, Tensor)>,
}

impl<'a> Registry<'a> {
    pub(crate) fn new(vb: VarBuilder<'a>) -> Registry<'a> {
        Registry {
            vb,
            params: Vec::new(),
        }
    }

    pub(crate) fn get(
        &mut self,
        prefix: &str,
        name: &str,
        shape: &[usize],
        init: Init,
    ) -> Result<Tensor> {
        let t = self
            .vb
            .pp(prefix)
            .get_with_hints(shape.to_vec(), name, init)?;
        self.params.push((format!("{prefix}.{name}"), t.clone()));
        Ok(t)
    }

    /// PyTorch's default for weights and biases of linear and conv layers:
    /// U(−1/√fan_in, 1/√fan_in).
    pub(crate) fn fan_in(fan_in: usize) -> Init {
        let bound = 1.0 / (fan_in as f64).sqrt();
        Init::Uniform {
            lo: -bound,
            up: bound,
        }
    }

    pub(crate) fn linear(&mut self, prefix: &str, inputs: usize, outputs: usize) -> Result<Linear> {
        let init = Self::fan_in(inputs);
        let w = self.get(prefix, "weight", &[outputs, inputs], init)?;
        let b = self.get(prefix, "bias", &[outputs], init)?;
        Ok(Linear::new(w, Some(b)))
    }
}

impl Policy {
    /// Builds the network from `vb` (variables named `conv1.weight`, …, `value2.bias`). A fresh
    /// network takes PyTorch's default initialisation from the hints given here; use
    /// [`crate::init::SeededInit`] for a deterministic one.
    pub fn new(config: &ModelConfig, vb: VarBuilder) -> Result<Policy> {
        let mut reg = Registry::new(vb);
        let mut convs = Vec::with_capacity(4);
        let mut in_channels = STACK_CHANNELS;
        for (i, &out_channels) in config.conv_channels.iter().enumerate() {
            let shape = [out_channels, in_channels, 3, 3];
            let weight = reg.get(
                &format!("conv{}", i + 1),
                "weight",
                &shape,
                Registry::fan_in(in_channels * 9),
            )?;
            let norm = format!("norm{}", i + 1);
            let gamma = reg.get(&norm, "weight", &[out_channels], Init::Const(1.0))?;
            let beta = reg.get(&norm, "bias", &[out_channels], Init::Const(0.0))?;
            convs.push(ConvLayer {
                weight,
                gamma,
                beta,
            });
            in_channels = out_channels;
        }
        let fc = reg.linear("fc", config.flat_features(), config.features)?;
        let embedding = reg.get(
            "embedding",
            "weight",
            &[config.n_targets, config.embedding],
            Init::Randn {
                mean: 0.0,
                stdev: 1.0,
            },
        )?;
        let gate = reg.linear("gate", config.embedding, config.features)?;
        let lstm_init = Registry::fan_in(config.lstm);
        let gates = 4 * config.lstm;
        let w_ih = reg.get("lstm", "weight_ih", &[gates, config.features], lstm_init)?;
        let w_hh = reg.get("lstm", "weight_hh", &[gates, config.lstm], lstm_init)?;
        let b_ih = reg.get("lstm", "bias_ih", &[gates], lstm_init)?;
        let b_hh = reg.get("lstm", "bias_hh", &[gates], lstm_init)?;
        let policy1 = reg.linear("policy1", config.lstm, config.head_hidden)?;
        let policy2 = reg.linear("policy2", config.head_hidden, NUM_ACTIONS)?;
        let value1 = reg.linear("value1", config.lstm, config.head_hidden)?;
        let value2 = reg.linear("value2", config.head_hidden, 1)?;
        Ok(Policy {
            config: config.clone(),
            convs,
            fc,
            embedding,
            gate,
            w_ih,
            w_hh,
            b_ih,
            b_hh,
            policy1,
            policy2,
            value1,
            value2,
            params: reg.params,
        })
    }

    /// The configuration the network was built with.
    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    /// The device its parameters live on.
    pub fn device(&self) -> &Device {
        self.fc.weight().device()
    }

    /// Every parameter with its name, in the fixed order of the flat weights: conv1.weight,
    /// norm1.weight, norm1.bias, … conv4.weight, norm4.weight, norm4.bias, fc.weight, fc.bias,
    /// embedding.weight, gate.weight, gate.bias, lstm.weight_ih, lstm.weight_hh, lstm.bias_ih,
    /// lstm.bias_hh, policy1.weight, policy1.bias, policy2.weight, policy2.bias, value1.weight,
    /// value1.bias, value2.weight, value2.bias (each row-major, PyTorch's shapes).
    pub fn params(&self) -> &[(String, Tensor)] {
        &self.params
    }

    /// Number of scalar parameters.
    pub fn n_params(&self) -> usize {
        self.params.iter().map(|(_, t)| t.elem_count()).sum()
    }

    /// All parameters as one flat vector, in [`Policy::params`] order.
    pub fn export_flat(&self) -> Result<Vec<f32>> {
        crate::tensor_ops::export_flat(self.params.iter().map(|(_, t)| t))
    }

    /// Overwrites all parameters, in place, from a flat vector in [`Policy::params`] order.
    pub fn import_flat(&self, flat: &[f32]) -> Result<()> {
        crate::tensor_ops::import_flat(self.params.iter().map(|(_, t)| t), flat, "flat weights")
    }

    /// The feature extractor: `[N, 16, 42, 42]` `u8` stacks → `[N, features]`.
    pub fn features(&self, stacks: &Tensor) -> Result<Tensor> {
        let flat = conv_block(stacks, &self.convs)?;
        self.fc.forward(&flat)?.relu()
    }

    /// The instruction gate: `[B]` `u32` instructions → `[B, features]` in (0, 1).
    fn gate(&self, instructions: &Tensor) -> Result<Tensor> {
        let e = self.embedding.index_select(instructions, 0)?;
        candle_nn::ops::sigmoid(&self.gate.forward(&e)?)
    }

    /// One LSTM step from precomputed input gates `x·W_ihᵀ + b_ih + b_hh` (`[B, 4·lstm]`).
    fn lstm_step(&self, x_gates: &Tensor, state: &LstmState) -> Result<LstmState> {
        let gates = (x_gates + state.h.matmul(&self.w_hh.t()?)?)?;
        let n = self.config.lstm;
        let i = candle_nn::ops::sigmoid(&gates.narrow(1, 0, n)?)?;
        let f = candle_nn::ops::sigmoid(&gates.narrow(1, n, n)?)?;
        let g = gates.narrow(1, 2 * n, n)?.tanh()?;
        let o = candle_nn::ops::sigmoid(&gates.narrow(1, 3 * n, n)?)?;
        let c = ((f * &state.c)? + (i * g)?)?;
        let h = (o * c.tanh()?)?;
        Ok(LstmState { h, c })
    }

    /// `x·W_ihᵀ + b_ih + b_hh` for gated features `x` (`[B, features]` → `[B, 4·lstm]`).
    fn input_gates(&self, x: &Tensor) -> Result<Tensor> {
        let bias = (&self.b_ih + &self.b_hh)?;
        x.matmul(&self.w_ih.t()?)?.broadcast_add(&bias)
    }

    /// The two heads on LSTM outputs `[B, lstm]` → logits `[B, 3]` and values `[B]`.
    fn heads(&self, h: &Tensor) -> Result<(Tensor, Tensor)> {
        let logits = self.policy2.forward(&self.policy1.forward(h)?.relu()?)?;
        let value = self.value2.forward(&self.value1.forward(h)?.relu()?)?;
        Ok((logits, value.squeeze(D::Minus1)?))
    }

    /// One acting step for a batch: `[B, 16, 42, 42]` `u8` stacks, `[B]` `u32` instructions and
    /// the LSTM state → logits `[B, 3]`, values `[B]` and the next state.
    pub fn step(
        &self,
        stacks: &Tensor,
        instructions: &Tensor,
        state: &LstmState,
    ) -> Result<StepOutput> {
        let x = (self.features(stacks)? * self.gate(instructions)?)?;
        let state = self.lstm_step(&self.input_gates(&x)?, state)?;
        let (logits, value) = self.heads(&state.h)?;
        Ok(StepOutput {
            logits,
            value,
            state,
        })
    }

    /// The forward pass of one episode for training: `[T, 16, 42, 42]` `u8` stacks played under
    /// `instruction` from `state` (batch 1). The conv stack runs once over all T stacks as a
    /// batch, the LSTM step by step; the result equals T calls of [`Policy::step`].
    pub fn episode(
        &self,
        stacks: &Tensor,
        instruction: u32,
        state: &LstmState,
    ) -> Result<EpisodeOutput> {
        self.episode_from_features(&self.features(stacks)?, instruction, state)
    }

    /// [`Policy::episode`] from the episode's features (`[T, features]`, as
    /// [`Policy::features`] gives them), so that one conv-block pass can serve several
    /// episodes and a SupCon batch.
    pub fn episode_from_features(
        &self,
        features: &Tensor,
        instruction: u32,
        state: &LstmState,
    ) -> Result<EpisodeOutput> {
        let steps = features.dim(0)?;
        let instructions = Tensor::new(&[instruction], features.device())?;
        let x = features.broadcast_mul(&self.gate(&instructions)?)?;
        let x_gates = self.input_gates(&x)?;
        let (hs, state) = if features.device().is_cpu() && steps > 0 {
            // The whole unrolled cell as one op (crate::lstm), its weight gradient one gemm.
            let n = self.config.lstm;
            let start = Tensor::cat(&[&state.h, &state.c], 0)?;
            let out = x_gates.apply_op3(&self.w_hh, &start, LstmSequenceOp::default())?;
            let last = out.narrow(0, steps - 1, 1)?;
            let state = LstmState {
                h: last.narrow(1, 0, n)?,
                c: last.narrow(1, n, n)?,
            };
            (out.narrow(1, 0, n)?, state)
        } else {
            let mut state = state.clone();
            let mut hs = Vec::with_capacity(steps);
            for t in 0..steps {
                state = self.lstm_step(&x_gates.narrow(0, t, 1)?, &state)?;
                hs.push(state.h.clone());
            }
            (Tensor::cat(&hs, 0)?, state)
        };
        let (logits, values) = self.heads(&hs)?;
        Ok(EpisodeOutput {
            logits,
            values,
            state,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{max_abs_diff, policy, random_stacks};

    /// The parameter count, layer by layer: convs 16·32·9 + 32·32·9 + 32·64·9 + 64·64·9 =
    /// 69,120; norms 2·(32+32+64+64) = 384; fc 576·256 + 256 = 147,712; embedding 4·25 = 100;
    /// gate 25·256 + 256 = 6,656; LSTM 2·1024·256 + 2·1024 = 526,336; heads 256·128 + 128 +
    /// 128·3 + 3 + 256·128 + 128 + 128 + 1 = 66,308. Sum 816,616.
    #[test]
    fn the_paper_network_has_the_parameters_of_its_layers() {
        let p = policy(1);
        assert_eq!(p.config().flat_features(), 576);
        assert_eq!(p.n_params(), 816_616);
        assert_eq!(p.params().len(), 4 * 3 + 2 + 1 + 2 + 4 + 8);
        assert_eq!(p.params()[0].0, "conv1.weight");
        assert_eq!(p.params().last().unwrap().0, "value2.bias");
    }

    #[test]
    fn the_same_seed_gives_the_same_network_and_flat_weights_round_trip() {
        let a = policy(7).export_flat().unwrap();
        assert_eq!(a, policy(7).export_flat().unwrap());
        let other = policy(8);
        assert_ne!(a, other.export_flat().unwrap());
        other.import_flat(&a).unwrap();
        assert_eq!(other.export_flat().unwrap(), a);
        assert!(other.import_flat(&a[1..]).is_err());
    }

    /// PyTorch's defaults: linear weights within ±1/√fan_in, norm scales 1, shifts 0.
    #[test]
    fn initial_values_follow_pytorch_defaults() {
        let p = policy(3);
        let get = |name: &str| {
            let (_, t) = p.params().iter().find(|(n, _)| n == name).unwrap();
            t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
        };
        let fc = get("fc.weight");
        let bound = 1.0 / 576f32.sqrt();
        assert!(fc.iter().all(|w| w.abs() <= bound));
        assert!(fc.iter().any(|w| w.abs() > 0.9 * bound));
        assert!(get("norm2.weight").iter().all(|&g| g == 1.0));
        assert!(get("norm2.bias").iter().all(|&b| b == 0.0));
    }

    /// The training forward pass (conv stack batched over T, LSTM unrolled) gives what T
    /// acting steps give.
    #[test]
    fn episode_forward_equals_step_by_step() {
        let p = policy(11);
        let steps = 6;
        let stacks = random_stacks(steps, 5);
        let device = Device::Cpu;
        let mut state = LstmState::zeros(1, p.config(), &device).unwrap();
        let episode = p.episode(&stacks, 2, &state).unwrap();
        assert_eq!(episode.logits.dims(), [steps, 3]);
        assert_eq!(episode.values.dims(), [steps]);
        let instruction = Tensor::new(&[2u32], &device).unwrap();
        let mut logits = Vec::new();
        let mut values = Vec::new();
        for t in 0..steps {
            let out = p
                .step(&stacks.narrow(0, t, 1).unwrap(), &instruction, &state)
                .unwrap();
            logits.extend(out.logits.flatten_all().unwrap().to_vec1::<f32>().unwrap());
            values.extend(out.value.to_vec1::<f32>().unwrap());
            state = out.state;
        }
        let flat = |t: &Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert!(max_abs_diff(&flat(&episode.logits), &logits) < 1e-5);
        assert!(max_abs_diff(&flat(&episode.values), &values) < 1e-5);
        assert!(max_abs_diff(&flat(&episode.state.h), &flat(&state.h)) < 1e-5);
        // And the steps differ from each other, so the comparison means something.
        assert!(max_abs_diff(&logits[0..3], &logits[3..6]) > 1e-4);
    }

    /// Per-sample normalisation: a stack's features do not depend on the rest of the batch.
    #[test]
    fn batching_does_not_change_a_stacks_features() {
        let p = policy(2);
        let stacks = random_stacks(3, 9);
        let together = p.features(&stacks).unwrap();
        let alone = p.features(&stacks.narrow(0, 1, 1).unwrap()).unwrap();
        let row = together.narrow(0, 1, 1).unwrap();
        let flat = |t: &Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert!(max_abs_diff(&flat(&row), &flat(&alone)) < 1e-5);
    }
}

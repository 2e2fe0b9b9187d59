//! One optimizer step: the A3C loss of one or more episodes plus η·SupCon on a batch of goal
//! states (or, for A3C + NGU, plus NGU's inverse-dynamics and RND losses), back-propagated,
//! optionally clipped to a global norm (or, with the authors' gradients, added to a running
//! sum that is clipped: [`crate::accumulate`]), and applied with AMSGrad.

use candle_core::{D, Result, Tensor};

use crate::accumulate::Accumulators;
use crate::loss::{ENTROPY_BETA, GAMMA, SUPCON_ETA, SUPCON_TEMPERATURE, a3c_loss, supcon_loss};
use crate::optim::{AmsGrad, AmsGradConfig, clip_coefficient, grad_norm};
use model::{FrameStats, LstmState, Ngu, Policy};

/// One episode as the learner trains on it.
#[derive(Debug, Clone, Copy)]
pub struct Episode<'a> {
    /// The stacks the policy acted on, `[T, 16, 42, 42]` `u8`.
    pub stacks: &'a Tensor,
    /// The instruction index.
    pub instruction: u32,
    /// The action taken at each step (T).
    pub actions: &'a [u8],
    /// The reward after each step (T).
    pub rewards: &'a [f32],
}

/// A SupCon batch of goal states and their instructions.
#[derive(Debug, Clone, Copy)]
pub struct SupconBatch<'a> {
    /// Goal-state stacks, `[B, 16, 42, 42]` `u8`.
    pub stacks: &'a Tensor,
    /// The instruction each was reached under (B).
    pub labels: &'a [u32],
}

/// The losses and gradient norm of one optimizer step (summed over its episodes).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct UpdateStats {
    /// `L_RL + η·L_S`.
    pub total: f64,
    /// The A3C policy term.
    pub policy: f64,
    /// The A3C value term.
    pub value: f64,
    /// The summed policy entropy.
    pub entropy: f64,
    /// `L_S`, when a SupCon batch was given.
    pub supcon: Option<f64>,
    /// NGU's inverse-dynamics loss (mean cross-entropy per transition), with NGU.
    pub inverse: Option<f64>,
    /// NGU's RND loss (mean squared error per frame and output), with NGU.
    pub rnd: Option<f64>,
    /// The global gradient norm before clipping (with the authors' gradients, of the running
    /// sum the step is taken with).
    pub grad_norm: f64,
}

/// NGU's networks as the learner trains them, and the statistics of the frames RND's input
/// is normalised with.
#[derive(Debug, Clone)]
pub struct NguPart {
    /// The embedding, inverse-dynamics head, RND predictor and target.
    pub nets: Ngu,
    /// The newest frames of every rollout trained on so far.
    pub frames: FrameStats,
}

/// A trainer's weights at one version, as gradient workers receive them.
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    /// The weights version (the learner's count of optimizer steps, from 1).
    pub version: u64,
    /// [`Trainer::export_flat`]: the policy's weights, then NGU's.
    pub flat: Vec<f32>,
    /// With NGU: RND's input normalisation (mean, std).
    pub normalisation: Option<(Vec<f32>, Vec<f32>)>,
}

/// The network (with NGU's, for `--method ngu`) and the optimiser.
#[derive(Debug, Clone)]
pub struct Trainer {
    /// The network being trained.
    pub policy: Policy,
    /// NGU's networks, trained beside the policy (`--method ngu` only).
    pub ngu: Option<NguPart>,
    /// The optimiser, one state per parameter in [`Trainer::params`] order.
    pub optimizer: AmsGrad,
    /// Scale each step's gradient down to this global norm when above it; `None`: no clip.
    pub max_grad_norm: Option<f64>,
    /// With the authors' gradients (`--gradients authors`): the running sums the steps are
    /// taken with, clipped with `max_grad_norm`.
    pub accumulators: Option<Accumulators>,
}

fn scalar(t: &Tensor) -> Result<f64> {
    Ok(f64::from(t.to_scalar::<f32>()?))
}

impl Trainer {
    /// A trainer with a fresh optimiser and no gradient clipping.
    pub fn new(policy: Policy, config: AmsGradConfig) -> Trainer {
        Self::build(policy, None, config)
    }

    /// A trainer of the policy and NGU's networks (one optimiser over both).
    pub fn with_ngu(policy: Policy, nets: Ngu, config: AmsGradConfig) -> Trainer {
        let part = NguPart {
            nets,
            frames: FrameStats::default(),
        };
        Self::build(policy, Some(part), config)
    }

    fn build(policy: Policy, ngu: Option<NguPart>, config: AmsGradConfig) -> Trainer {
        let mut trainer = Trainer {
            policy,
            ngu,
            optimizer: AmsGrad::new(Vec::new(), config),
            max_grad_norm: None,
            accumulators: None,
        };
        let sizes: Vec<usize> = trainer
            .params()
            .iter()
            .map(|(_, t)| t.elem_count())
            .collect();
        trainer.optimizer = AmsGrad::new(sizes, config);
        trainer
    }

    /// Every trained parameter with its name: the policy's ([`Policy::params`]), then NGU's
    /// trained ones.
    pub fn params(&self) -> Vec<(String, Tensor)> {
        let mut params = self.policy.params().to_vec();
        if let Some(ngu) = &self.ngu {
            params.extend(ngu.nets.trained().iter().cloned());
        }
        params
    }

    /// What the weights message carries: the policy's flat weights, then NGU's (trained and
    /// fixed), so that actors compute the bonus with the learner's networks.
    pub fn export_flat(&self) -> Result<Vec<f32>> {
        let mut flat = self.policy.export_flat()?;
        if let Some(ngu) = &self.ngu {
            flat.extend(ngu.nets.export_flat()?);
        }
        Ok(flat)
    }

    /// Merges a rollout's stacks (whole stacks back to back) into the frame statistics and
    /// sets RND's normalisation from them; nothing without NGU.
    pub fn observe(&mut self, stacks: &[u8]) -> Result<()> {
        if let Some(ngu) = &mut self.ngu {
            ngu.frames.update(stacks);
            let (mean, std) = ngu.frames.normalisation();
            ngu.nets.set_normalisation(&mean, &std)?;
        }
        Ok(())
    }

    /// The total loss (as a graph to back-propagate) and its parts, without a step.
    pub fn loss(
        &self,
        episodes: &[Episode],
        supcon: Option<&SupconBatch>,
    ) -> Result<(Tensor, UpdateStats)> {
        let mut stats = UpdateStats::default();
        let mut total: Option<Tensor> = None;
        let mut add = |t: Tensor| -> Result<()> {
            total = Some(match total.take() {
                Some(sum) => (sum + t)?,
                None => t,
            });
            Ok(())
        };
        // One pass of the feature extractor over every episode's stacks and the SupCon batch:
        // the conv block then splits one large batch over the threads.
        let mut stacks: Vec<&Tensor> = episodes.iter().map(|e| e.stacks).collect();
        stacks.extend(supcon.map(|b| b.stacks));
        let features = match stacks.as_slice() {
            [] => candle_core::bail!("an update needs at least one episode or a SupCon batch"),
            [one] => self.policy.features(one)?,
            all => self.policy.features(&Tensor::cat(all, 0)?)?,
        };
        let mut offset = 0;
        let mut next_features = |n: usize| {
            offset += n;
            features.narrow(0, offset - n, n)
        };
        for episode in episodes {
            let device = episode.stacks.device();
            let start = LstmState::zeros(1, self.policy.config(), device)?;
            let steps = next_features(episode.stacks.dim(0)?)?;
            let out = self
                .policy
                .episode_from_features(&steps, episode.instruction, &start)?;
            let loss = a3c_loss(
                &out.logits,
                &out.values,
                episode.actions,
                episode.rewards,
                GAMMA,
                ENTROPY_BETA,
            )?;
            stats.policy += scalar(&loss.policy)?;
            stats.value += scalar(&loss.value)?;
            stats.entropy += scalar(&loss.entropy)?;
            add(loss.total)?;
        }
        if let Some(batch) = supcon {
            let goals = next_features(batch.stacks.dim(0)?)?;
            let loss = supcon_loss(&goals, batch.labels, SUPCON_TEMPERATURE)?;
            stats.supcon = Some(scalar(&loss)?);
            add((loss * SUPCON_ETA)?)?;
        }
        if let (Some(ngu), false) = (&self.ngu, episodes.is_empty()) {
            let (inverse, rnd) = ngu_losses(&ngu.nets, episodes)?;
            if let Some(inverse) = inverse {
                stats.inverse = Some(scalar(&inverse)?);
                add(inverse)?;
            }
            stats.rnd = Some(scalar(&rnd)?);
            add(rnd)?;
        }
        let total = total.expect("one loss term at least: the stacks were not empty");
        stats.total = scalar(&total)?;
        Ok((total, stats))
    }

    /// The gradient of the total loss for every parameter, in [`Trainer::params`] order.
    pub fn gradients(
        &self,
        episodes: &[Episode],
        supcon: Option<&SupconBatch>,
    ) -> Result<(Vec<Option<Tensor>>, UpdateStats)> {
        let (total, stats) = self.loss(episodes, supcon)?;
        let store = total.backward()?;
        let grads = self
            .params()
            .iter()
            .map(|(_, t)| store.get(t).cloned())
            .collect();
        Ok((grads, stats))
    }

    /// One optimizer step on `episodes` and, if given, a SupCon batch; with `max_grad_norm`
    /// set, the gradient is first scaled down to that global norm.
    pub fn update(
        &mut self,
        episodes: &[Episode],
        supcon: Option<&SupconBatch>,
    ) -> Result<UpdateStats> {
        let (grads, mut stats) = self.gradients(episodes, supcon)?;
        self.apply(&grads, &mut stats)?;
        Ok(stats)
    }

    /// The step of [`Trainer::update`] for gradients computed elsewhere (by a gradient worker,
    /// on the weights of an earlier version): records their global norm in `stats`, clips with
    /// `max_grad_norm` and makes one AMSGrad step. With the authors' gradients the gradient is
    /// added to the running sum of this step instead, and the step taken with that sum.
    pub fn apply(&mut self, grads: &[Option<Tensor>], stats: &mut UpdateStats) -> Result<()> {
        let params: Vec<Tensor> = self.params().into_iter().map(|(_, t)| t).collect();
        if let Some(accumulators) = &mut self.accumulators {
            let step = self.optimizer.steps();
            let (sum, norm) = accumulators.add(step, grads, self.max_grad_norm)?;
            stats.grad_norm = norm;
            return self.optimizer.step(&params, &sum, 1.0);
        }
        stats.grad_norm = grad_norm(grads)?;
        let scale = self
            .max_grad_norm
            .map_or(1.0, |max| clip_coefficient(stats.grad_norm, max));
        self.optimizer.step(&params, grads, scale)
    }

    /// What a gradient worker needs to compute on this trainer's weights: the flat weights
    /// ([`Trainer::export_flat`], also what is broadcast) and, with NGU, RND's normalisation.
    pub fn snapshot(&self, version: u64) -> Result<Snapshot> {
        Ok(Snapshot {
            version,
            flat: self.export_flat()?,
            normalisation: self.ngu.as_ref().map(|ngu| ngu.frames.normalisation()),
        })
    }

    /// A trainer of the same networks on the same device, holding `snapshot`'s weights, for a
    /// gradient worker: it computes gradients and never steps, so its optimiser stays empty
    /// and it holds no running sums (the applier adds into them).
    pub fn replica(&self, snapshot: &Snapshot) -> Result<Trainer> {
        let device = self.policy.device();
        let policy = Policy::new(
            self.policy.config(),
            model::SeededInit::var_builder(0, device),
        )?;
        let ngu = match &self.ngu {
            Some(_) => Some(NguPart {
                nets: Ngu::new(0, device, true)?,
                frames: FrameStats::default(),
            }),
            None => None,
        };
        let replica = Trainer {
            policy,
            ngu,
            optimizer: AmsGrad::new(Vec::new(), *self.optimizer.config()),
            max_grad_norm: self.max_grad_norm,
            accumulators: None,
        };
        replica.load(snapshot)?;
        Ok(replica)
    }

    /// Overwrites the weights (and RND's normalisation) with `snapshot`'s.
    pub fn load(&self, snapshot: &Snapshot) -> Result<()> {
        let n = self.policy.n_params();
        if snapshot.flat.len() < n {
            candle_core::bail!(
                "a snapshot of {} values for a network of {n}",
                snapshot.flat.len()
            );
        }
        self.policy.import_flat(&snapshot.flat[..n])?;
        match (&self.ngu, &snapshot.normalisation) {
            (Some(ngu), Some((mean, std))) => {
                ngu.nets.import_flat(&snapshot.flat[n..])?;
                ngu.nets.set_normalisation(mean, std)
            }
            (None, None) if snapshot.flat.len() == n => Ok(()),
            _ => candle_core::bail!("a snapshot of other networks than this trainer's"),
        }
    }
}

/// NGU's two losses over the episodes' stacks (one pass of each network over all of them):
/// the inverse-dynamics cross-entropy of the action between consecutive stacks, as a mean over
/// the transitions (`None` when every episode is one step long), and RND's error as a mean
/// over the stacks. Their weight is 1: their parameters are the NGU networks', which no other
/// term touches, so the weight only scales their gradients (AMSGrad's steps hardly depend on
/// it).
fn ngu_losses(nets: &Ngu, episodes: &[Episode]) -> Result<(Option<Tensor>, Tensor)> {
    let stacks: Vec<&Tensor> = episodes.iter().map(|e| e.stacks).collect();
    let stacks = Tensor::cat(&stacks, 0)?;
    let device = stacks.device();
    let (mut from, mut to, mut actions) = (Vec::new(), Vec::new(), Vec::new());
    let mut offset = 0u32;
    for e in episodes {
        let steps = e.actions.len() as u32;
        for t in 0..steps.saturating_sub(1) {
            from.push(offset + t);
            to.push(offset + t + 1);
            actions.push(u32::from(e.actions[t as usize]));
        }
        offset += steps;
    }
    let rnd = nets.rnd_errors(&stacks)?.mean_all()?;
    if from.is_empty() {
        return Ok((None, rnd));
    }
    let pairs = from.len();
    let embeddings = nets.embed(&stacks)?;
    let pick = |index: Vec<u32>| -> Result<Tensor> {
        embeddings.index_select(&Tensor::from_vec(index, pairs, device)?, 0)
    };
    let logits = nets.inverse_logits(&pick(from)?, &pick(to)?)?;
    let log_probs = candle_nn::ops::log_softmax(&logits, D::Minus1)?;
    let actions = Tensor::from_vec(actions, (pairs, 1), device)?;
    let inverse = log_probs.gather(&actions, 1)?.mean_all()?.neg()?;
    Ok((Some(inverse), rnd))
}

/// The trainer's weights (what [`Trainer::export_flat`] gives) as bits, for the tests' exact
/// comparisons.
#[cfg(test)]
pub(crate) fn weight_bits(trainer: &Trainer) -> Vec<u32> {
    let flat = trainer.export_flat().expect("the weights read back");
    flat.iter().map(|v| v.to_bits()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use model::testing::{policy, random_stacks};

    /// A fixed tiny batch: one 5-step episode and 8 goal states of 2 labels.
    struct Batch {
        stacks: Tensor,
        goals: Tensor,
        actions: Vec<u8>,
        rewards: Vec<f32>,
        labels: Vec<u32>,
    }

    impl Batch {
        fn new() -> Batch {
            Batch {
                stacks: random_stacks(5, 21),
                goals: random_stacks(8, 22),
                actions: vec![2, 0, 2, 1, 2],
                rewards: vec![-0.01, -0.01, -0.01, -0.01, 10.0],
                labels: vec![0, 1, 0, 1, 0, 1, 0, 1],
            }
        }

        fn episode(&self) -> Episode<'_> {
            Episode {
                stacks: &self.stacks,
                instruction: 1,
                actions: &self.actions,
                rewards: &self.rewards,
            }
        }

        fn supcon(&self) -> SupconBatch<'_> {
            SupconBatch {
                stacks: &self.goals,
                labels: &self.labels,
            }
        }
    }

    #[test]
    fn every_trainable_parameter_gets_a_nonzero_gradient() {
        let trainer = Trainer::new(policy(4), AmsGradConfig::default());
        let batch = Batch::new();
        let (grads, stats) = trainer
            .gradients(&[batch.episode()], Some(&batch.supcon()))
            .unwrap();
        assert!(stats.supcon.is_some());
        assert_every_gradient_nonzero(&trainer, &grads);
    }

    /// Every parameter of `trainer` has a gradient in `grads` whose absolute values sum to a
    /// positive, finite number.
    fn assert_every_gradient_nonzero(trainer: &Trainer, grads: &[Option<Tensor>]) {
        assert_eq!(grads.len(), trainer.params().len());
        for ((name, _), grad) in trainer.params().iter().zip(grads) {
            let abs_sum = grad
                .as_ref()
                .unwrap_or_else(|| panic!("{name} has no gradient"))
                .abs()
                .unwrap()
                .sum_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap();
            assert!(
                abs_sum > 0.0 && abs_sum.is_finite(),
                "{name}: |grad| sums to {abs_sum}"
            );
        }
    }

    #[test]
    fn a_few_hundred_steps_on_a_fixed_batch_drive_the_loss_down() {
        let config = AmsGradConfig {
            lr: 1e-3,
            ..AmsGradConfig::default()
        };
        let mut trainer = Trainer::new(policy(5), config);
        let batch = Batch::new();
        let first = trainer
            .update(&[batch.episode()], Some(&batch.supcon()))
            .unwrap();
        let mut last = first;
        for _ in 0..200 {
            last = trainer
                .update(&[batch.episode()], Some(&batch.supcon()))
                .unwrap();
        }
        assert!(last.total < 0.1 * first.total, "{first:?} → {last:?}");
        assert!(last.value < 0.1 * first.value, "{first:?} → {last:?}");
        // With 3 positives per anchor SupCon cannot go below ln 3 (all three at the top
        // similarity); the batch gets there.
        let supcon = last.supcon.unwrap();
        assert!(first.supcon.unwrap() > 1.5, "{first:?}");
        assert!(supcon < 3f64.ln() + 0.05, "{first:?} → {last:?}");
        assert_eq!(trainer.optimizer.steps(), 201);
    }

    /// Two steps on different episodes (Adam's first step is nearly sign-like, so a clip only
    /// shows in how later steps weigh against earlier ones).
    fn two_steps(max_grad_norm: Option<f64>) -> (Vec<u32>, f64) {
        let mut trainer = Trainer::new(policy(7), AmsGradConfig::default());
        trainer.max_grad_norm = max_grad_norm;
        let batch = Batch::new();
        let timeout = [-0.01f32; 5];
        let failed = Episode {
            rewards: &timeout,
            ..batch.episode()
        };
        trainer.update(&[failed], None).unwrap();
        let stats = trainer.update(&[batch.episode()], None).unwrap();
        let bits = trainer
            .policy
            .export_flat()
            .unwrap()
            .iter()
            .map(|v| v.to_bits())
            .collect();
        (bits, stats.grad_norm)
    }

    #[test]
    fn a_clip_changes_the_step_only_where_it_binds() {
        let (unclipped, norm) = two_steps(None);
        assert!(
            norm > 1.0,
            "the successful episode's gradient norm is {norm}"
        );
        assert_eq!(
            two_steps(Some(1e6)).0,
            unclipped,
            "a clip far above the norm"
        );
        assert_ne!(two_steps(Some(0.1)).0, unclipped, "a clip below the norm");
    }

    /// With the authors' gradients (two sums, clip 1) the third step is taken with the first
    /// sum again: the first episode's clipped gradient plus the third's, clipped; computed
    /// here with tensor ops of its own and stepped with a plain optimiser, bit for bit.
    #[test]
    fn the_authors_gradients_step_with_each_sum_in_turn() {
        let batch = Batch::new();
        let timeout = [-0.01f32; 5];
        let failed = Episode {
            rewards: &timeout,
            ..batch.episode()
        };
        let episodes = [batch.episode(), failed, batch.episode()];
        let mut authors = Trainer::new(policy(9), AmsGradConfig::default());
        authors.max_grad_norm = Some(1.0);
        let params: Vec<Tensor> = authors.params().into_iter().map(|(_, t)| t).collect();
        authors.accumulators = Some(Accumulators::zeros(2, &params).unwrap());
        let mut norms = Vec::new();
        for e in &episodes {
            norms.push(authors.update(&[*e], None).unwrap().grad_norm);
        }

        let mut plain = Trainer::new(policy(9), AmsGradConfig::default());
        let params: Vec<Tensor> = plain.params().into_iter().map(|(_, t)| t).collect();
        let clip = |g: Vec<Tensor>| -> (Vec<Tensor>, f64) {
            let norm = g
                .iter()
                .map(|t| {
                    let v = t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
                    v.iter().map(|&x| f64::from(x) * f64::from(x)).sum::<f64>()
                })
                .sum::<f64>()
                .sqrt();
            let scale = (1.0 / (norm + 1e-6)).min(1.0);
            (
                g.iter().map(|t| t.affine(scale, 0.0).unwrap()).collect(),
                norm,
            )
        };
        let mut first_sum = Vec::new();
        for (n, e) in episodes.iter().enumerate() {
            let (grads, _) = plain.gradients(&[*e], None).unwrap();
            let grads: Vec<Tensor> = grads.into_iter().map(Option::unwrap).collect();
            let sum = match n {
                2 => first_sum
                    .iter()
                    .zip(&grads)
                    .map(|(a, b)| (a + b).unwrap())
                    .collect(),
                _ => grads,
            };
            let (sum, norm) = clip(sum);
            assert!(
                (norm - norms[n]).abs() <= 1e-4 * norm,
                "step {n}: {norm} against {}",
                norms[n]
            );
            let step: Vec<Option<Tensor>> = sum.iter().cloned().map(Some).collect();
            plain.optimizer.step(&params, &step, 1.0).unwrap();
            if n == 0 {
                first_sum = sum;
            }
        }
        assert!(
            norms[0] > 1.0 && norms[2] > 1.0,
            "the clip binds: {norms:?}"
        );
        assert_eq!(weight_bits(&authors), weight_bits(&plain));
    }

    /// On the GPU (where there is one) the losses and every parameter's gradient of an update
    /// match the CPU's fused path to float rounding: the stock conv block, the step-by-step
    /// LSTM and the losses, all on the device.
    #[test]
    fn the_gpu_gradients_match_the_cpu_gradients() {
        let Some(gpu) = model::testing::gpu("the_gpu_gradients_match_the_cpu_gradients") else {
            return;
        };
        let cpu = Trainer::new(policy(8), AmsGradConfig::default());
        let on_gpu = Trainer::new(
            Policy::new(
                &model::ModelConfig::paper(4),
                model::SeededInit::var_builder(8, &gpu),
            )
            .unwrap(),
            AmsGradConfig::default(),
        );
        let batch = Batch::new();
        let moved = Batch {
            stacks: batch.stacks.to_device(&gpu).unwrap(),
            goals: batch.goals.to_device(&gpu).unwrap(),
            ..Batch::new()
        };
        let (g_cpu, s_cpu) = cpu
            .gradients(&[batch.episode()], Some(&batch.supcon()))
            .unwrap();
        let (g_gpu, s_gpu) = on_gpu
            .gradients(&[moved.episode()], Some(&moved.supcon()))
            .unwrap();
        assert!(
            (s_cpu.total - s_gpu.total).abs() < 1e-4 * s_cpu.total.abs(),
            "{s_cpu:?} vs {s_gpu:?}"
        );
        for (((name, _), a), b) in cpu.policy.params().iter().zip(&g_cpu).zip(&g_gpu) {
            let flat = |g: &Option<Tensor>| {
                g.as_ref()
                    .unwrap()
                    .flatten_all()
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap()
            };
            let (a, b) = (flat(a), flat(b));
            let scale = a.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            let diff = model::testing::max_abs_diff(&a, &b);
            assert!(
                diff <= 1e-3 * scale,
                "{name}: differs by {diff} (scale {scale})"
            );
        }
    }

    /// With NGU every trained parameter, the policy's and NGU's, gets a gradient; steps on a
    /// fixed episode drive the inverse-dynamics and RND losses down, and the RND target and
    /// the normalisation stay what they were.
    #[test]
    fn ngu_trains_its_networks_and_leaves_the_target_fixed() {
        let device = candle_core::Device::Cpu;
        let config = AmsGradConfig {
            lr: 1e-3,
            ..AmsGradConfig::default()
        };
        let nets = Ngu::new(4, &device, true).unwrap();
        let mut trainer = Trainer::with_ngu(policy(4), nets, config);
        let batch = Batch::new();
        let (grads, stats) = trainer.gradients(&[batch.episode()], None).unwrap();
        assert!(stats.supcon.is_none() && stats.inverse.is_some() && stats.rnd.is_some());
        assert!(trainer.params().len() > trainer.policy.params().len());
        assert_every_gradient_nonzero(&trainer, &grads);
        let fixed = |t: &Trainer| {
            let nets = &t.ngu.as_ref().unwrap().nets;
            let n = nets
                .trained()
                .iter()
                .map(|(_, t)| t.elem_count())
                .sum::<usize>();
            nets.export_flat().unwrap()[n..].to_vec()
        };
        let before = fixed(&trainer);
        let first = trainer.update(&[batch.episode()], None).unwrap();
        let mut last = first;
        for _ in 0..150 {
            last = trainer.update(&[batch.episode()], None).unwrap();
        }
        let (inverse, rnd) = (last.inverse.unwrap(), last.rnd.unwrap());
        assert!(
            inverse < 0.2 * first.inverse.unwrap(),
            "{first:?} → {last:?}"
        );
        assert!(rnd < 0.1 * first.rnd.unwrap(), "{first:?} → {last:?}");
        assert_eq!(fixed(&trainer), before);
    }

    #[test]
    fn an_update_without_data_is_an_error() {
        let trainer = Trainer::new(policy(6), AmsGradConfig::default());
        assert!(trainer.loss(&[], None).is_err());
    }
}

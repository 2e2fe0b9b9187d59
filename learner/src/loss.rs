//! The losses of SPEC §4, as free functions on the network's outputs.

use candle_core::{D, DType, Device, Result, Tensor};

/// Discount γ.
pub const GAMMA: f64 = 0.99;
/// Entropy bonus β.
pub const ENTROPY_BETA: f64 = 0.01;
/// SupCon temperature τs.
pub const SUPCON_TEMPERATURE: f64 = 0.07;
/// Weight η of the SupCon loss in the total.
pub const SUPCON_ETA: f64 = 0.5;
/// Weight β of NGU's intrinsic reward in the reward trained on, `r_e + β·r_i` (NGU's 0.3; the
/// L-SA paper gives no value of its own).
pub const NGU_BETA: f64 = 0.3;

/// The A3C loss of one episode and its parts (each a scalar tensor, summed over the steps).
#[derive(Debug, Clone)]
pub struct A3cLoss {
    /// `policy − β·entropy + value`.
    pub total: Tensor,
    /// `Σ −log π(a_t)·(R_t − V_t)`, the advantage detached.
    pub policy: Tensor,
    /// `Σ 0.5·(R_t − V_t)²`.
    pub value: Tensor,
    /// `Σ H(π_t)`.
    pub entropy: Tensor,
}

/// Discounted returns `R_t = r_t + γ·R_{t+1}`, bootstrapped with 0 after the last step.
pub fn discounted_returns(rewards: &[f32], gamma: f64) -> Vec<f32> {
    let mut returns = vec![0.0; rewards.len()];
    let mut next = 0.0f64;
    for (t, &r) in rewards.iter().enumerate().rev() {
        next = f64::from(r) + gamma * next;
        returns[t] = next as f32;
    }
    returns
}

/// The A3C loss of one episode: `logits` `[T, 3]` and `values` `[T]` from the episode's forward
/// pass, the actions taken and the rewards that followed (length T each).
pub fn a3c_loss(
    logits: &Tensor,
    values: &Tensor,
    actions: &[u8],
    rewards: &[f32],
    gamma: f64,
    beta: f64,
) -> Result<A3cLoss> {
    let (steps, n_actions) = logits.dims2()?;
    if values.dims() != [steps] || actions.len() != steps || rewards.len() != steps {
        candle_core::bail!(
            "a3c_loss: logits {:?}, values {:?}, {} actions and {} rewards must all have T = {steps} steps",
            logits.dims(),
            values.dims(),
            actions.len(),
            rewards.len()
        );
    }
    if let Some(&a) = actions.iter().find(|&&a| usize::from(a) >= n_actions) {
        candle_core::bail!("a3c_loss: action {a} out of range for {n_actions} actions");
    }
    let device = logits.device();
    let returns = Tensor::from_vec(discounted_returns(rewards, gamma), steps, device)?;
    let log_probs = candle_nn::ops::log_softmax(logits, D::Minus1)?;
    let entropy = (log_probs.exp()? * &log_probs)?.sum_all()?.neg()?;
    let index: Vec<u32> = actions.iter().map(|&a| u32::from(a)).collect();
    let index = Tensor::from_vec(index, (steps, 1), device)?;
    let taken = log_probs.gather(&index, 1)?.squeeze(1)?;
    let advantage = (returns - values)?;
    let policy = (taken * advantage.detach())?.sum_all()?.neg()?;
    let value = (advantage.sqr()?.sum_all()? * 0.5)?;
    let total = ((&policy - (&entropy * beta)?)? + &value)?;
    Ok(A3cLoss {
        total,
        policy,
        value,
        entropy,
    })
}

/// The supervised contrastive loss (Khosla et al. 2020) of a batch of features `[B, D]` with
/// their labels, at temperature `temperature`. Features are L2-normalised first. For anchor j
/// with positives P(j) (same label, j excluded):
/// `ℓ_j = −1/|P(j)| Σ_{p∈P(j)} log( exp(z_j·z_p/τ) / Σ_{h≠j} exp(z_j·z_h/τ) )`;
/// the loss is the mean of ℓ_j over the anchors that have a positive (the paper's equation
/// sums over anchors; the mean, as in the reference implementation, keeps the scale
/// independent of the batch size). A batch without any positive pair gives 0.
pub fn supcon_loss(features: &Tensor, labels: &[u32], temperature: f64) -> Result<Tensor> {
    let (batch, _) = features.dims2()?;
    if labels.len() != batch {
        candle_core::bail!(
            "supcon_loss: {} labels for {batch} features {:?}",
            labels.len(),
            features.dims()
        );
    }
    let device = features.device();
    let (positives, anchor_weights) = positive_masks(labels, device)?;
    let norm = features.sqr()?.sum_keepdim(1)?.sqrt()?.maximum(1e-12)?;
    let z = features.broadcast_div(&norm)?;
    let logits = (z.matmul(&z.t()?)? / temperature)?;
    // Leave each anchor out of its own denominator.
    let eye = Tensor::eye(batch, DType::F32, device)?;
    let masked = (&logits - (eye * 1e9)?)?;
    let max = masked.max_keepdim(1)?.detach();
    let log_denominator = (masked.broadcast_sub(&max)?.exp()?.sum_keepdim(1)?.log()? + max)?;
    let log_prob = logits.broadcast_sub(&log_denominator)?;
    let per_anchor = (log_prob * &positives)?.sum(1)?;
    (per_anchor * anchor_weights)?.sum_all()?.neg()
}

/// The positive-pair mask `[B, B]` (same label, diagonal excluded) and, per anchor, the weight
/// `1 / (|P(j)| · anchors with a positive)` (0 for an anchor without a positive).
fn positive_masks(labels: &[u32], device: &Device) -> Result<(Tensor, Tensor)> {
    let b = labels.len();
    let mut mask = vec![0.0f32; b * b];
    let mut counts = vec![0usize; b];
    for (j, &lj) in labels.iter().enumerate() {
        for (p, &lp) in labels.iter().enumerate() {
            if p != j && lp == lj {
                mask[j * b + p] = 1.0;
                counts[j] += 1;
            }
        }
    }
    let anchors = counts.iter().filter(|&&c| c > 0).count();
    let weights: Vec<f32> = counts
        .iter()
        .map(|&c| {
            if c == 0 {
                0.0
            } else {
                1.0 / (c * anchors) as f32
            }
        })
        .collect();
    Ok((
        Tensor::from_vec(mask, (b, b), device)?,
        Tensor::from_vec(weights, b, device)?,
    ))
}

/// The learner's total loss `L_RL + η·L_S` (without SupCon, `--method a3c`, just `L_RL`).
pub fn total_loss(rl: &Tensor, supcon: Option<&Tensor>, eta: f64) -> Result<Tensor> {
    match supcon {
        Some(s) => rl + (s * eta)?,
        None => Ok(rl.clone()),
    }
}

#[cfg(test)]
mod tests {
    use candle_core::Var;

    use super::*;
    use model::testing::random_values;

    fn scalar(t: &Tensor) -> f64 {
        f64::from(t.to_scalar::<f32>().unwrap())
    }

    /// Three steps worked by hand, γ = 0.99, β = 0.01.
    /// Logits [0, ln 2, 0], [0, 0, 0], [ln 3, 0, 0] give π = [¼, ½, ¼], [⅓, ⅓, ⅓], [⅗, ⅕, ⅕];
    /// actions 1, 0, 0 have log π = ln ½, ln ⅓, ln ⅗.
    /// Rewards −0.01, −0.01, 10: R₂ = 10, R₁ = −0.01 + 0.99·10 = 9.89,
    /// R₀ = −0.01 + 0.99·9.89 = 9.7811. Values 0.5, −0.2, 0.1: advantages 9.2811, 10.09, 9.9.
    /// policy = 9.2811·ln 2 + 10.09·ln 3 + 9.9·ln(5/3) = 6.433168 + 11.084998 + 5.057174
    ///        = 22.575340;
    /// entropy = 1.5·ln 2 + ln 3 + (0.6·ln(5/3) + 0.4·ln 5) = 1.039721 + 1.098612 + 0.950271
    ///         = 3.088604;
    /// value = 0.5·(86.138817 + 101.8081 + 98.01) = 142.978459;
    /// total = 22.575340 − 0.01·3.088604 + 142.978459 = 165.522913.
    #[test]
    fn a3c_loss_of_three_steps_worked_by_hand() {
        let device = Device::Cpu;
        let (l2, l3) = (2f32.ln(), 3f32.ln());
        let logits =
            Tensor::new(&[[0.0, l2, 0.0], [0.0, 0.0, 0.0], [l3, 0.0, 0.0]], &device).unwrap();
        let values = Var::new(&[0.5f32, -0.2, 0.1], &device).unwrap();
        let loss = a3c_loss(
            &logits,
            values.as_tensor(),
            &[1, 0, 0],
            &[-0.01, -0.01, 10.0],
            GAMMA,
            ENTROPY_BETA,
        )
        .unwrap();
        assert!((scalar(&loss.policy) - 22.575340).abs() < 1e-4);
        assert!((scalar(&loss.entropy) - 3.088604).abs() < 1e-5);
        assert!((scalar(&loss.value) - 142.978459).abs() < 1e-3);
        assert!((scalar(&loss.total) - 165.522913).abs() < 1e-3);
        // The advantage is detached in the policy term, so ∂total/∂V_t = −(R_t − V_t) only.
        let grads = loss.total.backward().unwrap();
        let dv = grads
            .get(values.as_tensor())
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        for (got, want) in dv.iter().zip([-9.2811f32, -10.09, -9.9]) {
            assert!((got - want).abs() < 1e-4, "{dv:?}");
        }
    }

    #[test]
    fn a3c_loss_rejects_mismatched_lengths_and_bad_actions() {
        let device = Device::Cpu;
        let logits = Tensor::zeros((2, 3), DType::F32, &device).unwrap();
        let values = Tensor::zeros(2, DType::F32, &device).unwrap();
        let err = a3c_loss(&logits, &values, &[0], &[0.0, 0.0], GAMMA, ENTROPY_BETA).unwrap_err();
        assert!(err.to_string().contains("1 actions"), "{err}");
        assert!(a3c_loss(&logits, &values, &[0, 3], &[0.0, 0.0], GAMMA, ENTROPY_BETA).is_err());
    }

    /// Worked by hand, τ = 0.5: features (1,0), (2,0), (0,1), (0,3), (1,1) with labels
    /// 0, 0, 1, 1, 2. After normalisation each of the first four anchors has one positive at
    /// similarity 1/τ = 2, two negatives at 0 and the fifth stack at (1/√2)/τ = √2; the fifth
    /// has no positive and is not an anchor. So every ℓ_j = ln(e² + 2 + e^√2) − 2
    /// = ln(7.389056 + 2 + 4.113250) − 2 = 0.602861, and so is their mean.
    #[test]
    fn supcon_worked_by_hand() {
        let device = Device::Cpu;
        let f = Tensor::new(
            &[
                [1.0f32, 0.0],
                [2.0, 0.0],
                [0.0, 1.0],
                [0.0, 3.0],
                [1.0, 1.0],
            ],
            &device,
        )
        .unwrap();
        let loss = supcon_loss(&f, &[0, 0, 1, 1, 2], 0.5).unwrap();
        assert!((scalar(&loss) - 0.602861).abs() < 1e-5, "{loss}");
    }

    /// The paper's equation written as plain f64 loops.
    fn supcon_reference(features: &[f32], dim: usize, labels: &[u32], tau: f64) -> f64 {
        let b = labels.len();
        let z: Vec<Vec<f64>> = (0..b)
            .map(|i| {
                let row: Vec<f64> = features[i * dim..(i + 1) * dim]
                    .iter()
                    .map(|&x| f64::from(x))
                    .collect();
                let norm = row.iter().map(|x| x * x).sum::<f64>().sqrt();
                row.iter().map(|x| x / norm).collect()
            })
            .collect();
        let dot = |i: usize, j: usize| z[i].iter().zip(&z[j]).map(|(a, b)| a * b).sum::<f64>();
        let mut total = 0.0;
        let mut anchors = 0;
        for j in 0..b {
            let positives: Vec<usize> = (0..b)
                .filter(|&p| p != j && labels[p] == labels[j])
                .collect();
            if positives.is_empty() {
                continue;
            }
            let denominator: f64 = (0..b)
                .filter(|&h| h != j)
                .map(|h| (dot(j, h) / tau).exp())
                .sum();
            let sum: f64 = positives
                .iter()
                .map(|&p| ((dot(j, p) / tau).exp() / denominator).ln())
                .sum();
            total += -sum / positives.len() as f64;
            anchors += 1;
        }
        total / f64::from(anchors)
    }

    #[test]
    fn supcon_matches_a_plain_f64_loop_on_random_data() {
        let device = Device::Cpu;
        for (seed, batch, dim) in [(1, 80, 256), (2, 17, 8), (3, 40, 32)] {
            let features = random_values(batch * dim, seed);
            let labels: Vec<u32> = random_values(batch, seed + 100)
                .iter()
                .map(|v| ((v + 1.0) * 2.5) as u32)
                .collect();
            let t = Tensor::from_vec(features.clone(), (batch, dim), &device).unwrap();
            let got = scalar(&supcon_loss(&t, &labels, SUPCON_TEMPERATURE).unwrap());
            let want = supcon_reference(&features, dim, &labels, SUPCON_TEMPERATURE);
            assert!(
                (got - want).abs() < 1e-4 * want.abs().max(1.0),
                "{got} vs {want}"
            );
        }
    }

    #[test]
    fn supcon_rejects_a_label_count_that_does_not_match() {
        let f = Tensor::zeros((3, 4), DType::F32, &Device::Cpu).unwrap();
        let err = supcon_loss(&f, &[0, 1], 0.07).unwrap_err();
        assert!(err.to_string().contains("2 labels for 3 features"), "{err}");
    }

    #[test]
    fn total_loss_adds_eta_times_supcon() {
        let device = Device::Cpu;
        let rl = Tensor::new(2.0f32, &device).unwrap();
        let s = Tensor::new(3.0f32, &device).unwrap();
        assert_eq!(scalar(&total_loss(&rl, Some(&s), SUPCON_ETA).unwrap()), 3.5);
        assert_eq!(scalar(&total_loss(&rl, None, SUPCON_ETA).unwrap()), 2.0);
    }
}

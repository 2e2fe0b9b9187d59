//! Adam with AMSGrad (PyTorch's `torch.optim.Adam(amsgrad=True)`), fused and in place, and
//! global gradient-norm clipping (PyTorch's `clip_grad_norm_`).

use std::cell::RefCell;

use candle_core::{CpuStorage, InplaceOp2, Layout, Result, Storage, Tensor};

use model::tensor_ops::{f32_slice, f32_slice_mut};

/// Learning rate of SPEC §4.
pub const LEARNING_RATE: f64 = 7e-5;
/// The paper's global gradient-norm limit (SPEC §4). Runs clip only when asked to
/// (`learner run --max-grad-norm 10`): clipping each episode's gradient on its own shrinks the
/// rare successful episodes most, and on `studio` the policy then learns to avoid every target
/// (`docs/learning-check/README.md`).
pub const PAPER_MAX_GRAD_NORM: f64 = 10.0;

/// AMSGrad's hyper-parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AmsGradConfig {
    /// Learning rate.
    pub lr: f64,
    /// Decay of the first moment.
    pub beta1: f64,
    /// Decay of the second moment.
    pub beta2: f64,
    /// Added to the denominator.
    pub eps: f64,
}

impl Default for AmsGradConfig {
    /// SPEC §4's learning rate with PyTorch's default betas and epsilon.
    fn default() -> AmsGradConfig {
        AmsGradConfig {
            lr: LEARNING_RATE,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }
}

/// The optimiser state of one parameter tensor (flat, row-major like the parameter).
#[derive(Debug, Clone, PartialEq)]
pub struct Moments {
    /// First moment (`exp_avg`).
    pub m: Vec<f32>,
    /// Second moment (`exp_avg_sq`).
    pub v: Vec<f32>,
    /// Running maximum of the second moment (`max_exp_avg_sq`).
    pub v_max: Vec<f32>,
}

impl Moments {
    fn zeros(n: usize) -> Moments {
        Moments {
            m: vec![0.0; n],
            v: vec![0.0; n],
            v_max: vec![0.0; n],
        }
    }
}

/// One parameter's optimiser state: on the host beside a CPU parameter (the fused step updates
/// both in place), or on the parameter's GPU, where the step runs as device ops and nothing
/// crosses to the host.
#[derive(Debug, Clone)]
enum State {
    Host(Moments),
    Device { m: Tensor, v: Tensor, v_max: Tensor },
}

impl State {
    /// A host copy (for checkpoints).
    fn to_host(&self) -> Result<Moments> {
        let host = |t: &Tensor| t.flatten_all()?.to_vec1::<f32>();
        match self {
            State::Host(moments) => Ok(moments.clone()),
            State::Device { m, v, v_max } => Ok(Moments {
                m: host(m)?,
                v: host(v)?,
                v_max: host(v_max)?,
            }),
        }
    }
}

/// Adam with AMSGrad over a fixed list of parameters.
#[derive(Debug, Clone)]
pub struct AmsGrad {
    config: AmsGradConfig,
    steps: u64,
    states: Vec<State>,
}

impl PartialEq for AmsGrad {
    /// Same hyper-parameters, step count and moments (wherever they live).
    fn eq(&self, other: &AmsGrad) -> bool {
        self.config == other.config
            && self.steps == other.steps
            && matches!((self.moments(), other.moments()), (Ok(a), Ok(b)) if a == b)
    }
}

/// The per-step scalars of the update, shared by every element.
#[derive(Debug, Clone, Copy)]
struct StepCoefficients {
    beta1: f32,
    beta2: f32,
    /// `1 − β1`, computed in f64 as PyTorch does.
    one_minus_beta1: f32,
    /// `1 − β2`, computed in f64.
    one_minus_beta2: f32,
    /// `lr / (1 − β1^t)`.
    step_size: f32,
    /// `√(1 − β2^t)`.
    bias_correction2_sqrt: f32,
    eps: f32,
    /// Multiplies the gradient first (the clipping coefficient).
    grad_scale: f32,
}

/// One fused AMSGrad update of a parameter slice, as PyTorch computes it:
/// `m ← β1·m + (1−β1)·g`, `v ← β2·v + (1−β2)·g²`, `v_max ← max(v_max, v)`,
/// `p ← p − lr/(1−β1^t) · m / (√v_max / √(1−β2^t) + ε)`.
/// Refuses a parameter, gradient and optimiser state of different lengths.
fn check_lengths(p: &[f32], g: &[f32], state: &Moments) -> Result<()> {
    if p.len() != g.len() || p.len() != state.m.len() {
        candle_core::bail!(
            "amsgrad: parameter has {} values, gradient {}, state {}",
            p.len(),
            g.len(),
            state.m.len()
        );
    }
    Ok(())
}

fn update(p: &mut [f32], g: &[f32], state: &mut Moments, k: StepCoefficients) {
    let Moments { m, v, v_max } = state;
    for ((((p, &g), m), v), v_max) in p.iter_mut().zip(g).zip(m).zip(v).zip(v_max) {
        let g = g * k.grad_scale;
        *m = k.beta1 * *m + k.one_minus_beta1 * g;
        *v = k.beta2 * *v + k.one_minus_beta2 * g * g;
        *v_max = v_max.max(*v);
        let denom = v_max.sqrt() / k.bias_correction2_sqrt + k.eps;
        *p -= k.step_size * *m / denom;
    }
}

/// The in-place op that runs [`update`] on a parameter's storage with its gradient.
struct FusedStep<'a> {
    state: RefCell<&'a mut Moments>,
    coefficients: StepCoefficients,
}

impl InplaceOp2 for FusedStep<'_> {
    fn name(&self) -> &'static str {
        "amsgrad-step"
    }

    fn cpu_fwd(
        &self,
        s1: &mut CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<()> {
        let p = f32_slice_mut(s1, l1)?;
        let g = f32_slice(s2, l2)?;
        let mut state = self.state.borrow_mut();
        check_lengths(p, g, &state)?;
        update(p, g, &mut state, self.coefficients);
        Ok(())
    }
}

impl AmsGrad {
    /// A fresh optimiser for parameters of these element counts.
    pub fn new(sizes: impl IntoIterator<Item = usize>, config: AmsGradConfig) -> AmsGrad {
        AmsGrad {
            config,
            steps: 0,
            states: sizes
                .into_iter()
                .map(|n| State::Host(Moments::zeros(n)))
                .collect(),
        }
    }

    /// An optimiser resumed from saved state (see [`crate::checkpoint`]).
    pub fn from_state(config: AmsGradConfig, steps: u64, moments: Vec<Moments>) -> AmsGrad {
        AmsGrad {
            config,
            steps,
            states: moments.into_iter().map(State::Host).collect(),
        }
    }

    /// The hyper-parameters.
    pub fn config(&self) -> &AmsGradConfig {
        &self.config
    }

    /// Steps taken so far (PyTorch's `state["step"]`).
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The state of each parameter, in the order the parameters are passed to [`AmsGrad::step`]
    /// (copied from the GPU for parameters there).
    pub fn moments(&self) -> Result<Vec<Moments>> {
        self.states.iter().map(State::to_host).collect()
    }

    /// Counts a step and returns its scalars.
    fn next_step(&mut self, grad_scale: f64) -> StepCoefficients {
        self.steps += 1;
        let c = self.config;
        let t = self.steps as i32;
        StepCoefficients {
            beta1: c.beta1 as f32,
            beta2: c.beta2 as f32,
            one_minus_beta1: (1.0 - c.beta1) as f32,
            one_minus_beta2: (1.0 - c.beta2) as f32,
            step_size: (c.lr / (1.0 - c.beta1.powi(t))) as f32,
            bias_correction2_sqrt: (1.0 - c.beta2.powi(t)).sqrt() as f32,
            eps: c.eps as f32,
            grad_scale: grad_scale as f32,
        }
    }

    /// One step over all parameters, in place. `grads[i]` is the gradient of `params[i]`
    /// (`None` leaves that parameter and its state untouched, as PyTorch skips a parameter
    /// without a gradient); every gradient is multiplied by `grad_scale` first.
    pub fn step(
        &mut self,
        params: &[Tensor],
        grads: &[Option<Tensor>],
        grad_scale: f64,
    ) -> Result<()> {
        if params.len() != self.states.len() || grads.len() != params.len() {
            candle_core::bail!(
                "amsgrad: {} parameters, {} gradients, state for {}",
                params.len(),
                grads.len(),
                self.states.len()
            );
        }
        let coefficients = self.next_step(grad_scale);
        for ((param, grad), state) in params.iter().zip(grads).zip(&mut self.states) {
            let Some(grad) = grad else { continue };
            if param.device().is_cpu() {
                step_on_host(param, grad, state, coefficients)?;
            } else {
                step_on_device(param, grad, state, coefficients)?;
            }
        }
        Ok(())
    }
}

/// One CPU parameter's update, in place in its storage.
fn step_on_host(
    param: &Tensor,
    grad: &Tensor,
    state: &mut State,
    coefficients: StepCoefficients,
) -> Result<()> {
    let State::Host(moments) = state else {
        candle_core::bail!("amsgrad: a CPU parameter with its state on a GPU");
    };
    let op = FusedStep {
        state: RefCell::new(moments),
        coefficients,
    };
    param.inplace_op2(&grad.contiguous()?, &op)
}

/// One GPU parameter's update as device ops, the same arithmetic as [`update`]; the moments
/// move to the parameter's device at its first step (fresh or resumed) and stay there.
fn step_on_device(
    param: &Tensor,
    grad: &Tensor,
    state: &mut State,
    k: StepCoefficients,
) -> Result<()> {
    if grad.shape() != param.shape() {
        candle_core::bail!(
            "amsgrad: parameter {:?}, gradient {:?}",
            param.dims(),
            grad.dims()
        );
    }
    if let State::Host(host) = state {
        if host.m.len() != param.elem_count() {
            candle_core::bail!(
                "amsgrad: parameter has {} values, state {}",
                param.elem_count(),
                host.m.len()
            );
        }
        let upload = |v: &[f32]| Tensor::from_slice(v, param.shape(), param.device());
        *state = State::Device {
            m: upload(&host.m)?,
            v: upload(&host.v)?,
            v_max: upload(&host.v_max)?,
        };
    }
    let State::Device { m, v, v_max } = state else {
        unreachable!("the state was just moved to the device")
    };
    let g = grad.affine(f64::from(k.grad_scale), 0.0)?;
    *m = (m.affine(f64::from(k.beta1), 0.0)? + g.affine(f64::from(k.one_minus_beta1), 0.0)?)?;
    *v = (v.affine(f64::from(k.beta2), 0.0)?
        + g.sqr()?.affine(f64::from(k.one_minus_beta2), 0.0)?)?;
    *v_max = v_max.maximum(&*v)?;
    let denom = v_max
        .sqrt()?
        .affine(1.0 / f64::from(k.bias_correction2_sqrt), f64::from(k.eps))?;
    let step = (&*m / denom)?.affine(f64::from(k.step_size), 0.0)?;
    param.slice_set(&(param.detach() - step)?, 0, 0)
}

/// The sum of the squares of `values`, in f64: one tensor's part of [`grad_norm`].
pub(crate) fn sum_of_squares(values: &[f32]) -> f64 {
    values.iter().map(|&x| f64::from(x) * f64::from(x)).sum()
}

/// The global L2 norm of all gradients together, as PyTorch's `clip_grad_norm_` measures it.
pub fn grad_norm(grads: &[Option<Tensor>]) -> Result<f64> {
    let mut sum = 0.0f64;
    let mut on_device = Vec::new();
    for grad in grads.iter().flatten() {
        let grad = grad.contiguous()?;
        let (storage, layout) = grad.storage_and_layout();
        match &*storage {
            Storage::Cpu(cpu) => sum += sum_of_squares(f32_slice(cpu, layout)?),
            _ => on_device.push(grad.sqr()?.sum_all()?),
        }
    }
    if !on_device.is_empty() {
        // Summed on the device (in f32); one scalar comes down.
        sum += f64::from(
            Tensor::stack(&on_device, 0)?
                .sum_all()?
                .to_scalar::<f32>()?,
        );
    }
    Ok(sum.sqrt())
}

/// The factor PyTorch's `clip_grad_norm_` multiplies every gradient by:
/// `min(1, max_norm / (norm + 1e-6))`.
pub fn clip_coefficient(norm: f64, max_norm: f64) -> f64 {
    (max_norm / (norm + 1e-6)).min(1.0)
}

#[cfg(test)]
mod tests {
    use candle_core::{Device, Var};

    use super::*;

    fn values(t: &Tensor) -> Vec<f32> {
        t.to_vec1::<f32>().unwrap()
    }

    /// Two steps worked by hand, lr 0.1, β = (0.9, 0.999), ε = 1e-8, parameters [1, −1].
    /// Step 1, g = [0.5, −2]: m = [0.05, −0.2], v = [0.00025, 0.004] = v_max;
    /// bias corrections 0.1 and 0.001, so the denominator is √v_max/√0.001 + ε = [0.5, 2] and
    /// p ← p − (0.1/0.1)·m/denominator = [1 − 0.1, −1 + 0.1] = [0.9, −0.9] (Adam's first step
    /// is lr·sign(g)).
    /// Step 2, g = [0, 0]: m = [0.045, −0.18], v = 0.999·v = [0.00024975, 0.003996] falls
    /// below v_max, which keeps [0.00025, 0.004]; corrections 1 − 0.9² = 0.19 and
    /// 1 − 0.999² = 0.001999; denominator √v_max/√0.001999 = [0.3536418, 1.4145673];
    /// p ← [0.9 − (0.1/0.19)·0.045/0.3536418, −0.9 + (0.1/0.19)·0.18/1.4145673]
    ///   = [0.8330277, −0.8330277]. (With v instead of v_max it would be 0.8329984.)
    #[test]
    fn two_amsgrad_steps_worked_by_hand() {
        for device in model::testing::devices("two_amsgrad_steps_worked_by_hand") {
            two_steps_by_hand_on(&device);
        }
    }

    fn two_steps_by_hand_on(device: &Device) {
        let p = Var::new(&[1.0f32, -1.0], device).unwrap();
        let params = [p.as_tensor().clone()];
        let config = AmsGradConfig {
            lr: 0.1,
            ..AmsGradConfig::default()
        };
        let mut opt = AmsGrad::new([2], config);
        let g1 = Tensor::new(&[0.5f32, -2.0], device).unwrap();
        opt.step(&params, &[Some(g1)], 1.0).unwrap();
        let after1 = values(p.as_tensor());
        assert!(
            (after1[0] - 0.9).abs() < 1e-6 && (after1[1] + 0.9).abs() < 1e-6,
            "{after1:?}"
        );
        assert_eq!(opt.moments().unwrap()[0].v_max, opt.moments().unwrap()[0].v);
        let g2 = Tensor::new(&[0.0f32, 0.0], device).unwrap();
        opt.step(&params, &[Some(g2)], 1.0).unwrap();
        let after2 = values(p.as_tensor());
        assert!((after2[0] - 0.833_027_7).abs() < 2e-6, "{after2:?}");
        assert!((after2[1] + 0.833_027_7).abs() < 2e-6, "{after2:?}");
        let state = &opt.moments().unwrap()[0];
        assert!((state.v_max[0] - 0.00025).abs() < 1e-10 && state.v[0] < state.v_max[0]);
        assert!((state.m[1] + 0.18).abs() < 1e-6);
        assert_eq!(opt.steps(), 2);
    }

    #[test]
    fn a_parameter_without_gradient_is_left_alone() {
        let device = Device::Cpu;
        let a = Var::new(&[1.0f32], &device).unwrap();
        let b = Var::new(&[2.0f32], &device).unwrap();
        let params = [a.as_tensor().clone(), b.as_tensor().clone()];
        let mut opt = AmsGrad::new([1, 1], AmsGradConfig::default());
        let g = Tensor::new(&[1.0f32], &device).unwrap();
        opt.step(&params, &[Some(g), None], 1.0).unwrap();
        assert!(values(a.as_tensor())[0] < 1.0);
        assert_eq!(values(b.as_tensor()), [2.0]);
        assert_eq!(opt.moments().unwrap()[1].m, [0.0]);
    }

    /// Gradients [3, 4] and [12]: global norm √(9 + 16 + 144) = 13. Clipped at 10 every
    /// gradient is multiplied by 10/(13 + 1e-6) = 0.7692307; at 20 it is left alone.
    #[test]
    fn gradient_clipping_worked_by_hand() {
        let device = Device::Cpu;
        let grads = [
            Some(Tensor::new(&[3.0f32, 4.0], &device).unwrap()),
            None,
            Some(Tensor::new(&[12.0f32], &device).unwrap()),
        ];
        let norm = grad_norm(&grads).unwrap();
        assert!((norm - 13.0).abs() < 1e-12);
        assert!((clip_coefficient(norm, PAPER_MAX_GRAD_NORM) - 0.769_230_7).abs() < 1e-7);
        assert_eq!(clip_coefficient(norm, 20.0), 1.0);
    }

    /// Three steps (one with its gradient scaled) on a parameter on `device`, through the
    /// device ops or (on the CPU) the fused op: the parameter and its moments after them.
    fn three_steps(device: &Device, device_ops: bool) -> (Vec<f32>, Moments) {
        let config = AmsGradConfig {
            lr: 0.01,
            ..AmsGradConfig::default()
        };
        let p = Var::new(&[0.3f32, -0.7, 1.1, 0.0], device).unwrap();
        let mut opt = AmsGrad::new([4], config);
        for (g, scale) in [
            ([2.0f32, -1.0, 0.5, 0.0], 1.0),
            ([0.1, 0.2, -3.0, 1.0], 0.5),
            ([0.0, 0.0, 0.0, 0.0], 1.0),
        ] {
            let g = Tensor::new(&g, device).unwrap();
            let k = opt.next_step(scale);
            let state = &mut opt.states[0];
            if device_ops {
                step_on_device(p.as_tensor(), &g, state, k).unwrap();
            } else {
                step_on_host(p.as_tensor(), &g, state, k).unwrap();
            }
        }
        let moments = opt.moments().unwrap().remove(0);
        (values(p.as_tensor()), moments)
    }

    /// The same to float rounding (the device ops multiply by 1/√(1−β2^t) where the fused op
    /// divides).
    fn assert_close(a: &(Vec<f32>, Moments), b: &(Vec<f32>, Moments)) {
        let close = |a: &[f32], b: &[f32], what: &str| {
            for (x, y) in a.iter().zip(b) {
                assert!(
                    (x - y).abs() <= 1e-6 * x.abs().max(1e-3),
                    "{what}: {a:?} vs {b:?}"
                );
            }
        };
        assert_ne!(a.0, [0.3, -0.7, 1.1, 0.0], "the steps moved nothing");
        close(&a.0, &b.0, "parameters");
        close(&a.1.m, &b.1.m, "m");
        close(&a.1.v, &b.1.v, "v");
        close(&a.1.v_max, &b.1.v_max, "v_max");
    }

    /// The GPU's arithmetic (device ops, moments moved to the device at the first step), run
    /// on the CPU so that every machine checks it, gives the fused op's values.
    #[test]
    fn the_device_ops_step_matches_the_fused_step() {
        let fused = three_steps(&Device::Cpu, false);
        assert_close(&fused, &three_steps(&Device::Cpu, true));
    }

    /// On the GPU (where there is one) the same three steps give the fused CPU path's values.
    #[test]
    fn the_gpu_step_matches_the_cpu_step() {
        let Some(gpu) = model::testing::gpu("the_gpu_step_matches_the_cpu_step") else {
            return;
        };
        assert_close(&three_steps(&Device::Cpu, false), &three_steps(&gpu, true));
    }

    /// A step with a gradient scale equals a step on gradients scaled beforehand.
    #[test]
    fn the_gradient_scale_applies_before_the_moments() {
        let device = Device::Cpu;
        let start = [0.3f32, -0.7, 1.1];
        let g = [2.0f32, -1.0, 0.5];
        let run = |grad: Vec<f32>, scale: f64| {
            let p = Var::new(&start, &device).unwrap();
            let mut opt = AmsGrad::new([3], AmsGradConfig::default());
            let grad = Tensor::new(grad.as_slice(), &device).unwrap();
            for _ in 0..3 {
                opt.step(&[p.as_tensor().clone()], &[Some(grad.clone())], scale)
                    .unwrap();
            }
            (values(p.as_tensor()), opt)
        };
        let (scaled, a) = run(g.to_vec(), 0.25);
        let (pre, b) = run(g.iter().map(|x| x * 0.25).collect(), 1.0);
        assert_eq!(scaled, pre);
        assert_eq!(a, b);
    }
}

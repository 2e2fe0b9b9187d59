//! The LSTM cell unrolled over one episode as one CPU op, with back-propagation through time
//! written out.
//!
//! Stock candle ops record every step's recurrent product with its own transposed weight and
//! accumulate a full `[4H, H]` weight gradient per step; here the steps run in one op and the
//! recurrent weight's gradient is one gemm over all steps at the end.
//!
//! Arguments: the input gates `x·W_ihᵀ + b_ih + b_hh` of every step `[T, 4H]` (gate order i, f,
//! g, o as PyTorch's), the recurrent weight `W_hh` `[4H, H]` and the start state `[2, H]`
//! (h₀; c₀). Output `[T, 2H]`: row t is (h_t, c_t).

use std::sync::Mutex;

use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Storage, Tensor};

use crate::kernels::{View, matmul};
use crate::tensor_ops::f32_slice;

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// What the forward keeps: activated gates `[T, 4H]`, cell states `[T + 1, H]` (c₀ first),
/// hidden states `[T + 1, H]` (h₀ first) and tanh of each new cell state `[T, H]`.
#[derive(Default)]
struct Saved {
    gates: Vec<f32>,
    c: Vec<f32>,
    h: Vec<f32>,
    tanh_c: Vec<f32>,
}

/// The unrolled LSTM; one instance per forward pass.
#[derive(Default)]
pub struct LstmSequenceOp {
    saved: Mutex<Saved>,
}

fn slice<'a>(storage: &'a Storage, layout: &Layout) -> Result<&'a [f32]> {
    match storage {
        Storage::Cpu(cpu) => f32_slice(cpu, layout),
        _ => candle_core::bail!("lstm sequence: backward on a non-CPU device"),
    }
}

impl CustomOp3 for LstmSequenceOp {
    fn name(&self) -> &'static str {
        "lstm-sequence"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (x_gates, w_hh, state) = (f32_slice(s1, l1)?, f32_slice(s2, l2)?, f32_slice(s3, l3)?);
        let (steps, four_h) = l1.shape().dims2()?;
        let h_size = four_h / 4;
        if l2.dims() != [four_h, h_size] || l3.dims() != [2, h_size] || four_h % 4 != 0 {
            candle_core::bail!(
                "lstm sequence: gates {:?}, W_hh {:?} and state {:?} do not fit",
                l1.dims(),
                l2.dims(),
                l3.dims()
            );
        }
        let mut saved = Saved {
            gates: vec![0.0; steps * four_h],
            c: Vec::with_capacity((steps + 1) * h_size),
            h: Vec::with_capacity((steps + 1) * h_size),
            tanh_c: Vec::with_capacity(steps * h_size),
        };
        saved.h.extend_from_slice(&state[..h_size]);
        saved.c.extend_from_slice(&state[h_size..]);
        let mut out = Vec::with_capacity(steps * 2 * h_size);
        for t in 0..steps {
            let g = &mut saved.gates[t * four_h..(t + 1) * four_h];
            let h_prev = &saved.h[t * h_size..(t + 1) * h_size];
            // g = h_{t−1} · W_hhᵀ, then the input gates on top.
            matmul(
                g,
                1,
                four_h,
                h_size,
                View::row_major(h_prev, h_size),
                View::transposed(w_hh, h_size),
            );
            for (g, &x) in g.iter_mut().zip(&x_gates[t * four_h..(t + 1) * four_h]) {
                *g += x;
            }
            let (i, rest) = g.split_at_mut(h_size);
            let (f, rest) = rest.split_at_mut(h_size);
            let (gg, o) = rest.split_at_mut(h_size);
            i.iter_mut().for_each(|v| *v = sigmoid(*v));
            f.iter_mut().for_each(|v| *v = sigmoid(*v));
            gg.iter_mut().for_each(|v| *v = v.tanh());
            o.iter_mut().for_each(|v| *v = sigmoid(*v));
            for j in 0..h_size {
                let c = f[j] * saved.c[t * h_size + j] + i[j] * gg[j];
                let tc = c.tanh();
                saved.c.push(c);
                saved.tanh_c.push(tc);
                saved.h.push(o[j] * tc);
            }
            out.extend_from_slice(&saved.h[(t + 1) * h_size..(t + 2) * h_size]);
            out.extend_from_slice(&saved.c[(t + 1) * h_size..(t + 2) * h_size]);
        }
        *self.saved.lock().expect("lstm state poisoned") = saved;
        Ok((CpuStorage::F32(out), Shape::from((steps, 2 * h_size))))
    }

    fn bwd(
        &self,
        x_gates: &Tensor,
        w_hh: &Tensor,
        state: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (steps, four_h) = x_gates.dims2()?;
        let h_size = four_h / 4;
        let saved = self.saved.lock().expect("lstm state poisoned");
        let grad_res = grad_res.contiguous()?;
        let w_c = w_hh.contiguous()?;
        let (gs, gl) = grad_res.storage_and_layout();
        let (ws, wl) = w_c.storage_and_layout();
        let (d_out, w) = (slice(&gs, gl)?, slice(&ws, wl)?);
        let mut d_gates = vec![0.0f32; steps * four_h];
        let mut dh_next = vec![0.0f32; h_size];
        let mut dc_next = vec![0.0f32; h_size];
        for t in (0..steps).rev() {
            let gates = &saved.gates[t * four_h..(t + 1) * four_h];
            let (i, f, gg, o) = (
                &gates[..h_size],
                &gates[h_size..2 * h_size],
                &gates[2 * h_size..3 * h_size],
                &gates[3 * h_size..],
            );
            let c_prev = &saved.c[t * h_size..(t + 1) * h_size];
            let tanh_c = &saved.tanh_c[t * h_size..(t + 1) * h_size];
            let d_row = &d_out[t * 2 * h_size..(t + 1) * 2 * h_size];
            let dg = &mut d_gates[t * four_h..(t + 1) * four_h];
            for j in 0..h_size {
                let dh = d_row[j] + dh_next[j];
                let dc = d_row[h_size + j] + dc_next[j] + dh * o[j] * (1.0 - tanh_c[j] * tanh_c[j]);
                dg[j] = dc * gg[j] * i[j] * (1.0 - i[j]);
                dg[h_size + j] = dc * c_prev[j] * f[j] * (1.0 - f[j]);
                dg[2 * h_size + j] = dc * i[j] * (1.0 - gg[j] * gg[j]);
                dg[3 * h_size + j] = dh * tanh_c[j] * o[j] * (1.0 - o[j]);
                dc_next[j] = dc * f[j];
            }
            // dh_{t−1} = dgates_t · W_hh.
            matmul(
                &mut dh_next,
                1,
                h_size,
                four_h,
                View::row_major(dg, four_h),
                View::row_major(w, h_size),
            );
        }
        // dW_hh = Σ_t dgates_tᵀ · h_{t−1}: [4H, T] · [T, H].
        let mut d_w = vec![0.0f32; four_h * h_size];
        if steps > 0 {
            matmul(
                &mut d_w,
                four_h,
                h_size,
                steps,
                View::transposed(&d_gates, four_h),
                View::row_major(&saved.h[..steps * h_size], h_size),
            );
        }
        let device = x_gates.device();
        let mut d_state = dh_next;
        d_state.extend_from_slice(&dc_next);
        let d_state = match state.track_op() {
            true => Some(Tensor::from_vec(d_state, (2, h_size), device)?),
            false => None,
        };
        Ok((
            Some(Tensor::from_vec(d_gates, (steps, four_h), device)?),
            Some(Tensor::from_vec(d_w, (four_h, h_size), device)?),
            d_state,
        ))
    }
}

#[cfg(test)]
mod tests {
    use candle_core::{Device, Var};

    use super::*;
    use crate::testing::{max_abs_diff, random_values};

    fn flat(t: &Tensor) -> Vec<f32> {
        t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
    }

    /// PyTorch's LSTMCell equations, one step at a time, in stock candle ops.
    fn stock(x_gates: &Tensor, w_hh: &Tensor, state: &Tensor) -> Tensor {
        let (steps, four_h) = x_gates.dims2().unwrap();
        let n = four_h / 4;
        let mut h = state.narrow(0, 0, 1).unwrap();
        let mut c = state.narrow(0, 1, 1).unwrap();
        let mut rows = Vec::new();
        for t in 0..steps {
            let g =
                (x_gates.narrow(0, t, 1).unwrap() + h.matmul(&w_hh.t().unwrap()).unwrap()).unwrap();
            let part = |k: usize| g.narrow(1, k * n, n).unwrap();
            let sig = |x: Tensor| candle_nn::ops::sigmoid(&x).unwrap();
            let (i, f, gg, o) = (
                sig(part(0)),
                sig(part(1)),
                part(2).tanh().unwrap(),
                sig(part(3)),
            );
            c = ((f * &c).unwrap() + (i * gg).unwrap()).unwrap();
            h = (o * c.tanh().unwrap()).unwrap();
            rows.push(Tensor::cat(&[&h, &c], 1).unwrap());
        }
        Tensor::cat(&rows, 0).unwrap()
    }

    /// Outputs and the gradients of all three arguments agree with the stock unrolled cell,
    /// for a random weighting of every output (h and c of every step).
    #[test]
    fn the_unrolled_op_matches_stock_steps_and_their_gradients() {
        let device = Device::Cpu;
        let (steps, n) = (7, 16);
        let x = Var::from_vec(random_values(steps * 4 * n, 1), (steps, 4 * n), &device).unwrap();
        let w: Vec<f32> = random_values(4 * n * n, 2)
            .iter()
            .map(|v| v * 0.5)
            .collect();
        let w = Var::from_vec(w, (4 * n, n), &device).unwrap();
        let s = Var::from_vec(random_values(2 * n, 3), (2, n), &device).unwrap();
        let fused = x
            .as_tensor()
            .apply_op3(w.as_tensor(), s.as_tensor(), LstmSequenceOp::default())
            .unwrap();
        let reference = stock(x.as_tensor(), w.as_tensor(), s.as_tensor());
        assert!(max_abs_diff(&flat(&fused), &flat(&reference)) < 1e-5);
        let weights =
            Tensor::from_vec(random_values(steps * 2 * n, 4), (steps, 2 * n), &device).unwrap();
        let g1 = (fused * &weights)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let g2 = (reference * &weights)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        for (name, var) in [("x_gates", &x), ("w_hh", &w), ("state", &s)] {
            let a = flat(g1.get(var.as_tensor()).unwrap());
            let b = flat(g2.get(var.as_tensor()).unwrap());
            assert!(
                b.iter().any(|v| v.abs() > 1e-3),
                "{name}: reference gradient is ~0"
            );
            let diff = max_abs_diff(&a, &b);
            assert!(diff < 1e-4, "{name}: gradients differ by {diff}");
        }
    }
}

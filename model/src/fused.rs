//! The whole conv block as one candle op on the CPU, with its own backward.
//!
//! Forward, per layer: im2col of the channels-last input (`[N·P, 9·C_in]`, columns ordered
//! kernel row, kernel column, input channel), one gemm with the reordered kernel
//! (`[9·C_in, C_out]`), per-sample per-channel normalisation over the P output positions,
//! scale and shift, ReLU. The intermediate results the backward needs (im2col matrices,
//! normalised values, inverse deviations, activations) are kept in the op. Backward, per layer
//! from the last: ReLU mask, scale/shift gradients, the normalisation's backward, the kernel
//! gradient as one gemm, and, for all but the first layer, the input gradient as one gemm and
//! col2im. The observation gets no gradient: nothing needs it.
//!
//! On a CPU with AVX-512F the convolutions, kernel gradients and (from 16 input channels) input
//! gradients run as the direct kernels of module `direct` instead: each layer keeps its
//! zero-padded input in place of the im2col matrix, and no gemm or col2im is needed. The
//! group functions are compiled for AVX-512 there as well, so their element-wise loops
//! vectorise 16 wide.
//!
//! The op's arguments are the `u8` stacks and all conv-block parameters concatenated in
//! [`crate::Policy::params`] order (conv weight, norm scale, norm shift, per layer); its output
//! is `[N, C·3·3]`, flattened channel-major like PyTorch.

use std::sync::Mutex;

use candle_core::{CpuStorage, CustomOp2, Layout, Result, Shape, Storage, Tensor};
use proto::{OBS_HEIGHT, OBS_WIDTH, STACK_BYTES, STACK_CHANNELS};

use rayon::prelude::*;

use crate::direct::{self, Conv};
use crate::kernels::{NORM_EPS, View, give, matmul, sample_groups, take};
use crate::tensor_ops::f32_slice;

/// One layer's geometry.
#[derive(Debug, Clone, Copy)]
struct Geometry {
    side_in: usize,
    side_out: usize,
    c_in: usize,
    c_out: usize,
}

impl Geometry {
    fn positions(&self) -> usize {
        self.side_out * self.side_out
    }

    fn k(&self) -> usize {
        9 * self.c_in
    }

    /// Values of this layer in the packed parameters: kernel, scale, shift.
    fn n_params(&self) -> usize {
        self.c_out * self.k() + 2 * self.c_out
    }

    fn conv(&self) -> Conv {
        Conv {
            side_in: self.side_in,
            side_out: self.side_out,
            c_in: self.c_in,
            c_out: self.c_out,
        }
    }
}

fn geometries(channels: &[usize; 4]) -> [Geometry; 4] {
    let mut side = OBS_HEIGHT;
    let mut c_in = STACK_CHANNELS;
    channels.map(|c_out| {
        let g = Geometry {
            side_in: side,
            side_out: (side - 1) / 2 + 1,
            c_in,
            c_out,
        };
        side = g.side_out;
        c_in = c_out;
        g
    })
}

/// What one layer's forward keeps for the backward.
struct LayerSaved {
    /// The layer's input as its kernel gradient reads it: the im2col matrix, or on the direct
    /// path the zero-padded input.
    input: Vec<f32>,
    xhat: Vec<f32>,
    rstd: Vec<f32>,
}

/// What a forward pass keeps: per layer, and the output of each layer (`acts[l]`, channels
/// last).
#[derive(Default)]
struct Saved {
    layers: Vec<LayerSaved>,
    acts: Vec<Vec<f32>>,
}

/// The conv block op; one instance per forward pass, holding that pass's intermediates.
pub struct ConvBlockOp {
    layers: [Geometry; 4],
    /// Per layer: the direct kernels (module `direct`), or im2col and gemm.
    direct: [bool; 4],
    keep: bool,
    saved: Mutex<Vec<(std::ops::Range<usize>, Saved)>>,
}

impl ConvBlockOp {
    /// The op for a block with these output channels; `keep` saves what a backward needs.
    /// Each layer takes the direct kernels where this CPU and its shape allow (`im2col`
    /// forces im2col and gemm everywhere).
    pub fn new(channels: &[usize; 4], keep: bool, im2col: bool) -> ConvBlockOp {
        let layers = geometries(channels);
        ConvBlockOp {
            direct: layers.map(|g| !im2col && g.conv().direct()),
            layers,
            keep,
            saved: Mutex::new(Vec::new()),
        }
    }

    /// Values in the packed parameters the op expects.
    pub fn n_params(&self) -> usize {
        self.layers.iter().map(Geometry::n_params).sum()
    }
}

/// im2col of one sample for a 3×3 stride-2 pad-1 conv: `image` `[S, S, C]` → `cols`
/// `[P, 9·C]`, each value converted by `value` (the observation's bytes are scaled to [0, 1]
/// here). For a given kernel row the three kernel columns read three neighbouring input
/// pixels, so each kernel row is one contiguous run of 3·C values away from the border.
#[inline(always)]
fn im2col<T: Copy>(image: &[T], g: Geometry, cols: &mut [f32], value: impl Fn(T) -> f32) {
    let (s, so, c) = (g.side_in, g.side_out, g.c_in);
    let copy = |dst: &mut [f32], src: &[T]| {
        for (d, &v) in dst.iter_mut().zip(src) {
            *d = value(v);
        }
    };
    for (row, dst) in cols.chunks_exact_mut(9 * c).enumerate() {
        let (oh, ow) = (row / so, row % so);
        for (kh, seg) in dst.chunks_exact_mut(3 * c).enumerate() {
            let ih = (2 * oh + kh).wrapping_sub(1);
            if ih >= s {
                seg.fill(0.0);
                continue;
            }
            let line = &image[ih * s * c..(ih + 1) * s * c];
            let iw0 = (2 * ow).wrapping_sub(1);
            if iw0 < s && iw0 + 2 < s {
                copy(seg, &line[iw0 * c..(iw0 + 3) * c]);
                continue;
            }
            for (kw, chunk) in seg.chunks_exact_mut(c).enumerate() {
                let iw = (2 * ow + kw).wrapping_sub(1);
                if iw < s {
                    copy(chunk, &line[iw * c..(iw + 1) * c]);
                } else {
                    chunk.fill(0.0);
                }
            }
        }
    }
}

/// The adjoint of [`im2col`] for one sample: `image` `[S, S, C]` = the sum of `cols`
/// `[P, 9·C]` over the positions each value was copied to.
#[inline(always)]
fn col2im(cols: &[f32], g: Geometry, image: &mut [f32]) {
    let (s, so, c) = (g.side_in, g.side_out, g.c_in);
    image.fill(0.0);
    for (row, src) in cols.chunks_exact(9 * c).enumerate() {
        let (oh, ow) = (row / so, row % so);
        for (kh, seg) in src.chunks_exact(3 * c).enumerate() {
            let ih = (2 * oh + kh).wrapping_sub(1);
            if ih >= s {
                continue;
            }
            let line = &mut image[ih * s * c..(ih + 1) * s * c];
            let iw0 = (2 * ow).wrapping_sub(1);
            if iw0 < s && iw0 + 2 < s {
                for (d, &v) in line[iw0 * c..(iw0 + 3) * c].iter_mut().zip(seg) {
                    *d += v;
                }
                continue;
            }
            for (kw, chunk) in seg.chunks_exact(c).enumerate() {
                let iw = (2 * ow + kw).wrapping_sub(1);
                if iw < s {
                    for (d, &v) in line[iw * c..(iw + 1) * c].iter_mut().zip(chunk) {
                        *d += v;
                    }
                }
            }
        }
    }
}

/// The kernel `[C_out, C_in, 3, 3]` as the gemm's right operand `[9·C_in, C_out]`.
fn kernel_to_gemm(w: &[f32], g: Geometry) -> Vec<f32> {
    let mut out = vec![0.0; g.k() * g.c_out];
    for co in 0..g.c_out {
        for ci in 0..g.c_in {
            for k in 0..9 {
                out[(k * g.c_in + ci) * g.c_out + co] = w[(co * g.c_in + ci) * 9 + k];
            }
        }
    }
    out
}

/// The kernel `[C_out, C_in, 3, 3]` as the transpose of the gemm operand, `[C_out, 9·C_in]`
/// (each row ordered kernel row, kernel column, input channel), for the direct input gradient.
fn kernel_to_gemm_transposed(w: &[f32], g: Geometry) -> Vec<f32> {
    let mut out = vec![0.0; g.k() * g.c_out];
    for co in 0..g.c_out {
        for ci in 0..g.c_in {
            for k in 0..9 {
                out[co * g.k() + k * g.c_in + ci] = w[(co * g.c_in + ci) * 9 + k];
            }
        }
    }
    out
}

/// A kernel gradient `[9·C_in, C_out]` back in the parameter's layout `[C_out, C_in, 3, 3]`.
fn gemm_to_kernel(d: &[f32], g: Geometry, out: &mut [f32]) {
    for co in 0..g.c_out {
        for ci in 0..g.c_in {
            for k in 0..9 {
                out[(co * g.c_in + ci) * 9 + k] = d[(k * g.c_in + ci) * g.c_out + co];
            }
        }
    }
}

/// Per-sample, per-channel normalisation of `y` `[N·P, C]` in place (to x̂), with the layer's
/// output `relu(γ·x̂ + β)` written to `out` in the same pass; returns the inverse standard
/// deviations `[N, C]`.
#[inline(always)]
fn normalise(
    y: &mut [f32],
    out: &mut [f32],
    (gamma, beta): (&[f32], &[f32]),
    (n, p, c): (usize, usize, usize),
) -> Vec<f32> {
    let mut rstd = vec![0.0; n * c];
    let mut mean = vec![0.0f32; c];
    let mut var = vec![0.0f32; c];
    for sample in 0..n {
        let block = &mut y[sample * p * c..(sample + 1) * p * c];
        mean.fill(0.0);
        var.fill(0.0);
        for row in block.chunks_exact(c) {
            for (m, &v) in mean.iter_mut().zip(row) {
                *m += v;
            }
        }
        mean.iter_mut().for_each(|m| *m /= p as f32);
        for row in block.chunks_exact(c) {
            for ((s, &v), &m) in var.iter_mut().zip(row).zip(&mean) {
                *s += (v - m) * (v - m);
            }
        }
        let r = &mut rstd[sample * c..(sample + 1) * c];
        for (r, &s) in r.iter_mut().zip(&var) {
            *r = 1.0 / (s / p as f32 + NORM_EPS as f32).sqrt();
        }
        let out_block = &mut out[sample * p * c..(sample + 1) * p * c];
        for (row, o_row) in block.chunks_exact_mut(c).zip(out_block.chunks_exact_mut(c)) {
            for (((((v, o), &m), &r), &ga), &be) in row
                .iter_mut()
                .zip(o_row)
                .zip(&mean)
                .zip(r.iter())
                .zip(gamma)
                .zip(beta)
            {
                *v = (*v - m) * r;
                *o = (ga * *v + be).max(0.0);
            }
        }
    }
    rstd
}

impl ConvBlockOp {
    /// The forward pass of one group of `n` samples on this thread: the flattened output and
    /// what the backward needs.
    fn forward_group(&self, stacks: &[u8], params: &[f32], n: usize) -> (Vec<f32>, Saved) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F.
            return unsafe { self.forward_group_avx512(stacks, params, n) };
        }
        self.forward_group_any(stacks, params, n)
    }

    /// [`ConvBlockOp::forward_group`] compiled for AVX-512: its element-wise loops (im2col,
    /// padding, normalisation) vectorise 16 wide.
    ///
    /// # Safety
    /// The CPU must have AVX-512F.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn forward_group_avx512(
        &self,
        stacks: &[u8],
        params: &[f32],
        n: usize,
    ) -> (Vec<f32>, Saved) {
        self.forward_group_any(stacks, params, n)
    }

    #[inline(always)]
    fn forward_group_any(&self, stacks: &[u8], params: &[f32], n: usize) -> (Vec<f32>, Saved) {
        // The observation's bytes, channels last.
        let plane = OBS_HEIGHT * OBS_WIDTH;
        let mut pixels = vec![0u8; n * STACK_BYTES];
        for (src, dst) in stacks
            .chunks_exact(STACK_BYTES)
            .zip(pixels.chunks_exact_mut(STACK_BYTES))
        {
            for (ch, src_plane) in src.chunks_exact(plane).enumerate() {
                for (pos, &v) in src_plane.iter().enumerate() {
                    dst[pos * STACK_CHANNELS + ch] = v;
                }
            }
        }
        let mut acts: Vec<Vec<f32>> = Vec::with_capacity(4);
        let mut layers = Vec::with_capacity(4);
        let mut offset = 0;
        for (g, direct) in self.layers.into_iter().zip(self.direct) {
            let (p, k, c) = (g.positions(), g.k(), g.c_out);
            let w = kernel_to_gemm(&params[offset..offset + c * k], g);
            let gamma = &params[offset + c * k..offset + c * k + c];
            let beta = &params[offset + c * k + c..offset + g.n_params()];
            offset += g.n_params();
            // The layer's input, one sample at a time: padded for the direct kernels, or
            // unfolded by im2col (the observation's bytes scaled to [0, 1] on the way).
            let per_sample = if direct { g.conv().padded_len() } else { p * k };
            let mut input = take(n * per_sample);
            let image_len = g.side_in * g.side_in * g.c_in;
            let chunks = input.chunks_exact_mut(per_sample);
            match (acts.last(), direct) {
                (None, true) => {
                    for (image, chunk) in pixels.chunks_exact(image_len).zip(chunks) {
                        direct::pad(image, g.conv(), chunk, |v| f32::from(v) * (1.0 / 255.0));
                    }
                }
                (Some(act), true) => {
                    for (image, chunk) in act.chunks_exact(image_len).zip(chunks) {
                        direct::pad(image, g.conv(), chunk, |v| v);
                    }
                }
                (None, false) => {
                    for (image, chunk) in pixels.chunks_exact(image_len).zip(chunks) {
                        im2col(image, g, chunk, |v| f32::from(v) * (1.0 / 255.0));
                    }
                }
                (Some(act), false) => {
                    for (image, chunk) in act.chunks_exact(image_len).zip(chunks) {
                        im2col(image, g, chunk, |v| v);
                    }
                }
            }
            let mut xhat = take(n * p * c);
            if direct {
                for (padded, out) in input
                    .chunks_exact(per_sample)
                    .zip(xhat.chunks_exact_mut(p * c))
                {
                    direct::forward(padded, &w, g.conv(), out);
                }
            } else {
                matmul(
                    &mut xhat,
                    n * p,
                    c,
                    k,
                    View::row_major(&input, k),
                    View::row_major(&w, c),
                );
            }
            let mut out = take(n * p * c);
            let rstd = normalise(&mut xhat, &mut out, (gamma, beta), (n, p, c));
            acts.push(out);
            layers.push(LayerSaved { input, xhat, rstd });
        }
        // Channels last [N, P, C] → PyTorch's flattening [N, C, P].
        let x = acts.last().expect("output");
        let last = self.layers[3];
        let (p, c) = (last.positions(), last.c_out);
        let mut flat = vec![0.0; n * p * c];
        for (dst, src) in flat.chunks_exact_mut(p * c).zip(x.chunks_exact(p * c)) {
            for (pos, px) in src.chunks_exact(c).enumerate() {
                for (ch, &v) in px.iter().enumerate() {
                    dst[ch * p + pos] = v;
                }
            }
        }
        (flat, Saved { layers, acts })
    }

    /// The forward pass of `n` samples, one group per thread.
    fn forward(&self, stacks: &[u8], params: &[f32], n: usize) -> Vec<f32> {
        let groups = sample_groups(n);
        let run = |r: &std::ops::Range<usize>| {
            let group = &stacks[r.start * STACK_BYTES..r.end * STACK_BYTES];
            self.forward_group(group, params, r.len())
        };
        let results: Vec<(Vec<f32>, Saved)> = match groups.len() {
            1 => groups.iter().map(run).collect(),
            _ => groups.par_iter().map(run).collect(),
        };
        let mut flat = Vec::with_capacity(n * self.out_features());
        let mut saved = Vec::with_capacity(groups.len());
        for (r, (part, group)) in groups.into_iter().zip(results) {
            flat.extend_from_slice(&part);
            saved.push((r, group));
        }
        if self.keep {
            *self.saved.lock().expect("conv block state poisoned") = saved;
        } else {
            saved.into_iter().for_each(|(_, s)| s.recycle());
        }
        flat
    }

    /// Values of one sample's output.
    fn out_features(&self) -> usize {
        let last = self.layers[3];
        last.c_out * last.positions()
    }

    /// The parameters' gradient from every group's kept forward pass, one group per thread.
    fn backward(&self, params: &[f32], grad_out: &[f32]) -> Result<Vec<f32>> {
        let saved = self.saved.lock().expect("conv block state poisoned");
        if saved.is_empty() {
            candle_core::bail!("conv block: backward without a kept forward pass");
        }
        let per = self.out_features();
        let run = |(r, s): &(std::ops::Range<usize>, Saved)| {
            self.backward_group(s, params, &grad_out[r.start * per..r.end * per], r.len())
        };
        let parts: Vec<Vec<f32>> = match saved.len() {
            1 => saved.iter().map(run).collect(),
            _ => saved.par_iter().map(run).collect(),
        };
        let mut parts = parts.into_iter();
        let mut total = parts.next().expect("one group at least");
        for part in parts {
            total.iter_mut().zip(&part).for_each(|(t, &p)| *t += p);
        }
        Ok(total)
    }

    /// The parameters' gradient from one group of `n` samples, on this thread.
    fn backward_group(
        &self,
        saved: &Saved,
        params: &[f32],
        grad_out: &[f32],
        n: usize,
    ) -> Vec<f32> {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F.
            return unsafe { self.backward_group_avx512(saved, params, grad_out, n) };
        }
        self.backward_group_any(saved, params, grad_out, n)
    }

    /// [`ConvBlockOp::backward_group`] compiled for AVX-512, as the forward.
    ///
    /// # Safety
    /// The CPU must have AVX-512F.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn backward_group_avx512(
        &self,
        saved: &Saved,
        params: &[f32],
        grad_out: &[f32],
        n: usize,
    ) -> Vec<f32> {
        self.backward_group_any(saved, params, grad_out, n)
    }

    #[inline(always)]
    fn backward_group_any(
        &self,
        saved: &Saved,
        params: &[f32],
        grad_out: &[f32],
        n: usize,
    ) -> Vec<f32> {
        let last = self.layers[3];
        let (p, c) = (last.positions(), last.c_out);
        // PyTorch's flattening [N, C, P] → channels last [N, P, C].
        let mut grad = take(n * p * c);
        for (dst, src) in grad
            .chunks_exact_mut(p * c)
            .zip(grad_out.chunks_exact(p * c))
        {
            for (pos, px) in dst.chunks_exact_mut(c).enumerate() {
                for (ch, v) in px.iter_mut().enumerate() {
                    *v = src[ch * p + pos];
                }
            }
        }
        let mut grad_params = vec![0.0; self.n_params()];
        let mut offsets = [0; 4];
        let mut offset = 0;
        for (o, g) in offsets.iter_mut().zip(&self.layers) {
            *o = offset;
            offset += g.n_params();
        }
        for (l, g) in self.layers.iter().enumerate().rev() {
            let s = &saved.layers[l];
            let out = &saved.acts[l];
            let (p, k, c) = (g.positions(), g.k(), g.c_out);
            let offset = offsets[l];
            let gamma = &params[offset + c * k..offset + c * k + c];
            let (d_kernel, rest) = grad_params[offset..offset + g.n_params()].split_at_mut(c * k);
            let (d_gamma, d_beta) = rest.split_at_mut(c);
            // Per sample: through ReLU, scale and shift (dz; dγ, dβ; dx̂ = dz·γ in place, and
            // the sums of dx̂ and dx̂·x̂ per channel), then through the normalisation:
            // dy = rstd·(dx̂ − mean(dx̂) − x̂·mean(dx̂·x̂)).
            let mut mean_d = vec![0.0f32; c];
            let mut mean_dx = vec![0.0f32; c];
            let inv_p = 1.0 / p as f32;
            for (((d_block, o_block), x_block), rstd) in grad
                .chunks_exact_mut(p * c)
                .zip(out.chunks_exact(p * c))
                .zip(s.xhat.chunks_exact(p * c))
                .zip(s.rstd.chunks_exact(c))
            {
                mean_d.fill(0.0);
                mean_dx.fill(0.0);
                for ((d_row, o_row), x_row) in d_block
                    .chunks_exact_mut(c)
                    .zip(o_block.chunks_exact(c))
                    .zip(x_block.chunks_exact(c))
                {
                    for (((((((d, &o), &xh), dg), db), &ga), md), mdx) in d_row
                        .iter_mut()
                        .zip(o_row)
                        .zip(x_row)
                        .zip(d_gamma.iter_mut())
                        .zip(d_beta.iter_mut())
                        .zip(gamma)
                        .zip(mean_d.iter_mut())
                        .zip(mean_dx.iter_mut())
                    {
                        let dz = if o > 0.0 { *d } else { 0.0 };
                        *dg += dz * xh;
                        *db += dz;
                        *d = dz * ga;
                        *md += *d;
                        *mdx += *d * xh;
                    }
                }
                mean_d.iter_mut().for_each(|m| *m *= inv_p);
                mean_dx.iter_mut().for_each(|m| *m *= inv_p);
                for (d_row, x_row) in d_block.chunks_exact_mut(c).zip(x_block.chunks_exact(c)) {
                    for ((((d, &xh), &r), &md), &mdx) in d_row
                        .iter_mut()
                        .zip(x_row)
                        .zip(rstd)
                        .zip(&mean_d)
                        .zip(&mean_dx)
                    {
                        *d = r * (*d - md - xh * mdx);
                    }
                }
            }
            // Kernel gradient: colsᵀ · dy, [K, N·P] · [N·P, C], or its direct sums per sample.
            let mut d_w = vec![0.0; k * c];
            if self.direct[l] {
                let per_sample = g.conv().padded_len();
                for (padded, dy) in s
                    .input
                    .chunks_exact(per_sample)
                    .zip(grad.chunks_exact(p * c))
                {
                    direct::kernel_grad(padded, dy, g.conv(), &mut d_w);
                }
            } else {
                matmul(
                    &mut d_w,
                    k,
                    c,
                    n * p,
                    View::transposed(&s.input, k),
                    View::row_major(&grad, c),
                );
            }
            gemm_to_kernel(&d_w, *g, d_kernel);
            if l == 0 {
                break;
            }
            // Input gradient: dy · Wᵀ, [N·P, C] · [C, K], then col2im; or on the direct path
            // summed into a padded image per sample and its interior kept.
            let image_len = g.side_in * g.side_in * g.c_in;
            let mut d_input = take(n * image_len);
            if self.direct[l] && g.conv().direct_input() {
                let w_t = kernel_to_gemm_transposed(&params[offset..offset + c * k], *g);
                let mut padded = take(g.conv().padded_len());
                for (image, dy) in d_input
                    .chunks_exact_mut(image_len)
                    .zip(grad.chunks_exact(p * c))
                {
                    padded.fill(0.0);
                    direct::input_grad(dy, &w_t, g.conv(), &mut padded);
                    direct::unpad(&padded, g.conv(), image);
                }
                give(padded);
            } else {
                let w = kernel_to_gemm(&params[offset..offset + c * k], *g);
                let mut d_cols = take(n * p * k);
                matmul(
                    &mut d_cols,
                    n * p,
                    k,
                    c,
                    View::row_major(&grad, c),
                    View::transposed(&w, c),
                );
                for (image, chunk) in d_input
                    .chunks_exact_mut(image_len)
                    .zip(d_cols.chunks_exact(p * k))
                {
                    col2im(chunk, *g, image);
                }
                give(d_cols);
            }
            give(std::mem::replace(&mut grad, d_input));
        }
        give(grad);
        grad_params
    }
}

impl Saved {
    /// Hands every buffer back to the pool.
    fn recycle(self) {
        for layer in self.layers {
            give(layer.input);
            give(layer.xhat);
            give(layer.rstd);
        }
        self.acts.into_iter().for_each(give);
    }
}

impl Drop for ConvBlockOp {
    fn drop(&mut self) {
        let saved = std::mem::take(self.saved.get_mut().expect("conv block state poisoned"));
        saved.into_iter().for_each(|(_, s)| s.recycle());
    }
}

impl CustomOp2 for ConvBlockOp {
    fn name(&self) -> &'static str {
        "conv-block"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let CpuStorage::U8(stacks) = s1 else {
            candle_core::bail!("conv block: the stacks must be u8");
        };
        let Some((start, end)) = l1.contiguous_offsets() else {
            candle_core::bail!("conv block: the stacks must be contiguous");
        };
        let n = l1.dims()[0];
        let params = f32_slice(s2, l2)?;
        if params.len() != self.n_params() || end - start != n * STACK_BYTES {
            candle_core::bail!(
                "conv block: {} parameters for {} and stacks {:?}",
                params.len(),
                self.n_params(),
                l1.dims()
            );
        }
        let flat = self.forward(&stacks[start..end], params, n);
        let last = self.layers[3];
        let shape = Shape::from((n, last.c_out * last.positions()));
        Ok((CpuStorage::F32(flat), shape))
    }

    fn bwd(
        &self,
        _stacks: &Tensor,
        params: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let grad_res = grad_res.contiguous()?;
        let params_c = params.contiguous()?;
        let (gs, gl) = grad_res.storage_and_layout();
        let (ps, pl) = params_c.storage_and_layout();
        let (Storage::Cpu(gs), Storage::Cpu(ps)) = (&*gs, &*ps) else {
            candle_core::bail!("conv block: backward on a non-CPU device");
        };
        let grad = self.backward(f32_slice(ps, pl)?, f32_slice(gs, gl)?)?;
        Ok((
            None,
            Some(Tensor::from_vec(grad, params.shape(), params.device())?),
        ))
    }
}

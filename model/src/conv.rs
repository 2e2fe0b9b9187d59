//! The feature extractor's conv block: four 3×3 stride-2 convs, each with per-sample,
//! per-channel normalisation, a learned scale and shift, and ReLU.
//!
//! On the CPU it runs as one fused op with its own backward (module `fused`); elsewhere, and
//! as the independent check of the fused op in tests, as candle's stock ops
//! ([`conv_block_stock`]).

use candle_core::{DType, Result, Tensor};
use proto::{OBS_HEIGHT, OBS_WIDTH, STACK_CHANNELS};

use crate::fused::ConvBlockOp;
use crate::kernels::NORM_EPS;

/// One conv layer's parameters.
#[derive(Debug, Clone)]
pub struct ConvLayer {
    /// `[C_out, C_in, 3, 3]`, no bias (it would cancel in the normalisation).
    pub weight: Tensor,
    /// Normalisation scale, `[C_out]`.
    pub gamma: Tensor,
    /// Normalisation shift, `[C_out]`.
    pub beta: Tensor,
}

fn check_stacks(stacks: &Tensor) -> Result<usize> {
    let (n, c, h, w) = stacks.dims4()?;
    if (c, h, w) != (STACK_CHANNELS, OBS_HEIGHT, OBS_WIDTH) || stacks.dtype() != DType::U8 {
        candle_core::bail!(
            "conv block: expected u8 stacks [N, {STACK_CHANNELS}, {OBS_HEIGHT}, {OBS_WIDTH}], got {:?} {:?}",
            stacks.dtype(),
            stacks.dims()
        );
    }
    Ok(n)
}

/// `[N, 16, 42, 42]` `u8` stacks → the flattened output of the last layer, `[N, C·3·3]`
/// (channel-major, as PyTorch flattens). The stacks get no gradient.
pub fn conv_block(stacks: &Tensor, layers: &[ConvLayer]) -> Result<Tensor> {
    fused_block(stacks, layers, false)
}

/// The fused op, with the direct kernels where they run or (`im2col`) im2col and gemm only.
fn fused_block(stacks: &Tensor, layers: &[ConvLayer], im2col: bool) -> Result<Tensor> {
    check_stacks(stacks)?;
    if !stacks.device().is_cpu() {
        return conv_block_stock(stacks, layers);
    }
    let mut channels = [0; 4];
    let mut packed = Vec::with_capacity(3 * layers.len());
    if layers.len() != 4 {
        candle_core::bail!("conv block: {} layers, expected 4", layers.len());
    }
    for (c, layer) in channels.iter_mut().zip(layers) {
        *c = layer.weight.dim(0)?;
        packed.extend([
            layer.weight.flatten_all()?,
            layer.gamma.clone(),
            layer.beta.clone(),
        ]);
    }
    let packed = Tensor::cat(&packed, 0)?;
    let op = ConvBlockOp::new(&channels, packed.track_op(), im2col);
    stacks.contiguous()?.apply_op2(&packed, op)
}

/// [`conv_block`] built from candle's stock ops.
pub fn conv_block_stock(stacks: &Tensor, layers: &[ConvLayer]) -> Result<Tensor> {
    let n = check_stacks(stacks)?;
    let mut x = (stacks.to_dtype(DType::F32)? / 255.0)?;
    for layer in layers {
        let y = x.conv2d(&layer.weight, 1, 2, 1, 1)?;
        let c = y.dim(1)?;
        let mean = y.mean_keepdim((2, 3))?;
        let centred = y.broadcast_sub(&mean)?;
        let var = centred.sqr()?.mean_keepdim((2, 3))?;
        let xhat = centred.broadcast_div(&(var + NORM_EPS)?.sqrt()?)?;
        let gamma = layer.gamma.reshape((1, c, 1, 1))?;
        let beta = layer.beta.reshape((1, c, 1, 1))?;
        x = xhat.broadcast_mul(&gamma)?.broadcast_add(&beta)?.relu()?;
    }
    x.reshape((n, ()))
}

#[cfg(test)]
mod tests {
    use candle_core::{Device, Var};

    use super::*;
    use crate::testing::{max_abs_diff, random_stacks, random_values};

    /// Layers with random kernels and random (non-trivial) scales and shifts.
    fn random_layers(seed: u64) -> (Vec<ConvLayer>, Vec<Var>) {
        let device = Device::Cpu;
        let mut vars = Vec::new();
        let mut layers = Vec::new();
        let mut c_in = STACK_CHANNELS;
        for (i, c_out) in [32usize, 32, 64, 64].into_iter().enumerate() {
            let s = seed * 10 + i as u64;
            let scale = 1.0 / ((c_in * 9) as f32).sqrt();
            let w: Vec<f32> = random_values(c_out * c_in * 9, s)
                .iter()
                .map(|v| v * scale)
                .collect();
            let gamma: Vec<f32> = random_values(c_out, s + 1000)
                .iter()
                .map(|v| 1.0 + 0.5 * v)
                .collect();
            let beta: Vec<f32> = random_values(c_out, s + 2000)
                .iter()
                .map(|v| 0.3 * v)
                .collect();
            let w = Var::from_vec(w, (c_out, c_in, 3, 3), &device).unwrap();
            let gamma = Var::from_vec(gamma, c_out, &device).unwrap();
            let beta = Var::from_vec(beta, c_out, &device).unwrap();
            layers.push(ConvLayer {
                weight: w.as_tensor().clone(),
                gamma: gamma.as_tensor().clone(),
                beta: beta.as_tensor().clone(),
            });
            vars.extend([w, gamma, beta]);
            c_in = c_out;
        }
        (layers, vars)
    }

    fn flat(t: &Tensor) -> Vec<f32> {
        t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
    }

    /// The fused op, on either path (the direct kernels where this CPU has them, and im2col),
    /// and the stock ops agree on outputs and on every parameter's gradient (for a random
    /// weighting of the outputs), at a batch of 1 and of 5.
    #[test]
    fn the_fused_block_matches_the_stock_ops() {
        let (layers, vars) = random_layers(3);
        for (n, seed, im2col) in [(1, 40, false), (5, 41, false), (1, 42, true), (5, 43, true)] {
            let stacks = random_stacks(n, seed);
            let fused = fused_block(&stacks, &layers, im2col).unwrap();
            let stock = conv_block_stock(&stacks, &layers).unwrap();
            assert_eq!(fused.dims(), [n, 576]);
            assert_eq!(stock.dims(), [n, 576]);
            let (f, s) = (flat(&fused), flat(&stock));
            assert!(
                max_abs_diff(&f, &s) < 1e-4,
                "outputs differ by {}",
                max_abs_diff(&f, &s)
            );
            assert!(
                f.iter().any(|&v| v > 0.5),
                "the block's output is degenerate"
            );

            let weights =
                Tensor::from_vec(random_values(n * 576, seed + 7), (n, 576), &Device::Cpu).unwrap();
            let grads_fused = (fused * &weights)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            let grads_stock = (stock * &weights)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            for (i, var) in vars.iter().enumerate() {
                let a = flat(grads_fused.get(var.as_tensor()).unwrap());
                let b = flat(grads_stock.get(var.as_tensor()).unwrap());
                let scale = b.iter().map(|v| v.abs()).fold(0.0, f32::max);
                assert!(scale > 0.0, "parameter {i} has a zero gradient");
                let diff = max_abs_diff(&a, &b);
                assert!(
                    diff < 1e-3 * scale,
                    "parameter {i}: gradients differ by {diff} (scale {scale})"
                );
            }
        }
    }

    #[test]
    fn the_block_rejects_stacks_of_the_wrong_shape() {
        let (layers, _) = random_layers(1);
        let bad = Tensor::zeros((2, 16, 40, 42), DType::U8, &Device::Cpu).unwrap();
        let err = conv_block(&bad, &layers).unwrap_err();
        assert!(err.to_string().contains("[2, 16, 40, 42]"), "{err}");
    }
}

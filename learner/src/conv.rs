//! The feature extractor's conv block: four 3×3 stride-2 convs, each with per-sample,
//! per-channel normalisation, a learned scale and shift, and ReLU.

use candle_core::{DType, Result, Tensor};
use proto::{OBS_HEIGHT, OBS_WIDTH, STACK_CHANNELS};

/// Normalisation epsilon (PyTorch's batch-norm default).
pub const NORM_EPS: f64 = 1e-5;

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
/// (channel-major, as PyTorch flattens), built from candle's stock ops.
pub fn conv_block(stacks: &Tensor, layers: &[ConvLayer]) -> Result<Tensor> {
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

//! Small helpers on candle tensors' storage.

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, Layout, Result, Tensor};

/// Overwrites a tensor's values in place, on any device (its storage stays the same, so a
/// parameter stays the parameter the graph and the optimiser know).
pub fn overwrite(t: &Tensor, values: &[f32]) -> Result<()> {
    if values.len() != t.elem_count() {
        candle_core::bail!("overwrite: {} values into {:?}", values.len(), t.dims());
    }
    t.slice_set(&Tensor::from_slice(values, t.shape(), t.device())?, 0, 0)
}

/// The `f32` values of a contiguous tensor's storage.
pub fn f32_slice<'a>(storage: &'a CpuStorage, layout: &Layout) -> Result<&'a [f32]> {
    let CpuStorage::F32(data) = storage else {
        candle_core::bail!("expected f32 storage, got {:?}", storage.dtype());
    };
    match layout.contiguous_offsets() {
        Some((start, end)) => Ok(&data[start..end]),
        None => candle_core::bail!("expected a contiguous tensor"),
    }
}

/// The `f32` values of a contiguous tensor's storage, mutable.
pub fn f32_slice_mut<'a>(storage: &'a mut CpuStorage, layout: &Layout) -> Result<&'a mut [f32]> {
    let CpuStorage::F32(data) = storage else {
        candle_core::bail!("expected f32 storage, got {:?}", storage.dtype());
    };
    match layout.contiguous_offsets() {
        Some((start, end)) => Ok(&mut data[start..end]),
        None => candle_core::bail!("expected a contiguous tensor"),
    }
}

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

/// The values of `tensors`, one after the other, flat (each row-major).
pub fn export_flat<'a>(tensors: impl Iterator<Item = &'a Tensor>) -> Result<Vec<f32>> {
    let mut flat = Vec::new();
    for t in tensors {
        flat.extend(t.flatten_all()?.to_vec1::<f32>()?);
    }
    Ok(flat)
}

/// Overwrites `tensors` in place, one after the other, from [`export_flat`]'s layout; `what`
/// names them in the error when `flat` has another length.
pub fn import_flat<'a>(
    tensors: impl Iterator<Item = &'a Tensor> + Clone,
    flat: &[f32],
    what: &str,
) -> Result<()> {
    let n: usize = tensors.clone().map(Tensor::elem_count).sum();
    if flat.len() != n {
        candle_core::bail!("{what}: {} values given, the network has {n}", flat.len());
    }
    let mut offset = 0;
    for t in tensors {
        let k = t.elem_count();
        overwrite(t, &flat[offset..offset + k])?;
        offset += k;
    }
    Ok(())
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

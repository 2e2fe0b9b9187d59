//! Small in-place helpers on candle tensors' CPU storage.

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, Layout, Result};

/// Overwrites a contiguous `f32` tensor with the given values.
pub struct CopyFrom<'a>(pub &'a [f32]);

impl candle_core::InplaceOp1 for CopyFrom<'_> {
    fn name(&self) -> &'static str {
        "copy-from"
    }

    fn cpu_fwd(&self, storage: &mut CpuStorage, layout: &Layout) -> Result<()> {
        let dst = f32_slice_mut(storage, layout)?;
        if dst.len() != self.0.len() {
            candle_core::bail!("copy-from: {} values into {}", self.0.len(), dst.len());
        }
        dst.copy_from_slice(self.0);
        Ok(())
    }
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

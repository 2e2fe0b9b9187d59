//! Small helpers on candle tensors' storage.

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, InplaceOp1, Layout, Result, Storage, Tensor};

/// Copies values into a contiguous CPU tensor's storage (one copy, no temporary tensor).
struct CopyIn<'a>(&'a [f32]);

impl InplaceOp1 for CopyIn<'_> {
    fn name(&self) -> &'static str {
        "copy-in"
    }

    fn cpu_fwd(&self, storage: &mut CpuStorage, layout: &Layout) -> Result<()> {
        f32_slice_mut(storage, layout)?.copy_from_slice(self.0);
        Ok(())
    }
}

/// Overwrites a tensor's values in place, on any device (its storage stays the same, so a
/// parameter stays the parameter the graph and the optimiser know). A contiguous CPU tensor
/// takes them with one copy: gradient workers load every version's weights this way.
pub fn overwrite(t: &Tensor, values: &[f32]) -> Result<()> {
    if values.len() != t.elem_count() {
        candle_core::bail!("overwrite: {} values into {:?}", values.len(), t.dims());
    }
    if t.device().is_cpu() && t.is_contiguous() {
        return t.inplace_op1(&CopyIn(values));
    }
    t.slice_set(&Tensor::from_slice(values, t.shape(), t.device())?, 0, 0)
}

/// The values of `tensors`, one after the other, flat (each row-major); copied once from a
/// contiguous CPU tensor, through the host from any other.
pub fn export_flat<'a>(tensors: impl Iterator<Item = &'a Tensor>) -> Result<Vec<f32>> {
    let mut flat = Vec::new();
    for t in tensors {
        {
            let (storage, layout) = t.storage_and_layout();
            if let Storage::Cpu(cpu) = &*storage
                && layout.is_contiguous()
            {
                flat.extend_from_slice(f32_slice(cpu, layout)?);
                continue;
            }
        }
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

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    /// In place, one copy: the values land in the variable's own storage, row-major; a
    /// transposed view exports in its own (logical) order.
    #[test]
    fn overwrite_and_export_write_and_read_the_storage() {
        let a = Var::zeros((2, 3), candle_core::DType::F32, &Device::Cpu).unwrap();
        let b = Var::zeros(2, candle_core::DType::F32, &Device::Cpu).unwrap();
        let tensors = [a.as_tensor().clone(), b.as_tensor().clone()];
        import_flat(tensors.iter(), &[1., 2., 3., 4., 5., 6., 7., 8.], "test").unwrap();
        assert_eq!(a.to_vec2::<f32>().unwrap(), [[1., 2., 3.], [4., 5., 6.]]);
        assert_eq!(b.to_vec1::<f32>().unwrap(), [7., 8.]);
        assert_eq!(
            export_flat(tensors.iter()).unwrap(),
            [1., 2., 3., 4., 5., 6., 7., 8.]
        );
        let t = a.t().unwrap();
        assert_eq!(
            export_flat([&t].into_iter()).unwrap(),
            [1., 4., 2., 5., 3., 6.]
        );
        let e = import_flat(tensors.iter(), &[1.0; 7], "test").unwrap_err();
        assert!(
            e.to_string().contains("7 values given, the network has 8"),
            "{e}"
        );
    }
}

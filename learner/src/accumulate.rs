//! The authors' gradients (`--gradients authors`): what the A3C workers of the authors' GDAN
//! code (from which L-SA was built) step with.
//!
//! Each of their workers calls `zero_grad` on the *shared* optimiser only, so the gradients of
//! its local model are never zeroed: every episode's gradient is added to the worker's running
//! sum, `clip_grad_norm_` (max norm 10) scales that sum in place, and the shared model steps
//! with it. A success's large gradient is thus not shrunk against the other terms of its own
//! episode only, and it carries into the worker's next updates, fading with the clips.
//!
//! Here the learner keeps [`AUTHORS_WORKERS`] such sums, one per worker of theirs, and gives
//! update n (counted by the optimiser's steps, so a resumed run continues the same rotation)
//! to sum n mod 20. Our actors are not their workers (one actor plays many episodes side by
//! side, and two cores run one or two actors), but the rotation gives each sum what a worker's
//! gets: every twentieth update, each on weights twenty steps newer than the last.
//!
//! One update, with g the episode's gradient and w its sum:
//! `w ← w + g`, `w ← w · min(1, c / (‖w‖ + 1e-6))` with the clip c (`--max-grad-norm`, none
//! when `off`), and one AMSGrad step with w.

use std::cell::Cell;

use candle_core::{CpuStorage, InplaceOp1, InplaceOp2, Layout, Result, Storage, Tensor};

use crate::optim::{clip_coefficient, grad_norm, sum_of_squares};
use model::tensor_ops::{f32_slice, f32_slice_mut};

/// Workers in the authors' code (`params.py`): the number of running sums.
pub const AUTHORS_WORKERS: usize = 20;

/// The running gradient sums, one tensor per trained parameter each. A clone shares them, as
/// a clone of a trainer shares its weights.
#[derive(Debug, Clone)]
pub struct Accumulators {
    /// `sums[w][i]`: sum `w`'s gradient of parameter `i` (in [`crate::train::Trainer::params`]
    /// order).
    pub sums: Vec<Vec<Tensor>>,
}

impl Accumulators {
    /// `workers` sums of zeros, shaped and placed as `params`, each in storage of its own (they
    /// are added to in place).
    pub fn zeros(workers: usize, params: &[Tensor]) -> Result<Accumulators> {
        let sums = (0..workers)
            .map(|_| {
                params
                    .iter()
                    .map(Tensor::zeros_like)
                    .collect::<Result<Vec<_>>>()
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Accumulators { sums })
    }

    /// The number of sums.
    pub fn workers(&self) -> usize {
        self.sums.len()
    }

    /// Adds `grads` into the sum `step` falls to (`step` mod the number of sums), clips that
    /// sum to `max_norm` in place, and returns it (to step with) and its norm before the clip.
    /// A parameter without a gradient adds nothing. On the CPU the sum is added to and scaled
    /// in place, its squares summed in the same pass (in f64, as [`grad_norm`] sums them); a
    /// clip that does not bind costs no second pass.
    pub fn add(
        &mut self,
        step: u64,
        grads: &[Option<Tensor>],
        max_norm: Option<f64>,
    ) -> Result<(Vec<Option<Tensor>>, f64)> {
        let workers = self.sums.len() as u64;
        let sum = &mut self.sums[(step % workers) as usize];
        if sum.len() != grads.len() {
            candle_core::bail!(
                "accumulators of {} parameters, {} gradients",
                sum.len(),
                grads.len()
            );
        }
        let norm = if sum.iter().all(|s| s.device().is_cpu()) {
            let squares = AddInPlace::default();
            for (s, g) in sum.iter().zip(grads) {
                match g {
                    Some(g) => s.inplace_op2(&g.contiguous()?, &squares)?,
                    None => squares.add_squares_of(s)?,
                }
            }
            squares.total.get().sqrt()
        } else {
            for (s, g) in sum.iter_mut().zip(grads) {
                if let Some(g) = g {
                    *s = (&*s + g)?;
                }
            }
            grad_norm(&sum.iter().cloned().map(Some).collect::<Vec<_>>())?
        };
        let scale = max_norm.map_or(1.0, |max| clip_coefficient(norm, max));
        // Below the clip the sum stays as it is: no pass over it.
        if scale < 1.0 {
            for s in sum.iter_mut() {
                if s.device().is_cpu() {
                    s.inplace_op1(&ScaleInPlace(scale as f32))?;
                } else {
                    *s = s.affine(scale, 0.0)?;
                }
            }
        }
        Ok((sum.iter().cloned().map(Some).collect(), norm))
    }
}

/// `sum += grad` on a CPU sum in place, adding the squares of the new sum to `total`.
#[derive(Default)]
struct AddInPlace {
    total: Cell<f64>,
}

impl AddInPlace {
    fn add_squares(&self, values: &[f32]) {
        self.total.set(self.total.get() + sum_of_squares(values));
    }

    /// The squares of a sum its parameter's missing gradient leaves as it was.
    fn add_squares_of(&self, sum: &Tensor) -> Result<()> {
        let (storage, layout) = sum.storage_and_layout();
        match &*storage {
            Storage::Cpu(cpu) => self.add_squares(f32_slice(cpu, layout)?),
            _ => candle_core::bail!("accumulate: a sum off the CPU"),
        }
        Ok(())
    }
}

impl InplaceOp2 for AddInPlace {
    fn name(&self) -> &'static str {
        "accumulate-add"
    }

    fn cpu_fwd(
        &self,
        s1: &mut CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<()> {
        let sum = f32_slice_mut(s1, l1)?;
        let grad = f32_slice(s2, l2)?;
        if sum.len() != grad.len() {
            candle_core::bail!(
                "accumulate: a sum of {}, a gradient of {}",
                sum.len(),
                grad.len()
            );
        }
        for (s, &g) in sum.iter_mut().zip(grad) {
            *s += g;
        }
        self.add_squares(sum);
        Ok(())
    }
}

/// `sum *= scale` on a CPU sum in place.
struct ScaleInPlace(f32);

impl InplaceOp1 for ScaleInPlace {
    fn name(&self) -> &'static str {
        "accumulate-scale"
    }

    fn cpu_fwd(&self, storage: &mut CpuStorage, layout: &Layout) -> Result<()> {
        for v in f32_slice_mut(storage, layout)? {
            *v *= self.0;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use candle_core::Device;

    use super::*;

    fn t(values: &[f32]) -> Tensor {
        Tensor::new(values, &Device::Cpu).unwrap()
    }

    fn values(grads: &[Option<Tensor>]) -> Vec<f32> {
        grads
            .iter()
            .flat_map(|g| g.as_ref().unwrap().to_vec1::<f32>().unwrap())
            .collect()
    }

    fn close(got: &[f32], want: &[f32]) {
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 1e-5, "{got:?} against {want:?}");
        }
    }

    /// Two workers' sums over three updates with the clip at 5 binding, worked by hand.
    /// Parameters: one of two values and one of one.
    ///
    /// - Update 0 (sum 0): g = ([3, 0], [4]); w0 = ([3, 0], [4]), ‖w0‖ = 5, so the clip
    ///   multiplies by 5/(5 + 1e-6) = 0.9999998: w0 ≈ ([3, 0], [4]).
    /// - Update 1 (sum 1): g = ([0, 1], [0]); w1 = ([0, 1], [0]), norm 1, left alone.
    /// - Update 2 (sum 0 again): g = ([3, 0], [-4]); w0 = ([6, 0], [0]), norm 6, clipped by
    ///   5/6: ([5, 0], [0]), which stays in w0.
    /// - Update 3 (sum 1): g = ([0, 0], [0]); w1 is still ([0, 1], [0]): its first gradient
    ///   carries on unshrunk.
    #[test]
    fn two_sums_over_their_updates_with_a_binding_clip() {
        let params = [t(&[0.0, 0.0]), t(&[0.0])];
        let mut acc = Accumulators::zeros(2, &params).unwrap();
        let grads = |a: &[f32], b: &[f32]| vec![Some(t(a)), Some(t(b))];

        let (w, norm) = acc.add(0, &grads(&[3.0, 0.0], &[4.0]), Some(5.0)).unwrap();
        assert!((norm - 5.0).abs() < 1e-9);
        close(&values(&w), &[3.0, 0.0, 4.0]);

        let (w, norm) = acc.add(1, &grads(&[0.0, 1.0], &[0.0]), Some(5.0)).unwrap();
        assert!((norm - 1.0).abs() < 1e-9);
        close(&values(&w), &[0.0, 1.0, 0.0]);

        let (w, norm) = acc.add(2, &grads(&[3.0, 0.0], &[-4.0]), Some(5.0)).unwrap();
        assert!((norm - 6.0).abs() < 1e-5, "{norm}");
        close(&values(&w), &[5.0, 0.0, 0.0]);
        close(
            &values(&acc.sums[0].iter().cloned().map(Some).collect::<Vec<_>>()),
            &[5.0, 0.0, 0.0],
        );

        let (w, _) = acc.add(3, &grads(&[0.0, 0.0], &[0.0]), Some(5.0)).unwrap();
        close(&values(&w), &[0.0, 1.0, 0.0]);
    }

    /// Without a clip the sums only add up: 1 + 2 + 4 in one sum over three of its updates.
    #[test]
    fn without_a_clip_a_sum_keeps_every_gradient() {
        let params = [t(&[0.0])];
        let mut acc = Accumulators::zeros(AUTHORS_WORKERS, &params).unwrap();
        for (n, g) in [(0u64, 1.0f32), (20, 2.0), (40, 4.0)] {
            acc.add(n, &[Some(t(&[g]))], None).unwrap();
        }
        let (w, norm) = acc.add(60, &[None], None).unwrap();
        close(&values(&w), &[7.0]);
        assert!((norm - 7.0).abs() < 1e-9);
        close(
            &values(&acc.sums[1].iter().cloned().map(Some).collect::<Vec<_>>()),
            &[0.0],
        );
    }
}

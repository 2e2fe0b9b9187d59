//! Helpers shared by the unit tests.

use candle_core::{Device, Tensor};
use proto::STACK_BYTES;
use rand_core::Rng;
use rand_pcg::Pcg64Mcg;

use crate::init::SeededInit;
use crate::policy::{ModelConfig, Policy};

/// A generator for test data.
pub fn rng(seed: u64) -> Pcg64Mcg {
    Pcg64Mcg::new(u128::from(seed) << 1 | 1)
}

/// `n` observation stacks of random bytes, `[n, 16, 42, 42]` `u8`.
pub fn random_stacks(n: usize, seed: u64) -> Tensor {
    let mut rng = rng(seed);
    let bytes: Vec<u8> = (0..n * STACK_BYTES).map(|_| rng.next_u32() as u8).collect();
    Tensor::from_vec(bytes, (n, 16, 42, 42), &Device::Cpu).unwrap()
}

/// Uniform values in [−1, 1).
pub fn random_values(n: usize, seed: u64) -> Vec<f32> {
    let mut rng = rng(seed);
    (0..n)
        .map(|_| (rng.next_u32() >> 8) as f32 / (1u32 << 23) as f32 - 1.0)
        .collect()
}

/// The paper's network for 4 targets, drawn from `seed`.
pub fn policy(seed: u64) -> Policy {
    let vb = SeededInit::var_builder(seed, &Device::Cpu);
    Policy::new(&ModelConfig::paper(4), vb).unwrap()
}

/// The largest absolute difference between two equally long slices.
pub fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// GPU 0 for the tests that check the GPU path against the CPU one, or `None`, saying on
/// stderr why those tests skip (a build without the `cuda` feature, or no GPU).
pub fn gpu(test: &str) -> Option<Device> {
    gpu_or_say(test, "skipped")
}

/// The CPU, and GPU 0 where there is one: the devices a numerical test runs on.
pub fn devices(test: &str) -> Vec<Device> {
    std::iter::once(Device::Cpu)
        .chain(gpu_or_say(test, "ran on the CPU only"))
        .collect()
}

fn gpu_or_say(test: &str, outcome: &str) -> Option<Device> {
    if !cfg!(feature = "cuda") {
        eprintln!("{test}: {outcome}, built without the cuda feature");
        return None;
    }
    match crate::runtime::DeviceKind::Cuda.open() {
        Ok(device) => Some(device),
        Err(e) => {
            eprintln!("{test}: {outcome}, no GPU ({e})");
            None
        }
    }
}

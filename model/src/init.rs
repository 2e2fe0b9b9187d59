//! Deterministic parameter initialisation.
//!
//! candle's CPU random generator cannot be seeded, so a fresh network is drawn from a seeded
//! PCG stream instead: [`SeededInit`] is a `VarBuilder` backend that creates every variable the
//! model asks for, in the order it asks, from the init hint it gives (the model passes PyTorch's
//! default bounds). The same seed gives the same network, bit for bit.

use std::sync::Mutex;

use candle_core::{DType, Device, Result, Shape, Tensor, Var};
use candle_nn::var_builder::SimpleBackend;
use candle_nn::{Init, VarBuilder};
use rand_core::Rng;
use rand_pcg::Pcg64Mcg;

/// A `VarBuilder` backend that draws each requested variable from a seeded generator.
pub struct SeededInit {
    rng: Mutex<Pcg64Mcg>,
    trainable: bool,
}

impl SeededInit {
    /// A variable builder whose variables (trainable tensors) are drawn from the stream of
    /// `seed`.
    pub fn var_builder(seed: u64, device: &Device) -> VarBuilder<'static> {
        Self::builder(seed, true, device)
    }

    /// The same draws as plain tensors, for a network that only acts: candle records no graph
    /// for it. Its parameters are usually overwritten at once with [`crate::Policy::import_flat`].
    pub fn inference_builder(seed: u64, device: &Device) -> VarBuilder<'static> {
        Self::builder(seed, false, device)
    }

    fn builder(seed: u64, trainable: bool, device: &Device) -> VarBuilder<'static> {
        let seed = (u128::from(seed) << 64) | 0x5851_f42d_4c95_7f2d;
        let backend = SeededInit {
            rng: Mutex::new(Pcg64Mcg::new(seed | 1)),
            trainable,
        };
        VarBuilder::from_backend(Box::new(backend), DType::F32, device.clone())
    }
}

/// A uniform draw in [0, 1) with 24 random bits, exact in f32.
fn unit(rng: &mut Pcg64Mcg) -> f64 {
    f64::from(rng.next_u32() >> 8) / f64::from(1u32 << 24)
}

fn draw(rng: &mut Pcg64Mcg, init: Init, n: usize) -> Result<Vec<f32>> {
    let values = match init {
        Init::Const(c) => vec![c as f32; n],
        Init::Uniform { lo, up } => (0..n)
            .map(|_| (lo + (up - lo) * unit(rng)) as f32)
            .collect(),
        Init::Randn { mean, stdev } => (0..n)
            .map(|_| {
                // Box–Muller; 1 − u keeps the logarithm finite.
                let (u1, u2) = (1.0 - unit(rng), unit(rng));
                let z = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
                (mean + stdev * z) as f32
            })
            .collect(),
        Init::Kaiming { .. } => {
            candle_core::bail!("SeededInit: give explicit bounds instead of a Kaiming hint")
        }
    };
    Ok(values)
}

impl SimpleBackend for SeededInit {
    fn get(&self, s: Shape, name: &str, h: Init, dtype: DType, dev: &Device) -> Result<Tensor> {
        if dtype != DType::F32 {
            candle_core::bail!("SeededInit: {name} asked for {dtype:?}, only f32 is supported");
        }
        let mut rng = self.rng.lock().expect("init generator poisoned");
        let values = draw(&mut rng, h, s.elem_count())?;
        let tensor = Tensor::from_vec(values, s, dev)?;
        if self.trainable {
            Ok(Var::from_tensor(&tensor)?.as_tensor().clone())
        } else {
            Ok(tensor)
        }
    }

    fn get_unchecked(&self, name: &str, _dtype: DType, _dev: &Device) -> Result<Tensor> {
        candle_core::bail!("SeededInit: {name} has no shape to draw it with")
    }

    fn contains_tensor(&self, _name: &str) -> bool {
        true
    }
}

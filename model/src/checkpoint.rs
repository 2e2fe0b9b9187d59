//! The checkpoint format, as far as reading a network from it goes: one safetensors file whose
//! metadata carries `format`, `map`, the counters and `crc32`, the CRC-32 of every tensor's
//! name and bytes in name order (a flipped byte anywhere is refused rather than used). The
//! learner writes checkpoints and reads its optimiser state from them too (`learner::checkpoint`);
//! the evaluator reads only the network, through [`load_policy`] (the map from the file, then
//! a network of that map's shape) or [`load_weights`] (into a network it has).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use safetensors::tensor::{Dtype, SafeTensors};

use candle_core::Device;
use proto::MapName;

use crate::tensor_ops::overwrite;
use crate::{ModelConfig, Policy, SeededInit};

/// The `format` metadata value of this layout.
pub const FORMAT: &str = "lsa-learner-2";
/// The format before checksums; read without one.
pub const FORMAT_WITHOUT_CHECKSUM: &str = "lsa-learner-1";

/// The CRC-32 of `(name, bytes)` pairs taken in name order, as 8 hex digits.
pub fn checksum<'a>(tensors: impl IntoIterator<Item = (&'a str, &'a [u8])>) -> String {
    let mut sorted: Vec<(&str, &[u8])> = tensors.into_iter().collect();
    sorted.sort_unstable_by_key(|(name, _)| *name);
    let mut hasher = crc32fast::Hasher::new();
    for (name, bytes) in sorted {
        hasher.update(name.as_bytes());
        hasher.update(&(bytes.len() as u64).to_le_bytes());
        hasher.update(bytes);
    }
    format!("{:08x}", hasher.finalize())
}

/// The learner's counters saved with a checkpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Counters {
    /// Updates (episodes' gradients) applied.
    pub updates: u64,
    /// Episodes received.
    pub episodes: u64,
    /// Version of the weights (increases with every optimizer step).
    pub weights_version: u64,
}

/// Why a checkpoint could not be written or read; each prints as one line naming the file.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The file could not be read or written.
    // The cause is the error's source, so `{:#}` (every line a process prints) says it once.
    #[error("checkpoint {}", path.display())]
    Io {
        /// The checkpoint file.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The file is not a readable checkpoint (truncated, not safetensors, bad metadata).
    #[error("checkpoint {} is corrupt: {reason}", path.display())]
    Corrupt {
        /// The checkpoint file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// The checkpoint was written for another map.
    #[error("checkpoint {} is for map {found}, not {expected}", path.display())]
    WrongMap {
        /// The checkpoint file.
        path: PathBuf,
        /// The map of this run.
        expected: String,
        /// The map in the file.
        found: String,
    },
    /// A tensor's shape does not match the network.
    #[error("checkpoint {}: {name} has shape {found:?}, the network needs {expected:?}", path.display())]
    WrongShape {
        /// The checkpoint file.
        path: PathBuf,
        /// The tensor.
        name: String,
        /// The shape the network needs.
        expected: Vec<usize>,
        /// The shape in the file.
        found: Vec<usize>,
    },
    /// The network the checkpoint's map needs could not be built.
    #[error("checkpoint {}: cannot build its network: {source}", path.display())]
    Network {
        /// The checkpoint file.
        path: PathBuf,
        /// What candle said.
        source: candle_core::Error,
    },
}

/// A checkpoint file read and checked: its format, its checksum and its map.
pub struct Checkpoint<'a> {
    path: &'a Path,
    file: SafeTensors<'a>,
    metadata: HashMap<String, String>,
}

/// The bytes of the checkpoint at `path`.
pub fn read_bytes(path: &Path) -> Result<Vec<u8>, CheckpointError> {
    std::fs::read(path).map_err(|source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    })
}

impl<'a> Checkpoint<'a> {
    /// Parses `bytes`, read from `path`, as a checkpoint for `map`: a known format, a checksum
    /// that matches (files of the format before checksums have none), the same map.
    pub fn parse(path: &'a Path, bytes: &'a [u8], map: &str) -> Result<Self, CheckpointError> {
        let checkpoint = Self::read(path, bytes)?;
        let found_map = checkpoint.field("map")?;
        if found_map != map {
            return Err(CheckpointError::WrongMap {
                path: path.to_path_buf(),
                expected: map.to_string(),
                found: found_map.to_string(),
            });
        }
        Ok(checkpoint)
    }

    /// Parses `bytes`, read from `path`, as a checkpoint of whichever map: a known format and a
    /// checksum that matches.
    fn read(path: &'a Path, bytes: &'a [u8]) -> Result<Self, CheckpointError> {
        let corrupt = |reason: String| CheckpointError::Corrupt {
            path: path.to_path_buf(),
            reason,
        };
        let (_, header) = SafeTensors::read_metadata(bytes).map_err(|e| corrupt(e.to_string()))?;
        let file = SafeTensors::deserialize(bytes).map_err(|e| corrupt(e.to_string()))?;
        let checkpoint = Checkpoint {
            path,
            file,
            metadata: header.metadata().clone().unwrap_or_default(),
        };
        let format = checkpoint.field("format")?;
        if format == FORMAT {
            let expected = checkpoint.field("crc32")?;
            let found = checksum(
                checkpoint
                    .file
                    .tensors()
                    .iter()
                    .map(|(name, view)| (name.as_str(), view.data())),
            );
            if found != expected {
                return Err(corrupt(format!(
                    "its tensors' checksum is {found}, the file says {expected} (damaged data)"
                )));
            }
        } else if format != FORMAT_WITHOUT_CHECKSUM {
            return Err(corrupt(format!("format {format}, expected {FORMAT}")));
        }
        Ok(checkpoint)
    }

    /// The map the checkpoint was trained on.
    pub fn map(&self) -> Result<MapName, CheckpointError> {
        let name = self.field("map")?;
        name.parse()
            .map_err(|e: proto::maps::UnknownMap| self.corrupt(e.to_string()))
    }

    /// An error saying the file is corrupt for `reason`.
    pub fn corrupt(&self, reason: String) -> CheckpointError {
        CheckpointError::Corrupt {
            path: self.path.to_path_buf(),
            reason,
        }
    }

    /// The metadata value `key`.
    pub fn field(&self, key: &str) -> Result<&str, CheckpointError> {
        self.metadata
            .get(key)
            .map(String::as_str)
            .ok_or_else(|| self.corrupt(format!("no `{key}` in the metadata")))
    }

    /// The metadata value `key` as a whole number.
    pub fn number(&self, key: &str) -> Result<u64, CheckpointError> {
        self.field(key)?
            .parse::<u64>()
            .map_err(|e| self.corrupt(format!("`{key}`: {e}")))
    }

    /// The metadata value `key` as a real number.
    pub fn real(&self, key: &str) -> Result<f64, CheckpointError> {
        self.field(key)?
            .parse::<f64>()
            .map_err(|e| self.corrupt(format!("`{key}`: {e}")))
    }

    /// The counters it was saved with.
    pub fn counters(&self) -> Result<Counters, CheckpointError> {
        Ok(Counters {
            updates: self.number("updates")?,
            episodes: self.number("episodes")?,
            weights_version: self.number("weights_version")?,
        })
    }

    /// The f32 tensor `name`, which must have the shape `expected`.
    pub fn tensor(&self, name: &str, expected: &[usize]) -> Result<Vec<f32>, CheckpointError> {
        let data = self.bytes_of(name, Dtype::F32, expected)?;
        Ok(data
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect())
    }

    /// The f64 tensor `name`, which must have the shape `expected`.
    pub fn tensor_f64(&self, name: &str, expected: &[usize]) -> Result<Vec<f64>, CheckpointError> {
        let data = self.bytes_of(name, Dtype::F64, expected)?;
        Ok(data
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")))
            .collect())
    }

    fn bytes_of(
        &self,
        name: &str,
        dtype: Dtype,
        expected: &[usize],
    ) -> Result<&[u8], CheckpointError> {
        let view = self
            .file
            .tensor(name)
            .map_err(|_| self.corrupt(format!("no tensor {name}")))?;
        if view.dtype() != dtype {
            return Err(self.corrupt(format!("{name} is {:?}, not {dtype:?}", view.dtype())));
        }
        if view.shape() != expected {
            return Err(CheckpointError::WrongShape {
                path: self.path.to_path_buf(),
                name: name.to_string(),
                expected: expected.to_vec(),
                found: view.shape().to_vec(),
            });
        }
        Ok(view.data())
    }

    /// Every parameter of `policy`, read in its order (nothing is written to `policy`).
    pub fn params_for(&self, policy: &Policy) -> Result<Vec<Vec<f32>>, CheckpointError> {
        policy
            .params()
            .iter()
            .map(|(name, t)| self.tensor(name, t.dims()))
            .collect()
    }

    /// Overwrites `policy`'s parameters with `params` (as [`Checkpoint::params_for`] read them).
    pub fn overwrite(&self, policy: &Policy, params: &[Vec<f32>]) -> Result<(), CheckpointError> {
        for ((_, t), values) in policy.params().iter().zip(params) {
            overwrite(t, values).map_err(|e| self.corrupt(e.to_string()))?;
        }
        Ok(())
    }
}

/// Reads the network of the checkpoint at `path` for `map` into `policy` and returns the
/// counters; `policy` is unchanged when the file is unusable.
pub fn load_weights(path: &Path, policy: &Policy, map: &str) -> Result<Counters, CheckpointError> {
    let bytes = read_bytes(path)?;
    let checkpoint = Checkpoint::parse(path, &bytes, map)?;
    let counters = checkpoint.counters()?;
    let params = checkpoint.params_for(policy)?;
    checkpoint.overwrite(policy, &params)?;
    Ok(counters)
}

/// A checkpoint's network for acting, with what the file says about it.
pub struct Trained {
    /// The network, of the paper's shape for `map`, on the device it was asked for.
    pub policy: Policy,
    /// The map it was trained on.
    pub map: MapName,
    /// The learner's counters when it was written.
    pub counters: Counters,
}

/// Reads the checkpoint at `path` once: its map, a network of that map's shape on `device`,
/// and the network's weights.
pub fn load_policy(path: &Path, device: &Device) -> Result<Trained, CheckpointError> {
    let bytes = read_bytes(path)?;
    let checkpoint = Checkpoint::read(path, &bytes)?;
    let map = checkpoint.map()?;
    let policy = Policy::new(
        &ModelConfig::paper(map.targets().len()),
        SeededInit::inference_builder(0, device),
    )
    .map_err(|source| CheckpointError::Network {
        path: path.to_path_buf(),
        source,
    })?;
    let params = checkpoint.params_for(&policy)?;
    checkpoint.overwrite(&policy, &params)?;
    Ok(Trained {
        counters: checkpoint.counters()?,
        policy,
        map,
    })
}

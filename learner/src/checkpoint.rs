//! Learner checkpoints: one safetensors file with the network's parameters, the AMSGrad
//! moments, and the counters and settings in its metadata. Written atomically (temporary file,
//! fsync, rename, fsync of the directory), so a crash leaves the previous checkpoint intact.
//!
//! Tensor names: each parameter under its [`Policy::params`] name, its moments under
//! `amsgrad.m.<name>`, `amsgrad.v.<name>` and `amsgrad.v_max.<name>`. Metadata: `format`,
//! `map`, `updates`, `episodes`, `weights_version`, `optimizer_steps`, `lr`, `beta1`, `beta2`,
//! `eps`, and `crc32`: the CRC-32 of every tensor's name and bytes in name order, so a flipped
//! byte anywhere in the data is refused rather than trained on. Files of the previous format
//! (`lsa-learner-1`, no checksum) are still read.

use std::collections::HashMap;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

use safetensors::tensor::{Dtype, SafeTensors, TensorView};

use crate::optim::{AmsGrad, AmsGradConfig, Moments};
use model::Policy;
use model::tensor_ops::overwrite;

/// The `format` metadata value of this layout.
pub const FORMAT: &str = "lsa-learner-2";
/// The format before checksums; read without one.
const FORMAT_WITHOUT_CHECKSUM: &str = "lsa-learner-1";

/// The CRC-32 of `(name, bytes)` pairs taken in name order, as 8 hex digits.
fn checksum<'a>(tensors: impl IntoIterator<Item = (&'a str, &'a [u8])>) -> String {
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
    #[error("checkpoint {}: {source}", path.display())]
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
}

fn to_bytes(values: &[f32]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

fn moment_names(name: &str) -> [String; 3] {
    [
        format!("amsgrad.m.{name}"),
        format!("amsgrad.v.{name}"),
        format!("amsgrad.v_max.{name}"),
    ]
}

/// Writes `policy`, `optimizer` and `counters` for `map` to `path`, atomically.
pub fn save(
    path: &Path,
    policy: &Policy,
    optimizer: &AmsGrad,
    counters: &Counters,
    map: &str,
) -> Result<(), CheckpointError> {
    let corrupt = |reason: String| CheckpointError::Corrupt {
        path: path.to_path_buf(),
        reason,
    };
    let mut tensors: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
    let moments = optimizer
        .moments()
        .map_err(|e| corrupt(format!("reading the optimiser state: {e}")))?;
    for ((name, t), moments) in policy.params().iter().zip(&moments) {
        let values = t
            .flatten_all()
            .and_then(|t| t.to_vec1::<f32>())
            .map_err(|e| corrupt(e.to_string()))?;
        let shape = t.dims().to_vec();
        tensors.push((name.clone(), shape.clone(), to_bytes(&values)));
        let [m, v, v_max] = moment_names(name);
        tensors.push((m, shape.clone(), to_bytes(&moments.m)));
        tensors.push((v, shape.clone(), to_bytes(&moments.v)));
        tensors.push((v_max, shape, to_bytes(&moments.v_max)));
    }
    let config = optimizer.config();
    let metadata: HashMap<String, String> = [
        ("format", FORMAT.to_string()),
        ("map", map.to_string()),
        ("updates", counters.updates.to_string()),
        ("episodes", counters.episodes.to_string()),
        ("weights_version", counters.weights_version.to_string()),
        ("optimizer_steps", optimizer.steps().to_string()),
        ("lr", config.lr.to_string()),
        ("beta1", config.beta1.to_string()),
        ("beta2", config.beta2.to_string()),
        ("eps", config.eps.to_string()),
        (
            "crc32",
            checksum(
                tensors
                    .iter()
                    .map(|(name, _, bytes)| (name.as_str(), bytes.as_slice())),
            ),
        ),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    let views = tensors
        .iter()
        .map(|(name, shape, bytes)| {
            TensorView::new(Dtype::F32, shape.clone(), bytes).map(|view| (name.as_str(), view))
        })
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| corrupt(e.to_string()))?;
    let bytes =
        safetensors::serialize(views, Some(metadata)).map_err(|e| corrupt(e.to_string()))?;
    write_atomically(path, &bytes).map_err(|source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    })
}

fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut tmp_name = path.as_os_str().to_owned();
    tmp_name.push(".tmp");
    let tmp = PathBuf::from(tmp_name);
    let mut file = File::create(&tmp)?;
    file.write_all(bytes)?;
    file.sync_all()?;
    drop(file);
    std::fs::rename(&tmp, path)?;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    File::open(dir)?.sync_all()
}

/// Reads the checkpoint at `path` for `map`: overwrites `policy`'s parameters in place and
/// returns the optimiser and counters. Nothing is changed when the file is unusable.
pub fn load(
    path: &Path,
    policy: &Policy,
    map: &str,
) -> Result<(AmsGrad, Counters), CheckpointError> {
    let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let corrupt = |reason: String| CheckpointError::Corrupt {
        path: path.to_path_buf(),
        reason,
    };
    let (_, header) = SafeTensors::read_metadata(&bytes).map_err(|e| corrupt(e.to_string()))?;
    let file = SafeTensors::deserialize(&bytes).map_err(|e| corrupt(e.to_string()))?;
    let metadata = header.metadata().clone().unwrap_or_default();
    let field = |key: &str| {
        metadata
            .get(key)
            .ok_or_else(|| corrupt(format!("no `{key}` in the metadata")))
    };
    let format = field("format")?;
    if format == FORMAT {
        let expected = field("crc32")?;
        let found = checksum(
            file.tensors()
                .iter()
                .map(|(name, view)| (name.as_str(), view.data())),
        );
        if &found != expected {
            return Err(corrupt(format!(
                "its tensors' checksum is {found}, the file says {expected} (damaged data)"
            )));
        }
    } else if format != FORMAT_WITHOUT_CHECKSUM {
        return Err(corrupt(format!("format {format}, expected {FORMAT}")));
    }
    let found_map = field("map")?;
    if found_map != map {
        return Err(CheckpointError::WrongMap {
            path: path.to_path_buf(),
            expected: map.to_string(),
            found: found_map.clone(),
        });
    }
    let number = |key: &str| {
        field(key)?
            .parse::<u64>()
            .map_err(|e| corrupt(format!("`{key}`: {e}")))
    };
    let real = |key: &str| {
        field(key)?
            .parse::<f64>()
            .map_err(|e| corrupt(format!("`{key}`: {e}")))
    };
    let counters = Counters {
        updates: number("updates")?,
        episodes: number("episodes")?,
        weights_version: number("weights_version")?,
    };
    let steps = number("optimizer_steps")?;
    let config = AmsGradConfig {
        lr: real("lr")?,
        beta1: real("beta1")?,
        beta2: real("beta2")?,
        eps: real("eps")?,
    };
    let read = |name: &str, expected: &[usize]| -> Result<Vec<f32>, CheckpointError> {
        let view = file
            .tensor(name)
            .map_err(|_| corrupt(format!("no tensor {name}")))?;
        if view.dtype() != Dtype::F32 {
            return Err(corrupt(format!("{name} is {:?}, not F32", view.dtype())));
        }
        if view.shape() != expected {
            return Err(CheckpointError::WrongShape {
                path: path.to_path_buf(),
                name: name.to_string(),
                expected: expected.to_vec(),
                found: view.shape().to_vec(),
            });
        }
        Ok(view
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect())
    };
    let mut params = Vec::new();
    let mut moments = Vec::new();
    for (name, t) in policy.params() {
        let shape = t.dims();
        params.push(read(name, shape)?);
        let [m, v, v_max] = moment_names(name);
        moments.push(Moments {
            m: read(&m, shape)?,
            v: read(&v, shape)?,
            v_max: read(&v_max, shape)?,
        });
    }
    for ((_, t), values) in policy.params().iter().zip(&params) {
        overwrite(t, values).map_err(|e| corrupt(e.to_string()))?;
    }
    Ok((AmsGrad::from_state(config, steps, moments), counters))
}

#[cfg(test)]
mod tests {
    use candle_core::Device;

    use super::*;
    use crate::optim::AmsGradConfig;
    use crate::train::{Episode, Trainer};
    use model::ModelConfig;
    use model::SeededInit;
    use model::testing::{policy, random_stacks};

    struct Dir(PathBuf);

    impl Dir {
        fn new(tag: &str) -> Dir {
            let dir = std::env::temp_dir().join(format!("learner-{tag}-{}", std::process::id()));
            std::fs::create_dir_all(&dir).unwrap();
            Dir(dir)
        }
    }

    impl Drop for Dir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    fn trained(seed: u64, steps: usize) -> Trainer {
        let mut trainer = Trainer::new(policy(seed), AmsGradConfig::default());
        for _ in 0..steps {
            step(&mut trainer);
        }
        trainer
    }

    fn step(trainer: &mut Trainer) {
        let stacks = random_stacks(3, 31);
        let episode = Episode {
            stacks: &stacks,
            instruction: 2,
            actions: &[0, 2, 1],
            rewards: &[-0.01, -0.01, -1.0],
        };
        trainer.update(&[episode], None).unwrap();
    }

    /// Parameters, moments and counters come back bit for bit, and training on from the
    /// loaded state gives the same bits as training on without the round trip.
    #[test]
    fn a_round_trip_is_exact_and_training_resumes_bit_for_bit() {
        let dir = Dir::new("round-trip");
        let path = dir.0.join("learner.safetensors");
        let mut original = trained(1, 3);
        let counters = Counters {
            updates: 3,
            episodes: 4,
            weights_version: 3,
        };
        save(
            &path,
            &original.policy,
            &original.optimizer,
            &counters,
            "studio",
        )
        .unwrap();
        assert!(!dir.0.join("learner.safetensors.tmp").exists());

        let fresh = policy(2);
        let (optimizer, loaded) = load(&path, &fresh, "studio").unwrap();
        assert_eq!(loaded, counters);
        assert_eq!(optimizer, original.optimizer);
        let bits = |p: &Policy| -> Vec<u32> {
            p.export_flat()
                .unwrap()
                .iter()
                .map(|v| v.to_bits())
                .collect()
        };
        assert_eq!(bits(&fresh), bits(&original.policy));

        let mut resumed = Trainer {
            policy: fresh,
            optimizer,
            max_grad_norm: None,
        };
        step(&mut resumed);
        step(&mut original);
        assert_eq!(bits(&resumed.policy), bits(&original.policy));
        assert_eq!(resumed.optimizer, original.optimizer);
    }

    fn one_line(err: &CheckpointError, path: &Path, needle: &str) {
        let text = err.to_string();
        assert!(!text.contains('\n'), "{text}");
        assert!(text.contains(&path.display().to_string()), "{text}");
        assert!(text.contains(needle), "{text}");
    }

    /// A file of the format before checksums (rewritten here from a saved one: same tensors,
    /// the old `format`, no `crc32`) loads as before.
    #[test]
    fn a_checkpoint_without_a_checksum_still_loads() {
        let dir = Dir::new("old-format");
        let path = dir.0.join("learner.safetensors");
        let trainer = trained(6, 1);
        let counters = Counters {
            updates: 1,
            episodes: 1,
            weights_version: 1,
        };
        save(
            &path,
            &trainer.policy,
            &trainer.optimizer,
            &counters,
            "studio",
        )
        .unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let (_, header) = SafeTensors::read_metadata(&bytes).unwrap();
        let mut metadata = header.metadata().clone().unwrap();
        assert!(metadata.remove("crc32").is_some());
        metadata.insert("format".into(), FORMAT_WITHOUT_CHECKSUM.into());
        let file = SafeTensors::deserialize(&bytes).unwrap();
        let old = safetensors::serialize(file.tensors(), Some(metadata)).unwrap();
        std::fs::write(&path, old).unwrap();

        let target = policy(7);
        let (optimizer, loaded) = load(&path, &target, "studio").unwrap();
        assert_eq!(loaded, counters);
        assert_eq!(optimizer, trainer.optimizer);
        assert_eq!(
            target.export_flat().unwrap(),
            trainer.policy.export_flat().unwrap()
        );
    }

    #[test]
    fn unusable_checkpoints_are_one_line_errors_naming_the_file() {
        let dir = Dir::new("errors");
        let path = dir.0.join("learner.safetensors");
        let target = policy(3);
        let before = target.export_flat().unwrap();

        let missing = load(&path, &target, "studio").unwrap_err();
        one_line(&missing, &path, "No such file");

        let trainer = trained(4, 1);
        save(
            &path,
            &trainer.policy,
            &trainer.optimizer,
            &Counters::default(),
            "studio",
        )
        .unwrap();
        let wrong_map = load(&path, &target, "maze-2n2h").unwrap_err();
        one_line(&wrong_map, &path, "for map studio, not maze-2n2h");

        let six_targets = Policy::new(
            &ModelConfig::paper(6),
            SeededInit::var_builder(5, &Device::Cpu),
        )
        .unwrap();
        let wrong_shape = load(&path, &six_targets, "studio").unwrap_err();
        one_line(&wrong_shape, &path, "embedding.weight has shape [4, 25]");

        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
        let truncated = load(&path, &target, "studio").unwrap_err();
        one_line(&truncated, &path, "corrupt");

        std::fs::write(&path, b"not a checkpoint").unwrap();
        let garbage = load(&path, &target, "studio").unwrap_err();
        one_line(&garbage, &path, "corrupt");

        // One bit flipped in the last tensor's data (the header is at the front): the file
        // still parses, the checksum refuses it.
        std::fs::write(&path, &bytes).unwrap();
        let mut flipped = bytes.clone();
        let last = flipped.len() - 3;
        flipped[last] ^= 0x10;
        std::fs::write(&path, &flipped).unwrap();
        let damaged = load(&path, &target, "studio").unwrap_err();
        one_line(&damaged, &path, "checksum");

        assert_eq!(
            target.export_flat().unwrap(),
            before,
            "a failed load changed the network"
        );
    }
}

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

use safetensors::tensor::{Dtype, TensorView};

use crate::optim::{AmsGrad, AmsGradConfig, Moments};
use model::Policy;
use model::checkpoint::{Checkpoint, checksum, read_bytes};
pub use model::checkpoint::{CheckpointError, Counters, FORMAT};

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
    let written = File::create(&tmp).and_then(|mut file| {
        file.write_all(bytes)?;
        file.sync_all()
    });
    if let Err(e) = written {
        // A full disk leaves no half-written checkpoint holding the space.
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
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
    let bytes = read_bytes(path)?;
    let file = Checkpoint::parse(path, &bytes, map)?;
    let counters = file.counters()?;
    let steps = file.number("optimizer_steps")?;
    let config = AmsGradConfig {
        lr: file.real("lr")?,
        beta1: file.real("beta1")?,
        beta2: file.real("beta2")?,
        eps: file.real("eps")?,
    };
    let params = file.params_for(policy)?;
    let mut moments = Vec::new();
    for (name, t) in policy.params() {
        let shape = t.dims();
        let [m, v, v_max] = moment_names(name);
        moments.push(Moments {
            m: file.tensor(&m, shape)?,
            v: file.tensor(&v, shape)?,
            v_max: file.tensor(&v_max, shape)?,
        });
    }
    file.overwrite(policy, &params)?;
    Ok((AmsGrad::from_state(config, steps, moments), counters))
}

#[cfg(test)]
mod tests {
    use candle_core::Device;
    use model::checkpoint::FORMAT_WITHOUT_CHECKSUM;
    use safetensors::tensor::SafeTensors;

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

    /// A trainer of `seed` after `steps` updates, saved to `path` as a `studio` checkpoint.
    fn saved_on_studio(path: &Path, seed: u64, steps: usize) -> (Trainer, Counters) {
        let trainer = trained(seed, steps);
        let n = steps as u64;
        let counters = Counters {
            updates: n,
            episodes: n,
            weights_version: n,
        };
        save(
            path,
            &trainer.policy,
            &trainer.optimizer,
            &counters,
            "studio",
        )
        .unwrap();
        (trainer, counters)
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

    /// The evaluator's way in: the map comes from the file, the network is built for it and
    /// holds the saved weights; a file naming a map this version does not know is one line.
    #[test]
    fn a_policy_loads_with_the_map_it_names() {
        let dir = Dir::new("load-policy");
        let path = dir.0.join("learner.safetensors");
        let (trainer, counters) = saved_on_studio(&path, 8, 2);
        let loaded = model::checkpoint::load_policy(&path, &Device::Cpu).unwrap();
        assert_eq!(loaded.map, proto::MapName::Studio);
        assert_eq!(loaded.counters, counters);
        assert_eq!(
            loaded.policy.export_flat().unwrap(),
            trainer.policy.export_flat().unwrap()
        );

        save(
            &path,
            &trainer.policy,
            &trainer.optimizer,
            &counters,
            "atlantis",
        )
        .unwrap();
        let err = model::checkpoint::load_policy(&path, &Device::Cpu)
            .err()
            .expect("an unknown map is refused");
        one_line(&err, &path, "atlantis");
    }

    /// As a process prints it: the error and its causes.
    fn one_line(err: &CheckpointError, path: &Path, needle: &str) {
        let mut text = err.to_string();
        let mut cause = std::error::Error::source(err);
        while let Some(c) = cause {
            text = format!("{text}: {c}");
            cause = c.source();
        }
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
        let (trainer, counters) = saved_on_studio(&path, 6, 1);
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

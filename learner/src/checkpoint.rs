//! Learner checkpoints: one safetensors file with the network's parameters, the AMSGrad
//! moments, and the counters and settings in its metadata. Written atomically (temporary file,
//! fsync, rename, fsync of the directory), so a crash leaves the previous checkpoint intact.
//!
//! Tensor names: each trained parameter under its [`Trainer::params`] name, its moments under
//! `amsgrad.m.<name>`, `amsgrad.v.<name>` and `amsgrad.v_max.<name>`. With NGU, also the RND
//! target and the normalisation (`ngu.rnd_target.*`, `ngu.obs.*`, no moments) and the frame
//! statistics (`ngu.frames.mean`, `ngu.frames.var`, in f64, their count in the metadata's
//! `ngu_frames`). Metadata: `format`, `map`, `updates`, `episodes`, `weights_version`,
//! `optimizer_steps`, `lr`, `beta1`, `beta2`, `eps`, and `crc32`: the CRC-32 of every tensor's
//! name and bytes in name order, so a flipped byte anywhere in the data is refused rather than
//! trained on. Files of the previous format (`lsa-learner-1`, no checksum) are still read.
//! With the authors' gradients, also their running sums (`authors.sum.<w>.<name>`, their
//! number in the metadata's `authors_workers`), so that a resumed run steps exactly as it
//! would have.

use std::collections::HashMap;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

use safetensors::tensor::{Dtype, TensorView};

use crate::accumulate::Accumulators;
use crate::optim::{AmsGrad, AmsGradConfig, Moments};
use crate::train::Trainer;
use model::FrameStats;
use model::checkpoint::{Checkpoint, checksum, read_bytes};
pub use model::checkpoint::{CheckpointError, Counters, FORMAT};
use proto::{FRAME_CHANNELS, OBS_HEIGHT, OBS_WIDTH};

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

const FRAMES_MEAN: &str = "ngu.frames.mean";
const FRAMES_VAR: &str = "ngu.frames.var";
const FRAME_SHAPE: [usize; 3] = [FRAME_CHANNELS, OBS_HEIGHT, OBS_WIDTH];

fn sum_name(worker: usize, name: &str) -> String {
    format!("authors.sum.{worker}.{name}")
}

const AUTHORS_WORKERS: &str = "authors_workers";

fn values(t: &candle_core::Tensor) -> candle_core::Result<Vec<f32>> {
    t.flatten_all()?.to_vec1::<f32>()
}

/// Writes `trainer`'s networks and optimiser and `counters` for `map` to `path`, atomically.
pub fn save(
    path: &Path,
    trainer: &Trainer,
    counters: &Counters,
    map: &str,
) -> Result<(), CheckpointError> {
    let corrupt = |reason: String| CheckpointError::Corrupt {
        path: path.to_path_buf(),
        reason,
    };
    let optimizer = &trainer.optimizer;
    let mut tensors: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
    let mut f64_tensors: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
    let moments = optimizer
        .moments()
        .map_err(|e| corrupt(format!("reading the optimiser state: {e}")))?;
    for ((name, t), moments) in trainer.params().iter().zip(&moments) {
        let values = values(t).map_err(|e| corrupt(e.to_string()))?;
        let shape = t.dims().to_vec();
        tensors.push((name.clone(), shape.clone(), to_bytes(&values)));
        let [m, v, v_max] = moment_names(name);
        tensors.push((m, shape.clone(), to_bytes(&moments.m)));
        tensors.push((v, shape.clone(), to_bytes(&moments.v)));
        tensors.push((v_max, shape, to_bytes(&moments.v_max)));
    }
    let config = optimizer.config();
    let mut metadata: HashMap<String, String> = [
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
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    if let Some(accumulators) = &trainer.accumulators {
        let names = trainer.params();
        for (w, sum) in accumulators.sums.iter().enumerate() {
            for ((name, _), t) in names.iter().zip(sum) {
                let values = values(t).map_err(|e| corrupt(e.to_string()))?;
                tensors.push((sum_name(w, name), t.dims().to_vec(), to_bytes(&values)));
            }
        }
        metadata.insert(AUTHORS_WORKERS.into(), accumulators.workers().to_string());
    }
    if let Some(ngu) = &trainer.ngu {
        for (name, t) in ngu.nets.fixed() {
            let values = values(t).map_err(|e| corrupt(e.to_string()))?;
            tensors.push((name.clone(), t.dims().to_vec(), to_bytes(&values)));
        }
        let f64_bytes = |v: &[f64]| v.iter().flat_map(|x| x.to_le_bytes()).collect();
        let frames = &ngu.frames;
        f64_tensors.push((
            FRAMES_MEAN.into(),
            FRAME_SHAPE.to_vec(),
            f64_bytes(&frames.mean),
        ));
        f64_tensors.push((
            FRAMES_VAR.into(),
            FRAME_SHAPE.to_vec(),
            f64_bytes(&frames.var),
        ));
        metadata.insert("ngu_frames".into(), frames.count.to_string());
    }
    let all = || {
        let f32s = tensors.iter().map(|t| (t, Dtype::F32));
        f32s.chain(f64_tensors.iter().map(|t| (t, Dtype::F64)))
    };
    metadata.insert(
        "crc32".into(),
        checksum(all().map(|((name, _, bytes), _)| (name.as_str(), bytes.as_slice()))),
    );
    let views = all()
        .map(|((name, shape, bytes), dtype)| {
            TensorView::new(dtype, shape.clone(), bytes).map(|view| (name.as_str(), view))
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

/// What a checkpoint gives a trainer besides its networks' values.
#[derive(Debug)]
pub struct Loaded {
    /// The optimiser, moments included.
    pub optimizer: AmsGrad,
    /// The frame statistics (NGU only).
    pub frames: Option<FrameStats>,
    /// The authors' running sums, in a checkpoint of a run with them.
    pub accumulators: Option<Accumulators>,
    /// The counters.
    pub counters: Counters,
}

/// Reads the checkpoint at `path` for `map` into `trainer`'s networks (in place) and returns
/// the rest of its state. Nothing is changed when the file is unusable, or lacks a network
/// `trainer` has (NGU's, say).
pub fn load(path: &Path, trainer: &Trainer, map: &str) -> Result<Loaded, CheckpointError> {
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
    let params = trainer.params();
    let mut writes = Vec::new();
    let mut moments = Vec::new();
    for (name, t) in &params {
        let shape = t.dims();
        writes.push((t, file.tensor(name, shape)?));
        let [m, v, v_max] = moment_names(name);
        moments.push(Moments {
            m: file.tensor(&m, shape)?,
            v: file.tensor(&v, shape)?,
            v_max: file.tensor(&v_max, shape)?,
        });
    }
    let mut frames = None;
    if let Some(ngu) = &trainer.ngu {
        for (name, t) in ngu.nets.fixed() {
            writes.push((t, file.tensor(name, t.dims())?));
        }
        frames = Some(FrameStats {
            count: file.number("ngu_frames")?,
            mean: file.tensor_f64(FRAMES_MEAN, &FRAME_SHAPE)?,
            var: file.tensor_f64(FRAMES_VAR, &FRAME_SHAPE)?,
        });
    }
    let mut sums = Vec::new();
    if file.field(AUTHORS_WORKERS).is_ok() {
        for w in 0..file.number(AUTHORS_WORKERS)? as usize {
            let mut sum = Vec::new();
            for (name, t) in &params {
                let values = file.tensor(&sum_name(w, name), t.dims())?;
                let tensor = candle_core::Tensor::from_vec(values, t.dims(), t.device())
                    .map_err(|e| file.corrupt(e.to_string()))?;
                sum.push(tensor);
            }
            sums.push(sum);
        }
    }
    for (t, values) in writes {
        model::tensor_ops::overwrite(t, &values).map_err(|e| file.corrupt(e.to_string()))?;
    }
    Ok(Loaded {
        optimizer: AmsGrad::from_state(config, steps, moments),
        frames,
        accumulators: (!sums.is_empty()).then_some(Accumulators { sums }),
        counters,
    })
}

#[cfg(test)]
mod tests {
    use candle_core::Device;
    use model::checkpoint::FORMAT_WITHOUT_CHECKSUM;
    use safetensors::tensor::SafeTensors;

    use super::*;
    use crate::optim::AmsGradConfig;
    use crate::train::{Episode, Trainer, weight_bits};
    use model::SeededInit;
    use model::testing::{policy, random_stacks};
    use model::{ModelConfig, Policy};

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
        save(path, &trainer, &counters, "studio").unwrap();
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
        save(&path, &original, &counters, "studio").unwrap();
        assert!(!dir.0.join("learner.safetensors.tmp").exists());

        let mut resumed = Trainer::new(policy(2), AmsGradConfig::default());
        let loaded = load(&path, &resumed, "studio").unwrap();
        assert_eq!(loaded.counters, counters);
        assert_eq!(loaded.optimizer, original.optimizer);
        assert!(loaded.frames.is_none());
        assert_eq!(weight_bits(&resumed), weight_bits(&original));

        resumed.optimizer = loaded.optimizer;
        step(&mut resumed);
        step(&mut original);
        assert_eq!(weight_bits(&resumed), weight_bits(&original));
        assert_eq!(resumed.optimizer, original.optimizer);
    }

    /// With the authors' gradients the running sums come back too (and a plain checkpoint
    /// has none): three sums after four steps of clip 1, then two more steps give the same
    /// bits with and without the round trip.
    #[test]
    fn the_authors_sums_round_trip_and_resume_bit_for_bit() {
        let dir = Dir::new("authors");
        let path = dir.0.join("learner.safetensors");
        let authors = |seed| {
            let mut t = Trainer::new(policy(seed), AmsGradConfig::default());
            t.max_grad_norm = Some(1.0);
            let params: Vec<_> = t.params().into_iter().map(|(_, p)| p).collect();
            t.accumulators = Some(Accumulators::zeros(3, &params).unwrap());
            t
        };
        let mut original = authors(1);
        for _ in 0..4 {
            step(&mut original);
        }
        save(&path, &original, &Counters::default(), "studio").unwrap();

        let mut resumed = authors(2);
        let loaded = load(&path, &resumed, "studio").unwrap();
        let sums = |a: &Accumulators| -> Vec<Vec<u32>> {
            a.sums
                .iter()
                .map(|s| {
                    s.iter()
                        .flat_map(|t| values(t).unwrap())
                        .map(f32::to_bits)
                        .collect()
                })
                .collect()
        };
        let restored = loaded.accumulators.expect("the sums are in the checkpoint");
        assert_eq!(restored.workers(), 3);
        assert_eq!(
            sums(&restored),
            sums(original.accumulators.as_ref().unwrap())
        );
        resumed.accumulators = Some(restored);
        resumed.optimizer = loaded.optimizer;
        for _ in 0..2 {
            step(&mut resumed);
            step(&mut original);
        }
        assert_eq!(weight_bits(&resumed), weight_bits(&original));

        save(&path, &trained(1, 1), &Counters::default(), "studio").unwrap();
        assert!(
            load(&path, &authors(1), "studio")
                .unwrap()
                .accumulators
                .is_none()
        );
    }

    fn ngu_trainer(seed: u64) -> Trainer {
        let device = Device::Cpu;
        let nets = model::Ngu::new(seed, &device, true).unwrap();
        Trainer::with_ngu(policy(seed), nets, AmsGradConfig::default())
    }

    /// With NGU: its trained networks, their moments, the fixed target, the normalisation and
    /// the frame statistics come back, and training on from them gives the same bits; an A3C
    /// checkpoint does not resume an NGU trainer (it has no NGU networks).
    #[test]
    fn an_ngu_trainer_round_trips_and_resumes_bit_for_bit() {
        let dir = Dir::new("ngu-round-trip");
        let path = dir.0.join("learner.safetensors");
        let mut original = ngu_trainer(1);
        for _ in 0..2 {
            original
                .observe(&vec![90u8; 3 * proto::STACK_BYTES])
                .unwrap();
            step(&mut original);
        }
        let counters = Counters {
            updates: 2,
            episodes: 2,
            weights_version: 3,
        };
        save(&path, &original, &counters, "studio").unwrap();
        // The evaluator reads the policy alone out of it.
        let greedy = model::checkpoint::load_policy(&path, &Device::Cpu).unwrap();
        assert_eq!(
            greedy.policy.export_flat().unwrap(),
            original.policy.export_flat().unwrap()
        );
        let mut resumed = ngu_trainer(2);
        let loaded = load(&path, &resumed, "studio").unwrap();
        assert_eq!(loaded.counters, counters);
        let frames = loaded.frames.unwrap();
        assert_eq!(frames.count, 6);
        assert_eq!(frames, original.ngu.as_ref().unwrap().frames);
        assert_eq!(
            resumed.export_flat().unwrap(),
            original.export_flat().unwrap()
        );
        resumed.optimizer = loaded.optimizer;
        resumed.ngu.as_mut().unwrap().frames = frames;
        step(&mut resumed);
        step(&mut original);
        assert_eq!(
            resumed.export_flat().unwrap(),
            original.export_flat().unwrap()
        );

        saved_on_studio(&path, 3, 1);
        let err = load(&path, &resumed, "studio").unwrap_err();
        one_line(&err, &path, "no tensor ngu.embed.conv1.weight");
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

        save(&path, &trainer, &counters, "atlantis").unwrap();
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

        let target = Trainer::new(policy(7), AmsGradConfig::default());
        let loaded = load(&path, &target, "studio").unwrap();
        assert_eq!(loaded.counters, counters);
        assert_eq!(loaded.optimizer, trainer.optimizer);
        assert_eq!(
            target.export_flat().unwrap(),
            trainer.export_flat().unwrap()
        );
    }

    #[test]
    fn unusable_checkpoints_are_one_line_errors_naming_the_file() {
        let dir = Dir::new("errors");
        let path = dir.0.join("learner.safetensors");
        let target = Trainer::new(policy(3), AmsGradConfig::default());
        let before = target.export_flat().unwrap();

        let missing = load(&path, &target, "studio").unwrap_err();
        one_line(&missing, &path, "No such file");

        let trainer = trained(4, 1);
        save(&path, &trainer, &Counters::default(), "studio").unwrap();
        let wrong_map = load(&path, &target, "maze-2n2h").unwrap_err();
        one_line(&wrong_map, &path, "for map studio, not maze-2n2h");

        let six_targets = Trainer::new(
            Policy::new(
                &ModelConfig::paper(6),
                SeededInit::var_builder(5, &Device::Cpu),
            )
            .unwrap(),
            AmsGradConfig::default(),
        );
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

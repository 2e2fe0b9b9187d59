//! `run.json`, the run's manifest: every effective setting of every process, where and from
//! which commit each part of the run (the first start and every `--resume`) ran, and the run's
//! id. The supervisor writes it at each start and reads it back on `--resume`, so a resumed run
//! keeps its own settings; `actor summary` reads it for the results' provenance.
//!
//! Files written before the manifest had a struct (by the old bash launcher) lack the later
//! fields; they read with those fields empty.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// The manifest's file name in a run directory.
pub const MANIFEST_FILE: &str = "run.json";

/// The file the supervisor writes when the run reached its update budget (and only then).
pub const FINISHED_FILE: &str = "finished";

/// The file a live supervisor holds locked, so no second one runs in the same directory.
pub const LOCK_FILE: &str = "run.lock";

/// The manifest's path in `run_dir`.
pub fn manifest_path(run_dir: &Path) -> PathBuf {
    run_dir.join(MANIFEST_FILE)
}

fn clip_before_the_field() -> String {
    "10".to_string()
}

fn plain() -> String {
    "plain".to_string()
}

fn pytorch_eps() -> f64 {
    crate::gradients::PYTORCH_ADAM_EPS
}

fn cpu() -> String {
    "cpu".to_string()
}

fn builtin() -> String {
    "builtin".to_string()
}

/// Every setting a run was made with, as the supervisor resolved it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunManifest {
    /// The run's id: made at its first start, kept by every resume.
    #[serde(default)]
    pub run_id: Option<String>,
    /// The map.
    pub map: String,
    /// The method.
    pub method: String,
    /// Seed of the network and the actors.
    pub seed: u64,
    /// Actor processes.
    pub actors: u32,
    /// Episodes each actor plays side by side.
    pub envs_per_actor: u32,
    /// The update budget (0: until stopped).
    pub updates: u64,
    /// The wall-clock limit of this part, such as `2h`, or `none`.
    pub wall_clock: String,
    /// Threads of the learner's matrix products.
    pub learner_threads: u32,
    /// The learner's gradient workers (empty in manifests from before the field: one).
    #[serde(default)]
    pub gradient_workers: Option<u32>,
    /// The gradient-norm clip, or `off`. Manifests from before the field ran with the clip at
    /// 10, the learner's default then.
    #[serde(default = "clip_before_the_field")]
    pub max_grad_norm: String,
    /// What the learner steps with, `plain` or `authors` (manifests from before the field:
    /// `plain`, the only kind then).
    #[serde(default = "plain")]
    pub gradients: String,
    /// AMSGrad's epsilon (manifests from before the field: PyTorch's 1e-8, the only one then).
    #[serde(default = "pytorch_eps")]
    pub adam_eps: f64,
    /// Where the learner trains: `cpu` or `cuda` (manifests from before the field: `cpu`,
    /// the only device then).
    #[serde(default = "cpu")]
    pub device: String,
    /// The engine the actors played in: `builtin` or `vizdoom` (manifests from before the
    /// field: `builtin`, the only one then).
    #[serde(default = "builtin")]
    pub env: String,
    /// Learner updates between checkpoints.
    #[serde(default)]
    pub checkpoint_every: Option<u64>,
    /// Goal storage capacity.
    #[serde(default)]
    pub capacity: Option<u64>,
    /// Goal states before learning starts.
    #[serde(default)]
    pub warmup: Option<u64>,
    /// Seconds between goal-storage snapshots.
    #[serde(default)]
    pub snapshot_secs: Option<u64>,
    /// Greedy episodes per checkpoint evaluation.
    #[serde(default)]
    pub eval_episodes: Option<u64>,
    /// The iceoryx2 prefix of this part.
    pub prefix: String,
    /// Whether this part is a `--resume`.
    pub resumed: bool,
    /// When this part started (UTC, RFC 3339).
    pub started: String,
    /// The machine's cores.
    pub cores: usize,
    /// The machine in words (empty in the manifests from before the field).
    #[serde(default)]
    pub machine: String,
    /// Every part of the run, the first start first (this part last).
    #[serde(default)]
    pub parts: Vec<RunPart>,
}

/// One start of a run: the first, or a `--resume`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunPart {
    /// When it started (UTC, RFC 3339).
    pub started: String,
    /// The commit of the tree the binaries came from (`unknown` outside a git checkout).
    pub commit: String,
    /// Whether that tree had uncommitted changes to tracked files.
    pub dirty: bool,
    /// The machine in words.
    pub machine: String,
    /// Actor processes.
    pub actors: u32,
    /// Threads of the learner's matrix products.
    pub learner_threads: u32,
    /// The learner's gradient workers (empty in manifests from before the field: one).
    #[serde(default)]
    pub gradient_workers: Option<u32>,
    /// The learner's device.
    pub device: String,
    /// The update budget it was given.
    pub updates: u64,
}

/// Why a manifest could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum ManifestError {
    /// The file could not be read or written.
    #[error("cannot {what} {path}: {source}")]
    Io {
        /// `read` or `write`.
        what: &'static str,
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is not a manifest.
    #[error("{path} is not a run manifest: {why}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What serde found.
        why: String,
    },
}

impl RunManifest {
    /// The engine the run in `run_dir` trains in: its manifest's, or `builtin` where it has
    /// none (a learner started by hand).
    pub fn engine_of(run_dir: &Path) -> Result<String, ManifestError> {
        if !manifest_path(run_dir).exists() {
            return Ok(builtin());
        }
        Ok(RunManifest::read(run_dir)?.env)
    }

    /// Reads `run_dir/run.json`.
    pub fn read(run_dir: &Path) -> Result<RunManifest, ManifestError> {
        let path = manifest_path(run_dir);
        let text = std::fs::read_to_string(&path).map_err(|source| ManifestError::Io {
            what: "read",
            path: path.clone(),
            source,
        })?;
        serde_json::from_str(&text).map_err(|e| ManifestError::Format {
            path,
            why: e.to_string(),
        })
    }

    /// Writes `run_dir/run.json` whole or not at all (a temporary file renamed over it).
    pub fn write(&self, run_dir: &Path) -> Result<(), ManifestError> {
        let path = manifest_path(run_dir);
        let tmp = run_dir.join(format!("{MANIFEST_FILE}.tmp.{}", std::process::id()));
        let text = serde_json::to_string_pretty(self).expect("a manifest serialises") + "\n";
        let io = |source| ManifestError::Io {
            what: "write",
            path: path.clone(),
            source,
        };
        if let Err(e) = std::fs::write(&tmp, text) {
            let _ = std::fs::remove_file(&tmp);
            return Err(io(e));
        }
        std::fs::rename(&tmp, &path).map_err(io)
    }

    /// The commit the run's newest part ran, if recorded.
    pub fn commit(&self) -> Option<&str> {
        self.parts.last().map(|p| p.commit.as_str())
    }
}

/// This machine in words: the CPU model, its cores and memory (Linux).
pub fn this_machine() -> String {
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let model = cpuinfo
        .lines()
        .find_map(|l| {
            l.strip_prefix("model name")?
                .split_once(':')
                .map(|p| p.1.trim())
        })
        .unwrap_or("an unknown CPU")
        .to_string();
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let memory_gib = std::fs::read_to_string("/proc/meminfo").ok().and_then(|m| {
        let kib: f64 = m
            .lines()
            .find_map(|l| l.strip_prefix("MemTotal:"))?
            .trim()
            .trim_end_matches("kB")
            .trim()
            .parse()
            .ok()?;
        Some(kib / 1_048_576.0)
    });
    match memory_gib {
        Some(g) => format!("{model}, {cores} cores, {g:.0} GiB"),
        None => format!("{model}, {cores} cores"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> RunManifest {
        RunManifest {
            run_id: Some("5f1c0a2b9e3d4c71".into()),
            map: "studio".into(),
            method: "gdan".into(),
            seed: 2,
            actors: 3,
            envs_per_actor: 1,
            updates: 400_000,
            wall_clock: "2h".into(),
            learner_threads: 1,
            gradient_workers: Some(2),
            max_grad_norm: "10".into(),
            gradients: "authors".into(),
            adam_eps: 1e-3,
            device: "cpu".into(),
            env: "builtin".into(),
            checkpoint_every: Some(10_000),
            capacity: Some(100_000),
            warmup: Some(1_000),
            snapshot_secs: Some(60),
            eval_episodes: Some(500),
            prefix: "r123".into(),
            resumed: true,
            started: "2026-12-15T06:00:00Z".into(),
            cores: 2,
            machine: "a CPU, 2 cores, 24 GiB".into(),
            parts: vec![RunPart {
                started: "2026-12-15T06:00:00Z".into(),
                commit: "4dbdedc0aa4dbdedc0aa4dbdedc0aa4dbdedc0aa".into(),
                dirty: false,
                machine: "a CPU, 2 cores, 24 GiB".into(),
                actors: 3,
                learner_threads: 1,
                gradient_workers: Some(2),
                device: "cpu".into(),
                updates: 400_000,
            }],
        }
    }

    #[test]
    fn a_manifest_round_trips_through_its_file_and_names_the_commit() {
        let dir = std::env::temp_dir().join(format!("lsa-manifest-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let m = sample();
        m.write(&dir).unwrap();
        let back = RunManifest::read(&dir).unwrap();
        assert_eq!(back, m);
        assert_eq!(
            back.commit(),
            Some("4dbdedc0aa4dbdedc0aa4dbdedc0aa4dbdedc0aa")
        );
        let names: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, [MANIFEST_FILE], "no temporary file is left");
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn a_manifest_of_the_old_launcher_reads_with_the_later_fields_empty() {
        // What the bash launcher wrote, key for key.
        let old = r#"{
  "map": "studio-2n2h", "method": "lsa", "actors": 2, "envs_per_actor": 1,
  "updates": 400000, "wall_clock": "none", "learner_threads": 1, "max_grad_norm": "off",
  "device": "cpu", "seed": 1, "prefix": "x1-studio2n2h-lsa-1", "resumed": false,
  "started": "2026-12-15T05:43:55Z", "cores": 2,
  "machine": "Intel(R) Xeon(R) Processor, 2 cores, 24 GiB"
}"#;
        let m: RunManifest = serde_json::from_str(old).unwrap();
        assert_eq!(
            (m.map.as_str(), m.method.as_str(), m.seed),
            ("studio-2n2h", "lsa", 1)
        );
        assert_eq!(
            (m.run_id, m.capacity, m.checkpoint_every, m.gradient_workers),
            (None, None, None, None)
        );
        assert!(m.parts.is_empty());
        assert_eq!((m.gradients.as_str(), m.adam_eps), ("plain", 1e-8));
        assert_eq!(
            m.env, "builtin",
            "every run before the field trained in the simulator"
        );
        // Older still: no clip, device or machine recorded; the clip was then always 10.
        let oldest = r#"{"map": "studio-2n2h", "method": "gdan", "actors": 2,
            "envs_per_actor": 1, "updates": 400000, "wall_clock": "100m", "learner_threads": 1,
            "seed": 1, "prefix": "exp-gdan", "resumed": false,
            "started": "2026-12-12T08:19:13Z", "cores": 2}"#;
        let m: RunManifest = serde_json::from_str(oldest).unwrap();
        assert_eq!(
            (
                m.max_grad_norm.as_str(),
                m.device.as_str(),
                m.machine.as_str()
            ),
            ("10", "cpu", "")
        );
    }

    #[test]
    fn a_damaged_manifest_is_refused_naming_the_file() {
        let dir = std::env::temp_dir().join(format!("lsa-manifest-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(manifest_path(&dir), "{\"map\": \"studio\"").unwrap();
        let e = RunManifest::read(&dir).unwrap_err().to_string();
        assert!(e.contains("run.json is not a run manifest"), "{e}");
        std::fs::remove_dir_all(dir).unwrap();
    }
}

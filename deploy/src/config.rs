//! `deploy/run.sh`'s flags, checked once into a [`RunConfig`]: on a fresh run the flags and
//! their defaults; on `--resume` the run's own settings from its manifest, with the flags that
//! may change between parts (budget, wall clock, scale) applied and those that would make it
//! another run (map, method, seed, the network and storage settings) refused.

use std::path::PathBuf;
use std::time::Duration;

use clap::Parser;
use proto::MapName;
use proto::gradients::{DEFAULT_ADAM_EPS, Gradients, parse_adam_eps, parse_max_grad_norm};
use proto::manifest::RunManifest;

use crate::bridge::Security;

/// One L-SA training run: the storage daemon, the learner, N actors and an evaluator on a fresh
/// iceoryx2 prefix, every line of their logs on stdout with the process named.
#[derive(Parser, Debug, Clone, Default)]
#[command(name = "run.sh", version)]
pub struct Flags {
    /// studio, studio-2n2h (default), maze-2n2h, studio-6n, studio-3n3h, studio-8n; tiny-2n
    /// (2 targets, 256x256: a quick check).
    #[arg(long)]
    pub map: Option<String>,
    /// lsa (default), gdan, a5c, a3c, ngu (A3C + NGU), or an ablation row: uniform-sampling,
    /// a5c-sampling, adaptive-sampling, a5c-querying, active-querying.
    #[arg(long)]
    pub method: Option<String>,
    /// Stop after N learner updates (default 400000, the paper's L-SA budget; 0: until
    /// stopped).
    #[arg(long)]
    pub updates: Option<u64>,
    /// Also stop after T of training: 45s, 30m, 2h.
    #[arg(long)]
    pub wall_clock: Option<String>,
    /// Actor processes (default: 1 per 6 cores, at least 1: one actor feeds about five
    /// gradient workers).
    #[arg(long)]
    pub actors: Option<u32>,
    /// Actor processes per core.
    #[arg(long)]
    pub actors_per_core: Option<u32>,
    /// Episodes each actor plays side by side (default 1).
    #[arg(long)]
    pub envs: Option<u32>,
    /// Threads of the learner's matrix products (default 1; with more than one gradient
    /// worker each worker has one).
    #[arg(long)]
    pub learner_threads: Option<u32>,
    /// Gradient workers of the learner: episodes' gradients computed side by side, applied one
    /// by one in the order taken, as A3C's workers do (default: the cores the actors leave,
    /// plus one they share; 1 with --device cuda).
    #[arg(long)]
    pub gradient_workers: Option<u32>,
    /// Where the learner trains: cpu (default) or cuda (the learner `deploy/cuda.sh build`
    /// makes).
    #[arg(long)]
    pub device: Option<String>,
    /// What each update steps with: plain (default), the episode's gradient; or authors, as
    /// the authors' code does: added to one of 20 running sums, never zeroed, the sum clipped
    /// and stepped with (see docs/learning-check).
    #[arg(long)]
    pub gradients: Option<String>,
    /// Clip each update's gradient (with --gradients authors, the running sum) to global norm
    /// N, or off (default off for plain gradients, where the paper's 10 makes the agent avoid
    /// targets, see docs/learning-check; 10 for the authors').
    #[arg(long)]
    pub max_grad_norm: Option<String>,
    /// AMSGrad's epsilon (default 1e-3, the authors' code's, which learned faster than PyTorch's
    /// 1e-8 on two seeds, see docs/learning-check; a resumed run keeps its own).
    #[arg(long)]
    pub adam_eps: Option<String>,
    /// The engine the actors play and the evaluator scores in: builtin (default, the built-in
    /// simulator) or vizdoom (ViZDoom on the map exported, one game per env, from the venv
    /// `deploy/vizdoom.sh setup` makes; a resumed run keeps its own).
    #[arg(long)]
    pub env: Option<String>,
    /// With --env vizdoom: the venv holding the `vizdoom` package (default: the checkout's
    /// .vizdoom/venv).
    #[arg(long)]
    pub vizdoom_venv: Option<PathBuf>,
    /// Learner updates between checkpoints (default 5000).
    #[arg(long)]
    pub checkpoint_every: Option<u64>,
    /// Goal storage capacity (default 100000).
    #[arg(long)]
    pub capacity: Option<u64>,
    /// Goal states before learning starts (default 1000).
    #[arg(long)]
    pub warmup: Option<u64>,
    /// Seconds between goal-storage snapshots (default 60).
    #[arg(long)]
    pub snapshot_secs: Option<u64>,
    /// Seed of the network and the actors (default 1).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Where the run's files go (default runs/<map>-<method>-<time>).
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Continue the run in --run-dir from its checkpoint and snapshot, with its own settings.
    #[arg(long)]
    pub resume: bool,
    /// iceoryx2 prefix (default: derived from this launcher's pid).
    #[arg(long)]
    pub prefix: Option<String>,
    /// Greedy episodes per checkpoint evaluation (default 500).
    #[arg(long)]
    pub eval_episodes: Option<u64>,
    /// Take the binaries from DIR instead of building them.
    #[arg(long)]
    pub bin_dir: PathBuf,
    /// Where a run without --run-dir goes (run.sh passes the checkout's runs/).
    #[arg(long, hide = true, default_value = "runs")]
    pub runs_root: PathBuf,
    /// The checkout, whose .vizdoom/venv is the default --vizdoom-venv (run.sh passes it).
    #[arg(long, hide = true, default_value = ".")]
    pub checkout: PathBuf,
    /// Do not start the live page (deploy/dashboard.sh) beside the run.
    #[arg(long)]
    pub no_dashboard: bool,
    /// The live page's port on 127.0.0.1 (the next free one when it is busy).
    #[arg(long, default_value_t = 8340)]
    pub dashboard_port: u16,
    /// The GPU learner for --device cuda (run.sh passes target/cuda/release/learner when it
    /// built the binaries; with --bin-dir, DIR/learner is taken).
    #[arg(long)]
    pub cuda_learner: Option<PathBuf>,
    /// Take actors of other hosts into this run: listen for their bridges at this zenoh
    /// endpoint (tcp/ADDR:PORT, tls/ADDR:PORT, or a port on 127.0.0.1). --actors 0 then trains
    /// on remote actors only. The port must only be reachable from trusted hosts.
    #[arg(long, value_parser = crate::bridge::endpoint)]
    pub listen: Option<String>,
    /// Be an actor host: start only actors and a bridge, joined to the run of the learner host
    /// at this endpoint (its run.sh started with --listen). The map must be the learner
    /// host's; the run's id, method and seed come from it.
    #[arg(long, value_parser = crate::bridge::endpoint)]
    pub connect: Option<String>,
    /// Learner host, with --listen tls/ADDR:PORT: its certificate (PEM).
    #[arg(long)]
    pub tls_certificate: Option<String>,
    /// Learner host, with --listen tls/ADDR:PORT: its certificate's private key (PEM).
    #[arg(long)]
    pub tls_private_key: Option<String>,
    /// Learner host: admit only actor hosts with a user and password among this file's
    /// `user:password` lines.
    #[arg(long)]
    pub users_file: Option<String>,
    /// Actor host, with --connect tls/HOST:PORT: the authority that signed the learner host's
    /// certificate (PEM; without it, the system's roots).
    #[arg(long)]
    pub tls_root_ca: Option<String>,
    /// Actor host: the user name to join as (the learner host has --users-file).
    #[arg(long)]
    pub user: Option<String>,
    /// Actor host: a file holding the password of --user.
    #[arg(long)]
    pub password_file: Option<String>,
}

/// Starts an actor may have in one part of a run before its lives run into the next part's.
const LIVES_PER_PART: u64 = 100_000;

/// `actor run`'s arguments `args` for the actor's life `life`, on either host: a life other
/// than 0 is passed as `--life`, so a fresh run's first lives keep their command lines.
pub(crate) fn with_life(mut args: Vec<String>, life: u64) -> Vec<String> {
    if life > 0 {
        args.extend(["--life".to_string(), life.to_string()]);
    }
    args
}

/// Every effective setting of a run, checked.
#[derive(Debug, Clone, PartialEq)]
pub struct RunConfig {
    /// The map.
    pub map: MapName,
    /// The method.
    pub method: String,
    /// The update budget (0: none).
    pub updates: u64,
    /// The wall-clock budget, as given and in time.
    pub wall_clock: Option<(String, Duration)>,
    /// Actor processes.
    pub actors: u32,
    /// Episodes per actor.
    pub envs: u32,
    /// Learner threads.
    pub learner_threads: u32,
    /// The learner's gradient workers.
    pub gradient_workers: u32,
    /// `cpu` or `cuda`.
    pub device: String,
    /// What the learner steps with.
    pub gradients: Gradients,
    /// ViZDoom's venv, absolute, with `--env vizdoom` (none: the built-in simulator).
    pub vizdoom_venv: Option<PathBuf>,
    /// The clip, as the learner takes it (`off` or a number).
    pub max_grad_norm: String,
    /// AMSGrad's epsilon.
    pub adam_eps: f64,
    /// Updates between checkpoints.
    pub checkpoint_every: u64,
    /// Goal storage capacity.
    pub capacity: u64,
    /// Goal states before learning.
    pub warmup: u64,
    /// Seconds between snapshots.
    pub snapshot_secs: u64,
    /// The seed.
    pub seed: u64,
    /// The run directory.
    pub run_dir: PathBuf,
    /// Whether this continues a run.
    pub resume: bool,
    /// The parts of the run before this one (0 for a fresh run): the actors' lives of this
    /// part are numbered after theirs.
    pub parts_before: u64,
    /// The iceoryx2 prefix of this part.
    pub prefix: String,
    /// Episodes per evaluation.
    pub eval_episodes: u64,
    /// The live page's first port to try, or none with --no-dashboard.
    pub dashboard: Option<u16>,
    /// Where the actor, daemon and learner binaries are.
    pub bin_dir: PathBuf,
    /// The learner binary.
    pub learner_bin: PathBuf,
    /// The run's id: the manifest's on `--resume`, else a fresh one. Every message of the run
    /// carries it.
    pub run_id: String,
    /// What `--resume` changed against the run's last part, in words (for the log).
    pub changes: Vec<String>,
    /// Where this run listens for actor hosts (`--listen`), if it does.
    pub listen: Option<String>,
    /// How the bridge at `listen` secures its link.
    pub security: Security,
}

/// Turns `45s`, `30m` or `2h` into a duration.
pub fn parse_wall_clock(text: &str) -> Result<Duration, String> {
    let bad = || format!("--wall-clock takes a time such as 45s, 30m or 2h, not `{text}`");
    let unit = text.chars().last().ok_or_else(bad)?;
    let n: u64 = text[..text.len() - unit.len_utf8()]
        .parse()
        .map_err(|_| bad())?;
    if n == 0 || n > 9_999_999 {
        return Err(bad());
    }
    match unit {
        's' => Ok(Duration::from_secs(n)),
        'm' => Ok(Duration::from_secs(n * 60)),
        'h' => Ok(Duration::from_secs(n * 3600)),
        _ => Err(bad()),
    }
}

/// A setting that a resumed run keeps: the flag may repeat the run's value, not change it.
fn keep<T: PartialEq + std::fmt::Display>(
    flag: &str,
    given: Option<T>,
    recorded: Option<T>,
    default: T,
) -> Result<T, String> {
    match (given, recorded) {
        (Some(g), Some(r)) if g != r => Err(format!(
            "--{flag} {g} contradicts the run being resumed, which has {flag} {r}; a resumed \
             run keeps its {flag}"
        )),
        (_, Some(r)) => Ok(r),
        (Some(g), None) => Ok(g),
        (None, None) => Ok(default),
    }
}

/// The actor processes of a run when none are asked for: one per 6 cores, at least one. An
/// actor at batch 1 plays about 3,300 steps a second on a core and a gradient worker trains on
/// about 650, so one actor keeps five workers fed (measured on 2 cores: one actor and two
/// workers made 46.5 updates/s, two actors and two workers 42.8; README, "Speed").
pub fn default_actors(cores: usize) -> u32 {
    cores.div_ceil(6).clamp(1, 64) as u32
}

/// The learner's gradient workers when none are asked for: on the CPU the cores the actors
/// leave, plus one where there are actors (an actor that feeds workers keeps its core only
/// partly busy); one on a GPU, which computes in parallel already.
pub fn default_gradient_workers(cores: usize, actors: u32, device: &str) -> u32 {
    if device == "cuda" {
        1
    } else {
        (cores as u32 + u32::from(actors > 0))
            .saturating_sub(actors)
            .clamp(1, 64)
    }
}

/// A setting a resumed run may change: the flag wins, else the run's last value.
fn may_change<T: PartialEq + std::fmt::Display + Clone>(
    flag: &str,
    given: Option<T>,
    recorded: Option<T>,
    default: T,
    changes: &mut Vec<String>,
) -> T {
    match (given, recorded) {
        (Some(g), Some(r)) => {
            if g != r {
                changes.push(format!("{flag} {r} -> {g}"));
            }
            g
        }
        (Some(g), None) => g,
        (None, Some(r)) => r,
        (None, None) => default,
    }
}

impl RunConfig {
    /// The checked configuration of `flags`; `recorded` is the run's manifest on `--resume`.
    /// `cores` sizes the default actor count; `pid` names the default prefix; `now` the
    /// default run directory; `fresh_id` is the run id of a run without one yet.
    pub fn resolve(
        flags: Flags,
        recorded: Option<&RunManifest>,
        cores: usize,
        (pid, now, fresh_id): (u32, &str, &str),
    ) -> Result<RunConfig, String> {
        if flags.resume != recorded.is_some() {
            return Err("a resumed run needs its manifest and a fresh run none".to_string());
        }
        let mut changes = Vec::new();
        let r = recorded;
        let map_text = keep(
            "map",
            flags.map,
            r.map(|m| m.map.clone()),
            "studio-2n2h".into(),
        )?;
        let map: MapName = map_text.parse().map_err(|e| format!("{e}"))?;
        let method = keep(
            "method",
            flags.method,
            r.map(|m| m.method.clone()),
            "lsa".into(),
        )?;
        let seed = keep("seed", flags.seed, r.map(|m| m.seed), 1)?;
        let gradients: Gradients = keep(
            "gradients",
            flags.gradients,
            r.map(|m| m.gradients.clone()),
            "plain".into(),
        )?
        .parse()?;
        let max_grad_norm = keep(
            "max-grad-norm",
            flags.max_grad_norm,
            r.map(|m| m.max_grad_norm.clone()),
            gradients.default_max_grad_norm().into(),
        )?;
        parse_max_grad_norm(&max_grad_norm)?;
        let adam_eps = keep(
            "adam-eps",
            flags.adam_eps.as_deref().map(parse_adam_eps).transpose()?,
            r.map(|m| m.adam_eps),
            DEFAULT_ADAM_EPS,
        )?;
        let capacity = keep(
            "capacity",
            flags.capacity,
            r.and_then(|m| m.capacity),
            100_000,
        )?;
        let warmup = keep("warmup", flags.warmup, r.and_then(|m| m.warmup), 1_000)?;
        let env = keep("env", flags.env, r.map(|m| m.env.clone()), "builtin".into())?;
        let vizdoom_venv = match env.as_str() {
            "builtin" if flags.vizdoom_venv.is_some() => {
                return Err("--vizdoom-venv is for --env vizdoom".to_string());
            }
            "builtin" => None,
            "vizdoom" if flags.listen.is_some() => {
                return Err(
                    "--env vizdoom takes no actor hosts yet (--listen): the hosts \
                            would play in another engine than this one's actors"
                        .to_string(),
                );
            }
            "vizdoom" => {
                let venv = flags
                    .vizdoom_venv
                    .clone()
                    .unwrap_or_else(|| flags.checkout.join(".vizdoom/venv"));
                let venv = std::path::absolute(&venv).map_err(|e| format!("{e}"))?;
                if !venv.join("bin/python").is_file() {
                    return Err(format!(
                        "no ViZDoom venv: {}/bin/python does not exist (make it with \
                         `deploy/vizdoom.sh setup`, or give --vizdoom-venv)",
                        venv.display()
                    ));
                }
                Some(venv)
            }
            other => return Err(format!("--env takes builtin or vizdoom, not `{other}`")),
        };

        let updates = may_change(
            "updates",
            flags.updates,
            r.map(|m| m.updates),
            400_000,
            &mut changes,
        );
        let wall_clock = flags
            .wall_clock
            .map(|w| parse_wall_clock(&w).map(|d| (w, d)))
            .transpose()?;
        if let (Some((w, _)), Some(m)) = (&wall_clock, r) {
            changes.push(format!("wall clock {} -> {w}", m.wall_clock));
        }
        if flags.actors_per_core == Some(0) {
            return Err("--actors-per-core must be at least 1".to_string());
        }
        let per_core = flags.actors_per_core.map(|k| k * cores as u32);
        let actors = may_change(
            "actors",
            flags.actors.or(per_core),
            r.map(|m| m.actors),
            default_actors(cores),
            &mut changes,
        );
        let least = u32::from(flags.listen.is_none());
        if !(least..=64).contains(&actors) {
            return Err(format!(
                "--actors must be between {least} and 64 (got {actors}){}",
                if least == 1 {
                    "; 0 only with --listen, for a run of remote actors"
                } else {
                    ""
                }
            ));
        }
        let actor_host = [
            ("--tls-root-ca", flags.tls_root_ca.is_some()),
            ("--user", flags.user.is_some()),
            ("--password-file", flags.password_file.is_some()),
        ];
        if let Some((flag, _)) = actor_host.iter().find(|(_, given)| *given) {
            return Err(format!(
                "{flag} belongs to an actor host (--connect); the learner host has \
                 --tls-certificate, --tls-private-key and --users-file"
            ));
        }
        let security = Security {
            tls_certificate: flags.tls_certificate.clone(),
            tls_private_key: flags.tls_private_key.clone(),
            users_file: flags.users_file.clone(),
            ..Security::default()
        };
        match &flags.listen {
            Some(listen) => security.check(listen, true)?,
            None if security != Security::default() => {
                return Err(
                    "--tls-certificate, --tls-private-key and --users-file secure \
                            --listen: give it too"
                        .to_string(),
                );
            }
            None => {}
        }
        let envs = may_change(
            "envs",
            flags.envs,
            r.map(|m| m.envs_per_actor),
            1,
            &mut changes,
        );
        if !(1..=64).contains(&envs) {
            return Err(format!("--envs must be between 1 and 64 (got {envs})"));
        }
        let learner_threads = may_change(
            "learner threads",
            flags.learner_threads,
            r.map(|m| m.learner_threads),
            1,
            &mut changes,
        );
        if learner_threads == 0 {
            return Err("--learner-threads must be at least 1".to_string());
        }
        let device = may_change(
            "device",
            flags.device,
            r.map(|m| m.device.clone()),
            "cpu".into(),
            &mut changes,
        );
        if device != "cpu" && device != "cuda" {
            return Err(format!("--device takes cpu or cuda, not `{device}`"));
        }
        let gradient_workers = may_change(
            "gradient workers",
            flags.gradient_workers,
            // A run from before the field trained with one.
            r.map(|m| m.gradient_workers.unwrap_or(1)),
            default_gradient_workers(cores, actors, &device),
            &mut changes,
        );
        if !(1..=64).contains(&gradient_workers) {
            return Err(format!(
                "--gradient-workers must be between 1 and 64 (got {gradient_workers})"
            ));
        }
        if gradient_workers > 1 && device == "cuda" {
            return Err(format!(
                "--gradient-workers {gradient_workers} needs --device cpu: the GPU learner keeps \
                 one worker (the device computes in parallel already)"
            ));
        }
        if gradient_workers > 1 && learner_threads > 1 {
            return Err(format!(
                "--learner-threads {learner_threads} is for one gradient worker: with \
                 --gradient-workers {gradient_workers} each worker computes on one thread"
            ));
        }
        let checkpoint_every = may_change(
            "checkpoint every",
            flags.checkpoint_every,
            r.and_then(|m| m.checkpoint_every),
            5_000,
            &mut changes,
        );
        if checkpoint_every == 0 {
            return Err("--checkpoint-every must be at least 1".to_string());
        }
        let snapshot_secs = may_change(
            "snapshot secs",
            flags.snapshot_secs,
            r.and_then(|m| m.snapshot_secs),
            60,
            &mut changes,
        );
        let eval_episodes = may_change(
            "eval episodes",
            flags.eval_episodes,
            r.and_then(|m| m.eval_episodes),
            500,
            &mut changes,
        );
        if eval_episodes == 0 {
            return Err("--eval-episodes must be at least 1".to_string());
        }
        let prefix = flags.prefix.unwrap_or_else(|| format!("r{pid}"));
        proto::ServiceNames::new(&prefix).map_err(|e| e.to_string())?;
        let run_dir = match flags.run_dir {
            Some(d) => d,
            None if flags.resume => return Err("--resume needs --run-dir".to_string()),
            None => flags.runs_root.join(format!("{map_text}-{method}-{now}")),
        };
        let learner_bin = match (device.as_str(), flags.cuda_learner) {
            ("cuda", Some(gpu)) => gpu,
            _ => flags.bin_dir.join("learner"),
        };
        Ok(RunConfig {
            map,
            method,
            updates,
            wall_clock,
            actors,
            envs,
            learner_threads,
            gradient_workers,
            device,
            gradients,
            vizdoom_venv,
            max_grad_norm,
            adam_eps,
            checkpoint_every,
            capacity,
            warmup,
            snapshot_secs,
            seed,
            run_dir,
            resume: flags.resume,
            parts_before: r.map_or(0, |m| m.parts.len() as u64),
            prefix,
            eval_episodes,
            dashboard: (!flags.no_dashboard).then_some(flags.dashboard_port),
            listen: flags.listen,
            security,
            bin_dir: flags.bin_dir,
            learner_bin,
            run_id: r
                .and_then(|m| m.run_id.clone())
                .unwrap_or_else(|| fresh_id.to_string()),
            changes,
        })
    }

    /// The storage daemon's arguments.
    pub fn daemon_args(&self) -> Vec<String> {
        let mut a = self.common("run");
        a.extend(
            [
                ("--method", self.method.clone()),
                ("--capacity", self.capacity.to_string()),
                ("--warmup", self.warmup.to_string()),
                ("--seed", self.seed.to_string()),
                ("--snapshot-secs", self.snapshot_secs.to_string()),
            ]
            .into_iter()
            .flat_map(|(k, v)| [k.to_string(), v]),
        );
        a
    }

    /// The learner's arguments; `resume` adds `--resume`, a run that listens for actor hosts
    /// `--local-actors` (its progress line counts this host's actors and theirs).
    pub fn learner_args(&self, resume: bool) -> Vec<String> {
        let mut a = self.common("run");
        a.extend(
            [
                ("--method", self.method.clone()),
                ("--updates", self.updates.to_string()),
                ("--checkpoint-every", self.checkpoint_every.to_string()),
                ("--seed", self.seed.to_string()),
                ("--gradients", self.gradients.to_string()),
                ("--max-grad-norm", self.max_grad_norm.clone()),
                ("--adam-eps", self.adam_eps.to_string()),
                ("--device", self.device.clone()),
                ("--gradient-workers", self.gradient_workers.to_string()),
            ]
            .into_iter()
            .flat_map(|(k, v)| [k.to_string(), v]),
        );
        if resume {
            a.push("--resume".to_string());
        }
        if self.listen.is_some() {
            a.extend(["--local-actors".to_string(), self.actors.to_string()]);
        }
        a
    }

    fn common(&self, command: &str) -> Vec<String> {
        vec![
            command.to_string(),
            "--run-dir".to_string(),
            self.run_dir.display().to_string(),
            "--prefix".to_string(),
            self.prefix.clone(),
            "--run-id".to_string(),
            self.run_id.clone(),
            "--map".to_string(),
            self.map.as_str().to_string(),
        ]
    }

    /// Actor `i`'s arguments for its `start`-th start in this part (0 the first): its life is
    /// `start` after the lives of the parts before (`LIVES_PER_PART` each).
    pub fn actor_args(&self, i: u32, start: u64) -> Vec<String> {
        let args = [
            "run",
            "--prefix",
            &self.prefix,
            "--run-id",
            &self.run_id,
            "--map",
            self.map.as_str(),
            "--actor-id",
            &i.to_string(),
            "--envs",
            &self.envs.to_string(),
            "--seed",
            &self.seed.to_string(),
            "--method",
            &self.method,
        ]
        .map(str::to_string)
        .to_vec();
        let mut args = with_life(args, self.parts_before * LIVES_PER_PART + start);
        args.extend(self.engine_args(&format!("actor-{i}")));
        args
    }

    /// The engine, as `--env` and run.json name it: `builtin` or `vizdoom`.
    pub fn env(&self) -> &'static str {
        if self.vizdoom_venv.is_some() {
            "vizdoom"
        } else {
            "builtin"
        }
    }

    /// The engine's flags of an actor or the evaluator: none for the built-in simulator;
    /// ViZDoom's venv and the run's `vizdoom/<who>` folder for its scenario and its games'
    /// stderr.
    fn engine_args(&self, who: &str) -> Vec<String> {
        match &self.vizdoom_venv {
            None => Vec::new(),
            Some(venv) => vec![
                "--env".to_string(),
                "vizdoom".to_string(),
                "--vizdoom-venv".to_string(),
                venv.display().to_string(),
                "--vizdoom-dir".to_string(),
                self.run_dir.join("vizdoom").join(who).display().to_string(),
            ],
        }
    }

    /// The learner host's bridge's arguments, when the run listens for actor hosts.
    pub fn bridge_args(&self) -> Option<Vec<String>> {
        let listen = self.listen.as_ref()?;
        let mut a = vec![
            "learner".to_string(),
            "--listen".to_string(),
            listen.clone(),
        ];
        a.extend(
            [
                ("--prefix", self.prefix.clone()),
                ("--run-id", self.run_id.clone()),
                ("--map", self.map.as_str().to_string()),
                ("--method", self.method.clone()),
                ("--seed", self.seed.to_string()),
                ("--local-actors", self.actors.to_string()),
            ]
            .into_iter()
            .flat_map(|(k, v)| [k.to_string(), v]),
        );
        a.extend(self.security.flags());
        Some(a)
    }

    /// The evaluator's arguments: every checkpoint, `watch` for new ones as they appear.
    pub fn eval_args(&self, watch: bool) -> Vec<String> {
        let mut a = vec![
            "eval".to_string(),
            "--run-dir".to_string(),
            self.run_dir.display().to_string(),
            "--all".to_string(),
            "--episodes".to_string(),
            self.eval_episodes.to_string(),
        ];
        if watch {
            a.push("--watch".to_string());
        }
        a.extend(self.engine_args("eval"));
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flags(args: &[&str]) -> Flags {
        Flags::try_parse_from(["run.sh", "--bin-dir", "bin"].iter().chain(args)).unwrap()
    }

    fn fresh(args: &[&str]) -> Result<RunConfig, String> {
        RunConfig::resolve(
            flags(args),
            None,
            2,
            (77, "20261215-060000", "00000000000000ab"),
        )
    }

    fn manifest_of(c: &RunConfig) -> RunManifest {
        RunManifest {
            run_id: Some("id".into()),
            map: c.map.as_str().into(),
            method: c.method.clone(),
            seed: c.seed,
            actors: c.actors,
            envs_per_actor: c.envs,
            updates: c.updates,
            wall_clock: "none".into(),
            learner_threads: c.learner_threads,
            gradient_workers: Some(c.gradient_workers),
            max_grad_norm: c.max_grad_norm.clone(),
            gradients: c.gradients.to_string(),
            adam_eps: c.adam_eps,
            device: c.device.clone(),
            env: c.env().to_string(),
            checkpoint_every: Some(c.checkpoint_every),
            capacity: Some(c.capacity),
            warmup: Some(c.warmup),
            snapshot_secs: Some(c.snapshot_secs),
            eval_episodes: Some(c.eval_episodes),
            prefix: c.prefix.clone(),
            resumed: false,
            started: "then".into(),
            cores: 2,
            machine: "m".into(),
            parts: Vec::new(),
        }
    }

    #[test]
    fn a_fresh_run_takes_the_defaults_and_scales_with_the_cores() {
        let c = fresh(&[]).unwrap();
        assert_eq!(c.map, MapName::Studio2N2H);
        assert_eq!(
            (c.method.as_str(), c.updates, c.actors, c.envs),
            ("lsa", 400_000, 1, 1)
        );
        assert_eq!(
            (c.checkpoint_every, c.capacity, c.warmup),
            (5_000, 100_000, 1_000)
        );
        assert_eq!(c.prefix, "r77");
        assert_eq!(
            c.run_dir,
            PathBuf::from("runs/studio-2n2h-lsa-20261215-060000")
        );
        assert_eq!(c.learner_bin, PathBuf::from("bin/learner"));
        assert_eq!(fresh(&["--actors-per-core", "3"]).unwrap().actors, 6);
        // On 2 cores one actor and two gradient workers; one worker on a GPU.
        assert_eq!(c.gradient_workers, 2);
        assert_eq!(fresh(&["--device", "cuda"]).unwrap().gradient_workers, 1);
        // On 16: 3 actors and 14 workers; 8 workers beside 9 actors; all 16 without actors.
        assert_eq!(
            (default_actors(16), default_gradient_workers(16, 3, "cpu")),
            (3, 14)
        );
        assert_eq!(default_gradient_workers(16, 9, "cpu"), 8);
        assert_eq!(default_gradient_workers(16, 0, "cpu"), 16);
        assert_eq!(default_gradient_workers(2, 8, "cpu"), 1);
    }

    #[test]
    fn bad_values_are_one_line_each() {
        for (args, expect) in [
            (&["--map", "moon"][..], "moon"),
            (&["--wall-clock", "2d"], "--wall-clock takes a time"),
            (&["--wall-clock", "0s"], "--wall-clock takes a time"),
            (&["--actors", "65"], "--actors must be between 1 and 64"),
            (&["--envs", "0"], "--envs must be between 1 and 64"),
            (
                &["--max-grad-norm", "0"],
                "--max-grad-norm takes a positive number",
            ),
            (
                &["--gradients", "mine"],
                "--gradients takes `plain` or `authors`",
            ),
            (&["--adam-eps", "0"], "--adam-eps takes a positive number"),
            (
                &["--checkpoint-every", "0"],
                "--checkpoint-every must be at least 1",
            ),
            (&["--prefix", "a/b"], "invalid run prefix `a/b`"),
            (&["--device", "tpu"], "--device takes cpu or cuda"),
            (
                &["--gradient-workers", "0"],
                "--gradient-workers must be between 1 and 64",
            ),
            (
                &["--gradient-workers", "2", "--device", "cuda"],
                "the GPU learner keeps one worker",
            ),
            (
                &["--gradient-workers", "2", "--learner-threads", "2"],
                "each worker computes on one thread",
            ),
            (&["--resume"], "needs its manifest"),
        ] {
            let e = fresh(args).unwrap_err();
            assert!(e.contains(expect) && !e.contains('\n'), "{args:?}: {e}");
        }
        assert!(Flags::try_parse_from(["run.sh", "--bin-dir", "b", "--colour", "x"]).is_err());
    }

    #[test]
    fn the_authors_gradients_clip_at_10_unless_told_and_reach_the_learner() {
        let c = fresh(&["--gradients", "authors", "--adam-eps", "1e-3"]).unwrap();
        assert_eq!(
            (c.gradients, c.max_grad_norm.as_str(), c.adam_eps),
            (Gradients::Authors, "10", 1e-3)
        );
        let learner = c.learner_args(false).join(" ");
        assert!(
            learner.contains("--gradients authors --max-grad-norm 10 --adam-eps 0.001"),
            "{learner}"
        );
        let unclipped = fresh(&["--gradients", "authors", "--max-grad-norm", "off"]).unwrap();
        assert_eq!(unclipped.max_grad_norm, "off");
        let plain = fresh(&[]).unwrap();
        assert_eq!(
            (
                plain.gradients,
                plain.max_grad_norm.as_str(),
                plain.adam_eps
            ),
            (Gradients::Plain, "off", 1e-3)
        );
    }

    #[test]
    fn wall_clocks_read_in_seconds_minutes_and_hours() {
        assert_eq!(parse_wall_clock("45s"), Ok(Duration::from_secs(45)));
        assert_eq!(parse_wall_clock("30m"), Ok(Duration::from_secs(1_800)));
        assert_eq!(parse_wall_clock("2h"), Ok(Duration::from_secs(7_200)));
        assert!(parse_wall_clock("h").is_err());
    }

    #[test]
    fn a_resumed_run_keeps_its_own_settings_and_takes_a_new_scale() {
        let first = fresh(&[
            "--map",
            "studio",
            "--method",
            "gdan",
            "--seed",
            "2",
            "--updates",
            "1000",
            "--actors",
            "3",
            "--capacity",
            "2000",
            "--run-dir",
            "runs/a",
        ])
        .unwrap();
        let m = manifest_of(&first);
        let resume = |args: &[&str]| {
            let mut all = vec!["--resume", "--run-dir", "runs/a"];
            all.extend_from_slice(args);
            RunConfig::resolve(flags(&all), Some(&m), 2, (78, "later", "fresh"))
        };
        let again = resume(&[]).unwrap();
        assert_eq!(
            (
                again.map,
                again.method.as_str(),
                again.seed,
                again.updates,
                again.actors
            ),
            (MapName::Studio, "gdan", 2, 1000, 3)
        );
        assert_eq!((again.capacity, again.prefix.as_str()), (2000, "r78"));
        assert_eq!(again.run_id, "id", "a resumed run keeps its id");
        assert!(again.changes.is_empty());

        // The same values may be repeated; a new budget and scale are taken and said.
        let more = resume(&["--map", "studio", "--updates", "5000", "--actors", "4"]).unwrap();
        assert_eq!((more.updates, more.actors), (5000, 4));
        assert_eq!(more.changes, ["updates 1000 -> 5000", "actors 3 -> 4"]);

        for (args, expect) in [
            (
                &["--map", "studio-2n2h"][..],
                "--map studio-2n2h contradicts",
            ),
            (&["--method", "lsa"], "--method lsa contradicts"),
            (&["--seed", "1"], "--seed 1 contradicts"),
            (&["--capacity", "100000"], "--capacity 100000 contradicts"),
            (&["--max-grad-norm", "10"], "--max-grad-norm 10 contradicts"),
            (
                &["--gradients", "authors"],
                "--gradients authors contradicts",
            ),
            (&["--adam-eps", "1e-8"], "--adam-eps 0.00000001 contradicts"),
        ] {
            let e = resume(args).unwrap_err();
            assert!(e.contains(expect), "{args:?}: {e}");
        }
    }

    #[test]
    fn a_manifest_without_the_later_fields_resumes_with_the_flags_or_the_defaults() {
        let mut m = manifest_of(&fresh(&["--run-dir", "runs/a"]).unwrap());
        (m.capacity, m.warmup, m.checkpoint_every) = (None, None, None);
        m.gradient_workers = None;
        let flags = flags(&[
            "--resume",
            "--run-dir",
            "runs/a",
            "--checkpoint-every",
            "10000",
        ]);
        let c = RunConfig::resolve(flags, Some(&m), 2, (1, "now", "fresh")).unwrap();
        assert_eq!(
            (c.checkpoint_every, c.capacity, c.warmup),
            (10_000, 100_000, 1_000)
        );
        // It trained with one gradient worker, and goes on with one.
        assert_eq!(c.gradient_workers, 1);
    }

    #[test]
    fn a_vizdoom_run_passes_its_venv_and_a_folder_of_its_own_to_each_player() {
        let checkout = std::env::temp_dir().join(format!("lsa-checkout-{}", std::process::id()));
        let venv = checkout.join(".vizdoom/venv");
        let at = checkout.to_str().unwrap();
        let vizdoom = ["--run-dir", "/r", "--env", "vizdoom", "--checkout", at];
        // No venv yet: one line naming the interpreter that is missing and what makes it.
        let e = fresh(&vizdoom).unwrap_err();
        assert_eq!(
            e,
            format!(
                "no ViZDoom venv: {}/bin/python does not exist (make it with \
                 `deploy/vizdoom.sh setup`, or give --vizdoom-venv)",
                venv.display()
            )
        );
        std::fs::create_dir_all(venv.join("bin")).unwrap();
        std::fs::write(venv.join("bin/python"), "").unwrap();
        let c = fresh(&vizdoom).unwrap();
        let engine = format!(
            "--env vizdoom --vizdoom-venv {} --vizdoom-dir /r/vizdoom/",
            venv.display()
        );
        assert!(
            c.actor_args(1, 3)
                .join(" ")
                .ends_with(&format!("--life 3 {engine}actor-1")),
            "{:?}",
            c.actor_args(1, 3)
        );
        assert!(
            c.eval_args(true)
                .join(" ")
                .ends_with(&format!("{engine}eval"))
        );
        assert_eq!(manifest_of(&c).env, "vizdoom");
        // A resumed run keeps its engine.
        let m = manifest_of(&c);
        let resume = |args: &[&str]| {
            let mut all = vec!["--resume", "--run-dir", "/r", "--checkout", at];
            all.extend(args);
            RunConfig::resolve(flags(&all), Some(&m), 2, (1, "now", "fresh"))
        };
        assert_eq!(resume(&[]).unwrap().env(), "vizdoom");
        let e = resume(&["--env", "builtin"]).unwrap_err();
        assert!(e.contains("--env builtin contradicts"), "{e}");
        std::fs::remove_dir_all(&checkout).unwrap();

        for (args, expect) in [
            (
                &["--env", "doom"][..],
                "--env takes builtin or vizdoom, not `doom`",
            ),
            (
                &["--vizdoom-venv", "v"],
                "--vizdoom-venv is for --env vizdoom",
            ),
            (
                &["--env", "vizdoom", "--listen", "7447"],
                "--env vizdoom takes no actor hosts yet",
            ),
        ] {
            let e = fresh(args).unwrap_err();
            assert!(e.starts_with(expect), "{args:?}: {e}");
        }
        // The built-in simulator adds nothing to the players' command lines.
        let c = fresh(&["--run-dir", "d"]).unwrap();
        assert_eq!(c.engine_args("eval"), Vec::<String>::new());
    }

    #[test]
    fn the_processes_get_the_settings_as_their_flags() {
        let c = fresh(&["--run-dir", "d", "--prefix", "p", "--seed", "3"]).unwrap();
        let learner = c.learner_args(true).join(" ");
        assert_eq!(
            learner,
            "run --run-dir d --prefix p --run-id 00000000000000ab --map studio-2n2h --method lsa \
             --updates 400000 --checkpoint-every 5000 --seed 3 --gradients plain \
             --max-grad-norm off --adam-eps 0.001 --device cpu --gradient-workers 2 --resume"
        );
        assert_eq!(
            c.actor_args(1, 0).join(" "),
            "run --prefix p --run-id 00000000000000ab --map studio-2n2h --actor-id 1 --envs 1 \
             --seed 3 --method lsa"
        );
        // A restart is the actor's next life; a resumed run's lives follow its parts'.
        assert!(
            c.actor_args(1, 3)
                .join(" ")
                .ends_with("--method lsa --life 3")
        );
        let mut resumed = c.clone();
        resumed.parts_before = 2;
        assert!(
            resumed
                .actor_args(1, 0)
                .join(" ")
                .ends_with("--life 200000")
        );
        assert!(
            resumed
                .actor_args(1, 3)
                .join(" ")
                .ends_with("--life 200003")
        );
        assert_eq!(
            c.eval_args(true).join(" "),
            "eval --run-dir d --all --episodes 500 --watch"
        );
        assert_eq!(c.bridge_args(), None);
        let c = fresh(&["--run-dir", "d", "--prefix", "p", "--actors", "0"]);
        assert!(c.unwrap_err().contains("0 only with --listen"));
        let c = fresh(&[
            "--run-dir",
            "d",
            "--prefix",
            "p",
            "--actors",
            "2",
            "--listen",
            "7447",
        ])
        .unwrap();
        assert!(
            c.learner_args(false)
                .join(" ")
                .ends_with("--local-actors 2")
        );
        assert_eq!(
            c.bridge_args().unwrap().join(" "),
            "learner --listen tcp/127.0.0.1:7447 --prefix p --run-id 00000000000000ab --map \
             studio-2n2h --method lsa --seed 1 --local-actors 2"
        );
    }
}

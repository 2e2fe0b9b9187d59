//! `run.sh --connect E`: an actor host. It starts only actors and a bridge, joined to the run of
//! the learner host at `E` (whose run.sh has `--listen`): the run's id, method and seed and this
//! host's actor ids come from the learner host's answer, and its map must be this host's
//! `--map`. Everything else about the run (its budget, checkpoints, storage, evaluation) is
//! the learner host's; the flags for those are refused here.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::Result;
use proto::MapName;

use crate::bridge::{self, ActorSide, Announce, Security};
use crate::children::{Child, describe};
use crate::config::Flags;
use crate::{Ending, say};

/// An actor host's settings, checked.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ActorHost {
    /// The learner host's endpoint.
    pub connect: String,
    /// The map this host's actors play.
    pub map: MapName,
    /// Actor processes on this host.
    pub actors: u32,
    /// Episodes side by side in each.
    pub envs: u32,
    /// This host's iceoryx2 prefix.
    pub prefix: String,
    /// Where the binaries are.
    pub bin_dir: std::path::PathBuf,
    /// How the bridge secures its link to the learner host.
    pub security: Security,
}

impl ActorHost {
    /// The settings of `flags` (with `--connect`) on a host of `cores` cores, for supervisor
    /// process `pid`; one line naming the first flag that belongs to the learner host.
    pub fn from_flags(flags: &Flags, cores: usize, pid: u32) -> Result<ActorHost, String> {
        let connect = flags.connect.clone().ok_or("no --connect")?;
        let learners = [
            ("--method", flags.method.is_some()),
            ("--updates", flags.updates.is_some()),
            ("--wall-clock", flags.wall_clock.is_some()),
            ("--learner-threads", flags.learner_threads.is_some()),
            ("--gradient-workers", flags.gradient_workers.is_some()),
            ("--device", flags.device.is_some()),
            ("--env", flags.env.is_some()),
            ("--vizdoom-venv", flags.vizdoom_venv.is_some()),
            ("--gradients", flags.gradients.is_some()),
            ("--max-grad-norm", flags.max_grad_norm.is_some()),
            ("--adam-eps", flags.adam_eps.is_some()),
            ("--checkpoint-every", flags.checkpoint_every.is_some()),
            ("--capacity", flags.capacity.is_some()),
            ("--warmup", flags.warmup.is_some()),
            ("--snapshot-secs", flags.snapshot_secs.is_some()),
            ("--seed", flags.seed.is_some()),
            ("--run-dir", flags.run_dir.is_some()),
            ("--resume", flags.resume),
            ("--eval-episodes", flags.eval_episodes.is_some()),
            ("--listen", flags.listen.is_some()),
            ("--tls-certificate", flags.tls_certificate.is_some()),
            ("--tls-private-key", flags.tls_private_key.is_some()),
            ("--users-file", flags.users_file.is_some()),
        ];
        if let Some((flag, _)) = learners.iter().find(|(_, given)| *given) {
            return Err(format!(
                "{flag} belongs to the learner host: an actor host (--connect) takes the run's \
                 settings from it"
            ));
        }
        let map: MapName = flags
            .map
            .as_deref()
            .unwrap_or("studio-2n2h")
            .parse()
            .map_err(|e: proto::maps::UnknownMap| e.to_string())?;
        if flags.actors_per_core == Some(0) {
            return Err("--actors-per-core must be at least 1".to_string());
        }
        let actors = flags
            .actors
            .or(flags.actors_per_core.map(|k| k * cores as u32))
            .unwrap_or(cores as u32);
        if !(1..=64).contains(&actors) {
            return Err(format!(
                "--actors must be between 1 and 64 on an actor host (got {actors})"
            ));
        }
        let envs = flags.envs.unwrap_or(1);
        if !(1..=64).contains(&envs) {
            return Err(format!("--envs must be between 1 and 64 (got {envs})"));
        }
        let prefix = flags
            .prefix
            .clone()
            .unwrap_or_else(|| format!("remote-{pid}"));
        proto::ServiceNames::new(&prefix).map_err(|e| e.to_string())?;
        let security = Security {
            tls_root_ca: flags.tls_root_ca.clone(),
            user: flags.user.clone(),
            password_file: flags.password_file.clone(),
            ..Security::default()
        };
        security.check(&connect, false)?;
        Ok(ActorHost {
            connect,
            map,
            actors,
            envs,
            prefix,
            bin_dir: flags.bin_dir.clone(),
            security,
        })
    }

    fn side(&self, actors: u32, run_id: u64) -> ActorSide {
        ActorSide {
            connect: self.connect.clone(),
            prefix: self.prefix.clone(),
            map: self.map,
            run_id,
            actors,
            security: self.security.clone(),
        }
    }

    /// Asks the learner host for the run and this host's actor ids (one line when it does not
    /// answer, or trains another map).
    pub fn join(&self) -> Result<Announce> {
        let (_session, announce) = bridge::join(&self.side(self.actors, 0))?;
        Ok(announce)
    }

    fn bridge_args(&self, announce: &Announce) -> Vec<String> {
        let mut a: Vec<String> = [
            "actors",
            "--connect",
            &self.connect,
            "--prefix",
            &self.prefix,
            "--map",
            self.map.as_str(),
            "--run-id",
            &announce.run_id,
            "--actors",
            "0",
        ]
        .map(str::to_string)
        .to_vec();
        a.extend(self.security.flags());
        a
    }

    /// Actor `i`'s arguments for its `start`-th start on this host (0 the first), passed on as
    /// its `--life` so that a restarted actor plays new episodes.
    fn actor_args(&self, announce: &Announce, i: u32, start: u64) -> Vec<String> {
        let args = [
            "run",
            "--prefix",
            &self.prefix,
            "--run-id",
            &announce.run_id,
            "--map",
            self.map.as_str(),
            "--actor-id",
            &(announce.first_actor_id + i).to_string(),
            "--envs",
            &self.envs.to_string(),
            "--seed",
            &announce.seed.to_string(),
            "--method",
            &announce.method,
        ]
        .map(str::to_string)
        .to_vec();
        crate::config::with_life(args, start)
    }
}

/// Runs the actor host of `announce` until SIGINT or SIGTERM: the bridge and the actors,
/// each restarted when it dies.
pub fn run(host: &ActorHost, announce: &Announce, stop: &AtomicBool) -> Result<Ending> {
    say(&format!(
        "actor host of run {} ({} on {}) at {}: {} actor(s) × {} env(s), ids {} to {}; prefix {}",
        announce.run_id,
        announce.method,
        announce.map,
        host.connect,
        host.actors,
        host.envs,
        announce.first_actor_id,
        announce.first_actor_id + host.actors - 1,
        host.prefix
    ));
    let start_bridge = || {
        Child::start(
            "bridge",
            &host.bin_dir.join("bridge"),
            &host.bridge_args(announce),
            &[],
        )
    };
    let start_actor = |i: u32, start: u64| {
        Child::start(
            &format!("actor {}", announce.first_actor_id + i),
            &host.bin_dir.join("actor"),
            &host.actor_args(announce, i, start),
            &[("RAYON_NUM_THREADS", "1".to_string())],
        )
    };
    let mut bridge = start_bridge()?;
    let mut actors: Vec<Child> = (0..host.actors)
        .map(|i| start_actor(i, 0))
        .collect::<std::io::Result<_>>()?;
    let mut starts = vec![0; actors.len()];
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(200));
        if let Some(status) = bridge.exited() {
            say(&format!(
                "the bridge exited with {}; restarting it",
                describe(status)
            ));
            bridge = start_bridge()?;
        }
        for (i, actor) in actors.iter_mut().enumerate() {
            if let Some(status) = actor.exited() {
                say(&format!(
                    "{} exited with {}; restarting it",
                    actor.tag(),
                    describe(status)
                ));
                starts[i] += 1;
                *actor = start_actor(i as u32, starts[i])?;
            }
        }
    }
    say("stopping: interrupted");
    for actor in &mut actors {
        actor.signal(libc::SIGTERM);
    }
    for actor in &mut actors {
        actor.stop(Duration::from_secs(20));
    }
    bridge.stop(Duration::from_secs(20));
    if let Err(e) = proto::services::remove_stale_files(&host.prefix) {
        say(&format!(
            "cannot remove the prefix's shared-memory files: {e}"
        ));
    }
    Ok(Ending::Interrupted)
}

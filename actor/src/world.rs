//! What an episode is played in: the built-in simulator or ViZDoom ([`vizdoom`](::vizdoom)),
//! behind one trait, so that the same loop plays either. Both draw an episode's layout from
//! its (seed, stream) by `sim`'s rule, so episode `i` of an evaluation is the same room in both.

use std::path::PathBuf;

use anyhow::Result;
use clap::ValueEnum;
use proto::{Action, MapName};
use sim::StepResult;
use vizdoom::env::{Setup, VizdoomEnv};

/// An episode player.
pub trait World {
    /// Replaces the episode generator: the next reset draws from (seed, stream).
    fn reseed(&mut self, seed: u64, stream: u64);
    /// Starts an episode with `instruction`.
    fn reset(&mut self, instruction: usize) -> Result<()>;
    /// Plays one action.
    fn step(&mut self, action: Action) -> Result<StepResult>;
    /// The stack the agent acts on next.
    fn observation(&self) -> &[u8];
}

impl World for sim::Env {
    fn reseed(&mut self, seed: u64, stream: u64) {
        sim::Env::reseed(self, seed, stream);
    }

    fn reset(&mut self, instruction: usize) -> Result<()> {
        sim::Env::reset(self, instruction);
        Ok(())
    }

    fn step(&mut self, action: Action) -> Result<StepResult> {
        Ok(sim::Env::step(self, action))
    }

    fn observation(&self) -> &[u8] {
        sim::Env::observation(self)
    }
}

impl World for VizdoomEnv {
    fn reseed(&mut self, seed: u64, stream: u64) {
        VizdoomEnv::reseed(self, seed, stream);
    }

    fn reset(&mut self, instruction: usize) -> Result<()> {
        Ok(VizdoomEnv::reset(self, instruction)?)
    }

    fn step(&mut self, action: Action) -> Result<StepResult> {
        Ok(VizdoomEnv::step(self, action)?)
    }

    fn observation(&self) -> &[u8] {
        VizdoomEnv::observation(self)
    }
}

/// `--env`: which engine plays.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum EnvKind {
    /// The built-in simulator.
    Builtin,
    /// ViZDoom, one env process per game (`deploy/vizdoom.sh setup` makes its venv).
    Vizdoom,
}

impl EnvKind {
    /// The engine's name, for the log.
    pub fn engine(self) -> &'static str {
        match self {
            EnvKind::Builtin => "the built-in simulator",
            EnvKind::Vizdoom => "ViZDoom",
        }
    }

    /// `n` fresh worlds of `map` seeded by `seed` in this engine (ViZDoom's games named after
    /// `name`).
    pub fn worlds(
        self,
        vizdoom: &VizdoomArgs,
        map: MapName,
        seed: u64,
        n: usize,
        name: &str,
    ) -> Result<Vec<Box<dyn World>>> {
        Ok(match self {
            EnvKind::Builtin => (0..n)
                .map(|_| Box::new(sim::Env::new(map, seed)) as Box<dyn World>)
                .collect(),
            EnvKind::Vizdoom => vizdoom
                .games(map, seed, n, name)?
                .into_iter()
                .map(|game| Box::new(game) as Box<dyn World>)
                .collect(),
        })
    }
}

/// Where ViZDoom is, for `--env vizdoom`.
#[derive(Debug, Clone, clap::Args)]
pub struct VizdoomArgs {
    /// The venv holding the `vizdoom` package.
    #[arg(long, default_value = ".vizdoom/venv")]
    pub vizdoom_venv: PathBuf,
    /// Where the scenario, the env script and each game's stderr are written (default: a
    /// `vizdoom` folder in the system's temporary directory, one per process).
    #[arg(long)]
    pub vizdoom_dir: Option<PathBuf>,
}

impl VizdoomArgs {
    /// `games` ViZDoom games of `map` seeded by `seed`, their stderr files named after `name`.
    pub fn games(
        &self,
        map: MapName,
        seed: u64,
        games: usize,
        name: &str,
    ) -> Result<Vec<VizdoomEnv>> {
        let dir = self.vizdoom_dir.clone().unwrap_or_else(|| {
            std::env::temp_dir().join(format!("lsa-vizdoom-{}", std::process::id()))
        });
        let setup = Setup::new(&self.vizdoom_venv, &dir)?;
        (0..games)
            .map(|k| Ok(VizdoomEnv::new(&setup, map, seed, &format!("{name}-{k}"))?))
            .collect()
    }
}

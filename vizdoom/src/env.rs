//! [`VizdoomEnv`]: an episode played in ViZDoom under `sim`'s rules. The layout (targets,
//! looks, heading) is drawn by a `sim::Env` from the same seed stream, so an episode's seed
//! means the same room in both engines; the engine moves the player and renders; touches,
//! rewards and the time limit are decided here, from the player's position after every tic, by
//! `sim`'s rule ([`sim::touched`]), so success, wrong target and timeout mean the same.

use std::path::{Path, PathBuf};

use proto::rollout::Outcome;
use proto::{Action, FRAME_BYTES, MapName, STACK_BYTES, TICS_PER_ACTION};
use sim::{Item, StepResult};
use thiserror::Error;

use crate::observe::Resize;
use crate::process::{EnvProcess, Frame, ProcessError, SCRIPT, SCRIPT_NAME};
use crate::scenario::Scenario;

/// Where ViZDoom is and where a map's scenario goes.
#[derive(Debug, Clone)]
pub struct Setup {
    /// The interpreter of the venv that holds the `vizdoom` package.
    pub python: PathBuf,
    /// The directory the scenario files and the env script are written into.
    pub dir: PathBuf,
}

/// A setup that cannot work, named.
#[derive(Debug, Error)]
pub enum SetupError {
    /// No interpreter at the venv's path.
    #[error(
        "no ViZDoom venv: {} does not exist (make it with `deploy/vizdoom.sh setup`, or give --vizdoom-venv)",
        .0.display()
    )]
    NoVenv(PathBuf),
    /// The scenario could not be written.
    #[error("cannot write the ViZDoom scenario into {}: {source}", .dir.display())]
    Write {
        /// The directory.
        dir: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The env process failed to start or to say hello.
    #[error(transparent)]
    Process(#[from] ProcessError),
}

impl Setup {
    /// The setup of the venv at `venv` (its `bin/python`), writing into `dir`.
    pub fn new(venv: &Path, dir: &Path) -> Result<Setup, SetupError> {
        let python = venv.join("bin").join("python");
        if !python.is_file() {
            return Err(SetupError::NoVenv(python));
        }
        Ok(Setup {
            python,
            dir: dir.to_path_buf(),
        })
    }

    /// Writes `map`'s scenario and the env script, and starts an env process on them; its
    /// stderr goes to `<dir>/<name>.stderr`.
    pub fn start(&self, map: MapName, name: &str) -> Result<(Scenario, EnvProcess), SetupError> {
        let scenario = Scenario::new(map);
        let write_err = |source| SetupError::Write {
            dir: self.dir.clone(),
            source,
        };
        let written = scenario.write(&self.dir).map_err(write_err)?;
        let script = self.dir.join(SCRIPT_NAME);
        std::fs::write(&script, SCRIPT).map_err(write_err)?;
        let stderr = self.dir.join(format!("{name}.stderr"));
        let process = EnvProcess::spawn(&self.python, &script, &written.cfg, &stderr)?;
        Ok((scenario, process))
    }
}

/// One ViZDoom game playing our episodes.
pub struct VizdoomEnv {
    layout: sim::Env,
    scenario: Scenario,
    process: EnvProcess,
    frame: Frame,
    resize: Resize,
    observation: Box<[u8]>,
    looking: bool,
    steps: usize,
}

impl VizdoomEnv {
    /// A game of `map` whose episodes are drawn from `seed` (as `sim::Env::new`), its env
    /// process named `name` (for its stderr file).
    pub fn new(
        setup: &Setup,
        map: MapName,
        seed: u64,
        name: &str,
    ) -> Result<VizdoomEnv, SetupError> {
        let (scenario, process) = setup.start(map, name)?;
        Ok(VizdoomEnv::with_process(scenario, process, seed))
    }

    /// A game on a running env process (any program that speaks the protocol).
    pub fn with_process(scenario: Scenario, process: EnvProcess, seed: u64) -> VizdoomEnv {
        let mut layout = sim::Env::new(scenario.map, seed);
        layout.set_rendering(false);
        VizdoomEnv {
            layout,
            scenario,
            process,
            frame: Frame::default(),
            resize: Resize::default(),
            observation: vec![0; STACK_BYTES].into_boxed_slice(),
            looking: true,
            steps: 0,
        }
    }

    /// `false`: the steps' tics come without frames (as `sim::Env::set_rendering`), and the
    /// observation keeps the reset's first frame, for players that act without looking. The
    /// engine moves the player the same either way.
    pub fn set_looking(&mut self, looking: bool) {
        self.looking = looking;
    }

    /// Replaces the episode generator (as `sim::Env::reseed`).
    pub fn reseed(&mut self, seed: u64, stream: u64) {
        self.layout.reseed(seed, stream);
    }

    /// The targets of this episode, in instruction order.
    pub fn items(&self) -> &[Item] {
        self.layout.items()
    }

    /// The player's position after the last tic, as the engine gives it.
    pub fn position(&self) -> nalgebra::Point2<f64> {
        nalgebra::Point2::new(self.frame.x, self.frame.y)
    }

    /// The player's heading after the last tic, degrees.
    pub fn heading_degrees(&self) -> f64 {
        self.frame.angle
    }

    /// The last tic's frame, as the engine rendered it (its picture the last looking tic's).
    pub fn frame(&self) -> &Frame {
        &self.frame
    }

    /// The observation stack the agent acts on next (`sim::Env::observation`'s layout).
    pub fn observation(&self) -> &[u8] {
        &self.observation
    }

    /// Starts an episode with `instruction`: draws its layout, places it in the engine, and
    /// fills the stack with the first frame.
    pub fn reset(&mut self, instruction: usize) -> Result<(), ProcessError> {
        self.layout.reset(instruction);
        let commands = self
            .scenario
            .layout_commands(self.layout.items(), self.layout.heading());
        self.process.reset(&commands, &mut self.frame)?;
        self.expect_live()?;
        self.steps = 0;
        let (first, rest) = self.observation.split_at_mut(FRAME_BYTES);
        self.resize.frame(&self.frame, first);
        for slot in rest.chunks_exact_mut(FRAME_BYTES) {
            slot.copy_from_slice(first);
        }
        Ok(())
    }

    /// Plays one action: 4 tics (the first step 3, after the reset's tic), ending the episode
    /// on a touch, or at the time limit, by `sim`'s rule and rewards.
    pub fn step(&mut self, action: Action) -> Result<StepResult, ProcessError> {
        assert!(!self.layout.items().is_empty(), "call reset before step");
        self.steps += 1;
        // The reset's tic was the first of the first step's four.
        let first_slot = if self.steps == 1 { 1 } else { 0 };
        let mut reward = sim::STEP_REWARD;
        let mut outcome = None;
        for slot in first_slot..TICS_PER_ACTION {
            if self.looking {
                self.process.tic(action, &mut self.frame)?;
            } else {
                self.process.blind_tic(action, &mut self.frame)?;
            }
            self.expect_live()?;
            let pos = self.position();
            let (done, rest) = self.observation.split_at_mut((slot + 1) * FRAME_BYTES);
            if self.looking {
                self.resize
                    .frame(&self.frame, &mut done[slot * FRAME_BYTES..]);
            }
            if let Some(index) = sim::touched(self.layout.items(), pos) {
                if index == self.layout.instruction() {
                    reward += sim::SUCCESS_REWARD;
                    outcome = Some(Outcome::Success);
                } else {
                    reward += sim::WRONG_TARGET_REWARD;
                    outcome = Some(Outcome::WrongTarget);
                }
                let last = &done[slot * FRAME_BYTES..];
                for rest_slot in rest.chunks_exact_mut(FRAME_BYTES) {
                    rest_slot.copy_from_slice(last);
                }
                break;
            }
        }
        if outcome.is_none() && self.steps >= self.layout.map().max_steps() {
            reward += sim::TIMEOUT_REWARD;
            outcome = Some(Outcome::Timeout);
        }
        Ok(StepResult { reward, outcome })
    }

    fn expect_live(&self) -> Result<(), ProcessError> {
        if self.frame.live {
            Ok(())
        } else {
            Err(ProcessError::Died {
                what: format!(
                    "'s engine ended the episode itself after {} steps (its own time limit is \
                     longer than ours: is the .cfg another map's?)",
                    self.steps
                ),
                stderr: String::new(),
            })
        }
    }
}

//! The simulator benchmark: agent steps and rendered frames per second on one thread.

use std::time::{Duration, Instant};

use proto::{Action, MapName};
use serde::Serialize;

use sim::{Env, seeded_rng, uniform_index};

/// What `actor bench` prints.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// Map name.
    pub map: MapName,
    /// Agent steps per second (each renders 4 frames of 42×42 RGB-D).
    pub steps_per_sec: f64,
    /// Frames rendered per second, resets included.
    pub frames_per_sec: f64,
    /// Threads used (the benchmark runs on one).
    pub threads: usize,
}

/// Runs random agent steps with rendering for `seconds` and reports the rates.
pub fn run(map: MapName, seconds: f64) -> BenchReport {
    let mut env = Env::new(map, 1);
    let mut rng = seeded_rng(1, 1);
    let n = map.targets().len();
    env.reset(0);
    let budget = Duration::from_secs_f64(seconds);
    let start = Instant::now();
    let frames_before = env.frames_rendered();
    let mut steps = 0u64;
    while start.elapsed() < budget {
        // Check the clock every 1,000 steps so timing costs nothing measurable.
        for _ in 0..1_000 {
            let result = env.step(Action::ALL[uniform_index(&mut rng, 3)]);
            steps += 1;
            if result.done() {
                env.reset(uniform_index(&mut rng, n));
            }
        }
    }
    let elapsed = start.elapsed().as_secs_f64();
    BenchReport {
        map,
        steps_per_sec: steps as f64 / elapsed,
        frames_per_sec: (env.frames_rendered() - frames_before) as f64 / elapsed,
        threads: 1,
    }
}

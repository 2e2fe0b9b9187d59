//! The uniformly random agent: the calibration check of SPEC §3 and a baseline for any map.
//!
//! Episode `i` draws its layout, instruction and actions from its own generator seeded by
//! `(seed, i)`, so the result is the same whatever number of threads plays the episodes.

use proto::rollout::Outcome;
use proto::{Action, Difficulty, MapName};
use serde::Serialize;

use anyhow::Result;

use crate::stats::wilson_interval;
use crate::world::World;
use sim::{Env, seeded_rng, uniform_index};

/// Per-instruction counts of one random-agent run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Tally {
    /// Episodes played with each instruction.
    pub episodes: Vec<u64>,
    /// Of those, episodes ending on the instructed target.
    pub successes: Vec<u64>,
    /// Agent steps over all episodes.
    pub steps: u64,
}

impl Tally {
    fn new(targets: usize) -> Tally {
        Tally {
            episodes: vec![0; targets],
            successes: vec![0; targets],
            steps: 0,
        }
    }

    fn merge(&mut self, other: &Tally) {
        for (a, b) in self.episodes.iter_mut().zip(&other.episodes) {
            *a += b;
        }
        for (a, b) in self.successes.iter_mut().zip(&other.successes) {
            *a += b;
        }
        self.steps += other.steps;
    }
}

/// Plays episodes `range` of the run `seed` on `map` with uniformly random actions, in any
/// [`World`]: episode `i` has the same layout, instruction and actions in every world, so two
/// engines' tallies differ only by what the engines do.
pub fn play_in<W: World>(
    world: &mut W,
    map: MapName,
    seed: u64,
    range: std::ops::Range<u64>,
) -> Result<Tally> {
    let n = map.targets().len();
    let mut tally = Tally::new(n);
    for episode in range {
        world.reseed(seed, episode);
        let mut rng = seeded_rng(seed, episode ^ (1 << 63));
        let instruction = uniform_index(&mut rng, n);
        world.reset(instruction)?;
        let mut steps = 0;
        loop {
            let result = world.step(Action::ALL[uniform_index(&mut rng, Action::ALL.len())])?;
            steps += 1;
            if let Some(outcome) = result.outcome {
                tally.episodes[instruction] += 1;
                tally.successes[instruction] += u64::from(outcome == Outcome::Success);
                tally.steps += steps;
                break;
            }
        }
    }
    Ok(tally)
}

/// `episodes` episodes split over `worlds`, each on a thread of its own, their tallies summed.
pub fn play_in_parallel<W: World + Send>(
    worlds: &mut [W],
    map: MapName,
    seed: u64,
    episodes: u64,
) -> Result<Tally> {
    let chunk = episodes.div_ceil(worlds.len() as u64);
    let tallies: Vec<Result<Tally>> = std::thread::scope(|scope| {
        let handles: Vec<_> = worlds
            .iter_mut()
            .enumerate()
            .map(|(t, world)| {
                let t = t as u64;
                let range = (t * chunk).min(episodes)..((t + 1) * chunk).min(episodes);
                scope.spawn(move || play_in(world, map, seed, range))
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("random-agent thread panicked"))
            .collect()
    });
    let mut total = Tally::new(map.targets().len());
    for t in tallies {
        total.merge(&t?);
    }
    Ok(total)
}

/// Plays `episodes` episodes on `threads` threads and sums their tallies.
pub fn play_parallel(map: MapName, seed: u64, episodes: u64, threads: usize) -> Tally {
    let mut worlds: Vec<Env> = (0..threads.max(1))
        .map(|_| {
            let mut env = Env::new(map, seed);
            env.set_rendering(false);
            env
        })
        .collect();
    play_in_parallel(&mut worlds, map, seed, episodes)
        .expect("the built-in simulator does not fail")
}

/// One target's line of the report.
#[derive(Debug, Clone, Serialize)]
pub struct TargetReport {
    /// Class name.
    pub name: &'static str,
    /// `normal` or `hard`.
    pub difficulty: Difficulty,
    /// Episodes with this instruction.
    pub episodes: u64,
    /// Successes with this instruction.
    pub successes: u64,
    /// successes / episodes.
    pub success_rate: f64,
    /// 95 % Wilson interval of the rate.
    pub ci95: (f64, f64),
}

/// The report `actor random` prints.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Map name.
    pub map: MapName,
    /// Episodes played.
    pub episodes: u64,
    /// One entry per target, in instruction order.
    pub targets: Vec<TargetReport>,
    /// Successes over all episodes.
    pub overall_success_rate: f64,
    /// Mean agent steps per episode.
    pub mean_episode_steps: f64,
}

impl Report {
    /// The report of `tally` on `map`.
    pub fn new(map: MapName, tally: &Tally) -> Report {
        let targets = map
            .targets()
            .iter()
            .zip(tally.episodes.iter().zip(&tally.successes))
            .map(|(spec, (&episodes, &successes))| TargetReport {
                name: spec.class.name(),
                difficulty: spec.difficulty,
                episodes,
                successes,
                success_rate: if episodes == 0 {
                    0.0
                } else {
                    successes as f64 / episodes as f64
                },
                ci95: wilson_interval(successes, episodes),
            })
            .collect();
        let episodes: u64 = tally.episodes.iter().sum();
        let successes: u64 = tally.successes.iter().sum();
        Report {
            map,
            episodes,
            targets,
            overall_success_rate: if episodes == 0 {
                0.0
            } else {
                successes as f64 / episodes as f64
            },
            mean_episode_steps: if episodes == 0 {
                0.0
            } else {
                tally.steps as f64 / episodes as f64
            },
        }
    }

    /// The report as a table for people.
    pub fn to_table(&self) -> String {
        let mut out = format!("random agent on {}, {} episodes\n", self.map, self.episodes);
        out += &format!(
            "{:<12} {:<7} {:>9} {:>9} {:>8}  {:<17}\n",
            "target", "kind", "episodes", "successes", "rate", "95% CI"
        );
        for t in &self.targets {
            out += &format!(
                "{:<12} {:<7} {:>9} {:>9} {:>7.3}%  [{:.3}%, {:.3}%]\n",
                t.name,
                t.difficulty.name(),
                t.episodes,
                t.successes,
                100.0 * t.success_rate,
                100.0 * t.ci95.0,
                100.0 * t.ci95.1
            );
        }
        out += &format!(
            "overall success rate {:.3}%, mean episode length {:.2} steps\n",
            100.0 * self.overall_success_rate,
            self.mean_episode_steps
        );
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_tally_does_not_depend_on_the_thread_count() {
        let one = play_parallel(MapName::Studio2N2H, 7, 3_000, 1);
        let three = play_parallel(MapName::Studio2N2H, 7, 3_000, 3);
        assert_eq!(one, three);
        assert_eq!(one.episodes.iter().sum::<u64>(), 3_000);
        // Any world plays the same episodes: two rendering simulators as worlds.
        let mut worlds: Vec<Env> = (0..2).map(|_| Env::new(MapName::Studio2N2H, 7)).collect();
        let two = play_in_parallel(&mut worlds, MapName::Studio2N2H, 7, 3_000).unwrap();
        assert_eq!(one, two);
    }
}

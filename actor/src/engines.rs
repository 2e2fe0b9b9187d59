//! `actor compare-engines`: the same random episodes played in the built-in simulator and in
//! ViZDoom side by side, step by step, to find where the two engines' motion parts and why.
//!
//! Episode `i` has the same layout, instruction and actions in both (as `actor random`). After
//! every step the two poses are compared; the first step at which the positions are more than
//! [`APART`] units or the headings more than [`TURNED`] apart is put down to one cause, checked
//! in this order:
//! - **turn through the still tics**: the step is part of a run of turns that began during the
//!   first 7 tics, when neither engine moves. Doom counts a held turn's tics from the first
//!   (`G_BuildTiccmd`'s `turnheld`), so after the still tics it turns fast at once. `sim` counted
//!   only the tics after them, and turned slowly for 5 more, until it learnt to count them too:
//!   an episode put here now means the engines count a held turn differently again.
//! - **wall**: `sim`'s player ends the step within 2 units of a wall. `sim` slides as ZDoom
//!   does (`sim`'s `motion`), so a parting here is one of what that leaves out: walls Doom
//!   finds beyond a maze wall's end, or Doom's fixed point;
//! - **other**.

use anyhow::Result;
use nalgebra::Point2;
use proto::{Action, MapName};
use serde::Serialize;
use sim::map::MapGeometry;
use sim::{Env, PLAYER_HALF_WIDTH, seeded_rng, uniform_index};

use crate::world::World;

/// Positions further apart than this, in map units, count as parted.
pub const APART: f64 = 1.0;
/// Headings further apart than this, in degrees, count as parted.
pub const TURNED: f64 = 0.5;

/// What the comparison found.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Comparison {
    /// The map.
    pub map: String,
    /// Episodes compared.
    pub episodes: u64,
    /// Of those, episodes whose paths stayed within [`APART`] to their end, with the same
    /// outcome.
    pub agreed: u64,
    /// Episodes that parted first on a turn begun during the still tics.
    pub parted_turn_through_start: u64,
    /// Episodes that parted first where `sim`'s player was within 2 units of a wall.
    pub parted_at_wall: u64,
    /// Episodes that parted first for another reason.
    pub parted_other: u64,
    /// Episodes that stayed together but ended differently (a touch in one engine only, at a
    /// box's edge).
    pub outcome_differs: u64,
    /// The largest distance between the two positions at the end of an agreeing episode.
    pub max_agreeing_distance: f64,
}

impl Comparison {
    /// A table for people.
    pub fn to_table(&self) -> String {
        let pct = |n: u64| 100.0 * n as f64 / self.episodes.max(1) as f64;
        format!(
            "{} random episodes on {}, played in both engines with the same actions\n\
             paths within {APART} unit to the end, same outcome   {:>6}  {:5.1}%\n\
             parted first on a turn begun in the still tics   {:>6}  {:5.1}%\n\
             parted first at a wall                            {:>6}  {:5.1}%\n\
             parted first elsewhere                            {:>6}  {:5.1}%\n\
             together, but ended differently                   {:>6}  {:5.1}%\n\
             largest end distance of an agreeing episode: {:.3} units\n",
            self.episodes,
            self.map,
            self.agreed,
            pct(self.agreed),
            self.parted_turn_through_start,
            pct(self.parted_turn_through_start),
            self.parted_at_wall,
            pct(self.parted_at_wall),
            self.parted_other,
            pct(self.parted_other),
            self.outcome_differs,
            pct(self.outcome_differs),
            self.max_agreeing_distance,
        )
    }
}

fn at_wall(geometry: &MapGeometry, p: Point2<f64>) -> bool {
    geometry
        .grown_walls(PLAYER_HALF_WIDTH + 2.0)
        .any(|r| r.contains_strictly(p))
}

/// Plays episodes `0..episodes` of `seed` in `sim` and in `other`, comparing poses after every
/// step; `pose` reads `other`'s position and heading (degrees).
pub fn compare<W: World>(
    other: &mut W,
    pose: impl Fn(&W) -> (Point2<f64>, f64),
    map: MapName,
    seed: u64,
    episodes: u64,
) -> Result<Comparison> {
    let geometry = MapGeometry::new(map);
    let mut ours = Env::new(map, seed);
    ours.set_rendering(false);
    let n = map.targets().len();
    let mut found = Comparison {
        map: map.to_string(),
        episodes,
        ..Comparison::default()
    };
    // Steps 1 and 2 hold the still tics 1-7 (sim::map::V1_FREEZE_TICS).
    let still_steps = 2;
    for episode in 0..episodes {
        ours.reseed(seed, episode);
        other.reseed(seed, episode);
        let mut rng = seeded_rng(seed, episode ^ (1 << 63));
        let instruction = uniform_index(&mut rng, n);
        World::reset(&mut ours, instruction)?;
        other.reset(instruction)?;
        let mut turn_run_start = None;
        let mut step = 0;
        loop {
            step += 1;
            let action = Action::ALL[uniform_index(&mut rng, Action::ALL.len())];
            turn_run_start = match action {
                Action::MoveForward => None,
                _ => turn_run_start.or(Some(step)),
            };
            let (a, b) = (World::step(&mut ours, action)?, other.step(action)?);
            let (p, (q, heading)) = (ours.position(), pose(other));
            let turned =
                (sim::bam_to_degrees(ours.heading()) - heading + 540.0).rem_euclid(360.0) - 180.0;
            if (p - q).norm() > APART || turned.abs() > TURNED {
                if turn_run_start.is_some_and(|s| s <= still_steps) {
                    found.parted_turn_through_start += 1;
                } else if at_wall(&geometry, p) {
                    found.parted_at_wall += 1;
                } else {
                    found.parted_other += 1;
                }
                break;
            }
            if a.done() || b.done() {
                if a == b {
                    found.agreed += 1;
                    found.max_agreeing_distance = found.max_agreeing_distance.max((p - q).norm());
                } else {
                    found.outcome_differs += 1;
                }
                break;
            }
        }
    }
    Ok(found)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_simulator_agrees_with_itself_on_every_episode() {
        let map = MapName::Maze2N2H;
        let mut twin = Env::new(map, 9);
        twin.set_rendering(false);
        let pose = |e: &Env| (e.position(), sim::bam_to_degrees(e.heading()));
        let found = compare(&mut twin, pose, map, 9, 300).unwrap();
        assert_eq!((found.agreed, found.episodes), (300, 300), "{found:?}");
        assert_eq!(found.max_agreeing_distance, 0.0);
    }

    #[test]
    fn a_twin_that_turns_differently_is_caught_and_the_cause_named() {
        // A "simulator" that drifts by 2 units a step looks parted at once, at step 1, whose
        // turn run (if any) began in the still tics.
        struct Drifting(Env, f64);
        impl World for Drifting {
            fn reseed(&mut self, seed: u64, stream: u64) {
                self.0.reseed(seed, stream);
            }
            fn reset(&mut self, instruction: usize) -> Result<()> {
                self.1 = 0.0;
                World::reset(&mut self.0, instruction)
            }
            fn step(&mut self, action: Action) -> Result<sim::StepResult> {
                self.1 += 2.0;
                World::step(&mut self.0, action)
            }
            fn observation(&self) -> &[u8] {
                self.0.observation()
            }
        }
        let map = MapName::Studio;
        let mut drifting = Drifting(Env::new(map, 2), 0.0);
        let found = compare(
            &mut drifting,
            |d: &Drifting| {
                let p = d.0.position() + nalgebra::Vector2::new(d.1, 0.0);
                (p, sim::bam_to_degrees(d.0.heading()))
            },
            map,
            2,
            200,
        )
        .unwrap();
        assert_eq!(found.agreed + found.outcome_differs, 0);
        // Step 1 is a turn two times in three: those are put down to the still tics.
        assert_eq!(found.parted_turn_through_start + found.parted_other, 200);
        assert!(found.parted_turn_through_start > 100, "{found:?}");
    }
}

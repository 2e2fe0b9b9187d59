//! The built-in first-person simulator: the paper's six maps, Doom's running motion, and a
//! 42×42 RGB-D raycaster. No external simulator is needed.
//!
//! # Rules (SPEC §3)
//! - Actions turn left, turn right or thrust forward, each repeated for 4 tics.
//! - Motion per tic, Doom's running player as measured in ViZDoom 1.3.2: a forward thrust
//!   adds 1.5625 units/tic of momentum along the heading; the player moves by its momentum,
//!   sliding along any wall it meets as ZDoom slides (`motion`: it stops 1/32 of the move short
//!   of the wall and keeps, along it, only the rest of the move); then friction multiplies the
//!   momentum by 0.90625 (and, with no thrust, stops it below 0.0625 units/tic, Doom's
//!   `STOPSPEED`). Forward speed thus approaches 16.67 units/tic. Turning is 320·2¹⁶ angle
//!   units (1.7578°) per tic for the first 5 tics a turn is held, then 1280·2¹⁶ (7.0313°); the
//!   hold counter is shared by both turn directions and reset by a forward step. Angles are
//!   Doom's 32-bit binary angles, so turns are exact.
//! - The player cannot move or turn during the first 7 tics of an episode (ViZDoom's level
//!   start), so the first agent step does nothing and the second moves for one tic only.
//! - An item is touched when the player's box (half-width 16) and the item's (half-width 20)
//!   overlap. Touching the instructed target gives +10 and ends the episode; touching another
//!   target gives −1 and ends it; T steps without a touch give −0.1 and end it. Every step also
//!   costs 0.01 (paper, appendix), so a success on step t returns 10 − 0.01·t.
//! - Spawn: item boxes lie inside the room, overlap no wall, no other item and not the agent's
//!   start box; hard targets lie ≥ 450 units (centre to centre) from the start.
//! - Observation: the 4 frames rendered after each of the last action's 4 tics, oldest first,
//!   each as R, G, B, depth planes; after a reset the first frame is repeated 4 times; if a
//!   touch ends the episode mid-action, the last rendered frame fills the remaining slots.
//!
//! # Calibration (SPEC §3)
//! Doom's motion, the 7-tic freeze and V1's room are kept as measured. The one constant tuned
//! is what the paper leaves open, where Studio-2N2H's normal targets may spawn:
//! [`map::STUDIO_2N2H_NORMAL_WALL_MARGIN`] = 100 units from the outer walls (the central
//! 528×528 of the room); with V1's "anywhere up to the walls" a random agent reached them only
//! 5.0–5.2 % of the time (margin 50: 6.0–6.3 %, 100: 7.3–7.7 %, 150: 9.2–9.4 %, each over
//! 200,000 episodes). Normal targets may spawn right next to the start
//! ([`map::NORMAL_MIN_START_DISTANCE`] = 0) as long as the boxes do not overlap, and hard
//! targets anywhere ≥ 450 units from it. The measured rates, 1,000,000 episodes,
//! `actor random --map studio-2n2h --episodes 1000000 --threads 2 --seed 1`, with the turn
//! counter and the wall slide as Doom's:
//!
//! | target | kind | success rate | 95 % CI |
//! |---|---|---|---|
//! | Card | normal | 7.511 % | [7.408 %, 7.615 %] |
//! | Armor | normal | 7.591 % | [7.488 %, 7.695 %] |
//! | Skull | hard | 0.216 % | [0.199 %, 0.235 %] |
//! | Bonus | hard | 0.218 % | [0.200 %, 0.237 %] |
//!
//! (seed 2: 7.623 %, 7.484 %, 0.224 %, 0.219 %; before those two fixes, seed 1: 7.417 %,
//! 7.466 %, 0.215 %, 0.228 %). The paper's targets are 7–8 % and about 0.2 %;
//! `tests/calibration.rs` keeps them. `deploy/calibrate.sh` prints all six maps.

pub mod look;
pub mod map;
mod motion;
pub mod pool;
pub mod render;
pub mod top_down;

use nalgebra::{Point2, Vector2};
use proto::rollout::Outcome;
use proto::{
    Action, Difficulty, FRAME_BYTES, MAX_TARGETS, MapName, STACK_BYTES, TICS_PER_ACTION, TargetSpec,
};
use rand_core::Rng;
use rand_pcg::Pcg64Mcg;

use look::Look;
use map::{MapGeometry, Wall};
use render::{Renderer, Sprite};

pub use motion::PLAYER_HALF_WIDTH;

/// Half-width of an item's box (Doom's pickup radius).
pub const ITEM_HALF_WIDTH: f64 = 20.0;
/// Momentum added by one tic of running forward thrust (units/tic).
pub const RUN_THRUST: f64 = 1.5625;
/// Doom's `FRICTION` (0xE800 / 0x10000).
pub const FRICTION: f64 = 0.90625;
/// Doom's `STOPSPEED` (0x1000 / 0x10000).
pub const STOP_SPEED: f64 = 0.0625;
/// Turn per tic while a turn has been held for fewer than [`SLOW_TURN_TICS`] tics.
pub const SLOW_TURN: u32 = 320 << 16;
/// Turn per tic afterwards, running.
pub const FAST_TURN: u32 = 1280 << 16;
/// Tics a turn must be held before it turns fast (Doom's `SLOWTURNTICS`).
pub const SLOW_TURN_TICS: u32 = 6;
/// Reward for touching the instructed target.
pub const SUCCESS_REWARD: f32 = 10.0;
/// Reward for touching another target.
pub const WRONG_TARGET_REWARD: f32 = -1.0;
/// Reward for running out of time.
pub const TIMEOUT_REWARD: f32 = -0.1;
/// Reward of every step.
pub const STEP_REWARD: f32 = -0.01;

/// Degrees of a Doom binary angle.
pub fn bam_to_degrees(bam: u32) -> f64 {
    bam as f64 * (360.0 / 4_294_967_296.0)
}

fn degrees_to_bam(deg: f64) -> u32 {
    (deg.rem_euclid(360.0) / 360.0 * 4_294_967_296.0).round() as u64 as u32
}

/// A target placed for the current episode.
#[derive(Debug, Clone, Copy)]
pub struct Item {
    /// Centre on the floor.
    pub pos: Point2<f64>,
    /// Its class and spawn rule.
    pub spec: TargetSpec,
    /// The look drawn for this episode.
    pub look: Look,
}

/// What one agent step did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepResult {
    /// The step's reward.
    pub reward: f32,
    /// How the episode ended, if this step ended it.
    pub outcome: Option<Outcome>,
}

impl StepResult {
    /// `true` if the episode is over.
    pub fn done(&self) -> bool {
        self.outcome.is_some()
    }
}

fn splitmix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// A generator seeded from `seed` and a stream number, so episode `i` of a run has its own
/// seed whatever thread plays it.
pub fn seeded_rng(seed: u64, stream: u64) -> Pcg64Mcg {
    let hi = splitmix64(seed ^ splitmix64(stream));
    let lo = splitmix64(hi ^ 0x5851_F42D_4C95_7F2D);
    Pcg64Mcg::new(((hi as u128) << 64) | lo as u128 | 1)
}

/// A uniform draw in `[0, 1)`.
pub fn uniform(rng: &mut impl Rng) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A uniform index in `0..n`.
pub fn uniform_index(rng: &mut impl Rng, n: usize) -> usize {
    ((uniform(rng) * n as f64) as usize).min(n - 1)
}

/// The item the player at `pos` touches, if any: the boxes (half-widths
/// [`PLAYER_HALF_WIDTH`] and [`ITEM_HALF_WIDTH`]) overlap; of several, the nearest centre.
pub fn touched(items: &[Item], pos: Point2<f64>) -> Option<usize> {
    let touch = PLAYER_HALF_WIDTH + ITEM_HALF_WIDTH;
    items
        .iter()
        .enumerate()
        .filter(|(_, item)| {
            (item.pos.x - pos.x).abs() < touch && (item.pos.y - pos.y).abs() < touch
        })
        .min_by(|(_, a), (_, b)| {
            (a.pos - pos)
                .norm_squared()
                .total_cmp(&(b.pos - pos).norm_squared())
        })
        .map(|(i, _)| i)
}

/// One simulator instance. Every buffer is allocated by [`Env::new`]; `reset` and `step`
/// allocate nothing.
#[derive(Debug, Clone)]
pub struct Env {
    geometry: MapGeometry,
    renderer: Renderer,
    /// What the player collides with ([`MapGeometry::solid_walls`]).
    solid_walls: Vec<Wall>,
    rng: Pcg64Mcg,
    render: bool,
    random_heading: bool,
    pos: Point2<f64>,
    momentum: Vector2<f64>,
    angle: u32,
    turn_held: u32,
    tic: u32,
    steps: usize,
    instruction: usize,
    items: Vec<Item>,
    sprites: Vec<Sprite>,
    observation: Box<[u8]>,
    frames_rendered: u64,
}

impl Env {
    /// A simulator of `map` whose episodes are drawn from `seed`.
    pub fn new(map: MapName, seed: u64) -> Env {
        let geometry = MapGeometry::new(map);
        let renderer = Renderer::new(&geometry);
        let solid_walls = geometry.solid_walls();
        let pos = geometry.start;
        Env {
            renderer,
            solid_walls,
            rng: seeded_rng(seed, 0),
            render: true,
            random_heading: false,
            pos,
            momentum: Vector2::zeros(),
            angle: degrees_to_bam(geometry.start_heading_deg),
            turn_held: 0,
            tic: 0,
            steps: 0,
            instruction: 0,
            items: Vec::with_capacity(MAX_TARGETS),
            sprites: Vec::with_capacity(MAX_TARGETS),
            observation: vec![0u8; STACK_BYTES].into_boxed_slice(),
            frames_rendered: 0,
            geometry,
        }
    }

    /// Turns rendering on or off. Off, observations are not updated: rewards and motion are
    /// unchanged (the random agent's statistics need no pixels).
    pub fn set_rendering(&mut self, on: bool) {
        self.render = on;
    }

    /// Starts each episode with a uniformly random heading instead of the map's.
    pub fn set_random_heading(&mut self, on: bool) {
        self.random_heading = on;
    }

    /// Replaces the episode generator, e.g. to give each episode its own seed.
    pub fn reseed(&mut self, seed: u64, stream: u64) {
        self.rng = seeded_rng(seed, stream);
    }

    /// The map's geometry.
    pub fn geometry(&self) -> &MapGeometry {
        &self.geometry
    }

    /// The map.
    pub fn map(&self) -> MapName {
        self.geometry.name
    }

    /// The targets of this episode, in instruction order.
    pub fn items(&self) -> &[Item] {
        &self.items
    }

    /// The player's position.
    pub fn position(&self) -> Point2<f64> {
        self.pos
    }

    /// The player's heading, Doom binary angle.
    pub fn heading(&self) -> u32 {
        self.angle
    }

    /// The player's momentum, units/tic.
    pub fn momentum(&self) -> Vector2<f64> {
        self.momentum
    }

    /// Agent steps taken in this episode.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// This episode's instruction.
    pub fn instruction(&self) -> usize {
        self.instruction
    }

    /// Frames rendered since the simulator was made.
    pub fn frames_rendered(&self) -> u64 {
        self.frames_rendered
    }

    /// The observation stack the agent acts on next: `[16][42][42]`, four frames of R, G, B,
    /// depth planes, oldest first.
    pub fn observation(&self) -> &[u8] {
        &self.observation
    }

    /// Starts an episode with instruction `instruction` (an index into the map's targets):
    /// places the agent at the start and draws the targets' positions and looks.
    pub fn reset(&mut self, instruction: usize) {
        let targets = self.geometry.name.targets();
        assert!(
            instruction < targets.len(),
            "instruction {instruction} out of range for {}",
            self.geometry.name
        );
        self.instruction = instruction;
        self.pos = self.geometry.start;
        self.momentum = Vector2::zeros();
        self.angle = if self.random_heading {
            self.rng.next_u32()
        } else {
            degrees_to_bam(self.geometry.start_heading_deg)
        };
        self.turn_held = 0;
        self.tic = 0;
        self.steps = 0;
        self.items.clear();
        // Hard targets first: their region is the smaller one.
        for pass in [Difficulty::Hard, Difficulty::Normal] {
            for spec in targets.iter().filter(|t| t.difficulty == pass) {
                let pos = self.spawn_point(spec.difficulty);
                let variants = look::variants(spec.class);
                let look = variants[uniform_index(&mut self.rng, variants.len())];
                self.items.push(Item {
                    pos,
                    spec: *spec,
                    look,
                });
            }
        }
        // Back to instruction order.
        self.items
            .sort_unstable_by_key(|item| targets.iter().position(|t| *t == item.spec));
        self.place_sprites();
        if self.render {
            self.render_frame(0);
            let (first, rest) = self.observation.split_at_mut(FRAME_BYTES);
            for slot in rest.chunks_exact_mut(FRAME_BYTES) {
                slot.copy_from_slice(first);
            }
        }
    }

    fn spawn_point(&mut self, difficulty: Difficulty) -> Point2<f64> {
        let room = self.geometry.room;
        let (min_distance, margin) = match difficulty {
            Difficulty::Normal => (
                self.geometry.normal_min_start_distance,
                self.geometry.normal_wall_margin,
            ),
            Difficulty::Hard => (self.geometry.hard_min_start_distance, 0.0),
        };
        let inset = Vector2::repeat(ITEM_HALF_WIDTH + margin);
        let (lo, hi) = (room.min + inset, room.max - inset);
        let touch = PLAYER_HALF_WIDTH + ITEM_HALF_WIDTH;
        for _ in 0..1_000_000 {
            let p = Point2::new(
                lo.x + uniform(&mut self.rng) * (hi.x - lo.x),
                lo.y + uniform(&mut self.rng) * (hi.y - lo.y),
            );
            let from_start = p - self.geometry.start;
            let ok = from_start.norm() >= min_distance
                && (from_start.x.abs() >= touch || from_start.y.abs() >= touch)
                && self.items.iter().all(|other| {
                    (p.x - other.pos.x).abs() >= 2.0 * ITEM_HALF_WIDTH
                        || (p.y - other.pos.y).abs() >= 2.0 * ITEM_HALF_WIDTH
                })
                && !self
                    .geometry
                    .grown_walls(ITEM_HALF_WIDTH)
                    .any(|r| r.contains_strictly(p));
            if ok {
                return p;
            }
        }
        unreachable!(
            "{}: no spawn point found in a million draws",
            self.geometry.name
        )
    }

    /// Plays one action for 4 tics.
    pub fn step(&mut self, action: Action) -> StepResult {
        assert!(!self.items.is_empty(), "call reset before step");
        self.steps += 1;
        let mut reward = STEP_REWARD;
        let mut outcome = None;
        for tic in 0..TICS_PER_ACTION {
            let touched = self.tic_once(action);
            if self.render {
                self.render_frame(tic);
            }
            if let Some(index) = touched {
                if index == self.instruction {
                    reward += SUCCESS_REWARD;
                    outcome = Some(Outcome::Success);
                } else {
                    reward += WRONG_TARGET_REWARD;
                    outcome = Some(Outcome::WrongTarget);
                }
                if self.render {
                    let (done, rest) = self.observation.split_at_mut((tic + 1) * FRAME_BYTES);
                    let last = &done[tic * FRAME_BYTES..];
                    for slot in rest.chunks_exact_mut(FRAME_BYTES) {
                        slot.copy_from_slice(last);
                    }
                }
                break;
            }
        }
        if outcome.is_none() && self.steps >= self.geometry.name.max_steps() {
            reward += TIMEOUT_REWARD;
            outcome = Some(Outcome::Timeout);
        }
        StepResult { reward, outcome }
    }

    /// One simulator tic; returns the index of the item touched, if any.
    ///
    /// The still tics count towards a held turn, as Doom's `turnheld` does (`G_BuildTiccmd`
    /// builds every tic's command, still or not): a turn held through them turns fast on the
    /// first tic the player may move.
    fn tic_once(&mut self, action: Action) -> Option<usize> {
        self.tic += 1;
        let turning = matches!(action, Action::TurnLeft | Action::TurnRight);
        self.turn_held = if turning { self.turn_held + 1 } else { 0 };
        if self.tic <= self.geometry.freeze_tics {
            return None;
        }
        let thrust = match action {
            Action::TurnLeft | Action::TurnRight => {
                let speed = if self.turn_held < SLOW_TURN_TICS {
                    SLOW_TURN
                } else {
                    FAST_TURN
                };
                self.angle = if action == Action::TurnLeft {
                    self.angle.wrapping_add(speed)
                } else {
                    self.angle.wrapping_sub(speed)
                };
                false
            }
            Action::MoveForward => {
                let rad = bam_to_degrees(self.angle).to_radians();
                self.momentum += Vector2::new(rad.cos(), rad.sin()) * RUN_THRUST;
                true
            }
        };
        motion::xy_move(&self.solid_walls, &mut self.pos, &mut self.momentum);
        if !thrust && self.momentum.x.abs() < STOP_SPEED && self.momentum.y.abs() < STOP_SPEED {
            self.momentum = Vector2::zeros();
        } else {
            self.momentum *= FRICTION;
        }
        touched(&self.items, self.pos)
    }

    /// The renderer's view of the items, rebuilt whenever they are placed (items never move
    /// within an episode, so frames need not rebuild it).
    fn place_sprites(&mut self) {
        self.sprites.clear();
        self.sprites.extend(self.items.iter().map(|item| Sprite {
            pos: item.pos,
            look: item.look,
        }));
    }

    fn render_frame(&mut self, slot: usize) {
        let heading = bam_to_degrees(self.angle).to_radians();
        let frame = &mut self.observation[slot * FRAME_BYTES..(slot + 1) * FRAME_BYTES];
        self.renderer
            .render(self.pos, heading, &self.sprites, frame);
        self.frames_rendered += 1;
    }
}

#[cfg(test)]
mod tests;

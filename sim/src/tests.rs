//! Tests of the simulator's rules, each against values worked by hand or a rule of SPEC §3.

use super::*;
use map::Rect;
use proto::{OBS_WIDTH, PLANE_BYTES};

const EAST: u32 = 0;

/// An environment whose episode has started and whose first 7 frozen tics are switched off,
/// so a test sees motion from the first tic.
fn unfrozen(map: MapName, instruction: usize) -> Env {
    let mut env = Env::new(map, 1);
    env.geometry.freeze_tics = 0;
    env.reset(instruction);
    env
}

/// Puts the targets where a test wants them (instruction order) and the agent at the start
/// facing `angle`.
fn arrange(env: &mut Env, positions: &[(f64, f64)], angle: u32) {
    for (item, &(x, y)) in env.items.iter_mut().zip(positions) {
        item.pos = Point2::new(x, y);
    }
    env.place_sprites();
    env.angle = angle;
    env.render_frame(0);
}

/// Studio with the targets out of the way (behind and to the sides) and the agent at the
/// start facing `angle`: room to run east or north-east and to turn freely.
fn open_studio(angle: u32) -> Env {
    let mut env = unfrozen(MapName::Studio, 0);
    arrange(
        &mut env,
        &[
            (100.0, 100.0),
            (100.0, 700.0),
            (700.0, 100.0),
            (100.0, 420.0),
        ],
        angle,
    );
    env
}

fn degrees(env: &Env) -> f64 {
    bam_to_degrees(env.heading())
}

/// Forward from rest, heading east: each tic adds 1.5625 to the momentum, moves by it, then
/// multiplies it by 0.90625:
/// tic 1: v = 1.5625, x += 1.5625 → 1.5625, v → 1.416015625
/// tic 2: v = 2.978515625, x → 4.541015625, v → 2.69927978515625
/// tic 3: v = 4.26177978515625, x → 8.80279541015625, v → 3.86223793029785
/// tic 4: v = 5.42473793029785, x → 14.2275333404541, v → 4.91616874933243
#[test]
fn running_forward_from_rest_follows_doom_thrust_and_friction() {
    let mut env = open_studio(EAST);
    let start = env.position();
    env.step(Action::MoveForward);
    assert!(
        (env.position().x - start.x - 14.227533340454102).abs() < 1e-9,
        "{}",
        env.position().x - start.x
    );
    assert!((env.position().y - start.y).abs() < 1e-9);
    assert!((env.momentum().x - 4.916168749332428).abs() < 1e-9);
}

/// Turning: 320·2¹⁶ binary-angle units (1.7578125°) per tic for the first 5 held tics, then
/// 1280·2¹⁶ (7.03125°). Step 1: 4 × 1.7578125 = 7.03125°. Step 2: 1.7578125 + 3 × 7.03125 =
/// 22.8515625°, total 29.8828125°. The counter is shared, so turning right next is fast at once:
/// 29.8828125 − 4 × 7.03125 = 1.7578125°. A forward step resets it: left again is slow.
#[test]
fn turning_from_rest_gives_the_measured_doom_angles() {
    let mut env = open_studio(EAST);
    env.step(Action::TurnLeft);
    assert_eq!(degrees(&env), 7.03125);
    env.step(Action::TurnLeft);
    assert_eq!(degrees(&env), 29.8828125);
    env.step(Action::TurnRight);
    assert_eq!(degrees(&env), 1.7578125);
    env.step(Action::MoveForward);
    env.step(Action::TurnLeft);
    assert_eq!(degrees(&env), 1.7578125 + 7.03125);
}

/// ViZDoom keeps the player still for the first 7 tics: step 1 does nothing, step 2 moves for
/// one tic only (1.5625 units along the V1 heading of 259.19°).
#[test]
fn the_first_seven_tics_are_frozen() {
    let mut env = Env::new(MapName::Studio, 3);
    env.reset(0);
    let start = env.position();
    let heading = env.heading();
    env.step(Action::MoveForward);
    assert_eq!(env.position(), start);
    assert_eq!(env.heading(), heading);
    env.step(Action::MoveForward);
    let moved = env.position() - start;
    assert!((moved.norm() - 1.5625).abs() < 1e-9, "{}", moved.norm());
    let direction = moved.y.atan2(moved.x).to_degrees().rem_euclid(360.0);
    assert!((direction - 259.19).abs() < 1e-6, "{direction}");
}

/// The still tics count towards a held turn, as Doom's `turnheld` does: ViZDoom, turning left
/// from the reset on, stayed at 259.189° through the 7 still tics and was at 266.221° one tic
/// later (`docs/vizdoom/README.md`). Step 2 is tics 5-8, so its tic 8 turns fast: 7.03125°.
/// A turn begun after a forward step 1 has been held 4 tics at tic 8: slow, 1.7578125°; step 3
/// turns slowly on tic 9 (held 5) and fast on tics 10-12: 1.7578125 + 3 × 7.03125 = 22.8515625°.
#[test]
fn a_turn_held_through_the_still_tics_turns_fast_at_once() {
    let turned = |env: &Env, from: u32| bam_to_degrees(env.heading().wrapping_sub(from));
    let mut env = Env::new(MapName::Studio, 3);
    env.reset(0);
    let start = env.heading();
    env.step(Action::TurnLeft);
    assert_eq!(turned(&env, start), 0.0);
    env.step(Action::TurnLeft);
    assert_eq!(turned(&env, start), 7.03125);

    env.reset(0);
    let start = env.heading();
    env.step(Action::MoveForward);
    env.step(Action::TurnLeft);
    assert_eq!(turned(&env, start), 1.7578125);
    env.step(Action::TurnLeft);
    assert_eq!(turned(&env, start), 1.7578125 + 22.8515625);
}

#[test]
fn touching_the_instructed_target_pays_ten_and_ends_the_episode() {
    let mut env = unfrozen(MapName::Studio2N2H, 0);
    // Card 100 units east of the start; the others far away.
    arrange(
        &mut env,
        &[
            (520.0, 420.0),
            (420.0, 120.0),
            (760.0, 760.0),
            (90.0, 760.0),
        ],
        EAST,
    );
    let mut rewards = Vec::new();
    let outcome = loop {
        let r = env.step(Action::MoveForward);
        rewards.push(r.reward);
        if let Some(o) = r.outcome {
            break o;
        }
    };
    assert_eq!(outcome, Outcome::Success);
    let (last, before) = rewards.split_last().unwrap();
    assert_eq!(*last, 10.0 - 0.01);
    assert!(before.iter().all(|&r| r == -0.01));
    // The boxes touch once the centres are less than 16 + 20 apart: 64 units of travel.
    assert!(env.position().x > 520.0 - 36.0 - 17.0 && env.position().x < 520.0 - 36.0 + 17.0);
}

#[test]
fn touching_another_target_costs_one_and_ends_the_episode() {
    let mut env = unfrozen(MapName::Studio2N2H, 0);
    // Armor (instruction 1) ahead; the instruction is Card.
    arrange(
        &mut env,
        &[
            (420.0, 120.0),
            (520.0, 420.0),
            (760.0, 760.0),
            (90.0, 760.0),
        ],
        EAST,
    );
    let outcome = loop {
        let r = env.step(Action::MoveForward);
        if let Some(o) = r.outcome {
            assert_eq!(r.reward, -1.0 - 0.01);
            break o;
        }
    };
    assert_eq!(outcome, Outcome::WrongTarget);
}

#[test]
fn running_out_of_time_costs_a_tenth_after_exactly_t_steps() {
    let mut env = unfrozen(MapName::Studio2N2H, 0);
    arrange(
        &mut env,
        &[
            (420.0, 120.0),
            (120.0, 420.0),
            (760.0, 760.0),
            (90.0, 760.0),
        ],
        EAST,
    );
    for step in 1..=20 {
        let r = env.step(Action::TurnLeft);
        if step < 20 {
            assert_eq!(
                r,
                StepResult {
                    reward: -0.01,
                    outcome: None
                },
                "step {step}"
            );
        } else {
            assert_eq!(r.outcome, Some(Outcome::Timeout));
            assert!((r.reward - (-0.1 - 0.01)).abs() < 1e-6);
        }
    }
}

/// Running into the east wall stops the player's box short of it and cancels the momentum
/// into it. Pressed on, each tic's thrust of 1.5625 meets the wall at the fraction left by the
/// last (`motion`), so the box settles 1.5625/32 = 0.048828125 short of the wall, as ViZDoom's
/// player does (`docs/vizdoom/README.md`: 0.048). Running diagonally into it slides along it.
#[test]
fn walls_stop_and_slide() {
    let pressed = 816.0 - PLAYER_HALF_WIDTH - RUN_THRUST / 32.0;
    let mut env = open_studio(EAST);
    for _ in 0..15 {
        env.step(Action::MoveForward);
    }
    assert!(
        (env.position().x - pressed).abs() < 1e-9,
        "{}",
        env.position()
    );
    assert_eq!(env.position().y, 420.0);
    assert_eq!(env.momentum().x, 0.0);

    let mut env = open_studio(degrees_to_bam(30.0));
    let mut last_y = env.position().y;
    let mut slid = 0;
    for _ in 0..12 {
        env.step(Action::MoveForward);
        if env.position().x > 816.0 - PLAYER_HALF_WIDTH - 1.0 {
            assert!(env.position().y > last_y, "slides along the wall");
            slid += 1;
        }
        last_y = env.position().y;
    }
    assert!(slid >= 3, "reached the wall after {} steps only", 12 - slid);
    assert!(env.position().x < 816.0 - PLAYER_HALF_WIDTH);
}

/// A random agent on every map, the maze included, never puts its box into a wall.
#[test]
fn the_agent_never_passes_a_wall() {
    for map in MapName::ALL {
        let mut env = Env::new(map, 11);
        env.set_rendering(false);
        let room = env.geometry().room;
        let blocks: Vec<Rect> = env.geometry().grown_walls(PLAYER_HALF_WIDTH).collect();
        let mut rng = seeded_rng(11, 2);
        for episode in 0..400 {
            env.reset(episode % map.targets().len());
            loop {
                // Bias towards running so the agent reaches the walls.
                let action = if uniform(&mut rng) < 0.6 {
                    Action::MoveForward
                } else {
                    Action::ALL[uniform_index(&mut rng, 2)]
                };
                let done = env.step(action).done();
                let p = env.position();
                assert!(
                    p.x >= room.min.x + PLAYER_HALF_WIDTH && p.x <= room.max.x - PLAYER_HALF_WIDTH,
                    "{map}: {p}"
                );
                assert!(
                    p.y >= room.min.y + PLAYER_HALF_WIDTH && p.y <= room.max.y - PLAYER_HALF_WIDTH,
                    "{map}: {p}"
                );
                assert!(
                    !blocks.iter().any(|b| b.contains_strictly(p)),
                    "{map}: player inside a wall at {p}"
                );
                if done {
                    break;
                }
            }
        }
    }
}

/// Spawn rules over many seeds: boxes inside the room and off the walls, apart from each other
/// and from the start box, hard targets ≥ 450 from the start.
#[test]
fn spawn_rules_hold_over_many_seeds() {
    for map in MapName::ALL {
        let mut env = Env::new(map, 5);
        env.set_rendering(false);
        let g = env.geometry().clone();
        for seed in 0..2_000 {
            env.reseed(5, seed);
            env.reset(0);
            let items = env.items();
            assert_eq!(items.len(), map.targets().len());
            for (i, item) in items.iter().enumerate() {
                assert_eq!(item.spec, map.targets()[i], "instruction order");
                let p = item.pos;
                let margin = if item.spec.difficulty == Difficulty::Normal {
                    g.normal_wall_margin
                } else {
                    0.0
                };
                let inset = ITEM_HALF_WIDTH + margin;
                assert!(
                    p.x >= g.room.min.x + inset && p.x <= g.room.max.x - inset,
                    "{map}: {p}"
                );
                assert!(
                    p.y >= g.room.min.y + inset && p.y <= g.room.max.y - inset,
                    "{map}: {p}"
                );
                assert!(
                    !g.grown_walls(ITEM_HALF_WIDTH)
                        .any(|r| r.contains_strictly(p)),
                    "{map}: {p} in a wall"
                );
                let d = p - g.start;
                let touch = PLAYER_HALF_WIDTH + ITEM_HALF_WIDTH;
                assert!(
                    d.x.abs() >= touch || d.y.abs() >= touch,
                    "{map}: {p} on the start"
                );
                if item.spec.difficulty == Difficulty::Hard {
                    assert!(
                        d.norm() >= 450.0,
                        "{map}: hard target {} from the start",
                        d.norm()
                    );
                }
                for other in &items[i + 1..] {
                    let o = other.pos - p;
                    let apart = 2.0 * ITEM_HALF_WIDTH;
                    assert!(
                        o.x.abs() >= apart || o.y.abs() >= apart,
                        "{map}: items overlap"
                    );
                }
            }
        }
    }
}

#[test]
fn same_seed_and_actions_give_byte_identical_episodes() {
    let play = |seed: u64| {
        let mut env = Env::new(MapName::Maze2N2H, seed);
        let mut rng = seeded_rng(99, 0);
        let mut trace = Vec::new();
        for episode in 0..3 {
            env.reset(episode % 4);
            trace.extend(
                env.items()
                    .iter()
                    .flat_map(|i| [i.pos.x.to_le_bytes(), i.pos.y.to_le_bytes()])
                    .flatten(),
            );
            trace.extend_from_slice(env.observation());
            loop {
                let r = env.step(Action::ALL[uniform_index(&mut rng, 3)]);
                trace.extend_from_slice(env.observation());
                trace.extend_from_slice(&r.reward.to_le_bytes());
                if r.done() {
                    break;
                }
            }
        }
        trace
    };
    let a = play(42);
    // Compared as booleans: a failure should not print megabytes of pixels.
    assert!(a == play(42), "same seed, different episodes");
    assert!(a != play(43), "different seeds, same episodes");
}

fn pixel(env: &Env, plane: usize, row: usize, col: usize) -> u8 {
    env.observation()[plane * PLANE_BYTES + row * OBS_WIDTH + col]
}

fn greenish(env: &Env, row: usize, col: usize) -> bool {
    let (r, g, b) = (
        pixel(env, 0, row, col) as i32,
        pixel(env, 1, row, col) as i32,
        pixel(env, 2, row, col) as i32,
    );
    g > r + 25 && g > b + 25
}

/// The green armor 150 units straight ahead shows in the centre columns in its class colour,
/// nearer (in the depth plane) than the wall behind it, and nowhere near the image's sides.
#[test]
fn a_target_straight_ahead_is_centred_in_its_colour_and_nearer_than_the_wall() {
    let mut env = unfrozen(MapName::Studio, 1);
    arrange(
        &mut env,
        &[
            (100.0, 100.0),
            (570.0, 420.0),
            (100.0, 700.0),
            (100.0, 420.0),
        ],
        EAST,
    );
    let rows_with_green: Vec<usize> = (0..42)
        .filter(|&row| greenish(&env, row, 20) && greenish(&env, row, 21))
        .collect();
    assert!(
        !rows_with_green.is_empty(),
        "armor not in the centre columns"
    );
    // A row in the middle of the sprite, fully covered (edge rows blend with the wall).
    let row = rows_with_green[rows_with_green.len() / 2];
    // Depth levels are 6 map units: the armor is 150 away (25), the wall behind 396 (66).
    let armor_depth = pixel(&env, 3, row, 20);
    let wall_depth = pixel(&env, 3, 21, 20);
    assert!(
        armor_depth < wall_depth,
        "armor depth {armor_depth} vs wall {wall_depth}"
    );
    assert!((24..=26).contains(&armor_depth), "{armor_depth}");
    for col in (0..12).chain(30..42) {
        assert!(
            !(0..42).any(|row| greenish(&env, row, col)),
            "green at column {col}"
        );
    }
}

/// 350 units away the armor is under two pixels wide, yet area coverage still tints the
/// centre pixels green.
#[test]
fn a_distant_target_still_shows_up() {
    let mut env = unfrozen(MapName::Studio, 1);
    arrange(
        &mut env,
        &[
            (100.0, 100.0),
            (770.0, 420.0),
            (100.0, 700.0),
            (100.0, 420.0),
        ],
        EAST,
    );
    assert!((0..42).any(|row| greenish(&env, row, 20) || greenish(&env, row, 21)));
}

/// After a reset all four frames of the stack are the same frame.
#[test]
fn a_reset_repeats_the_first_frame_four_times() {
    let mut env = Env::new(MapName::Studio2N2H, 8);
    env.reset(2);
    let obs = env.observation();
    let first = &obs[..FRAME_BYTES];
    assert!(obs.chunks_exact(FRAME_BYTES).all(|f| f == first));
    env.step(Action::TurnLeft);
    env.step(Action::TurnLeft);
    let obs = env.observation();
    assert_ne!(
        &obs[..FRAME_BYTES],
        &obs[3 * FRAME_BYTES..],
        "frames of a turn differ"
    );
}

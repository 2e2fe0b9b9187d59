//! One short real ViZDoom game, where a venv with the `vizdoom` package exists (made by
//! `deploy/vizdoom.sh setup` at `<repo>/.vizdoom/venv`, or named by `LSA_VIZDOOM_VENV`);
//! without one each test says so on one line and passes.
//!
//! The exported map loads, the layout's commands place the targets where `sim` drew them, and
//! the player moves, turns and slides along walls in ViZDoom as in `sim` (its motion is Doom's,
//! measured and read from the engine's source). Doom thrusts along its heading truncated to its
//! 8192-entry sine table (360°/8192 = 0.044°) and `sim` along the exact heading, so positions
//! part by up to 7.7·10⁻⁴ of the path walked.

use std::path::{Path, PathBuf};

use proto::{Action, MapName};
use vizdoom::env::{Setup, VizdoomEnv};

fn setup(test: &str) -> Option<Setup> {
    let venv = std::env::var_os("LSA_VIZDOOM_VENV")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../.vizdoom/venv"));
    if !venv.join("bin/python").is_file() {
        println!("{test}: skipped, no ViZDoom venv at {}", venv.display());
        return None;
    }
    let dir = std::env::temp_dir().join(format!("lsa-real-vizdoom-{}-{test}", std::process::id()));
    Some(Setup::new(&venv, &dir).unwrap())
}

#[test]
fn the_player_moves_and_turns_as_in_the_simulator() {
    let Some(setup) = setup("motion") else { return };
    let map = MapName::Studio2N2H;
    let mut doom = VizdoomEnv::new(&setup, map, 3, "motion").unwrap();
    let mut ours = sim::Env::new(map, 3);
    ours.set_rendering(false);
    let (f, l, r) = (Action::MoveForward, Action::TurnLeft, Action::TurnRight);
    // The second episode turns from its first step on, through the 7 still tics, after which
    // both engines turn fast at once.
    let episodes = [
        vec![f, f, f, l, l, l, l, f, f, f, r, r, r, r, r, r, f, f],
        vec![l, l, l, f, f, f, r, r, f, f, l, f, f],
    ];
    for (instruction, actions) in episodes.into_iter().enumerate() {
        doom.reset(instruction).unwrap();
        ours.reset(instruction);
        for (a, b) in doom.items().iter().zip(ours.items()) {
            assert_eq!((a.pos, a.spec), (b.pos, b.spec), "the same layout");
        }
        let mut path = 0.0;
        for (step, action) in actions.into_iter().enumerate() {
            let before = ours.position();
            let (a, b) = (doom.step(action).unwrap(), ours.step(action));
            let (p, q) = (doom.position(), ours.position());
            path += (q - before).norm();
            assert!(
                (p - q).norm() < 0.01 + 7.7e-4 * path,
                "step {step}: ViZDoom at ({:.3}, {:.3}), sim at ({:.3}, {:.3})",
                p.x,
                p.y,
                q.x,
                q.y
            );
            let heading = sim::bam_to_degrees(ours.heading());
            let diff = (doom.heading_degrees() - heading + 540.0).rem_euclid(360.0) - 180.0;
            assert!(
                diff.abs() < 0.01,
                "step {step}: {} against {heading}",
                doom.heading_degrees()
            );
            assert_eq!(a, b, "step {step}: the same reward and outcome");
            if a.done() {
                break;
            }
        }
    }
    // The third runs from the start's heading into the bottom wall (y = 48) and slides west
    // along it. Both engines stop the box 1/32 of the thrust into the wall short of it, and
    // take the same speed from the slide, so each step moves alike: to 7.4·10⁻⁴ of its length
    // in the open, as above, and to 0.4 % along the wall, where only the thrust's x part moves
    // the player and Doom's truncated heading changes that part by tan(79.19°)·7.7·10⁻⁴.
    // (Before `sim` slid as Doom does, its steps along this wall were 12.1–12.5 units against
    // ViZDoom's 4.5–9.2.)
    doom.reseed(1, 0);
    ours.reseed(1, 0);
    doom.reset(0).unwrap();
    ours.reset(0);
    // Below this y the box is against the wall: it settles 1/32 of the thrust's y part short.
    let against_wall = 48.0 + sim::PLAYER_HALF_WIDTH + sim::RUN_THRUST / 32.0;
    let (mut p, mut q) = (doom.position(), ours.position());
    let mut slid = 0;
    for step in 0..19 {
        let (a, b) = (doom.step(f).unwrap(), ours.step(f));
        let (moved_doom, moved_ours) = (doom.position() - p, ours.position() - q);
        (p, q) = (doom.position(), ours.position());
        assert!(
            (moved_doom - moved_ours).norm() < 0.01 + 0.005 * moved_ours.norm(),
            "step {step}: ViZDoom moved ({:.3}, {:.3}), sim ({:.3}, {:.3})",
            moved_doom.x,
            moved_doom.y,
            moved_ours.x,
            moved_ours.y
        );
        assert_eq!(a, b, "step {step}: the same reward and outcome");
        if q.y < against_wall {
            assert!(
                (p.y - q.y).abs() < 1e-3,
                "step {step}: ViZDoom at y {}, sim {}",
                p.y,
                q.y
            );
            slid += 1;
        }
        if a.done() {
            break;
        }
    }
    assert!(slid >= 8, "slid along the wall for {slid} steps only");
    // Once the game has ended, its settings file is beside the scenario, not where the test
    // was started.
    drop(doom);
    assert!(setup.dir.join("_vizdoom.ini").is_file());
    assert!(!Path::new("_vizdoom.ini").exists());
}

#[test]
fn blind_tics_move_the_player_exactly_as_looking_ones() {
    let Some(setup) = setup("blind") else { return };
    let map = MapName::Studio2N2H;
    let mut seen = VizdoomEnv::new(&setup, map, 4, "seen").unwrap();
    let mut blind = VizdoomEnv::new(&setup, map, 4, "blind").unwrap();
    blind.set_looking(false);
    // Blind tics read the pose with `get_game_variable` instead of the state's copy: the same
    // doubles, step by step, over three episodes of a fixed mix of actions.
    let actions = [
        Action::MoveForward,
        Action::TurnLeft,
        Action::MoveForward,
        Action::TurnRight,
    ];
    for instruction in 0..3 {
        seen.reset(instruction).unwrap();
        blind.reset(instruction).unwrap();
        let (seen_first, blind_first) = (seen.observation().to_vec(), blind.observation().to_vec());
        for step in 0..40 {
            let action = actions[(step * 7 + instruction) % actions.len()];
            let (a, b) = (seen.step(action).unwrap(), blind.step(action).unwrap());
            assert_eq!(
                (seen.position(), seen.heading_degrees(), seen.frame().tic),
                (blind.position(), blind.heading_degrees(), blind.frame().tic),
                "episode {instruction}, step {step}"
            );
            assert_eq!(a, b, "episode {instruction}, step {step}");
            if a.done() {
                break;
            }
        }
        // The looking game's stack moved on from the reset's frame; the blind one's did not.
        assert!(seen.observation() != &seen_first[..]);
        assert!(blind.observation() == &blind_first[..]);
    }
}

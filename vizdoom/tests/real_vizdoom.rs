//! One short real ViZDoom game, where a venv with the `vizdoom` package exists (made by
//! `deploy/vizdoom.sh setup` at `<repo>/.vizdoom/venv`, or named by `LSA_VIZDOOM_VENV`);
//! without one each test says so on one line and passes.
//!
//! The exported map loads, the layout's commands place the targets where `sim` drew them, and
//! the player moves and turns in ViZDoom as in `sim` (its motion is Doom's, measured). Doom
//! thrusts along its heading truncated to its 8192-entry sine table (360°/8192 = 0.044°) and
//! `sim` along the exact heading, so positions part by up to 7.7·10⁻⁴ of the path walked.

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
    // Once the game has ended, its settings file is beside the scenario, not where the test
    // was started.
    drop(doom);
    assert!(setup.dir.join("_vizdoom.ini").is_file());
    assert!(!Path::new("_vizdoom.ini").exists());
}

//! The env process's protocol against a fake env process (`fake_env.py`, Python without
//! ViZDoom): hello, resets, tics, frames, touches by our rule, and every way it can fail.

use std::path::{Path, PathBuf};

use proto::rollout::Outcome;
use proto::{Action, FRAME_BYTES, MapName, PLANE_BYTES};
use vizdoom::env::{Setup, SetupError, VizdoomEnv};
use vizdoom::process::EnvProcess;
use vizdoom::scenario::Scenario;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lsa-vizdoom-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn fake(
    dir: &Path,
    mode: &str,
    map: MapName,
) -> Result<EnvProcess, vizdoom::process::ProcessError> {
    let cfg = Scenario::new(map).write(dir).unwrap().cfg;
    // The mode reaches the fake through its environment, set by a two-line shim.
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fake_env.py");
    let python = PathBuf::from("python3");
    let shim = dir.join(format!("fake-{mode}.sh"));
    if !shim.exists() {
        std::fs::write(
            &shim,
            format!(
                "#!/bin/sh\nFAKE_MODE={mode} exec {} \"$@\"\n",
                python.display()
            ),
        )
        .unwrap();
        make_executable(&shim);
    }
    // A child forked by another test's thread while the shim was open for writing holds it
    // open until that child execs, and exec refuses a file open for writing: try again then.
    for _ in 0..100 {
        match EnvProcess::spawn(&shim, &script, &cfg, &dir.join(format!("{mode}.stderr"))) {
            Err(vizdoom::process::ProcessError::Spawn { source, .. })
                if source.kind() == std::io::ErrorKind::ExecutableFileBusy =>
            {
                std::thread::sleep(std::time::Duration::from_millis(10));
            }
            other => return other,
        }
    }
    panic!("{} stayed busy for a second", shim.display());
}

fn make_executable(path: &Path) {
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o755)).unwrap();
}

/// The tic, as the fake writes it into every RGB byte, of each of the stack's 4 frames.
fn tics_in(observation: &[u8]) -> Vec<u8> {
    observation
        .chunks_exact(FRAME_BYTES)
        .map(|f| f[0])
        .collect()
}

#[test]
fn an_episode_walks_to_its_first_target_and_touches_it_by_our_rule() {
    let dir = scratch("walk");
    let map = MapName::Studio2N2H;
    let process = fake(&dir, "ok", map).unwrap();
    let mut env = VizdoomEnv::with_process(Scenario::new(map), process, 5);
    env.reset(0).unwrap();
    // The reset's frame is tic 1, in every slot; depth is 255 − tic.
    assert_eq!(tics_in(env.observation()), [1, 1, 1, 1]);
    assert_eq!(env.observation()[3 * PLANE_BYTES], 254);
    let target = env.items()[0].pos;
    // Worked apart from the env: the fake walks 10 units a tic from (420, 420) straight at
    // target 0; the boxes (16 + 20) overlap at the first tic t where both |dx|, |dy| < 36.
    let (dx, dy) = (target.x - 420.0, target.y - 420.0);
    let d = dx.hypot(dy);
    let touch_tic = (1usize..)
        .find(|&t| {
            let s = (10.0 * t as f64).min(d) / d;
            (dx * (1.0 - s)).abs() < 36.0 && (dy * (1.0 - s)).abs() < 36.0
        })
        .unwrap();
    // Step 1 plays tics 2-4 of the episode's clock (moves 1-3), every later step 4.
    let touch_step = if touch_tic <= 3 {
        1
    } else {
        1 + (touch_tic - 3).div_ceil(4)
    };
    assert!(
        touch_step <= map.max_steps(),
        "seed 5's target 0 is within reach"
    );
    let mut steps = 0;
    let mut last = None;
    while last.is_none() {
        let result = env.step(Action::MoveForward).unwrap();
        steps += 1;
        if steps == 1 {
            assert_eq!(tics_in(env.observation()), [1, 2, 3, 4]);
        } else if result.outcome.is_none() {
            let first = 4 * steps as u8 - 3;
            assert_eq!(
                tics_in(env.observation()),
                [first, first + 1, first + 2, first + 3]
            );
        }
        last = result.outcome.map(|o| (o, result.reward));
    }
    let (outcome, reward) = last.unwrap();
    assert_eq!((outcome, steps), (Outcome::Success, touch_step));
    assert!((reward - (10.0 - 0.01)).abs() < 1e-6);
    // The stack ends with the touching tic's frame, repeated.
    let frames = tics_in(env.observation());
    assert!(frames.windows(2).all(|w| w[0] <= w[1]));
}

#[test]
fn a_blind_episode_moves_and_ends_as_a_looking_one_and_keeps_the_first_frame() {
    let dir = scratch("blind");
    let map = MapName::Studio2N2H;
    let play = |looking: bool| {
        let process = fake(&dir, "ok", map).unwrap();
        let mut env = VizdoomEnv::with_process(Scenario::new(map), process, 5);
        env.set_looking(looking);
        env.reset(0).unwrap();
        let mut poses = Vec::new();
        loop {
            let result = env.step(Action::MoveForward).unwrap();
            poses.push((env.position(), env.frame().tic));
            if let Some(outcome) = result.outcome {
                return (poses, outcome, result.reward, tics_in(env.observation()));
            }
        }
    };
    let (seen, seen_outcome, seen_reward, _) = play(true);
    let (blind, blind_outcome, blind_reward, stack) = play(false);
    assert_eq!(blind, seen);
    assert_eq!((blind_outcome, blind_reward), (seen_outcome, seen_reward));
    // No frame came after the reset's (tic 1): the stack still holds it in every slot.
    assert_eq!(stack, [1, 1, 1, 1]);
}

#[test]
fn a_bad_hello_a_dead_process_and_a_short_engine_are_one_line_each() {
    let dir = scratch("bad");
    let map = MapName::Studio;
    let err = fake(&dir, "bad-version", map).err().unwrap();
    assert_eq!(
        err.to_string(),
        "the ViZDoom env process speaks protocol version 99, this actor 2"
    );

    let process = fake(&dir, "die-at-tic-3", map).unwrap();
    let mut env = VizdoomEnv::with_process(Scenario::new(map), process, 1);
    env.reset(0).unwrap();
    let err = env.step(Action::TurnLeft).err().unwrap();
    assert_eq!(
        err.to_string(),
        "the ViZDoom env process ended instead of replying: fake env: dying as asked"
    );

    // Looking, then blind: blind, the engine's end is the pose's 29 bytes alone, so the next
    // reset reads its own reply (tic 1's frame), not the rest of a frame.
    let process = fake(&dir, "stop-at-tic-2", map).unwrap();
    let mut env = VizdoomEnv::with_process(Scenario::new(map), process, 1);
    for looking in [true, false] {
        env.set_looking(looking);
        env.reset(0).unwrap();
        let err = env.step(Action::TurnLeft).err().unwrap();
        assert!(
            err.to_string()
                .contains("ended the episode itself after 1 steps"),
            "{err}"
        );
    }
    env.reset(0).unwrap();
    assert_eq!(tics_in(env.observation()), [1, 1, 1, 1]);
}

#[test]
fn a_missing_venv_or_interpreter_is_named() {
    let dir = scratch("venv");
    let err = Setup::new(&dir.join("no-such-venv"), &dir).err().unwrap();
    assert!(matches!(err, SetupError::NoVenv(_)));
    assert!(
        err.to_string().starts_with("no ViZDoom venv: ")
            && err.to_string().contains("deploy/vizdoom.sh setup"),
        "{err}"
    );
    let cfg = Scenario::new(MapName::Studio).write(&dir).unwrap().cfg;
    let err = EnvProcess::spawn(
        Path::new("/no/such/python"),
        Path::new("x.py"),
        &cfg,
        &dir.join("e"),
    )
    .err()
    .unwrap();
    assert!(
        err.to_string()
            .starts_with("cannot start the ViZDoom env process `/no/such/python`: "),
        "{err}"
    );
}

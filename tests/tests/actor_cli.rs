//! The `actor` binary as a user meets it: its commands, their output, and its errors.

use serde_json::Value;
use tests::{Scratch, assert_one_line_error, run};

fn stdout(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn stderr(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn random_prints_one_json_object_with_the_promised_fields() {
    let out = run(
        "actor",
        &[
            "random",
            "--map",
            "studio",
            "--episodes",
            "2000",
            "--seed",
            "3",
            "--json",
        ],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let json: Value = serde_json::from_str(stdout(&out).trim()).expect("one JSON object");
    assert_eq!(json["map"], "studio");
    assert_eq!(json["episodes"], 2000);
    let targets = json["targets"].as_array().unwrap();
    let names: Vec<&str> = targets
        .iter()
        .map(|t| t["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["Card", "Armor", "Skull", "Bonus"]);
    let (mut episodes, mut successes) = (0, 0);
    for t in targets {
        assert_eq!(t["difficulty"], "normal");
        let (n, k) = (
            t["episodes"].as_u64().unwrap(),
            t["successes"].as_u64().unwrap(),
        );
        let rate = t["success_rate"].as_f64().unwrap();
        assert!((rate - k as f64 / n as f64).abs() < 1e-12);
        let ci = t["ci95"].as_array().unwrap();
        let (lo, hi) = (ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap());
        assert!(lo <= rate && rate <= hi && lo >= 0.0 && hi <= 1.0);
        episodes += n;
        successes += k;
    }
    assert_eq!(episodes, 2000);
    assert!(
        (json["overall_success_rate"].as_f64().unwrap() - successes as f64 / 2000.0).abs() < 1e-12
    );
    let steps = json["mean_episode_steps"].as_f64().unwrap();
    assert!(steps > 1.0 && steps <= 25.0, "{steps}");
}

#[test]
fn random_gives_the_same_answer_on_any_number_of_threads() {
    let args = |threads: &'static str| {
        [
            "random",
            "--map",
            "studio-3n3h",
            "--episodes",
            "3000",
            "--threads",
            threads,
            "--json",
        ]
    };
    let one = run("actor", &args("1"));
    let two = run("actor", &args("2"));
    assert!(one.status.success() && two.status.success());
    assert_eq!(stdout(&one), stdout(&two));
}

#[test]
fn random_prints_a_table_by_default() {
    let out = run(
        "actor",
        &["random", "--map", "studio-2n2h", "--episodes", "500"],
    );
    assert!(out.status.success());
    let text = stdout(&out);
    for word in [
        "Card",
        "Armor",
        "Skull",
        "Bonus",
        "hard",
        "95% CI",
        "mean episode length",
    ] {
        assert!(text.contains(word), "{word} missing from\n{text}");
    }
}

/// A run directory with a checkpoint of 40 updates (a fresh seeded network) and a storage
/// snapshot holding 3 goal states of Card and 2 of Skull.
fn evaluable_run(dir: &std::path::Path) {
    use candle_core::Device;
    use learner::{checkpoint, optim::AmsGradConfig};
    use model::{ModelConfig, Policy, SeededInit};
    use storage_daemon::{config::DaemonConfig, state::State, storage::Entry};
    let map = proto::MapName::Studio2N2H;
    let policy = Policy::new(
        &ModelConfig::paper(4),
        SeededInit::var_builder(5, &Device::Cpu),
    )
    .unwrap();
    let trainer = learner::train::Trainer::new(policy, AmsGradConfig::default());
    let path = proto::run_files::checkpoint_path(dir, 40);
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    let counters = checkpoint::Counters {
        updates: 40,
        episodes: 40,
        weights_version: 40,
    };
    checkpoint::save(&path, &trainer, &counters, map.as_str()).unwrap();
    let mut state = State::new(DaemonConfig::new(map, "lsa").unwrap());
    for (i, label) in [0, 0, 2, 0, 2].into_iter().enumerate() {
        let entry = Entry {
            label,
            actor_id: 0,
            episode_id: i as u64,
            arrival_update: 0,
        };
        let stack = vec![40 * i as u8; proto::STACK_BYTES];
        state.add_goal(entry, &stack).unwrap();
    }
    storage_daemon::snapshot::write(&state, dir).unwrap();
}

#[test]
fn eval_scores_a_checkpoint_as_json_and_films_its_episodes() {
    let scratch = Scratch::new("eval");
    let dir = scratch.path().join("run");
    evaluable_run(&dir);
    let d = dir.to_str().unwrap();
    let out = run(
        "actor",
        &["eval", "--run-dir", d, "--episodes", "40", "--json"],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let j: Value = serde_json::from_str(stdout(&out).trim()).expect("one JSON object");
    assert_eq!(j["map"], "studio-2n2h");
    assert_eq!(
        (j["updates"].as_u64(), j["episodes"].as_u64()),
        (Some(40), Some(40))
    );
    let targets = j["targets"].as_array().unwrap();
    let names: Vec<&str> = targets
        .iter()
        .map(|t| t["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["Card", "Armor", "Skull", "Bonus"]);
    let kinds: Vec<&str> = targets
        .iter()
        .map(|t| t["difficulty"].as_str().unwrap())
        .collect();
    assert_eq!(kinds, ["normal", "normal", "hard", "hard"]);
    let (mut episodes, mut successes) = (0, 0);
    for t in targets {
        let (n, k) = (
            t["episodes"].as_u64().unwrap(),
            t["successes"].as_u64().unwrap(),
        );
        let rate = t["success_rate"].as_f64().unwrap();
        let ci = t["ci95"].as_array().unwrap();
        let (lo, hi) = (ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap());
        assert!(n == 0 || (rate - k as f64 / n as f64).abs() < 1e-12, "{t}");
        assert!(lo <= rate && rate <= hi && hi <= 1.0, "{t}");
        episodes += n;
        successes += k;
    }
    assert_eq!(episodes, 40);
    let overall = j["overall_success_rate"].as_f64().unwrap();
    assert!((overall - successes as f64 / 40.0).abs() < 1e-12);
    // Card and Skull have goal states in the snapshot, Armor and Bonus none.
    let valued: Vec<bool> = targets
        .iter()
        .map(|t| t["goal_state_value"].as_f64().is_some())
        .collect();
    assert_eq!(valued, [true, false, true, false]);

    let films = scratch.path().join("films");
    let out = run(
        "actor",
        &[
            "eval",
            "--run-dir",
            d,
            "--video",
            films.to_str().unwrap(),
            "--episodes",
            "3",
            "--json",
        ],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let listed: Value = serde_json::from_str(stdout(&out).trim()).unwrap();
    let listed = listed.as_array().unwrap();
    assert_eq!(listed.len(), 3);
    assert_eq!(std::fs::read_dir(&films).unwrap().count(), 3);
    for v in listed {
        let path = v["path"].as_str().unwrap();
        assert!(path.ends_with(".gif"), "{v}");
        let gif = image::open(path).unwrap_or_else(|e| panic!("{path}: {e}"));
        assert_eq!((gif.width(), gif.height()), (528, 312), "{path}");
        assert!(v["steps"].as_u64().unwrap() >= 1);
    }

    // A missing checkpoint and a video of --all are one line each, naming the problem.
    let out = run(
        "actor",
        &[
            "eval",
            "--run-dir",
            d,
            "--checkpoint",
            "/no/such.safetensors",
        ],
    );
    assert_one_line_error(&out, 1, "no checkpoint /no/such.safetensors", "missing");
    let out = run("actor", &["eval", "--run-dir", d, "--all", "--video", "x"]);
    assert_one_line_error(&out, 2, "--video", "--all with --video");
}

/// The per-target episode counts of an eval's JSON: the instructions it drew.
fn episodes_per_target(j: &Value) -> Vec<u64> {
    j["targets"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["episodes"].as_u64().unwrap())
        .collect()
}

#[test]
fn eval_in_vizdoom_plays_the_built_in_evaluations_episodes_or_says_what_is_missing() {
    let scratch = Scratch::new("eval-vizdoom");
    let dir = scratch.path().join("run");
    evaluable_run(&dir);
    let d = dir.to_str().unwrap();
    let out = run(
        "actor",
        &[
            "eval",
            "--run-dir",
            d,
            "--env",
            "vizdoom",
            "--vizdoom-venv",
            "/no/venv",
        ],
    );
    assert_one_line_error(
        &out,
        1,
        "no ViZDoom venv: /no/venv/bin/python does not exist",
        "no venv",
    );
    // A run's eval.csv is of the engine it trains in: this one trained in the simulator.
    for keep in ["--record", "--all"] {
        let out = run("actor", &["eval", "--run-dir", d, "--env", "vizdoom", keep]);
        assert_one_line_error(
            &out,
            1,
            "trains in builtin: its eval.csv holds evaluations in that engine only (add --env \
             builtin, or leave out --record and --all to score in vizdoom alone)",
            keep,
        );
    }
    let video = ["eval", "--run-dir", d, "--env", "vizdoom", "--video", d];
    assert_one_line_error(&run("actor", &video), 2, "--video", "--video in ViZDoom");

    let venv = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../.vizdoom/venv");
    if !venv.join("bin/python").is_file() {
        println!(
            "the ViZDoom half: skipped, no venv at {} (deploy/vizdoom.sh setup)",
            venv.display()
        );
        return;
    }
    let games = scratch.path().join("games");
    let args = [
        "eval",
        "--run-dir",
        d,
        "--episodes",
        "12",
        "--seed",
        "4",
        "--json",
    ];
    let ours = run("actor", &args);
    assert!(ours.status.success(), "{}", stderr(&ours));
    let mut in_vizdoom = args.to_vec();
    let (v, g) = (venv.to_str().unwrap(), games.to_str().unwrap());
    in_vizdoom.extend(["--env", "vizdoom", "--vizdoom-venv", v, "--vizdoom-dir", g]);
    let doom = run("actor", &in_vizdoom);
    assert!(doom.status.success(), "{}", stderr(&doom));
    let (ours, doom): (Value, Value) = (
        serde_json::from_str(stdout(&ours).trim()).unwrap(),
        serde_json::from_str(stdout(&doom).trim()).unwrap(),
    );
    // The same 12 episodes: the same instructions, so the same count per target.
    assert_eq!(doom["episodes"].as_u64(), Some(12));
    assert_eq!(episodes_per_target(&doom), episodes_per_target(&ours));
    // Two games (the default), each with its scenario's files and its own stderr.
    for file in [
        "studio-2n2h.wad",
        "studio-2n2h.cfg",
        "lsa_env.py",
        "eval-0.stderr",
        "eval-1.stderr",
    ] {
        assert!(games.join(file).is_file(), "{file}");
    }

    // The same episode rendered in both engines, one row per shown step.
    let pictures = scratch.path().join("pictures");
    let out = run(
        "actor",
        &[
            "render",
            "--seed",
            "3",
            "--env",
            "vizdoom",
            "--vizdoom-venv",
            v,
            "--vizdoom-dir",
            g,
            "--out",
            pictures.to_str().unwrap(),
        ],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let engines = image::open(pictures.join("engines.png")).unwrap();
    // 110 + 480 + 2 · (336 + 6) + 6 wide; a 36-pixel strip and rows of 360 + 6.
    assert_eq!(engines.width(), 1280);
    assert_eq!((engines.height() - 36) % 366, 0);
}

#[test]
fn export_vizdoom_writes_a_wad_and_a_cfg_per_map() {
    let scratch = Scratch::new("export-vizdoom");
    let out_dir = scratch.path().join("maps");
    let out = run(
        "actor",
        &[
            "export-vizdoom",
            "--map",
            "maze-2n2h",
            "--map",
            "tiny-2n",
            "--out",
            out_dir.to_str().unwrap(),
        ],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let mut files: Vec<String> = std::fs::read_dir(&out_dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    files.sort();
    assert_eq!(
        files,
        [
            "maze-2n2h.cfg",
            "maze-2n2h.wad",
            "tiny-2n.cfg",
            "tiny-2n.wad"
        ]
    );
    let wad = std::fs::read(out_dir.join("tiny-2n.wad")).unwrap();
    assert_eq!(&wad[..4], b"PWAD");
    let cfg = std::fs::read_to_string(out_dir.join("tiny-2n.cfg")).unwrap();
    assert!(cfg.contains("doom_scenario_path = tiny-2n.wad"), "{cfg}");
    let out = run(
        "actor",
        &["export-vizdoom", "--map", "studio-9n", "--out", "x"],
    );
    assert_one_line_error(&out, 2, "studio-9n", "an unknown map");
}

#[test]
fn render_writes_the_observation_depth_and_top_down_pngs() {
    let dir = Scratch::new("render");
    let out = run(
        "actor",
        &[
            "render",
            "--map",
            "maze-2n2h",
            "--seed",
            "4",
            "--out",
            dir.path().to_str().unwrap(),
        ],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    for (name, width, height) in [
        ("observation.png", 1362, 336),
        ("depth.png", 1362, 336),
        ("top_down.png", 640, 640),
    ] {
        let img = image::open(dir.path().join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!((img.width(), img.height()), (width, height), "{name}");
    }
}

#[test]
fn bench_reports_rates_as_json() {
    let out = run(
        "actor",
        &[
            "bench",
            "--map",
            "studio-2n2h",
            "--seconds",
            "0.2",
            "--json",
        ],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let json: Value = serde_json::from_str(stdout(&out).trim()).unwrap();
    assert_eq!(json["map"], "studio-2n2h");
    assert_eq!(json["threads"], 1);
    let (steps, frames) = (
        json["steps_per_sec"].as_f64().unwrap(),
        json["frames_per_sec"].as_f64().unwrap(),
    );
    // Each step renders 4 frames (fewer only on the step a touch ends); resets render one.
    assert!(
        steps > 0.0 && frames > 3.0 * steps && frames < 5.0 * steps,
        "{steps} {frames}"
    );
}

/// Bad input: a one-line error that names the problem, exit code 2, nothing on stdout.
#[test]
fn bad_arguments_give_a_one_line_error_naming_the_problem() {
    for (args, needle) in [
        (vec!["random", "--map", "nowhere"], "unknown map `nowhere`"),
        (vec!["random", "--episodes", "0"], "--episodes"),
        (vec!["bench", "--seconds", "-1"], "--seconds"),
        (vec!["render"], "--out"),
        (vec!["random", "--frobnicate"], "--frobnicate"),
        (vec!["fly"], "fly"),
    ] {
        let out = run("actor", &args);
        assert_one_line_error(&out, 2, needle, &format!("{args:?}"));
        assert!(out.stdout.is_empty());
    }
}

#[test]
fn every_command_has_help() {
    for args in [
        vec!["--help"],
        vec!["random", "--help"],
        vec!["render", "--help"],
        vec!["bench", "--help"],
    ] {
        let out = run("actor", &args);
        assert!(out.status.success());
        assert!(stdout(&out).contains("Usage"), "{args:?}");
    }
}

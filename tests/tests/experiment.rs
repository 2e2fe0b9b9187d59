//! `deploy/experiment.sh` on a tiny budget: every file and figure it promises, and a second
//! call that skips the runs already finished.

use std::path::Path;
use std::process::{Command, Stdio};

use tests::{Scratch, binary};

#[test]
fn the_experiment_runner_writes_every_file_it_promises_and_skips_finished_runs() {
    let scratch = Scratch::new("experiment");
    let out = scratch.path().join("exp");
    let bin = binary("actor");
    binary("learner");
    binary("storage-daemon");
    let bin_dir = bin.parent().unwrap().to_str().unwrap().to_string();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/experiment.sh");
    let args = [
        "--out",
        out.to_str().unwrap(),
        "--bin-dir",
        &bin_dir,
        "--methods",
        "gdan lsa",
        "--seeds",
        "1",
        "--updates",
        "60",
        "--parallel",
        "2",
        "--",
        "--actors",
        "2",
        "--warmup",
        "60",
        "--capacity",
        "1000",
        "--checkpoint-every",
        "30",
        "--eval-episodes",
        "10",
        "--snapshot-secs",
        "5",
    ];
    let run = || {
        Command::new("bash")
            .arg(&script)
            .args(args)
            .stdin(Stdio::null())
            .output()
            .unwrap()
    };
    let first = run();
    let text = String::from_utf8_lossy(&first.stdout);
    assert!(
        first.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&first.stderr)
    );
    for method in ["gdan", "lsa"] {
        let dir = out.join(format!("studio-2n2h/{method}-seed1"));
        for f in [
            "eval.csv",
            "finished",
            "learner.csv",
            "storage.csv",
            "plots/eval_success.png",
        ] {
            assert!(dir.join(f).exists(), "{method}: no {f}");
        }
    }
    let summary = out.join("summary/studio-2n2h");
    for f in [
        "summary.json",
        "comparison.png",
        "hard_targets.png",
        "target_card.png",
        "target_bonus.png",
    ] {
        assert!(summary.join(f).exists(), "no summary {f}");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(summary.join("summary.json")).unwrap())
            .unwrap();
    let methods: Vec<&str> = json["methods"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["method"].as_str().unwrap())
        .collect();
    assert_eq!(methods, ["gdan", "lsa"]);
    let results = std::fs::read_to_string(out.join("RESULTS.md")).unwrap();
    assert!(results.contains("| gdan | 1 | 60 |"), "{results}");
    assert!(
        results.contains("](summary/studio-2n2h/comparison.png)"),
        "{results}"
    );
    // The paper's four tables with ours beside them, and how each run was made.
    for n in 1..=4 {
        assert!(results.contains(&format!("### Table {n}:")), "{results}");
    }
    assert!(
        results.contains("| A3C + SupCon (GDAN) | 44.0 ± 1.3 | "),
        "{results}"
    );
    assert!(
        results.contains("## How these numbers were made"),
        "{results}"
    );
    assert!(
        results.contains("| method | Card | Armor | Skull | Bonus |"),
        "{results}"
    );
    assert!(
        results.contains("deploy/run.sh --map studio-2n2h --method lsa --seed 1 --updates 60"),
        "{results}"
    );
    assert!(!results.contains("not recorded"), "{results}");

    let second = run();
    let text = String::from_utf8_lossy(&second.stdout);
    assert!(second.status.success(), "{text}");
    assert_eq!(
        text.matches("finished earlier, skipped").count(),
        2,
        "{text}"
    );
}

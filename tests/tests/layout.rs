//! The house's shape as `cargo metadata` sees it: the process crates are siblings over the
//! libraries (`proto`, `sim`, `model`, `report`); none depends on another, not even for tests.

use std::process::Command;

/// The crates that build a process of a run.
const PROCESSES: [&str; 4] = ["actor", "learner", "storage-daemon", "deploy"];

#[test]
fn no_process_crate_depends_on_another() {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_string());
    let out = Command::new(cargo)
        .args(["metadata", "--format-version", "1", "--no-deps"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run cargo metadata");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let metadata: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let mut seen = 0;
    for package in metadata["packages"].as_array().unwrap() {
        let name = package["name"].as_str().unwrap();
        if !PROCESSES.contains(&name) {
            continue;
        }
        seen += 1;
        for dependency in package["dependencies"].as_array().unwrap() {
            let on = dependency["name"].as_str().unwrap();
            assert!(
                !PROCESSES.contains(&on),
                "{name} depends on {on} ({} dependency)",
                dependency["kind"].as_str().unwrap_or("normal")
            );
        }
    }
    assert_eq!(
        seen,
        PROCESSES.len(),
        "every process crate is in the workspace"
    );
}

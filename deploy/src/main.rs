//! `supervisor`: what `deploy/run.sh` runs after building. Parses the flags, checks them into a
//! configuration (one line and nothing started on a bad one), locks the run directory, writes
//! `run.json`, runs the run and maps how it ended to an exit status.

use std::process::ExitCode;

use clap::Parser;
use deploy::config::{Flags, RunConfig};
use deploy::lock::RunLock;
use deploy::output;
use proto::manifest::{RunManifest, manifest_path};

fn fail(why: &str) -> ExitCode {
    eprintln!("run.sh: {why}");
    ExitCode::from(2)
}

/// `--connect`: only actors and a bridge, joined to the learner host's run.
fn actor_host(flags: &Flags, cores: usize) -> ExitCode {
    let host = match deploy::remote::ActorHost::from_flags(flags, cores, std::process::id()) {
        Ok(h) => h,
        Err(why) => return fail(&why),
    };
    let announce = match host.join() {
        Ok(a) => a,
        Err(e) => return fail(&format!("{e:#}")),
    };
    let stop = match deploy::stop_flag() {
        Ok(s) => s,
        Err(e) => return fail(&format!("{e:#}")),
    };
    if let Err(e) = deploy::claim_shared_memory(&host.prefix) {
        return fail(&format!("{e:#}"));
    }
    match deploy::remote::run(&host, &announce, &stop) {
        Ok(ending) => ExitCode::from(ending.exit_code()),
        Err(e) => {
            eprintln!("run.sh: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn main() -> ExitCode {
    let flags = match Flags::try_parse() {
        Ok(f) => f,
        Err(e) if !e.use_stderr() => {
            print!("{e}");
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            eprintln!("{}", proto::usage::one_line("run.sh", &e.to_string()));
            return ExitCode::from(2);
        }
    };
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    if flags.connect.is_some() {
        return actor_host(&flags, cores);
    }
    let recorded = match (&flags.run_dir, flags.resume) {
        (Some(dir), true) => {
            if !dir.is_dir() {
                return fail(&format!(
                    "cannot resume {}: no such directory",
                    dir.display()
                ));
            }
            match RunManifest::read(dir) {
                Ok(m) => Some(m),
                Err(e) => return fail(&format!("cannot resume {}: {e}", dir.display())),
            }
        }
        (Some(dir), false) if manifest_path(dir).exists() => {
            return fail(&format!(
                "{} already holds a run; continue it with --resume or choose another --run-dir",
                dir.display()
            ));
        }
        _ => None,
    };
    let now = deploy::clock::utc_now().replace(['-', ':'], "");
    let stamp = format!("{}-{}", &now[..8], &now[9..15]);
    let config = match RunConfig::resolve(
        flags,
        recorded.as_ref(),
        cores,
        (std::process::id(), &stamp, &deploy::new_run_id()),
    ) {
        Ok(c) => c,
        Err(why) => return fail(&why),
    };
    // Every check before the run directory is made: a bad value leaves nothing behind.
    if let Err(e) = deploy::preflight(&config) {
        return fail(&format!("{e:#}"));
    }
    // The run's files, directories and shared memory are this user's alone.
    // SAFETY: umask has no preconditions; it only sets this process's file-mode mask.
    unsafe { libc::umask(0o077) };
    if let Err(e) = std::fs::create_dir_all(&config.run_dir) {
        return fail(&format!("cannot create {}: {e}", config.run_dir.display()));
    }
    let _lock = match RunLock::take(&config.run_dir) {
        Ok(l) => l,
        Err(why) => return fail(&why),
    };
    let stop = match deploy::stop_flag() {
        Ok(s) => s,
        Err(e) => return fail(&format!("{e:#}")),
    };
    if let Err(e) = deploy::claim_shared_memory(&config.prefix) {
        return fail(&format!("{e:#}"));
    }
    let manifest = deploy::manifest(&config, recorded.as_ref(), cores);
    if let Err(e) = manifest.write(&config.run_dir) {
        return fail(&e.to_string());
    }
    let part = if config.resume {
        "resumed"
    } else {
        "a fresh run"
    };
    let pid = std::process::id();
    if let Err(e) = output::open_run_log(&config.run_dir, &format!("{part}, supervisor pid {pid}"))
    {
        return fail(&format!(
            "cannot open {}: {e}",
            config.run_dir.join(output::RUN_LOG_FILE).display()
        ));
    }
    let (code, how) = match deploy::run(&config, &stop, cores) {
        Ok(ending) => (
            ExitCode::from(ending.exit_code()),
            ending.describe().to_string(),
        ),
        Err(e) => {
            output::error(&format!("run.sh: {e:#}"));
            (ExitCode::FAILURE, format!("failed: {e:#}"))
        }
    };
    output::close_run_log(&how);
    code
}

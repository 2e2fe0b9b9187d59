//! The dashboard binary: check the run directories and the port, print the URL, serve.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

/// A live page of one or more runs' learning curves, L-SA diagnostics, speed, losses and latest
/// evaluation, on 127.0.0.1.
#[derive(Parser)]
#[command(name = "dashboard.sh", version, about)]
struct Cli {
    /// The run directories to show, side by side.
    run_dirs: Vec<PathBuf>,
    /// The port to listen on (0: any free one).
    #[arg(long, default_value_t = 8340)]
    port: u16,
    /// Take the next free port when this one is busy (the supervisor's way).
    #[arg(long, hide = true)]
    next_free: bool,
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if !e.use_stderr() => {
            print!("{e}");
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            eprintln!("{}", proto::usage::one_line("dashboard.sh", &e.to_string()));
            return ExitCode::from(2);
        }
    };
    let checked = deploy::dashboard::watch(&cli.run_dirs)
        .and_then(|runs| Ok((runs, deploy::dashboard::bind(cli.port, cli.next_free)?)));
    let (runs, listener) = match checked {
        Ok(ok) => ok,
        Err(why) => {
            eprintln!("dashboard.sh: {why}");
            return ExitCode::from(2);
        }
    };
    match listener.local_addr() {
        Ok(addr) => println!("dashboard: http://{addr}/"),
        Err(e) => {
            eprintln!("dashboard.sh: {e}");
            return ExitCode::FAILURE;
        }
    }
    match deploy::dashboard::serve(listener, runs) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("dashboard.sh: {e}");
            ExitCode::FAILURE
        }
    }
}

use std::io::IsTerminal;
use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    // Candle's spin pool off and large buffers kept, as in the learner: the actors' forward
    // passes share the cores with it.
    model::runtime::configure();
    let cli = match actor::cli::Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if !e.use_stderr() => {
            // --help and --version
            print!("{e}");
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            eprintln!("{}", proto::usage::one_line("actor", &e.to_string()));
            return ExitCode::from(2);
        }
    };
    if matches!(cli.command, actor::cli::Command::Run(_))
        && std::env::var_os("RAYON_NUM_THREADS").is_none()
    {
        // SAFETY: no other thread exists yet. An actor's forward pass runs on one core; the
        // cores belong to the run's other actors and to the learner.
        unsafe { std::env::set_var("RAYON_NUM_THREADS", "1") };
    }
    tracing_subscriber::fmt()
        .with_target(false)
        .with_ansi(std::io::stdout().is_terminal())
        .with_writer(std::io::stdout)
        .init();
    match actor::cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("actor: {e:#}");
            if proto::run_files::is_disk_full(e.as_ref()) {
                ExitCode::from(proto::run_files::EXIT_DISK_FULL)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}

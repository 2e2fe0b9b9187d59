//! The learner binary: parse the command line, run, print one line on error.

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use learner::bench::{self, BenchConfig};

/// The L-SA learner.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Measure update and inference speed on 1 and 2 threads, next to a plain matmul.
    Bench {
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
        /// Timed repetitions of each measurement.
        #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..))]
        reps: u32,
        /// Thread counts to measure, each in its own process.
        #[arg(long, value_delimiter = ',', default_value = "1,2")]
        threads: Vec<usize>,
        /// Measure in this process and print its JSON (what each child of `bench` runs).
        #[arg(long, hide = true)]
        child: bool,
    },
}

fn main() -> ExitCode {
    learner::alloc::keep_large_buffers();
    let result = match Cli::parse().command {
        Cmd::Bench {
            reps, child: true, ..
        } => bench::run_child(reps as usize).map(|report| report.to_string()),
        Cmd::Bench {
            json,
            reps,
            threads,
            child: false,
        } => bench::run(&BenchConfig {
            reps: reps as usize,
            threads,
            json,
        }),
    };
    match result {
        Ok(text) => {
            println!("{text}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("learner: {e:#}");
            ExitCode::FAILURE
        }
    }
}

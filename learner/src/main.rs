//! The learner binary: parse the command line, run, print one line on error.

use std::process::ExitCode;

use std::io::IsTerminal;
use std::path::PathBuf;

use clap::{Parser, Subcommand};
use learner::bench::{self, BenchConfig};
use learner::process::{self, LearnerOptions, Stopped};
use model::runtime::DeviceKind;
use proto::MapName;
use proto::gradients::{Gradients, parse_max_grad_norm};
use proto::maps::UnknownMap;

/// The L-SA learner.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Learn in a training run: rollouts in, SupCon batches from the daemon, weights out
    /// (until the budget: exit status 0; or SIGINT or SIGTERM: 130, after a checkpoint).
    Run(RunArgs),
    /// Measure update and inference speed on 1 and 2 threads, next to a plain matmul; or,
    /// with --gradient-workers, the rate of K gradient workers against one.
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
        /// Where the maths runs: `cpu`, or `cuda` (GPU 0, checked against the CPU as well).
        #[arg(long, default_value = "cpu")]
        device: DeviceKind,
        /// Measure the rate of these gradient-worker counts instead (e.g. 1,2,4), each on one
        /// thread per worker, against one worker in the same run.
        #[arg(long, value_delimiter = ',', value_parser = clap::value_parser!(u64).range(1..=64))]
        gradient_workers: Option<Vec<u64>>,
        /// Rounds of the gradient-worker measurement (the counts in turn).
        #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..))]
        rounds: u32,
    },
}

/// `learner run`.
#[derive(clap::Args)]
struct RunArgs {
    /// The run directory: learner.json, learner.csv and checkpoints/ go here.
    #[arg(long)]
    run_dir: PathBuf,
    /// The run's iceoryx2 prefix (shared by all its processes).
    #[arg(long)]
    prefix: String,
    /// The run's id (16 hex digits, from the supervisor): rollouts of another run on this
    /// prefix are refused.
    #[arg(long, default_value = "0", value_parser = proto::usage::parse_run_id)]
    run_id: u64,
    /// The map.
    #[arg(long, default_value = "studio-2n2h")]
    map: String,
    /// The method; `a3c` and `ngu` train without SupCon, every other one with it; `ngu` also
    /// trains NGU's networks and on its intrinsic reward.
    #[arg(long, default_value = "lsa")]
    method: String,
    /// Stop after this many updates (0: until stopped).
    #[arg(long, default_value_t = 0)]
    updates: u64,
    /// Updates between checkpoints.
    #[arg(long, default_value_t = 5_000, value_parser = clap::value_parser!(u64).range(1..))]
    checkpoint_every: u64,
    /// Episodes folded into one optimizer step.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=64))]
    episodes_per_step: u64,
    /// Gradient workers: K episodes' gradients computed side by side, each on the newest
    /// weights when it was taken, applied as one AMSGrad step each in the order taken (A3C's
    /// workers; staleness at most K - 1). With K > 1 each worker computes on one thread
    /// (RAYON_NUM_THREADS is set to 1). `--device cuda` keeps one: the GPU is parallel already.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=64))]
    gradient_workers: u64,
    /// What each step is taken with: `plain` (the default), the episode's gradient; or
    /// `authors`, as the authors' code does: the gradient added to one of 20 running sums
    /// (update n to sum n mod 20, one per worker of theirs), never zeroed, the sum clipped in
    /// place with --max-grad-norm and stepped with.
    #[arg(long, default_value = "plain", value_parser = str::parse::<Gradients>)]
    gradients: Gradients,
    /// Clip each optimizer step's gradient (with `--gradients authors`, the running sum) to
    /// this global norm, or `off`. Default: `off` for plain gradients (with one episode per
    /// step the paper's 10 shrinks successful episodes most, see docs/learning-check), 10 for
    /// the authors'.
    #[arg(long)]
    max_grad_norm: Option<String>,
    /// AMSGrad's epsilon (the authors' code's 1e-3; PyTorch's and SPEC §4's is 1e-8). A
    /// resumed run keeps its checkpoint's.
    #[arg(long, default_value = "1e-3", value_parser = proto::gradients::parse_adam_eps)]
    adam_eps: f64,
    /// Stacks per SupCon batch.
    #[arg(long, default_value_t = 80, value_parser = clap::value_parser!(u64).range(2..=128))]
    supcon_batch: u64,
    /// Seed of the initial network.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Continue from the run directory's newest checkpoint.
    #[arg(long)]
    resume: bool,
    /// Check the options (and the checkpoint to resume from) and exit.
    #[arg(long)]
    check: bool,
    /// Where the training maths runs: `cpu`, or `cuda` (GPU 0; a build from `deploy/cuda.sh build`)
    #[arg(long, default_value = "cpu")]
    device: DeviceKind,
    /// With actor hosts: the actor ids below this are this host's, the others came through
    /// the bridge; the progress line counts both.
    #[arg(long)]
    local_actors: Option<u32>,
}

fn learner_options(args: RunArgs) -> Result<(LearnerOptions, bool), String> {
    let map: MapName = args.map.parse().map_err(|e: UnknownMap| e.to_string())?;
    proto::methods::check_method(&args.method)?;
    proto::ServiceNames::new(&args.prefix).map_err(|e| e.to_string())?;
    let max_grad_norm = parse_max_grad_norm(
        args.max_grad_norm
            .as_deref()
            .unwrap_or(args.gradients.default_max_grad_norm()),
    )?;
    if args.gradient_workers > 1 && args.device != DeviceKind::Cpu {
        return Err(format!(
            "--gradient-workers {} needs --device cpu: on a GPU the learner keeps one worker \
             (the device computes in parallel already)",
            args.gradient_workers
        ));
    }
    Ok((
        LearnerOptions {
            run_dir: args.run_dir,
            prefix: args.prefix,
            run_id: args.run_id,
            map,
            supcon: proto::methods::uses_supcon(&args.method),
            ngu: proto::methods::uses_ngu(&args.method),
            supcon_batch: args.supcon_batch as usize,
            episodes_per_step: args.episodes_per_step as usize,
            gradient_workers: args.gradient_workers as usize,
            gradients: args.gradients,
            max_grad_norm,
            adam_eps: args.adam_eps,
            updates: args.updates,
            checkpoint_every: args.checkpoint_every,
            seed: args.seed,
            resume: args.resume,
            device: args.device,
            local_actors: args.local_actors,
        },
        args.check,
    ))
}

fn run(args: RunArgs) -> ExitCode {
    let (options, check) = match learner_options(args) {
        Ok(o) => o,
        Err(why) => {
            eprintln!("learner: {why}");
            return ExitCode::from(2);
        }
    };
    if options.gradient_workers > 1 {
        // SAFETY: no other thread exists yet (the command line is all that ran).
        unsafe { std::env::set_var("RAYON_NUM_THREADS", "1") };
    }
    tracing_subscriber::fmt()
        .with_target(false)
        .with_ansi(std::io::stdout().is_terminal())
        .with_writer(std::io::stdout)
        .init();
    let outcome = if check {
        process::starting_point(&options, process::Damaged::Leave).map(|_| {
            println!("learner: configuration ok");
            Stopped::Budget
        })
    } else {
        process::run(options)
    };
    match outcome {
        Ok(Stopped::Budget) => ExitCode::SUCCESS,
        Ok(Stopped::Signal) => ExitCode::from(proto::run_files::EXIT_INTERRUPTED),
        Err(e) => {
            eprintln!("learner: {e:#}");
            if proto::run_files::is_disk_full(e.as_ref()) {
                ExitCode::from(proto::run_files::EXIT_DISK_FULL)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}

fn main() -> ExitCode {
    model::runtime::configure();
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if !e.use_stderr() => {
            print!("{e}");
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            eprintln!("{}", proto::usage::one_line("learner", &e.to_string()));
            return ExitCode::from(2);
        }
    };
    let result = match cli.command {
        Cmd::Run(args) => return run(args),
        Cmd::Bench {
            reps,
            gradient_workers: Some(counts),
            child: true,
            ..
        } => match counts.as_slice() {
            [k] => bench::run_workers_child(reps as usize, *k as usize)
                .map(|report| report.to_string()),
            _ => Err(anyhow::anyhow!("a child measures one worker count")),
        },
        Cmd::Bench {
            reps,
            device,
            child: true,
            ..
        } => bench::run_child(reps as usize, device).map(|report| report.to_string()),
        Cmd::Bench {
            json,
            reps,
            threads,
            device,
            gradient_workers,
            rounds,
            child: false,
        } => bench::run(&BenchConfig {
            reps: reps as usize,
            threads,
            json,
            device,
            gradient_workers: gradient_workers
                .map(|counts| counts.into_iter().map(|k| k as usize).collect()),
            rounds: rounds as usize,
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

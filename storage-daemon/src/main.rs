use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use proto::MapName;
use storage_daemon::config::{DaemonConfig, Querying, Sampling};
use storage_daemon::{bench, daemon, inspect};

/// The L-SA storage daemon: owns the goal storage, serves SupCon batches (adaptive sampling)
/// and publishes which instruction to practise (active querying).
#[derive(Parser)]
#[command(name = "storage-daemon", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the daemon of one training run until SIGINT or SIGTERM.
    Run(RunArgs),
    /// Print what a run directory's snapshot holds, without starting the daemon.
    Inspect {
        /// The run directory.
        run_dir: PathBuf,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Remove the shared-memory files a run left behind (only when none of its processes
    /// is alive).
    Cleanup {
        /// The run's iceoryx2 prefix.
        #[arg(long)]
        prefix: String,
    },
    /// Measure ingest, batch round trips and memory against a real daemon (a child process).
    Bench(bench::BenchArgs),
}

#[derive(Args)]
struct RunArgs {
    /// The run directory: configuration, storage.csv and the snapshot go here.
    #[arg(long)]
    run_dir: PathBuf,
    /// The run's iceoryx2 prefix (shared by all its processes).
    #[arg(long)]
    prefix: String,
    /// The map.
    #[arg(long, default_value = "studio-2n2h")]
    map: String,
    /// lsa, gdan, a5c, a3c, or an ablation row: uniform-sampling, a5c-sampling,
    /// adaptive-sampling, a5c-querying, active-querying.
    #[arg(long, default_value = "lsa")]
    method: String,
    /// Override the method's sampling rule: none, random, uniform, a5c, adaptive.
    #[arg(long)]
    sampling: Option<String>,
    /// Override the method's querying rule: random, a5c, active.
    #[arg(long)]
    querying: Option<String>,
    /// Goal states the storage holds.
    #[arg(long, default_value_t = 100_000)]
    capacity: usize,
    /// Goal states stored before learning starts.
    #[arg(long, default_value_t = 1_000)]
    warmup: usize,
    /// Episodes in each target's success-rate window.
    #[arg(long, default_value_t = 100)]
    window: usize,
    /// Share of a SupCon batch for the focused target (adaptive sampling's m).
    #[arg(long, default_value_t = 0.7)]
    m: f64,
    /// Learner updates between focus decisions.
    #[arg(long, default_value_t = 50)]
    focus_interval: u64,
    /// Temperature of active querying, τa.
    #[arg(long, default_value_t = 60.0)]
    tau_a: f64,
    /// Seconds between snapshots.
    #[arg(long, default_value_t = 60.0)]
    snapshot_secs: f64,
    /// Seconds between rows of storage.csv.
    #[arg(long, default_value_t = 10.0)]
    report_secs: f64,
    /// The zstd level goal states are packed at, in memory and in the snapshot.
    #[arg(long, default_value_t = proto::packed::DEFAULT_LEVEL, allow_negative_numbers = true)]
    compression_level: i32,
    /// Seed of the sampler.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The run's id (16 hex digits, from the supervisor): messages of another run on this
    /// prefix are refused.
    #[arg(long, default_value = "0", value_parser = proto::usage::parse_run_id)]
    run_id: u64,
    /// Check the configuration (and the snapshot, if any) and exit.
    #[arg(long)]
    check: bool,
}

impl RunArgs {
    fn config(&self) -> Result<DaemonConfig, String> {
        let map: MapName = self
            .map
            .parse()
            .map_err(|e: proto::maps::UnknownMap| e.to_string())?;
        let mut config = DaemonConfig::new(map, &self.method)?;
        if let Some(s) = &self.sampling {
            config.sampling = s.parse::<Sampling>()?;
            config.method = "custom".into();
        }
        if let Some(q) = &self.querying {
            config.querying = q.parse::<Querying>()?;
            config.method = "custom".into();
        }
        config.capacity = self.capacity;
        config.warmup = self.warmup;
        config.window = self.window;
        config.focus_share = self.m;
        config.focus_interval = self.focus_interval;
        config.tau_a = self.tau_a;
        config.snapshot_secs = self.snapshot_secs;
        config.report_secs = self.report_secs;
        config.compression_level = self.compression_level;
        config.seed = self.seed;
        config.validate()?;
        Ok(config)
    }
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if !e.use_stderr() => {
            print!("{e}");
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            eprintln!(
                "{}",
                proto::usage::one_line("storage-daemon", &e.to_string())
            );
            return ExitCode::from(2);
        }
    };
    tracing_subscriber::fmt()
        .with_target(false)
        .with_ansi(std::io::stdout().is_terminal())
        .with_writer(std::io::stdout)
        .init();
    let outcome = match cli.command {
        Command::Run(args) => match args.config() {
            Err(why) => {
                eprintln!("storage-daemon: {why}");
                return ExitCode::from(2);
            }
            Ok(config) => run(args, config),
        },
        Command::Inspect { run_dir, json } => {
            inspect::render(&run_dir, json).and_then(|text| Ok(proto::usage::print_report(&text)?))
        }
        Command::Cleanup { prefix } => proto::services::remove_stale_files(&prefix)
            .with_context(|| format!("cannot remove the files of run {prefix}"))
            .map(|n| println!("removed {n} shared-memory entries of run {prefix}")),
        Command::Bench(args) => bench::run(args),
    };
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("storage-daemon: {e:#}");
            if proto::run_files::is_disk_full(e.as_ref()) {
                ExitCode::from(proto::run_files::EXIT_DISK_FULL)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}

fn run(args: RunArgs, config: DaemonConfig) -> Result<()> {
    if args.check {
        daemon::open_state(&args.run_dir, &config)?;
        proto::ServiceNames::new(&args.prefix)?;
        println!("storage-daemon: configuration ok");
        return Ok(());
    }
    daemon::run(daemon::Options {
        run_dir: args.run_dir,
        prefix: args.prefix,
        config,
        run_id: args.run_id,
    })
}

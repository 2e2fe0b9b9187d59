//! The `actor` command line: arguments, validated into typed options in one step.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use proto::{Action, FRAME_BYTES, MapName, STACK_BYTES};

use report::summary;

use crate::world::{EnvKind, VizdoomArgs};
use crate::{acting, bench, engines, eval, ipc_bench, picture, random_agent, video};
use sim::{Env, seeded_rng, uniform_index};

/// The L-SA actor and its built-in first-person simulator.
#[derive(Debug, Parser)]
#[command(name = "actor", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The actor's subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Play episodes with a uniformly random agent and print per-target success rates.
    Random(RandomArgs),
    /// Play the same random episodes in the built-in simulator and in ViZDoom, step by step,
    /// and count where and why the two players' paths part.
    CompareEngines(CompareArgs),
    /// Write PNGs of the first observation and a top-down map of one random episode.
    Render(RenderArgs),
    /// Replay one episode with given actions and write its observation stacks as raw bytes.
    Replay(ReplayArgs),
    /// Write maps as ViZDoom scenarios: `<map>.wad` and `<map>.cfg` each, with the same
    /// geometry, targets and time limit as the built-in simulator's.
    ExportVizdoom(ExportVizdoomArgs),
    /// Measure simulator steps and rendered frames per second on one thread.
    Bench(BenchArgs),
    /// Score a checkpoint: greedy episodes with uniformly random instructions, per-target and
    /// overall success with 95 % intervals.
    Eval(EvalArgs),
    /// Measure the process boundary: rollouts over shared memory against a Unix socket with
    /// bincode, and the weights broadcast to many processes.
    BenchIpc(BenchIpcArgs),
    /// Summarise an experiment's runs: mean ± std curves over seeds, final and best success,
    /// SEI against a baseline, comparison figures and a markdown table.
    Summary(SummaryArgs),
    /// Draw a run directory's figures into its plots/ folder and write its TensorBoard
    /// events into tb/ (the supervisor does both during a run and at its end).
    Plot {
        /// The run directory.
        run_dir: PathBuf,
    },
    /// Act in a training run: play episodes with the learner's policy, send rollouts, goal
    /// states and results over iceoryx2 (until SIGINT or SIGTERM).
    Run(ActArgs),
}

/// `actor compare-engines`.
#[derive(Debug, Args)]
pub struct CompareArgs {
    /// Map to play.
    #[arg(long, default_value = "studio-2n2h")]
    pub map: MapName,
    /// Episodes to compare.
    #[arg(long, default_value_t = 1000)]
    pub episodes: u64,
    /// Seed of the episodes (as `actor random`'s).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub vizdoom: VizdoomArgs,
}

/// `actor export-vizdoom`.
#[derive(Debug, Args)]
pub struct ExportVizdoomArgs {
    /// Maps to export (repeat the flag for several; default: all seven).
    #[arg(long)]
    pub map: Vec<MapName>,
    /// Directory to write into (created if missing).
    #[arg(long)]
    pub out: PathBuf,
}

/// `actor eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// The run directory.
    #[arg(long)]
    pub run_dir: PathBuf,
    /// `latest`, or the path of a checkpoint.
    #[arg(long, default_value = "latest")]
    pub checkpoint: String,
    /// Episodes to play (default 500; 8 with --video).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: Option<u64>,
    /// Seed of the evaluation episodes (the same for every checkpoint of a run).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Episodes played side by side through one forward pass (default 50; with --env vizdoom
    /// each is a ViZDoom game of its own, default 2).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=500))]
    pub batch: Option<u64>,
    /// The engine the episodes are played in: the built-in simulator, or ViZDoom on the map
    /// exported (the same layouts, by the same rules); `--record` and `--all` take the engine
    /// the run trains in.
    #[arg(long, value_enum, default_value = "builtin", conflicts_with = "video")]
    pub env: EnvKind,
    #[command(flatten)]
    pub vizdoom: VizdoomArgs,
    /// Append the result to the run's eval.csv.
    #[arg(long)]
    pub record: bool,
    /// Evaluate every checkpoint of the run not yet in eval.csv, appending each.
    #[arg(long, conflicts_with = "checkpoint")]
    pub all: bool,
    /// With --all: keep watching for new checkpoints until SIGINT or SIGTERM.
    #[arg(long, requires = "all")]
    pub watch: bool,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Instead of scoring, write an animated GIF of each of the first episodes into this
    /// directory: what the agent sees beside the map from above, with the instruction, the path
    /// and the outcome.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["all", "record"])]
    pub video: Option<PathBuf>,
}

impl EvalArgs {
    /// Episodes side by side: as given, else 50 (2 ViZDoom games).
    pub fn batch(&self) -> usize {
        self.batch
            .unwrap_or(if self.env == EnvKind::Vizdoom { 2 } else { 50 }) as usize
    }

    /// Episodes to play: as given, else 8 videos or 500 scored episodes.
    pub fn episodes(&self) -> u64 {
        self.episodes
            .unwrap_or(if self.video.is_some() { 8 } else { 500 })
    }
}

/// Greedy episodes of `map` in the engine `args` asks for; ViZDoom's games are made at the
/// first call and kept in `games` for the next.
fn play_greedy_in(
    args: &EvalArgs,
    games: &mut Option<Vec<vizdoom::env::VizdoomEnv>>,
    policy: &model::Policy,
    map: MapName,
) -> Result<eval::Outcomes> {
    let (episodes, seed, batch) = (args.episodes(), args.seed, args.batch());
    match args.env {
        EnvKind::Builtin => eval::play_greedy(policy, map, episodes, seed, batch),
        EnvKind::Vizdoom => {
            let games = match games {
                Some(games) => games,
                None => games.insert(args.vizdoom.games(map, seed, batch, "eval")?),
            };
            eval::play_greedy_watched(policy, map, episodes, seed, games, &mut |_, _, _| {})
        }
    }
}

/// A run's eval.csv holds evaluations in the engine the run trains in, so that its curve is
/// of one engine: `--record` and `--all` in another are refused.
fn check_engine_of_run(args: &EvalArgs) -> Result<()> {
    let trained = proto::manifest::RunManifest::engine_of(&args.run_dir)?;
    let asked = args.env.to_possible_value().expect("a named engine");
    if trained != asked.get_name() {
        anyhow::bail!(
            "{} trains in {trained}: its eval.csv holds evaluations in that engine only \
             (add --env {trained}, or leave out --record and --all to score in {} alone)",
            args.run_dir.display(),
            asked.get_name()
        );
    }
    Ok(())
}

/// `actor bench-ipc`.
#[derive(Debug, Args)]
pub struct BenchIpcArgs {
    /// Seconds each rollout stream is measured.
    #[arg(long, default_value_t = 5.0, value_parser = positive_seconds, allow_negative_numbers = true)]
    pub seconds: f64,
    /// Processes receiving the weights broadcast.
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u64).range(1..=64))]
    pub subscribers: u64,
    /// Broadcasts timed.
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u64).range(1..=10_000))]
    pub rounds: u64,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// What a child process of the benchmark does (set by the benchmark itself).
    #[arg(long, hide = true)]
    pub role: Option<String>,
    /// The benchmark's iceoryx2 prefix (children).
    #[arg(long, hide = true)]
    pub prefix: Option<String>,
    /// The socket path (children).
    #[arg(long, hide = true)]
    pub socket: Option<String>,
}

/// `actor summary`.
#[derive(Debug, Args)]
pub struct SummaryArgs {
    /// Run directories.
    #[arg(required = true)]
    pub runs: Vec<PathBuf>,
    /// The method SEI is measured against.
    #[arg(long, default_value = "gdan")]
    pub baseline: String,
    /// Where the per-map summaries and figures go.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write the markdown to this file.
    #[arg(long)]
    pub markdown: Option<PathBuf>,
}

/// `actor run`.
#[derive(Debug, Args)]
pub struct ActArgs {
    /// The run's iceoryx2 prefix.
    #[arg(long)]
    pub prefix: String,
    /// Map to play.
    #[arg(long, default_value = "studio-2n2h")]
    pub map: MapName,
    /// This actor's id, distinct within the run.
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u32).range(0..64))]
    pub actor_id: u32,
    /// Episodes played side by side, sharing one batched forward pass.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=64))]
    pub envs: u64,
    /// Seed of the run.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The run's id (16 hex digits, from the supervisor): weights and querying distributions
    /// of another run on this prefix are refused.
    #[arg(long, default_value = "0", value_parser = proto::usage::parse_run_id)]
    pub run_id: u64,
    /// The run's method: with `ngu` the actor computes NGU's intrinsic reward of every step
    /// (the other methods act alike).
    #[arg(long, default_value = "lsa", value_parser = parse_method)]
    pub method: String,
    /// Which start of this actor in the run this is, from its supervisor (0: the first of a
    /// fresh run): a restarted actor plays new episodes, with ids of their own, rather than
    /// replaying those of its earlier lives.
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u64).range(0..1 << 31))]
    pub life: u64,
    /// The engine the episodes are played in: the built-in simulator, or ViZDoom on the map
    /// exported (one ViZDoom game, in an env process of its own, per env).
    #[arg(long, value_enum, default_value = "builtin")]
    pub env: EnvKind,
    #[command(flatten)]
    pub vizdoom: VizdoomArgs,
}

fn parse_method(name: &str) -> Result<String, String> {
    proto::methods::check_method(name).map(str::to_string)
}

/// `actor random`.
#[derive(Debug, Args)]
pub struct RandomArgs {
    /// Map to play.
    #[arg(long, default_value = "studio-2n2h")]
    pub map: MapName,
    /// Episodes to play.
    #[arg(long, default_value_t = 100_000, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: u64,
    /// Seed of the run; episode i uses (seed, i), so results do not depend on --threads.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Threads to play on.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=256))]
    pub threads: u64,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// The engine: the built-in simulator, or ViZDoom on the map exported (the same episodes;
    /// --threads games, one env process each).
    #[arg(long, value_enum, default_value = "builtin")]
    pub env: EnvKind,
    #[command(flatten)]
    pub vizdoom: VizdoomArgs,
}

/// `actor render`.
#[derive(Debug, Args)]
pub struct RenderArgs {
    /// Map to render.
    #[arg(long, default_value = "studio-2n2h")]
    pub map: MapName,
    /// Seed of the episode.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Directory to write the PNGs into (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// With `vizdoom`: also play the episode in ViZDoom and write `engines.png`, each step's
    /// newest frame in both engines side by side.
    #[arg(long, value_enum, default_value = "builtin")]
    pub env: EnvKind,
    #[command(flatten)]
    pub vizdoom: VizdoomArgs,
}

/// `actor replay`.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// Map to play.
    #[arg(long, default_value = "studio-2n2h")]
    pub map: MapName,
    /// Seed of the episode's layout.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The episode stream (env `i` of a Python pool plays stream `i` first).
    #[arg(long, default_value_t = 0)]
    pub stream: u64,
    /// The instruction (target index).
    #[arg(long, default_value_t = 0)]
    pub instruction: usize,
    /// The actions, comma-separated: 0 turn left, 1 turn right, 2 forward.
    #[arg(long, value_delimiter = ',', value_parser = clap::value_parser!(u8).range(0..3))]
    pub actions: Vec<u8>,
    /// Start with a random heading (drawn from the episode's generator).
    #[arg(long)]
    pub random_heading: bool,
    /// File to write: the first stack, then one after each step (16 × 42 × 42 bytes each).
    #[arg(long)]
    pub out: PathBuf,
}

/// `actor bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Map to step.
    #[arg(long, default_value = "studio-2n2h")]
    pub map: MapName,
    /// Seconds to run.
    #[arg(long, default_value_t = 5.0, value_parser = positive_seconds, allow_negative_numbers = true)]
    pub seconds: f64,
    /// Print one JSON object instead of a line.
    #[arg(long)]
    pub json: bool,
}

fn positive_seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v > 0.0 && v.is_finite() => Ok(v),
        _ => Err(format!("`{s}` is not a positive number of seconds")),
    }
}

/// Runs a parsed command.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Random(args) => {
            let tally = match args.env {
                EnvKind::Builtin => random_agent::play_parallel(
                    args.map,
                    args.seed,
                    args.episodes,
                    args.threads as usize,
                ),
                EnvKind::Vizdoom => {
                    let mut games =
                        args.vizdoom
                            .games(args.map, args.seed, args.threads as usize, "random")?;
                    games.iter_mut().for_each(|g| g.set_looking(false));
                    random_agent::play_in_parallel(&mut games, args.map, args.seed, args.episodes)?
                }
            };
            let report = random_agent::Report::new(args.map, &tally);
            if args.json {
                println!("{}", serde_json::to_string(&report)?);
            } else {
                print!("{}", report.to_table());
            }
        }
        Command::CompareEngines(args) => {
            let mut game = args
                .vizdoom
                .games(args.map, args.seed, 1, "compare")?
                .pop()
                .expect("one game");
            game.set_looking(false);
            let found = engines::compare(
                &mut game,
                |g| (g.position(), g.heading_degrees()),
                args.map,
                args.seed,
                args.episodes,
            )?;
            if args.json {
                println!("{}", serde_json::to_string(&found)?);
            } else {
                print!("{}", found.to_table());
            }
        }
        Command::Render(args) => render(&args)?,
        Command::Replay(args) => replay(&args)?,
        Command::ExportVizdoom(args) => {
            let maps = if args.map.is_empty() {
                MapName::ALL.to_vec()
            } else {
                args.map
            };
            for map in maps {
                let written = vizdoom::scenario::Scenario::new(map)
                    .write(&args.out)
                    .with_context(|| format!("writing {map} into {}", args.out.display()))?;
                println!(
                    "{map}: {} and {}",
                    written.wad.display(),
                    written.cfg.display()
                );
            }
        }
        Command::Eval(args) if args.all => {
            if !args.run_dir.is_dir() {
                anyhow::bail!("no run directory {}", args.run_dir.display());
            }
            check_engine_of_run(&args)?;
            let stop = crate::signals::stop_requested()?;
            let mut games = None;
            let made = eval::evaluate_all(
                &args.run_dir,
                args.episodes(),
                args.watch,
                &|| stop.load(std::sync::atomic::Ordering::Relaxed),
                &mut |policy, map| play_greedy_in(&args, &mut games, policy, map),
            )?;
            if args.json {
                println!("{}", serde_json::to_string(&made)?);
            } else {
                for e in &made {
                    print!("{}", e.to_table());
                }
            }
        }
        Command::Eval(args) => {
            let path = eval::resolve_checkpoint(&args.run_dir, &args.checkpoint)?;
            let (policy, map, updates) = eval::load_policy(&path)?;
            if let Some(dir) = &args.video {
                let videos = video::record(&policy, map, updates, args.episodes(), args.seed, dir)?;
                if args.json {
                    println!("{}", serde_json::to_string(&videos)?);
                } else {
                    for v in &videos {
                        println!(
                            "{}: {} in {} steps, {}",
                            v.path.display(),
                            v.target,
                            v.steps,
                            v.outcome
                        );
                    }
                }
            } else {
                if args.record {
                    check_engine_of_run(&args)?;
                }
                let results = play_greedy_in(&args, &mut None, &policy, map)?;
                let values = eval::values_or_warn(&policy, &args.run_dir, map);
                let evaluation = eval::score(map, &path, updates, &results, &values);
                if args.record {
                    eval::record(&args.run_dir, map, &evaluation)?;
                }
                if args.json {
                    println!("{}", serde_json::to_string(&evaluation)?);
                } else {
                    if args.env == EnvKind::Vizdoom {
                        println!("played in ViZDoom, on the layouts of the built-in evaluation");
                    }
                    print!("{}", evaluation.to_table());
                }
            }
        }
        Command::BenchIpc(args) => match (&args.role, &args.prefix) {
            (Some(role), Some(prefix)) => {
                ipc_bench::child(role, prefix, args.socket.as_deref(), args.rounds as usize)?
            }
            _ => {
                let report = ipc_bench::run(
                    args.seconds,
                    args.subscribers as usize,
                    args.rounds as usize,
                )?;
                if args.json {
                    println!("{}", serde_json::to_string(&report)?);
                } else {
                    print!("{}", report.to_table());
                }
            }
        },
        Command::Summary(args) => {
            let md = summary::run(
                &args.runs,
                &args.baseline,
                &args.out,
                args.markdown.as_deref(),
            )?;
            print!("{md}");
        }
        Command::Plot { run_dir } => {
            for f in report::figures::draw_all(&run_dir)? {
                println!("{}", f.display());
            }
            println!(
                "{}",
                report::tensorboard::EventLog::open(&run_dir)?
                    .path()
                    .display()
            );
        }
        Command::Run(args) => {
            proto::ServiceNames::new(&args.prefix)?;
            let envs = args.envs as usize;
            let worlds = args.env.worlds(
                &args.vizdoom,
                args.map,
                args.seed,
                envs,
                &format!("actor-{}-life-{}", args.actor_id, args.life),
            )?;
            acting::run(
                acting::ActOptions {
                    prefix: args.prefix,
                    map: args.map,
                    actor_id: args.actor_id,
                    envs,
                    seed: args.seed,
                    life: args.life,
                    run_id: args.run_id,
                    ngu: proto::methods::uses_ngu(&args.method),
                },
                worlds,
                args.env.engine(),
            )?
        }
        Command::Bench(args) => {
            let report = bench::run(args.map, args.seconds);
            if args.json {
                println!("{}", serde_json::to_string(&report)?);
            } else {
                println!(
                    "{}: {:.0} agent steps/s, {:.0} frames/s (42x42 RGB-D) on {} thread",
                    report.map, report.steps_per_sec, report.frames_per_sec, report.threads
                );
            }
        }
    }
    Ok(())
}

fn replay(args: &ReplayArgs) -> Result<()> {
    let targets = args.map.targets().len();
    if args.instruction >= targets {
        anyhow::bail!(
            "--instruction {} is not a target of {} (0..{targets})",
            args.instruction,
            args.map
        );
    }
    let mut env = Env::new(args.map, args.seed);
    env.set_random_heading(args.random_heading);
    env.reseed(args.seed, args.stream);
    env.reset(args.instruction);
    let mut bytes = env.observation().to_vec();
    let mut outcome = None;
    for &a in &args.actions {
        outcome = env.step(Action::ALL[usize::from(a)]).outcome;
        bytes.extend_from_slice(env.observation());
        if outcome.is_some() {
            break;
        }
    }
    std::fs::write(&args.out, &bytes)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    let end = match outcome {
        Some(o) => format!("the episode ended after {} steps: {o:?}", env.steps()),
        None => format!("the episode goes on after {} steps", env.steps()),
    };
    println!(
        "wrote {} observation stacks to {}; {end}",
        bytes.len() / proto::STACK_BYTES,
        args.out.display()
    );
    Ok(())
}

fn render(args: &RenderArgs) -> Result<()> {
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let mut env = Env::new(args.map, args.seed);
    let mut rng = seeded_rng(args.seed, 1);
    let instruction = uniform_index(&mut rng, args.map.targets().len());
    env.reset(instruction);
    picture::write_stack(
        env.observation(),
        &args.out.join("observation.png"),
        &args.out.join("depth.png"),
    )?;
    // ViZDoom plays the same episode (the same layout, drawn from the same seed) beside it.
    let mut doom = match args.env {
        EnvKind::Builtin => None,
        EnvKind::Vizdoom => {
            let mut game = args
                .vizdoom
                .games(args.map, args.seed, 1, "render")?
                .pop()
                .expect("one game");
            game.reset(instruction)?;
            Some(game)
        }
    };
    let newest = |stack: &[u8]| stack[STACK_BYTES - FRAME_BYTES..].to_vec();
    let mut poses = Vec::new();
    let mut pose = |label: String, env: &Env, doom: &Option<vizdoom::env::VizdoomEnv>| {
        if let Some(game) = doom {
            poses.push(picture::EnginePose {
                label,
                vizdoom_full: game.frame().rgb.clone(),
                vizdoom: newest(game.observation()),
                ours: newest(env.observation()),
            });
        }
    };
    pose("reset".into(), &env, &doom);
    let mut path = vec![env.position()];
    loop {
        let action = Action::ALL[uniform_index(&mut rng, 3)];
        let done = env.step(action).done();
        if let Some(game) = doom.as_mut() {
            game.step(action)?;
        }
        pose(format!("step {}", env.steps()), &env, &doom);
        if done {
            break;
        }
        path.push(env.position());
    }
    path.push(env.position());
    if args.env == EnvKind::Vizdoom {
        let step = poses.len().div_ceil(6).max(1);
        let shown: Vec<_> = poses.into_iter().step_by(step).collect();
        picture::write_engines(&shown, &args.out.join("engines.png"))?;
    }
    let heading = sim::bam_to_degrees(env.heading());
    picture::write_top_down(
        env.geometry(),
        env.items(),
        args.map.targets()[env.instruction()].class,
        &path,
        heading,
        &args.out.join("top_down.png"),
    )?;
    println!(
        "wrote observation.png, depth.png{} and top_down.png to {} (instruction {}: {})",
        if args.env == EnvKind::Vizdoom {
            ", engines.png"
        } else {
            ""
        },
        args.out.display(),
        env.instruction(),
        args.map.targets()[env.instruction()].class
    );
    Ok(())
}

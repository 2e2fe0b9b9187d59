//! The bridge binary: one run's hosts joined over zenoh (see `deploy::bridge`).

use std::io::IsTerminal;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};
use deploy::bridge::{self, ActorSide, LearnerSide, Seal, Security};
use deploy::bridge_bench;
use proto::{MapName, PROTOCOL_VERSION};

/// Carries a run's messages between this host's iceoryx2 services and other hosts over zenoh.
#[derive(Parser)]
#[command(name = "bridge", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// On the learner host: take actor hosts' rollouts, goal states and results into this
    /// run, send them the weights and the querying distribution.
    Learner(LearnerArgs),
    /// On an actor host: join the run of the learner host at --connect, print what it
    /// answered (one JSON line), then carry this host's actors' messages to it and its
    /// weights and querying distribution to them.
    Actors(ActorArgs),
    /// Rollouts/s and MB/s through two bridges on loopback against iceoryx2 on one host, and
    /// the weights' latency to an actor host: a table, or JSON with --json.
    Bench(BenchArgs),
    /// The benchmark's rollout sender (started by `bench`).
    #[command(hide = true)]
    BenchSender {
        #[arg(long)]
        prefix: String,
        #[arg(long)]
        steps: usize,
    },
}

#[derive(Args)]
struct BenchArgs {
    /// Seconds per rollout leg.
    #[arg(long, default_value_t = 5.0)]
    seconds: f64,
    /// Episode lengths to send, in steps (at most 30; a Studio-2N2H episode of the paper's
    /// agent takes about 16).
    #[arg(long, value_delimiter = ',', default_value = "16,30",
          value_parser = clap::value_parser!(u32).range(1..=proto::MAX_EPISODE_STEPS as i64))]
    steps: Vec<u32>,
    /// Weights publishes timed.
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u32).range(1..))]
    rounds: u32,
    /// Values per weights publish (Studio-2N2H's policy has 816,616).
    #[arg(long, default_value_t = 816_616)]
    floats: usize,
    /// Print JSON instead of the table.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct LearnerArgs {
    /// Where to listen: tcp/ADDR:PORT, tls/ADDR:PORT, or a port on 127.0.0.1.
    #[arg(long, value_parser = bridge::endpoint)]
    listen: String,
    /// The run's iceoryx2 prefix on this host.
    #[arg(long)]
    prefix: String,
    /// The run's id (16 hex digits).
    #[arg(long, value_parser = proto::usage::parse_run_id)]
    run_id: u64,
    /// The run's map.
    #[arg(long)]
    map: MapName,
    /// The run's method (joining hosts' actors act by it).
    #[arg(long, default_value = "lsa")]
    method: String,
    /// The run's seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Actors of this host: actor hosts get the ids after theirs.
    #[arg(long, default_value_t = 0)]
    local_actors: u32,
    /// TLS: this host's certificate (PEM), with --tls-private-key.
    #[arg(long, requires = "tls_private_key")]
    tls_certificate: Option<String>,
    /// TLS: this host's private key (PEM).
    #[arg(long, requires = "tls_certificate")]
    tls_private_key: Option<String>,
    /// User/password authentication: a file of `user:password` lines the actor hosts may use.
    #[arg(long)]
    users_file: Option<String>,
}

#[derive(Args)]
struct ActorArgs {
    /// The learner host: tcp/HOST:PORT, tls/HOST:PORT, or a port on 127.0.0.1.
    #[arg(long, value_parser = bridge::endpoint)]
    connect: String,
    /// This host's iceoryx2 prefix.
    #[arg(long)]
    prefix: String,
    /// The map this host's actors play (the learner host's must be the same).
    #[arg(long)]
    map: MapName,
    /// The run to join; by default whichever the learner host runs.
    #[arg(long, default_value = "0", value_parser = proto::usage::parse_run_id)]
    run_id: u64,
    /// Actors on this host: the ids reserved for them.
    #[arg(long, default_value_t = 1)]
    actors: u32,
    /// TLS: the certificate authority of the learner host's certificate (PEM).
    #[arg(long)]
    tls_root_ca: Option<String>,
    /// User/password authentication: this host's user name, with --password-file.
    #[arg(long, requires = "password_file")]
    user: Option<String>,
    /// User/password authentication: a file holding this host's password.
    #[arg(long, requires = "user")]
    password_file: Option<String>,
}

fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Bench(a) => {
            let steps: Vec<usize> = a.steps.iter().map(|&s| s as usize).collect();
            let report = bridge_bench::run(a.seconds, &steps, a.rounds as usize, a.floats)?;
            if a.json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print!("{}", bridge_bench::table(&report));
            }
            Ok(())
        }
        Command::BenchSender { prefix, steps } => bridge_bench::sender(&prefix, steps),
        Command::Learner(a) => {
            proto::ServiceNames::new(&a.prefix)?;
            proto::methods::check_method(&a.method).map_err(anyhow::Error::msg)?;
            let security = Security {
                tls_certificate: a.tls_certificate,
                tls_private_key: a.tls_private_key,
                users_file: a.users_file,
                ..Security::default()
            };
            security
                .check(&a.listen, true)
                .map_err(anyhow::Error::msg)?;
            let side = LearnerSide {
                listen: a.listen,
                prefix: a.prefix,
                method: a.method,
                seed: a.seed,
                local_actors: a.local_actors,
                security,
            };
            let ours = Seal {
                version: PROTOCOL_VERSION,
                run_id: a.run_id,
                map: a.map.as_str().to_string(),
            };
            bridge::learner_side(&side, &ours)
        }
        Command::Actors(a) => {
            proto::ServiceNames::new(&a.prefix)?;
            let security = Security {
                tls_root_ca: a.tls_root_ca,
                user: a.user,
                password_file: a.password_file,
                ..Security::default()
            };
            security
                .check(&a.connect, false)
                .map_err(anyhow::Error::msg)?;
            let side = ActorSide {
                connect: a.connect,
                prefix: a.prefix,
                map: a.map,
                run_id: a.run_id,
                actors: a.actors,
                security,
            };
            let (session, announce) = bridge::join(&side)?;
            println!("{}", serde_json::to_string(&announce)?);
            let run_id = proto::usage::parse_run_id(&announce.run_id)
                .map_err(|e| anyhow::anyhow!("the learner host's run id: {e}"))?;
            let ours = Seal {
                version: PROTOCOL_VERSION,
                run_id,
                map: announce.map,
            };
            bridge::actor_side(&side, &session, &ours)
        }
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
            eprintln!("{}", proto::usage::one_line("bridge", &e.to_string()));
            return ExitCode::from(2);
        }
    };
    // zenoh's own lines from warnings up, the bridge's from info; but not zenoh's notes that
    // gossip is off (on purpose) and that no peer came yet, nor its lines on each refused
    // handshake (a TLS or user/password refusal, retried every few seconds: the actor host
    // says once what may be wrong, and "increase the system open file limit" is not it).
    let filter = "warn,deploy=info,zenoh::net::routing::hat::peer=error,\
                  zenoh::net::runtime::orchestrator=error,zenoh_link_tls=error,\
                  zenoh_transport::unicast::establishment=off";
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::new(filter))
        .with_target(false)
        .with_ansi(std::io::stdout().is_terminal())
        .with_writer(std::io::stdout)
        .init();
    match run(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("bridge: {e:#}");
            ExitCode::FAILURE
        }
    }
}

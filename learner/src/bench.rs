//! `learner bench`: how fast the learner's maths runs on this machine, next to what the
//! machine's matmul can do.
//!
//! Each thread count runs in its own child process (`RAYON_NUM_THREADS`), because candle's and
//! gemm's thread pools are sized once, at start; candle's spin-waiting element-wise pool stays
//! off in the children as in every learner process (see [`model::runtime`]). A child times, as the median over `reps`
//! after one warm-up: the combined update (A3C on one T = 20 episode + SupCon on 80 goal
//! states, forward, backward, clipping and AMSGrad), the A3C-only and SupCon-only updates, the
//! A3C + NGU update (A3C with NGU's inverse-dynamics and RND losses), the optimizer step
//! alone and with the authors' running sums (`--gradients authors`), an inference step at
//! batch 1 and 20, NGU's bonus pass an actor adds to each step (embedding and RND error) at
//! the same batches, and a square f32 matmul. FLOPs are counted from the
//! shapes: the multiply-adds (×2) of every convolution, linear layer, LSTM product and SupCon
//! similarity, forward and backward (the observation gets no gradient); element-wise work and
//! the optimiser are not counted.

use std::process::Command;
use std::time::Instant;

use anyhow::Context;
use candle_core::{DType, Device, Tensor};
use proto::{NUM_ACTIONS, OBS_HEIGHT, STACK_CHANNELS};
use serde_json::{Value, json};

use crate::accumulate::{AUTHORS_WORKERS, Accumulators};
use crate::optim::AmsGradConfig;
use crate::train::{Episode, SupconBatch, Trainer, UpdateStats};
use crate::workers::{GradientWorkers, OwnedEpisode, Work};
use model::SeededInit;
use model::ngu::{EMBED_CHANNELS, EMBEDDING, INVERSE_HIDDEN, RND_CHANNELS, RND_HIDDEN, RND_OUT};
use model::runtime::DeviceKind;
use model::{LstmState, ModelConfig, Ngu, Policy};

/// Steps of the benchmark episode.
pub const EPISODE_STEPS: usize = 20;
/// Goal states in the benchmark SupCon batch.
pub const SUPCON_BATCH: usize = 80;
/// Side of the square matmul the network is compared with.
pub const MATMUL_SIDE: usize = 1024;

/// What `learner bench` runs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BenchConfig {
    /// Timed repetitions of each measurement (after one warm-up).
    pub reps: usize,
    /// Thread counts, one child process each.
    pub threads: Vec<usize>,
    /// Print JSON instead of a table.
    pub json: bool,
    /// Where the maths runs.
    pub device: DeviceKind,
    /// Measure these gradient-worker counts instead (CPU only).
    pub gradient_workers: Option<Vec<usize>>,
    /// Rounds of the gradient-worker benchmark, the counts in turn.
    pub rounds: usize,
}

/// FLOPs of the network's pieces, counted from its shapes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Flops {
    /// Forward of the four convolutions for one stack.
    pub conv_forward: u64,
    /// Backward of the convolutions for one stack: every kernel gradient, and the input
    /// gradient of all but the first layer.
    pub conv_backward: u64,
    /// Forward of the feature extractor's linear layer for one stack.
    pub fc: u64,
    /// The gate's linear layer, once per episode.
    pub gate: u64,
    /// One LSTM step (input and recurrent products).
    pub lstm: u64,
    /// Both heads for one step.
    pub heads: u64,
}

impl Flops {
    /// Counts the network of `config`.
    pub fn of(config: &ModelConfig) -> Flops {
        let mut side = OBS_HEIGHT;
        let mut c_in = STACK_CHANNELS;
        let (mut forward, mut backward) = (0, 0);
        for (i, &c_out) in config.conv_channels.iter().enumerate() {
            side = (side - 1) / 2 + 1;
            let layer = 2 * (side * side * c_out * c_in * 9) as u64;
            forward += layer;
            backward += if i == 0 { layer } else { 2 * layer };
            c_in = c_out;
        }
        let linear = |i: usize, o: usize| 2 * (i * o) as u64;
        Flops {
            conv_forward: forward,
            conv_backward: backward,
            fc: linear(config.flat_features(), config.features),
            gate: linear(config.embedding, config.features),
            lstm: linear(config.features, 4 * config.lstm) + linear(config.lstm, 4 * config.lstm),
            heads: linear(config.lstm, config.head_hidden) * 2
                + linear(config.head_hidden, NUM_ACTIONS)
                + linear(config.head_hidden, 1),
        }
    }

    /// Forward + backward of the feature extractor for `n` stacks.
    fn extractor_update(&self, n: u64) -> u64 {
        n * (self.conv_forward + self.conv_backward + 3 * self.fc)
    }

    /// The A3C update of one episode of `t` steps.
    pub fn a3c_update(&self, t: u64) -> u64 {
        self.extractor_update(t) + 3 * (self.gate + t * (self.lstm + self.heads))
    }

    /// The SupCon update of a batch of `b` stacks of `features` each.
    pub fn supcon_update(&self, b: u64, features: u64) -> u64 {
        self.extractor_update(b) + 3 * 2 * b * b * features
    }

    /// One acting step for a batch of `b`.
    pub fn step(&self, b: u64) -> u64 {
        self.gate + b * (self.conv_forward + self.fc + self.lstm + self.heads)
    }
}

/// FLOPs of NGU's networks for one stack, counted from their shapes as [`Flops`] counts the
/// policy's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NguFlops {
    /// The embedding's convolutions and linear layer.
    pub embed: u64,
    /// The RND trunk's convolutions (target and predictor alike).
    pub rnd_trunk: u64,
    /// The target's head.
    pub target_head: u64,
    /// The predictor's head.
    pub predictor_head: u64,
    /// The inverse-dynamics MLP, per transition.
    pub inverse: u64,
}

impl NguFlops {
    /// Counts NGU's networks (their shapes are fixed).
    pub fn of() -> NguFlops {
        let conv =
            |side: usize, c_out: usize, c_in: usize| 2 * (side * side * c_out * c_in * 9) as u64;
        let linear = |i: usize, o: usize| 2 * (i * o) as u64;
        let (mut side, mut c_in, mut embed) = (OBS_HEIGHT, STACK_CHANNELS, 0);
        for &c_out in &EMBED_CHANNELS {
            side = (side - 1) / 2 + 1;
            embed += conv(side, c_out, c_in);
            c_in = c_out;
        }
        embed += linear(c_in * side * side, EMBEDDING);
        let (mut side, mut c_in, mut rnd_trunk) = (OBS_HEIGHT, proto::FRAME_CHANNELS, 0);
        for &c_out in &RND_CHANNELS {
            side = (side - 1) / 2 + 1;
            rnd_trunk += conv(side, c_out, c_in);
            c_in = c_out;
        }
        let flat = c_in * side * side;
        NguFlops {
            embed,
            rnd_trunk,
            target_head: linear(flat, RND_OUT),
            predictor_head: linear(flat, RND_HIDDEN) + linear(RND_HIDDEN, RND_OUT),
            inverse: linear(2 * EMBEDDING, INVERSE_HIDDEN) + linear(INVERSE_HIDDEN, NUM_ACTIONS),
        }
    }

    /// An actor's bonus pass for a batch of `b`: embedding, target and predictor.
    pub fn bonus(&self, b: u64) -> u64 {
        b * (self.embed + 2 * self.rnd_trunk + self.target_head + self.predictor_head)
    }

    /// What NGU adds to the update of one episode of `t` steps: the target forward, and the
    /// trained networks' forward and backward (the backward counted as twice the forward).
    pub fn update(&self, t: u64) -> u64 {
        let trained = t * (self.embed + self.rnd_trunk + self.predictor_head)
            + t.saturating_sub(1) * self.inverse;
        t * (self.rnd_trunk + self.target_head) + 3 * trained
    }
}

/// Median wall time of `f` in milliseconds over `reps` runs after one warm-up, each run
/// ended by waiting for `device` to finish its queued work.
fn time_ms(
    reps: usize,
    device: &Device,
    mut f: impl FnMut() -> anyhow::Result<()>,
) -> anyhow::Result<f64> {
    f()?;
    device.synchronize()?;
    let mut times = Vec::with_capacity(reps);
    for _ in 0..reps {
        let start = Instant::now();
        f()?;
        device.synchronize()?;
        times.push(start.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(f64::total_cmp);
    Ok(times[times.len() / 2])
}

fn random_stacks(n: usize, seed: u64, device: &Device) -> anyhow::Result<Tensor> {
    let mut x = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    let bytes: Vec<u8> = (0..n * proto::STACK_BYTES)
        .map(|_| {
            // xorshift: cheap, deterministic filler for the benchmark's pixels.
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 32) as u8
        })
        .collect();
    Ok(Tensor::from_vec(
        bytes,
        (n, STACK_CHANNELS, OBS_HEIGHT, OBS_HEIGHT),
        device,
    )?)
}

/// One measurement: its name, its median time and its FLOPs.
fn row(name: &str, ms: f64, flop: u64, matmul_gflops: f64) -> Value {
    let gflops = flop as f64 / (ms * 1e6);
    json!({
        "name": name,
        "ms": ms,
        "per_s": 1e3 / ms,
        "gflop": flop as f64 / 1e9,
        "gflops": gflops,
        "of_matmul": gflops / matmul_gflops,
    })
}

/// The benchmark's fixed update: one T = 20 episode ending in a success, and a SupCon batch
/// of 80 goal states of 4 labels, on `device`.
struct Data {
    stacks: Tensor,
    actions: Vec<u8>,
    rewards: Vec<f32>,
    goals: Tensor,
    labels: Vec<u32>,
}

impl Data {
    fn new(device: &Device) -> anyhow::Result<Data> {
        let mut rewards = vec![-0.01f32; EPISODE_STEPS];
        rewards[EPISODE_STEPS - 1] = 10.0;
        Ok(Data {
            stacks: random_stacks(EPISODE_STEPS, 2, device)?,
            actions: (0..EPISODE_STEPS)
                .map(|t| (t % NUM_ACTIONS) as u8)
                .collect(),
            rewards,
            goals: random_stacks(SUPCON_BATCH, 3, device)?,
            labels: (0..SUPCON_BATCH as u32).map(|i| i % 4).collect(),
        })
    }

    fn episode(&self) -> Episode<'_> {
        Episode {
            stacks: &self.stacks,
            instruction: 1,
            actions: &self.actions,
            rewards: &self.rewards,
        }
    }

    fn batch(&self) -> SupconBatch<'_> {
        SupconBatch {
            stacks: &self.goals,
            labels: &self.labels,
        }
    }
}

/// The combined update's loss and gradient on `device` and on the CPU, from the same weights
/// and data: the losses' relative difference and the gradients' (the norm of the difference
/// over the CPU gradient's norm), as JSON.
fn agreement(device: &Device) -> anyhow::Result<Value> {
    let gradient = |device: &Device| -> anyhow::Result<(f64, Vec<f32>)> {
        let policy = Policy::new(&ModelConfig::paper(4), SeededInit::var_builder(1, device))?;
        let trainer = Trainer::new(policy, AmsGradConfig::default());
        let data = Data::new(device)?;
        let (grads, stats) = trainer.gradients(&[data.episode()], Some(&data.batch()))?;
        let mut flat = Vec::new();
        for grad in grads.iter().flatten() {
            flat.extend(grad.flatten_all()?.to_vec1::<f32>()?);
        }
        Ok((stats.total, flat))
    };
    let (loss_cpu, grad_cpu) = gradient(&Device::Cpu)?;
    let (loss_dev, grad_dev) = gradient(device)?;
    let norm = |v: &mut dyn Iterator<Item = f64>| v.map(|x| x * x).sum::<f64>().sqrt();
    let diff = norm(
        &mut grad_cpu
            .iter()
            .zip(&grad_dev)
            .map(|(a, b)| f64::from(a - b)),
    );
    let scale = norm(&mut grad_cpu.iter().map(|&a| f64::from(a)));
    Ok(json!({
        "loss_cpu": loss_cpu,
        "loss_device": loss_dev,
        "loss_rel_diff": (loss_dev - loss_cpu).abs() / loss_cpu.abs(),
        "grad_rel_diff": diff / scale,
    }))
}

/// The measurements of one process (its thread count fixed by the environment) on `kind`,
/// as JSON.
pub fn run_child(reps: usize, kind: DeviceKind) -> anyhow::Result<Value> {
    let device = kind.open()?;
    let config = ModelConfig::paper(4);
    let flops = Flops::of(&config);

    // A GPU needs a larger product to show its rate.
    let side = if device.is_cpu() {
        MATMUL_SIDE
    } else {
        4 * MATMUL_SIDE
    };
    let a = Tensor::ones((side, side), DType::F32, &device)?;
    let matmul_ms = time_ms(reps, &device, || Ok(a.matmul(&a).map(drop)?))?;
    let matmul_gflops = 2.0 * (side as f64).powi(3) / (matmul_ms * 1e6);

    let policy = Policy::new(&config, SeededInit::var_builder(1, &device))?;
    let mut trainer = Trainer::new(policy, AmsGradConfig::default());
    let data = Data::new(&device)?;
    let (episode, batch) = (data.episode(), data.batch());
    let t = EPISODE_STEPS as u64;
    let (b, f) = (SUPCON_BATCH as u64, config.features as u64);
    let mut rows = Vec::new();
    let combined = time_ms(reps, &device, || {
        Ok(trainer.update(&[episode], Some(&batch)).map(drop)?)
    })?;
    let combined_flop = flops.a3c_update(t) + flops.supcon_update(b, f);
    rows.push(row(
        "combined update",
        combined,
        combined_flop,
        matmul_gflops,
    ));
    let a3c = time_ms(reps, &device, || {
        Ok(trainer.update(&[episode], None).map(drop)?)
    })?;
    rows.push(row(
        "A3C update (T=20)",
        a3c,
        flops.a3c_update(t),
        matmul_gflops,
    ));
    let supcon = time_ms(reps, &device, || {
        Ok(trainer.update(&[], Some(&batch)).map(drop)?)
    })?;
    rows.push(row(
        "SupCon update (80)",
        supcon,
        flops.supcon_update(b, f),
        matmul_gflops,
    ));
    let ngu_flops = NguFlops::of();
    let nets = Ngu::new(1, &device, true)?;
    let policy = Policy::new(&config, SeededInit::var_builder(1, &device))?;
    let mut with_ngu = Trainer::with_ngu(policy, nets, AmsGradConfig::default());
    let ngu = time_ms(reps, &device, || {
        Ok(with_ngu.update(&[episode], None).map(drop)?)
    })?;
    rows.push(row(
        "A3C + NGU update (T=20)",
        ngu,
        flops.a3c_update(t) + ngu_flops.update(t),
        matmul_gflops,
    ));

    // The step alone, on a fixed gradient: AMSGrad, and with the authors' running sums (the
    // gradient added into one, which is clipped at 10, then the step). Not counted in FLOPs.
    let (grads, _) = trainer.gradients(&[episode], Some(&batch))?;
    let mut stats = UpdateStats::default();
    let plain_step = time_ms(reps, &device, || Ok(trainer.apply(&grads, &mut stats)?))?;
    rows.push(row("optimizer step", plain_step, 0, matmul_gflops));
    let params: Vec<Tensor> = trainer.params().into_iter().map(|(_, t)| t).collect();
    trainer.accumulators = Some(Accumulators::zeros(AUTHORS_WORKERS, &params)?);
    trainer.max_grad_norm = Some(10.0);
    let authors_step = time_ms(reps, &device, || Ok(trainer.apply(&grads, &mut stats)?))?;
    rows.push(row(
        "optimizer step, authors' sums",
        authors_step,
        0,
        matmul_gflops,
    ));

    let acting = Policy::new(&config, SeededInit::inference_builder(1, &device))?;
    acting.import_flat(&trainer.policy.export_flat()?)?;
    for batch in [1usize, 20] {
        let stacks = random_stacks(batch, 4, &device)?;
        let instructions = Tensor::from_vec(vec![1u32; batch], batch, &device)?;
        let state = LstmState::zeros(batch, &config, &device)?;
        let ms = time_ms(reps, &device, || {
            Ok(acting.step(&stacks, &instructions, &state).map(drop)?)
        })?;
        let name = format!("inference step, batch {batch}");
        rows.push(row(&name, ms, flops.step(batch as u64), matmul_gflops));
    }
    let nets = &with_ngu.ngu.as_ref().expect("the NGU trainer").nets;
    let acting_ngu = Ngu::new(1, &device, false)?;
    acting_ngu.import_flat(&nets.export_flat()?)?;
    for batch in [1usize, 20] {
        let stacks = random_stacks(batch, 5, &device)?;
        let ms = time_ms(reps, &device, || {
            acting_ngu.embed(&stacks)?.to_vec2::<f32>()?;
            Ok(acting_ngu.rnd_errors(&stacks)?.to_vec1::<f32>().map(drop)?)
        })?;
        let name = format!("NGU bonus pass, batch {batch}");
        rows.push(row(&name, ms, ngu_flops.bonus(batch as u64), matmul_gflops));
    }
    let agreement = if device.is_cpu() {
        Value::Null
    } else {
        agreement(&device)?
    };
    Ok(json!({
        "device": kind,
        "threads": candle_core::utils::get_num_threads(),
        "matmul_gflops": matmul_gflops,
        "matmul_side": side,
        "measurements": rows,
        "agreement": agreement,
    }))
}

/// Updates of the gradient-worker benchmark per worker and repetition.
const UPDATES_PER_WORKER: usize = 4;

/// The gradient workers' rate in this process (`workers` of them, each on one thread when
/// more than one): the benchmark's combined update over and over, handed out and applied as
/// `learner run` does, after one round of warm-up; as JSON.
pub fn run_workers_child(reps: usize, workers: usize) -> anyhow::Result<Value> {
    let device = Device::Cpu;
    let policy = Policy::new(&ModelConfig::paper(4), SeededInit::var_builder(1, &device))?;
    let mut trainer = Trainer::new(policy, AmsGradConfig::default());
    let data = Data::new(&device)?;
    let work = || Work {
        episodes: vec![OwnedEpisode {
            stacks: data.stacks.clone(),
            instruction: 1,
            actions: data.actions.clone(),
            rewards: data.rewards.clone(),
        }],
        supcon: Some((data.goals.clone(), data.labels.clone())),
    };
    let mut pool = GradientWorkers::new(workers, &trainer)?;
    let mut version = 1;
    pool.run_all(&mut trainer, &mut version, (0..workers).map(|_| work()))?;
    let n = reps * UPDATES_PER_WORKER * workers;
    let start = Instant::now();
    let first = version;
    let versions = pool.run_all(&mut trainer, &mut version, (0..n).map(|_| work()))?;
    let seconds = start.elapsed().as_secs_f64();
    let staleness: u64 = versions
        .iter()
        .enumerate()
        .map(|(j, &v)| first + j as u64 - v)
        .sum();
    Ok(json!({
        "workers": workers,
        "threads": candle_core::utils::get_num_threads(),
        "updates": n,
        "seconds": seconds,
        "per_s": n as f64 / seconds,
        "staleness_mean": staleness as f64 / n as f64,
    }))
}

/// Runs this binary's `bench --child` with `args` on `threads` threads and reads its JSON
/// report; `what` names the measurement in an error.
fn child(config: &BenchConfig, args: &[&str], threads: usize, what: &str) -> anyhow::Result<Value> {
    let exe = std::env::current_exe().context("finding the learner binary")?;
    let output = Command::new(&exe)
        .args(["bench", "--child", "--reps", &config.reps.to_string()])
        .args(args)
        .env("RAYON_NUM_THREADS", threads.to_string())
        .output()
        .with_context(|| format!("starting {}", exe.display()))?;
    if !output.status.success() {
        anyhow::bail!(
            "the {what} benchmark failed: {}",
            String::from_utf8_lossy(&output.stderr).trim()
        );
    }
    serde_json::from_slice(&output.stdout)
        .with_context(|| format!("reading the {what} benchmark's report"))
}

/// The gradient-worker table: each count in its own child process, `rounds` rounds in
/// turn (the machine's noise falls on every count alike), the median rate of each, and its
/// ratio to one worker's measured in the same run.
fn run_workers(config: &BenchConfig, counts: &[usize]) -> anyhow::Result<String> {
    let mut rates: Vec<Vec<f64>> = vec![Vec::new(); counts.len()];
    let mut staleness = vec![0.0; counts.len()];
    for _ in 0..config.rounds {
        for (i, &k) in counts.iter().enumerate() {
            let report = child(
                config,
                &["--gradient-workers", &k.to_string()],
                1,
                &format!("{k}-worker"),
            )?;
            rates[i].push(report["per_s"].as_f64().unwrap_or(f64::NAN));
            staleness[i] = report["staleness_mean"].as_f64().unwrap_or(f64::NAN);
        }
    }
    let median = |v: &[f64]| {
        let mut v = v.to_vec();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let medians: Vec<f64> = rates.iter().map(|r| median(r)).collect();
    let base = counts.iter().position(|&k| k == 1).map(|i| medians[i]);
    let rows: Vec<Value> = counts
        .iter()
        .enumerate()
        .map(|(i, &k)| {
            json!({
                "workers": k,
                "per_s": medians[i],
                "rounds": rates[i],
                "of_one_worker": base.map(|b| medians[i] / b),
                "staleness_mean": staleness[i],
            })
        })
        .collect();
    if config.json {
        return Ok(serde_json::to_string_pretty(&json!({
            "reps": config.reps,
            "rounds": config.rounds,
            "cores": std::thread::available_parallelism().map_or(1, |n| n.get()),
            "gradient_workers": rows,
        }))?);
    }
    let mut out = format!(
        "learner bench: gradient workers (each on 1 thread), combined update (A3C T={EPISODE_STEPS} \
         + SupCon {SUPCON_BATCH}), median of {} rounds of {} updates per worker, {} cores\n",
        config.rounds,
        config.reps * UPDATES_PER_WORKER,
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    out.push_str(&format!(
        "{:>7}  {:>9} {:>10} {:>11} {:>10}  {}\n",
        "workers", "updates/s", "ms/update", "of 1 worker", "staleness", "rounds (updates/s)"
    ));
    for row in &rows {
        let f = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
        let rounds: Vec<String> = row["rounds"]
            .as_array()
            .into_iter()
            .flatten()
            .map(|r| format!("{:.1}", f(r)))
            .collect();
        out.push_str(&format!(
            "{:>7}  {:>9.1} {:>10.2} {:>10.2}× {:>10.2}  {}\n",
            row["workers"],
            f(&row["per_s"]),
            1e3 / f(&row["per_s"]),
            f(&row["of_one_worker"]),
            f(&row["staleness_mean"]),
            rounds.join(" "),
        ));
    }
    Ok(out)
}

/// Runs one child per thread count and returns the report: a table, or JSON.
pub fn run(config: &BenchConfig) -> anyhow::Result<String> {
    if let Some(counts) = &config.gradient_workers {
        if config.device != DeviceKind::Cpu {
            anyhow::bail!("--gradient-workers measures the CPU learner (a GPU keeps one worker)");
        }
        return run_workers(config, counts);
    }
    let mut reports = Vec::new();
    for &threads in &config.threads {
        let device = config.device.to_string();
        let what = format!("{threads}-thread");
        reports.push(child(config, &["--device", &device], threads, &what)?);
    }
    let params = Policy::new(
        &ModelConfig::paper(4),
        SeededInit::inference_builder(0, &Device::Cpu),
    )?
    .n_params();
    let all = json!({ "reps": config.reps, "parameters": params, "runs": reports });
    if config.json {
        return Ok(serde_json::to_string_pretty(&all)?);
    }
    Ok(table(&all))
}

fn table(all: &Value) -> String {
    let mut out = format!(
        "learner bench: SPEC 4 network ({} parameters), median of {} runs\n",
        all["parameters"], all["reps"]
    );
    out.push_str(&format!(
        "{:>7}  {:<28} {:>9} {:>9} {:>8} {:>9} {:>10}\n",
        "threads", "measurement", "ms", "per s", "GFLOP", "GFLOP/s", "of matmul"
    ));
    for run in all["runs"].as_array().into_iter().flatten() {
        let threads = run["threads"].as_u64().unwrap_or(0);
        let f = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
        if run["device"] != "cpu" {
            out.push_str(&format!(
                "device {}, host threads {threads}\n",
                run["device"]
            ));
        }
        for m in run["measurements"].as_array().into_iter().flatten() {
            out.push_str(&format!(
                "{:>7}  {:<28} {:>9.2} {:>9.1} {:>8.3} {:>9.1} {:>9.0} %\n",
                threads,
                m["name"].as_str().unwrap_or("?"),
                f(&m["ms"]),
                f(&m["per_s"]),
                f(&m["gflop"]),
                f(&m["gflops"]),
                100.0 * f(&m["of_matmul"]),
            ));
        }
        out.push_str(&format!(
            "{:>7}  {:<28} {:>9} {:>9} {:>8} {:>9.1}\n",
            threads,
            format!("f32 matmul {}x{}", run["matmul_side"], run["matmul_side"]),
            "",
            "",
            "",
            f(&run["matmul_gflops"]),
        ));
        let agreement = &run["agreement"];
        if !agreement.is_null() {
            out.push_str(&format!(
                "against the CPU: loss {:.6} vs {:.6} (relative difference {:.1e}), gradient \
                 relative difference {:.1e}\n",
                f(&agreement["loss_device"]),
                f(&agreement["loss_cpu"]),
                f(&agreement["loss_rel_diff"]),
                f(&agreement["grad_rel_diff"]),
            ));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Counted layer by layer (FLOPs = 2 × multiply-adds): convs 2·21²·32·16·9 = 4,064,256,
    /// 2·11²·32·32·9 = 2,230,272, 2·6²·64·32·9 = 1,327,104 and 2·3²·64·64·9 = 663,552, together
    /// 8,285,184; the fc 2·576·256 = 294,912; so 8,580,096 per stack through the extractor.
    /// An acting step adds the gate 2·25·256 = 12,800, the LSTM 2·2·256·1024 = 1,048,576 and
    /// the heads 2·(2·256·128 + 128·3 + 128) = 132,096: 9,773,568 at batch 1.
    #[test]
    fn flops_counted_by_hand() {
        let f = Flops::of(&ModelConfig::paper(4));
        assert_eq!(f.conv_forward, 8_285_184);
        assert_eq!(
            f.conv_backward,
            4_064_256 + 2 * (2_230_272 + 1_327_104 + 663_552)
        );
        assert_eq!(f.conv_forward + f.fc, 8_580_096);
        assert_eq!(f.step(1), 9_773_568);
        assert_eq!(f.step(2), 12_800 + 2 * (9_773_568 - 12_800));
    }

    /// NGU's networks, layer by layer: the embedding's convs 2·21²·16·16·9 = 2,032,128,
    /// 2·11²·16·16·9 = 557,568, 2·6²·32·16·9 = 331,776, 2·3²·32·32·9 = 165,888 and its fc
    /// 2·288·32 = 18,432: 3,105,792. The RND trunk 2·21²·16·4·9 = 508,032 + 2·11²·32·16·9 =
    /// 1,115,136 + 2·6²·32·32·9 = 663,552 = 2,286,720; the target's head 2·1,152·64 = 147,456,
    /// the predictor's 2·1,152·128 + 2·128·64 = 311,296; the inverse MLP 2·64·128 + 2·128·3 =
    /// 17,152. A bonus pass: 3,105,792 + 2·2,286,720 + 147,456 + 311,296 = 8,137,984 per stack.
    #[test]
    fn ngu_flops_counted_by_hand() {
        let f = NguFlops::of();
        assert_eq!(f.embed, 3_105_792);
        assert_eq!(f.rnd_trunk, 2_286_720);
        assert_eq!((f.target_head, f.predictor_head), (147_456, 311_296));
        assert_eq!(f.inverse, 17_152);
        assert_eq!(f.bonus(1), 8_137_984);
        assert_eq!(
            f.update(2),
            2 * (2_286_720 + 147_456) + 3 * (2 * (3_105_792 + 2_286_720 + 311_296) + 17_152)
        );
    }
}

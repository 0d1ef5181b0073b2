//! `pqm bench`: throughput of the learning core.

use crate::train::AlgoArg;
use anyhow::{bail, Result};
use clap::{Args, Subcommand};
use pqm_core::{BitFlipTrainer, TrainConfig};
use std::time::Instant;

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Optimisation steps per second (sampling from the HER buffer, losses,
    /// backward, Adam, polyak) at batch 256; last line `steps_per_s=<n>`.
    TrainStep(TrainStepArgs),
    /// Fetch environment steps per second (random actions, a reset every 50
    /// steps), against raw `mj_step` x 20 on the same model, and for several
    /// environments side by side (one per thread); last line `steps_per_s=<n>`
    /// (one environment, one thread).
    Sim(SimArgs),
    /// The node suite on loopback: lockstep steps per second through
    /// fetch_sim -> aimer_node -> pqm_node against the same loop in one
    /// process, state-to-action and goal-to-target latencies; last line
    /// `steps_per_s=<n>` (through the nodes).
    Suite(crate::bench_suite::SuiteArgs),
    /// Fetch rendering: frames per second at each size, bare and to a GIF
    /// frame, beside MuJoCo's Python renderer on the same scene; last line
    /// `render_fps=<n>` (bare, last size).
    Render(crate::bench_render::RenderBenchArgs),
}

#[derive(Debug, Args)]
pub struct SimArgs {
    /// Environment: fetch-reach, fetch-push, fetch-slide or fetch-pick-and-place.
    #[arg(long, default_value = "fetch-push")]
    pub env: String,
    /// Timed steps per environment.
    #[arg(long, default_value_t = 5000)]
    pub steps: usize,
    /// Numbers of environments stepped side by side, one thread each.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4")]
    pub envs: Vec<usize>,
    /// Folder holding fetch/*.xml (default: $PQM_FETCH_ASSETS, then .deps/assets).
    #[arg(long)]
    pub assets: Option<std::path::PathBuf>,
}

#[derive(Debug, Args)]
pub struct TrainStepArgs {
    /// Environment: bitflip (discrete PQM or DQN), or a Fetch task
    /// (fetch-reach, fetch-push, fetch-slide, fetch-pick-and-place; PQM
    /// with the paper's sizes or DDPG+HER with the HER baselines' sizes).
    #[arg(long, default_value = "bitflip")]
    pub env: String,
    /// Learner whose update is timed.
    #[arg(long, value_enum, default_value = "pqm")]
    pub algo: AlgoArg,
    /// Threads for candle's CPU kernels.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Bits of the bit-flip environment.
    #[arg(long, default_value_t = 30)]
    pub bits: usize,
    /// Timed optimisation steps (after 100 warm-up steps).
    #[arg(long, default_value_t = 2000)]
    pub steps: usize,
    /// Episodes of random actions put in the buffer first (default: 2000
    /// on bit-flip, 200 on Fetch).
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Fetch: folder holding fetch/*.xml (default: $PQM_FETCH_ASSETS, then .deps/assets).
    #[arg(long)]
    pub assets: Option<std::path::PathBuf>,
    /// Fetch: where the networks run: cpu, cuda or cuda:N (CUDA needs a
    /// build with `--features cuda`).
    #[arg(long, default_value = "cpu")]
    pub device: String,
}

pub fn run(cmd: BenchCommand) -> Result<()> {
    match cmd {
        BenchCommand::TrainStep(args) => train_step(args),
        BenchCommand::Sim(args) => sim(args),
        BenchCommand::Suite(args) => crate::bench_suite::run(args),
        BenchCommand::Render(args) => crate::bench_render::run(args),
    }
}

/// Steps `steps` times with random actions and a reset every 50 steps;
/// returns the seconds taken.
fn run_env(env: &mut pqm_envs::fetch::FetchEnv, steps: usize, seed: u64) -> Result<f64> {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let actions: Vec<[f64; 4]> = (0..steps)
        .map(|_| std::array::from_fn(|_| rng.random_range(-1.0..1.0)))
        .collect();
    env.reset_f64(&mut rng);
    let start = Instant::now();
    for (i, a) in actions.iter().enumerate() {
        if i % pqm_envs::fetch::EPISODE_STEPS == 0 {
            env.reset_f64(&mut rng);
        }
        let s = env.step_f64(a)?;
        std::hint::black_box(&s);
    }
    Ok(start.elapsed().as_secs_f64())
}

fn sim(args: SimArgs) -> Result<()> {
    use pqm_envs::fetch::{find_assets, FetchEnv, FetchModel};
    let task = FetchModel::parse(&args.env)?;
    let assets = find_assets(args.assets.as_deref())?;
    let mut env = FetchEnv::new(task, &assets)?;
    run_env(&mut env, 200, 0)?; // warm-up
    let (step0, callback0) = env.physics_seconds();
    let secs = run_env(&mut env, args.steps, 1)?;
    let (step1, callback1) = env.physics_seconds();
    let env_rate = args.steps as f64 / secs;
    let raw_rate = args.steps as f64 / (step1 - step0);
    let mujoco_rate = args.steps as f64 / (step1 - step0 + callback1 - callback0);
    println!(
        "bench=sim impl=rust env={} threads=1 steps={} env_steps_per_s={env_rate:.1} mj_step_x20_per_s={raw_rate:.1} env_vs_mj_step_x20={:.3} mj_step_x20_plus_callback_per_s={mujoco_rate:.1} env_vs_all_mujoco_step_work={:.3}",
        task.name(),
        args.steps,
        env_rate / raw_rate,
        env_rate / mujoco_rate
    );
    for &n in &args.envs {
        let mut envs = (0..n)
            .map(|_| FetchEnv::new(task, &assets))
            .collect::<Result<Vec<_>, _>>()?;
        let start = Instant::now();
        let results: Vec<Result<f64>> = std::thread::scope(|scope| {
            let handles: Vec<_> = envs
                .iter_mut()
                .enumerate()
                .map(|(i, e)| scope.spawn(move || run_env(e, args.steps, 10 + i as u64)))
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().expect("bench thread"))
                .collect()
        });
        for r in results {
            r?;
        }
        let total = (n * args.steps) as f64 / start.elapsed().as_secs_f64();
        println!(
            "bench=sim impl=rust env={} envs={n} threads={n} total_steps_per_s={total:.1}",
            task.name()
        );
    }
    println!("steps_per_s={env_rate:.1}");
    Ok(())
}

fn train_step(args: TrainStepArgs) -> Result<()> {
    if args.threads == 0 {
        bail!("--threads must be at least 1");
    }
    crate::set_compute_threads(args.threads);
    if args.env != "bitflip" {
        return train_step_fetch(args);
    }
    if args.device != "cpu" {
        bail!(
            "--device {}: the bit-flip benchmark runs on the CPU; --device is for Fetch",
            args.device
        );
    }
    let config = TrainConfig::bitflip(args.bits, "first", args.algo.discrete()?, 1, 0);
    let batch = config.pqm.batch_size;
    let mut trainer = BitFlipTrainer::new(config, &candle_core::Device::Cpu)?;
    trainer.collect(args.episodes.unwrap_or(2000))?;
    for _ in 0..100 {
        trainer.train_step()?;
    }
    let start = Instant::now();
    for _ in 0..args.steps {
        trainer.train_step()?;
    }
    let secs = start.elapsed().as_secs_f64();
    let rate = args.steps as f64 / secs;
    println!(
        "bench=train-step impl=candle env=bitflip bits={} algo={} threads={} batch={batch} steps={} seconds={secs:.3}",
        args.bits,
        trainer.config().algo.name(),
        args.threads,
        args.steps
    );
    println!("steps_per_s={rate:.1}");
    Ok(())
}

/// One full continuous update on Fetch: for PQM the critic (both Bellman
/// terms and the term on the aimer's targets), the actor through the
/// frozen critic, the aimer through both frozen, then polyak of the target
/// networks; for DDPG critic, actor, polyak. Polyak runs after every step
/// here (training runs it once per cycle), so the figure is a lower bound
/// on the training loop's rate. The buffer holds random-action episodes of
/// the real environment, so HER relabels real achieved goals.
fn train_step_fetch(args: TrainStepArgs) -> Result<()> {
    use pqm_core::continuous::ContinuousTrainConfig;
    use pqm_core::continuous::{assemble, EnvFacts};
    use pqm_core::replay::Episode;
    use pqm_core::Agent;
    use pqm_envs::fetch::{find_assets, FetchEnv, FetchModel};
    use pqm_envs::GoalEnv;
    use rand::{Rng, SeedableRng};
    let Ok(task) = FetchModel::parse(&args.env) else {
        bail!(
            "unknown environment `{}` for this benchmark: valid environments are bitflip, {}",
            args.env,
            FetchModel::NAMES.join(", ")
        );
    };
    let algo = args.algo.continuous()?;
    let config = ContinuousTrainConfig::fetch(&args.env, algo, 1, 0);
    let batch = config.pqm.batch_size;
    // The replay's shape, goal coordinates and state layout: the env's.
    let mut env = FetchEnv::new(task, &find_assets(args.assets.as_deref())?)?;
    let facts = EnvFacts::of_env(&env, &args.env)?;
    let shape = facts.shape;
    let device = pqm_core::device::parse_device(&args.device)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut agent = assemble(&config, &facts, &mut rng, &device)?;
    let mut buffer = config.replay_buffer(shape, facts.goal_indices.clone());
    for _ in 0..args.episodes.unwrap_or(200) {
        let (s0, goal) = env.reset(&mut rng);
        let mut ep = Episode {
            states: s0,
            actions: Vec::new(),
            goal,
        };
        for _ in 0..shape.episode_len {
            let a: Vec<f32> = (0..shape.action_dim)
                .map(|_| rng.random_range(-1.0f32..1.0))
                .collect();
            let step = env.step(&pqm_envs::Action::Continuous(a.clone()))?;
            ep.states.extend_from_slice(&step.state);
            ep.actions.extend(a);
        }
        buffer.push(&ep);
        agent.observe(0, &ep)?;
    }
    let mut step = || -> Result<()> {
        agent.train_step(0, &buffer, &mut rng)?;
        agent.end_cycle()?;
        Ok(())
    };
    for _ in 0..20 {
        step()?;
    }
    let start = Instant::now();
    for _ in 0..args.steps {
        step()?;
    }
    let secs = start.elapsed().as_secs_f64();
    println!(
        "bench=train-step impl=candle env={} algo={} device={} threads={} batch={batch} steps={} seconds={secs:.3}",
        args.env,
        algo.name(),
        args.device,
        args.threads,
        args.steps
    );
    println!("steps_per_s={:.1}", args.steps as f64 / secs);
    Ok(())
}

//! `pqm train`: one run per seed, side by side on the available cores.

use crate::plot;
use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use pqm_core::curve::{write_csv, EpochRecord};
use pqm_core::{Algo, BitFlipTrainer, EnvSpec, TrainConfig};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Learner choice on the command line.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum AlgoArg {
    /// Planning quasi-metric with an aimer (the paper's method).
    Pqm,
    /// DQN + HER baseline (bit-flip).
    Dqn,
    /// DDPG + HER baseline (Fetch).
    Ddpg,
}

impl From<AlgoArg> for Algo {
    fn from(a: AlgoArg) -> Self {
        match a {
            AlgoArg::Pqm => Algo::Pqm,
            AlgoArg::Dqn => Algo::Dqn,
            AlgoArg::Ddpg => Algo::Ddpg,
        }
    }
}

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Environment: bitflip, fetch-reach, fetch-push, fetch-slide or
    /// fetch-pick-and-place.
    #[arg(long, default_value = "bitflip")]
    pub env: String,
    /// Number of bits of the bit-flip environment (the paper uses 30).
    #[arg(long, default_value_t = 30)]
    pub bits: usize,
    /// Task: `first` (bits 0..n/2), `last` (bits n/2..n), or explicit bit
    /// indices such as `0,1,5`.
    #[arg(long, default_value = "first")]
    pub task: String,
    /// Learner: `pqm` (quasi-metric + aimer), `dqn` (DQN+HER, bit-flip) or
    /// `ddpg` (DDPG+HER, Fetch).
    #[arg(long, value_enum, default_value = "pqm")]
    pub algo: AlgoArg,
    /// Epochs (default: 500 on bit-flip, 50 on Fetch; with --resume, the
    /// run's planned total). Bit-flip: 16 episodes then 40 optimisation
    /// steps of batch 256. Fetch: 50 cycles of --episodes-per-cycle
    /// episodes, 40 optimisation steps and a target-network update each.
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Seed of a single run.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Several seeds (e.g. `1,2,3`): one run each in DIR/seed<K>/, and
    /// DIR/curve.png with the mean and ±1 std bands (overrides --seed).
    #[arg(long, value_delimiter = ',')]
    pub seeds: Option<Vec<u64>>,
    /// Output folder: curve.csv, curve.png and model/ (the checkpoint).
    #[arg(long, required_unless_present = "resume")]
    pub out: Option<PathBuf>,
    /// Fetch: continue the run in RUN_DIR from its last epoch (networks,
    /// optimisers, normalisers, replay buffer, RNG state, curve), writing
    /// into RUN_DIR; with --seeds, RUN_DIR/seed<K> for each seed.
    #[arg(long, value_name = "RUN_DIR", conflicts_with_all = ["out", "transfer_from"])]
    pub resume: Option<PathBuf>,
    /// Start from another PQM run's metric (transfer): a run folder written
    /// by `pqm train`; with --seeds, RUN_DIR/seed<K> is used when present.
    /// A fresh aimer is trained and the metric fine-tuned. Fetch: the
    /// critic, actor, their target networks and the input normalisers are
    /// taken (e.g. from fetch-pick-and-place into fetch-push, figure 6),
    /// with the source's --hidden sizes.
    #[arg(long, value_name = "RUN_DIR")]
    pub transfer_from: Option<PathBuf>,
    /// Fetch PQM, one arm serving several tasks: the tasks, each with its
    /// own aimer on the one metric and actor (e.g. `reach,push,pick_and_place`
    /// on `--env fetch-pick-and-place`, gripper free). Built-in names are
    /// `reach`, `push`, `slide`, `pick_and_place`; others come from
    /// --task-file. Every cycle runs --episodes-per-cycle episodes of each.
    #[arg(long, value_delimiter = ',', value_name = "TASK,...")]
    pub tasks: Option<Vec<String>>,
    /// Fetch PQM with --tasks: a YAML list of task definitions (name,
    /// coordinates, region, tolerance: see params/tasks.yaml) that --tasks
    /// may name beside the built-in ones.
    #[arg(long, value_name = "FILE", requires = "tasks")]
    pub task_file: Option<PathBuf>,
    /// Fetch PQM with --tasks and --transfer-from: start TASK's aimer from
    /// the source run's SOURCE_TASK aimer (repeatable; a single-task
    /// source's aimer is its environment's task, e.g. `pick_and_place`).
    #[arg(long, value_name = "TASK=SOURCE_TASK", requires = "transfer_from")]
    pub aimer_from: Vec<String>,
    /// Fetch PQM with several tasks: TASK takes N turns of every round of
    /// optimisation steps, the tasks not named one (repeatable or
    /// comma-separated; e.g. `pick_and_place=6,push=3`: of a cycle's 40
    /// steps reach gets 4, push 12, pick-and-place 24). With --resume, a
    /// step from the run's next epoch on, recorded in config.yaml
    /// (`task_turns`).
    #[arg(long, value_name = "TASK=N", value_delimiter = ',')]
    pub task_turns: Vec<String>,
    /// Fetch PQM with --tasks and --transfer-from: train the aimers alone
    /// on the source's metric and actor, which never change (a new task
    /// learnt on a trained metric, as `trainer_node new_task` does online;
    /// compare with the same tasks from scratch).
    #[arg(long, requires_all = ["tasks", "transfer_from"])]
    pub freeze_metric: bool,
    /// Epsilon of the epsilon-greedy exploration during training episodes.
    #[arg(long, default_value_t = pqm_core::config::BITFLIP_EPSILON)]
    pub epsilon: f64,
    /// Greedy test episodes after each epoch (default: 50 on bit-flip, 10 on Fetch).
    #[arg(long)]
    pub test_episodes: Option<usize>,
    /// Fetch: episodes per cycle, run side by side (one HER-baselines worker: 2).
    #[arg(long, default_value_t = 2)]
    pub episodes_per_cycle: usize,
    /// Fetch: hidden layers of critic and actor (PQM) or of both DDPG
    /// networks (default: the paper's 512,512,512 for PQM, 256,256,256 for DDPG).
    #[arg(long, value_delimiter = ',')]
    pub hidden: Option<Vec<usize>>,
    /// Fetch PQM: hidden layers of the aimer (default 256,256,256).
    #[arg(long, value_delimiter = ',')]
    pub aimer_hidden: Option<Vec<usize>>,
    /// Fetch PQM: a YAML file of the PQM's hyper-parameters (the `pqm:`
    /// section of a run's config.yaml: lambda1, lambda2, max_steps,
    /// other_targets, aimer_target_weight, ...); fields it leaves out keep
    /// their defaults, unknown ones are refused. --hidden/--aimer-hidden
    /// still apply on top.
    #[arg(long, value_name = "FILE")]
    pub pqm_config: Option<PathBuf>,
    /// Fetch: share of the sampled transitions drawn from episodes whose
    /// object moved more than --moved-min-motion (0..=1; 0, the default,
    /// samples uniformly as the paper does). Ours: on Push, PQM's own
    /// exploration stops pushing the puck and this keeps the pushes it
    /// had in every batch (docs/RESULTS.md).
    #[arg(long, default_value_t = 0.0)]
    pub moved_share: f64,
    /// Fetch: how far (metres) an episode's object must get from its start
    /// to count as moved for --moved-share.
    #[arg(long, default_value_t = 0.05)]
    pub moved_min_motion: f32,
    /// Fetch pick-and-place: share of the training episodes (0..=1) that
    /// start with the object already held a few centimetres above the table
    /// (a scripted grasp with the real physics after the reset): the HER
    /// paper's exploration aid for this task. Test episodes and evaluations
    /// always start as the paper's. 0, the default, is the paper's set-up.
    #[arg(long)]
    pub grasped_start: Option<f64>,
    /// Fetch: Adam learning rate of every network (default 1e-3, the HER
    /// baselines'). With --resume, a step to this rate from the run's next
    /// epoch on, for a run whose curve oscillates; the optimiser moments
    /// carry over and config.yaml records the step (`lr_steps`).
    #[arg(long)]
    pub lr: Option<f64>,
    /// Fetch: folder holding fetch/*.xml (default: $PQM_FETCH_ASSETS, then .deps/assets).
    #[arg(long)]
    pub assets: Option<PathBuf>,
    /// Runs trained at once (default: one per core, at most one per seed).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Write the checkpoint every this many epochs (and at the end).
    #[arg(long, default_value_t = 50)]
    pub checkpoint_every: usize,
    /// Where the networks train: cpu, cuda or cuda:N (CUDA needs a build
    /// with `--features cuda`). Environments, replay and normalisers stay
    /// on the CPU; a resumed run may change device.
    #[arg(long, default_value = "cpu")]
    pub device: String,
}

/// One run to train: its configuration and output folder.
#[derive(Debug, Clone)]
pub struct Job {
    pub config: TrainConfig,
    pub out: PathBuf,
    pub label: String,
}

/// A progress bar (hidden when stdout is not a terminal).
pub fn progress_group() -> MultiProgress {
    if std::io::stdout().is_terminal() {
        MultiProgress::new()
    } else {
        MultiProgress::with_draw_target(ProgressDrawTarget::hidden())
    }
}

/// Trains one run, writing curve.csv, curve.png and model/ under `job.out`.
pub fn train_one(
    job: &Job,
    bar: &ProgressBar,
    checkpoint_every: usize,
) -> Result<Vec<EpochRecord>> {
    let device = candle_core::Device::Cpu;
    let mut trainer = BitFlipTrainer::new(job.config.clone(), &device)
        .with_context(|| format!("cannot start run {}", job.label))?;
    std::fs::create_dir_all(&job.out)
        .with_context(|| format!("cannot create {}", job.out.display()))?;
    let mut records = Vec::with_capacity(job.config.epochs);
    for epoch in 1..=job.config.epochs {
        let rec = trainer.run_epoch()?;
        bar.set_message(format!(
            "{} success {:.2} time-to-goal {:.1}",
            job.label, rec.success_rate, rec.median_time_to_goal
        ));
        bar.inc(1);
        records.push(rec);
        if epoch % checkpoint_every.max(1) == 0 || epoch == job.config.epochs {
            trainer.save(&job.out)?;
            write_csv(&job.out.join("curve.csv"), &records)?;
        }
    }
    plot::single_curve(&job.out.join("curve.png"), &job.label, &records)?;
    Ok(records)
}

/// Trains `jobs` with `workers` at a time; results are in job order.
pub fn train_many(
    jobs: &[Job],
    workers: usize,
    checkpoint_every: usize,
) -> Vec<Result<Vec<EpochRecord>>> {
    in_parallel(
        jobs,
        workers,
        |job| job.config.epochs as u64,
        |job| job.label.clone(),
        |job, bar| train_one(job, bar, checkpoint_every),
    )
}

/// Runs `train` on every job, `workers` at a time, each with its own
/// progress bar of `len(job)` epochs; results are in job order.
pub fn in_parallel<J: Sync>(
    jobs: &[J],
    workers: usize,
    len: impl Fn(&J) -> u64 + Sync,
    label: impl Fn(&J) -> String + Sync,
    train: impl Fn(&J, &ProgressBar) -> Result<Vec<EpochRecord>> + Sync,
) -> Vec<Result<Vec<EpochRecord>>> {
    let group = progress_group();
    let style =
        ProgressStyle::with_template("{bar:30} {pos:>4}/{len} epochs {elapsed_precise} {msg}")
            .expect("valid template");
    let next = Mutex::new(0usize);
    let results: Vec<Mutex<Option<Result<Vec<EpochRecord>>>>> =
        jobs.iter().map(|_| Mutex::new(None)).collect();
    std::thread::scope(|scope| {
        for _ in 0..workers.max(1).min(jobs.len()) {
            scope.spawn(|| loop {
                let i = {
                    let mut n = next.lock().expect("job counter");
                    let i = *n;
                    *n += 1;
                    i
                };
                let Some(job) = jobs.get(i) else { break };
                let bar = group.add(ProgressBar::new(len(job)).with_style(style.clone()));
                let result = train(job, &bar);
                bar.finish();
                if let Ok(records) = &result {
                    if let Some(last) = records.last() {
                        tracing::info!(
                            run = %label(job),
                            success = last.success_rate,
                            time_to_goal = last.median_time_to_goal,
                            wall_s = format!("{:.1}", last.wall_s),
                            "finished"
                        );
                    }
                }
                *results[i].lock().expect("result slot") = Some(result);
            });
        }
    });
    results
        .into_iter()
        .map(|r| r.into_inner().expect("result slot").expect("every job ran"))
        .collect()
}

/// Default number of runs trained at once.
pub fn default_workers(runs: usize) -> usize {
    std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(runs)
        .max(1)
}

/// The transfer source of a seed: `dir/seed<K>` when it exists, else `dir`.
pub fn transfer_source(dir: &Path, seed: u64) -> PathBuf {
    let per_seed = dir.join(format!("seed{seed}"));
    if per_seed.join("model").exists() {
        per_seed
    } else {
        dir.to_path_buf()
    }
}

pub fn run(args: TrainArgs) -> Result<()> {
    crate::set_compute_threads(1);
    if let Ok(task) = pqm_envs::fetch::FetchTask::parse(&args.env) {
        return crate::train_fetch::run(&args, task);
    }
    if args.resume.is_some() {
        bail!("--resume is for Fetch runs; a bit-flip run is short enough to run again");
    }
    if args.device != "cpu" {
        bail!(
            "--device {}: bit-flip trains on the CPU (its networks are too small for a GPU to help); --device is for Fetch runs",
            args.device
        );
    }
    let out = args
        .out
        .clone()
        .expect("clap requires --out without --resume");
    let epochs = args.epochs.unwrap_or(500);
    if !EnvSpec::VALID.contains(&args.env.as_str()) {
        bail!(
            "unknown environment `{}`: valid environments are {}, {}",
            args.env,
            EnvSpec::VALID.join(", "),
            pqm_envs::fetch::FetchTask::NAMES.join(", ")
        );
    }
    let multi = args.seeds.is_some();
    let seeds = args.seeds.clone().unwrap_or_else(|| vec![args.seed]);
    let jobs: Vec<Job> = seeds
        .iter()
        .map(|&seed| {
            let mut config =
                TrainConfig::bitflip(args.bits, &args.task, args.algo.into(), seed, epochs);
            config.env.name = args.env.clone();
            config.epsilon = args.epsilon;
            config.test_episodes = args.test_episodes.unwrap_or(config.test_episodes);
            config.transfer_from = args
                .transfer_from
                .as_deref()
                .map(|d| transfer_source(d, seed));
            let out = if multi {
                out.join(format!("seed{seed}"))
            } else {
                out.clone()
            };
            Job {
                label: format!("{}-{}-seed{seed}", config.algo.name(), config.env.task),
                config,
                out,
            }
        })
        .collect();
    // Fail fast on bad configuration before any thread starts.
    for job in &jobs {
        job.config.validate()?;
        if let Some(src) = &job.config.transfer_from {
            pqm_core::train::read_manifest(src)
                .with_context(|| format!("--transfer-from {}", src.display()))?;
        }
    }
    let workers = args.jobs.unwrap_or_else(|| default_workers(jobs.len()));
    let results = train_many(&jobs, workers, args.checkpoint_every);
    let mut curves = Vec::new();
    for (job, result) in jobs.iter().zip(results) {
        let records = result.with_context(|| format!("run {} failed", job.label))?;
        let last = records.last().copied();
        if let Some(last) = last {
            println!(
                "{}: final success_rate={:.3} median_time_to_goal={:.1} wall_s={:.1} -> {}",
                job.label,
                last.success_rate,
                last.median_time_to_goal,
                last.wall_s,
                job.out.display()
            );
        }
        curves.push(records);
    }
    if multi {
        let label = format!("{} {}", args.algo_name(), args.task);
        plot::write_mean_csv(&out.join("curve_mean.csv"), &curves)?;
        plot::band_curves(
            &out.join("curve.png"),
            &format!("bit-flip {} bits", args.bits),
            &[(label, curves)],
        )?;
        println!("mean curve: {}", out.join("curve.png").display());
    }
    Ok(())
}

impl TrainArgs {
    pub fn algo_name(&self) -> &'static str {
        Algo::from(self.algo).name()
    }
}

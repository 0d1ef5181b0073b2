//! `pqm train`: one run per seed, side by side on the available cores.

use crate::plot;
pub use crate::train_args::{AlgoArg, TrainArgs};
use anyhow::{bail, Context, Result};
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use pqm_core::config::{BITFLIP_BITS, BITFLIP_EPOCHS};
use pqm_core::curve::{write_csv, EpochRecord};
use pqm_core::{BitFlipTrainer, EnvSpec, TrainConfig};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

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
        args.refuse_inapplicable(true)?;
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
    let epochs = args.epochs.unwrap_or(BITFLIP_EPOCHS);
    if !EnvSpec::VALID.contains(&args.env.as_str()) {
        bail!(
            "unknown environment `{}`: valid environments are {}, {}",
            args.env,
            EnvSpec::VALID.join(", "),
            pqm_envs::fetch::FetchTask::NAMES.join(", ")
        );
    }
    args.refuse_inapplicable(false)?;
    let multi = args.seeds.is_some();
    let seeds = args.seed_list();
    let (bits, task) = (
        args.bits.unwrap_or(BITFLIP_BITS),
        args.task.clone().unwrap_or_else(|| "first".into()),
    );
    let jobs: Vec<Job> = seeds
        .iter()
        .map(|&seed| {
            let mut config = TrainConfig::bitflip(bits, &task, args.algo.into(), seed, epochs);
            config.env.name = args.env.clone();
            config.epsilon = args.epsilon.unwrap_or(config.epsilon);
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
        let label = format!("{} {task}", args.algo_name());
        plot::write_mean_csv(&out.join("curve_mean.csv"), &curves)?;
        plot::band_curves(
            &out.join("curve.png"),
            &format!("bit-flip {bits} bits"),
            &[(label, curves)],
        )?;
        println!("mean curve: {}", out.join("curve.png").display());
    }
    Ok(())
}

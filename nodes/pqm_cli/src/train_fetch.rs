//! `pqm train --env fetch-*`: continuous PQM or DDPG+HER on a Fetch task,
//! one run per seed side by side on the cores, each resumable.

use crate::plot;
use crate::train::{default_workers, in_parallel, TrainArgs};
use anyhow::{bail, Context, Result};
use indicatif::ProgressBar;
use pqm_core::continuous::trainer::{resume_path, EnvFactory};
use pqm_core::continuous::{
    ContinuousPqmConfig, ContinuousTrainConfig, ContinuousTrainer, ResumeOverrides, FETCH_EPOCHS,
};
use pqm_core::curve::{write_csv, EpochRecord};
use pqm_envs::fetch::{find_assets, FetchEnv, FetchTask};
use pqm_envs::GoalEnv;
use std::path::PathBuf;

/// One Fetch run: a fresh configuration, or a folder to resume.
struct FetchJob {
    label: String,
    out: PathBuf,
    start: Start,
    epochs: usize,
    /// Transfer: the PQM run whose metric and actor this one starts from.
    transfer: Option<PathBuf>,
    /// Aimers taken from the transfer source, `(task, source_task)`.
    aimer_from: Vec<(String, String)>,
}

enum Start {
    New(Box<ContinuousTrainConfig>),
    Resume(ResumeOverrides),
}

pub fn run(args: &TrainArgs, task: FetchTask) -> Result<()> {
    if args.transfer_from.is_some() && !matches!(args.algo, crate::train::AlgoArg::Pqm) {
        bail!("--transfer-from needs --algo pqm: only PQM has a metric and actor to transfer");
    }
    if args.resume.is_some()
        && (args.hidden.is_some()
            || args.aimer_hidden.is_some()
            || args.pqm_config.is_some()
            || args.grasped_start.is_some())
    {
        bail!(
            "--hidden/--aimer-hidden/--pqm-config/--grasped-start cannot change with --resume: the run keeps its configuration"
        );
    }
    let pqm_config = args
        .pqm_config
        .as_deref()
        .map(read_pqm_config)
        .transpose()?;
    let device = pqm_core::device::parse_device(&args.device)?;
    let assets = find_assets(args.assets.as_deref())?;
    let multi = args.seeds.is_some();
    let seeds = args.seed_list();
    let root = args
        .resume
        .clone()
        .or_else(|| args.out.clone())
        .expect("clap requires --out or --resume");
    // The trainer sets the training aid (grasped starts) from the run's
    // configuration, so a resumed run keeps its own.
    let factory: EnvFactory = Box::new(move |space| {
        let env = match space {
            None => FetchEnv::new(task, &assets)?,
            Some(space) => FetchEnv::with_goal_space(task, space.clone(), &assets)?,
        };
        Ok(Box::new(env) as Box<dyn GoalEnv>)
    });
    let tasks = match &args.tasks {
        Some(names) if args.resume.is_none() => {
            if !matches!(args.algo, crate::train::AlgoArg::Pqm) {
                bail!("--tasks needs --algo pqm: one aimer per task on one metric");
            }
            resolve_tasks(names, args.task_file.as_deref())?
        }
        Some(_) => bail!("--tasks cannot change with --resume: the run keeps its tasks"),
        None => Vec::new(),
    };
    let aimer_from = args
        .aimer_from
        .iter()
        .map(|pair| match pair.split_once('=') {
            Some((t, s)) if !t.is_empty() && !s.is_empty() => Ok((t.to_string(), s.to_string())),
            _ => bail!("--aimer-from {pair}: expected TASK=SOURCE_TASK, e.g. push=pick_and_place"),
        })
        .collect::<Result<Vec<_>>>()?;
    let task_turns = args
        .task_turns
        .iter()
        .map(|pair| match pair.split_once('=').map(|(t, n)| (t, n.parse::<u32>())) {
            Some((t, Ok(n))) if !t.is_empty() => Ok((t.to_string(), n)),
            _ => bail!("--task-turns {pair}: expected TASK=N with N a whole number, e.g. pick_and_place=6"),
        })
        .collect::<Result<Vec<_>>>()?;
    let mut jobs = Vec::new();
    for &seed in &seeds {
        let out = if multi {
            root.join(format!("seed{seed}"))
        } else {
            root.clone()
        };
        let label = format!("{}-{}-seed{seed}", args.algo_name(), task.name());
        let job = if args.resume.is_some() {
            let path = resume_path(&out);
            if !path.exists() {
                bail!(
                    "--resume {}: {} does not exist (a run folder written by `pqm train --env fetch-*` holds it)",
                    root.display(),
                    path.display()
                );
            }
            FetchJob {
                label,
                out,
                start: Start::Resume(ResumeOverrides {
                    epochs: args.epochs,
                    lr: args.lr,
                    task_turns: (!task_turns.is_empty()).then(|| task_turns.clone()),
                }),
                epochs: args.epochs.unwrap_or(0),
                transfer: None,
                aimer_from: Vec::new(),
            }
        } else {
            let epochs = args.epochs.unwrap_or(FETCH_EPOCHS);
            let mut config =
                ContinuousTrainConfig::fetch(task.name(), args.algo.into(), seed, epochs);
            config.episodes_per_cycle =
                args.episodes_per_cycle.unwrap_or(config.episodes_per_cycle);
            config.moved_share = args.moved_share.unwrap_or(config.moved_share);
            config.moved_min_motion = args.moved_min_motion.unwrap_or(config.moved_min_motion);
            config.grasped_start_share = args.grasped_start.unwrap_or(0.0);
            config.tasks = tasks.clone();
            config.frozen_metric = args.freeze_metric;
            if let Some(pqm) = &pqm_config {
                config.pqm = pqm.clone();
            }
            let transfer = args
                .transfer_from
                .as_deref()
                .map(|dir| crate::train::transfer_source(dir, seed));
            if let Some(source) = &transfer {
                // The metric's sizes are the source's unless --hidden says otherwise.
                let src = pqm_core::continuous::trainer::read_run_config(source)
                    .context("--transfer-from")?;
                if src.algo != pqm_core::Algo::Pqm {
                    bail!(
                        "--transfer-from {}: a {} run has no metric to transfer (it needs a PQM run)",
                        source.display(),
                        src.algo.name()
                    );
                }
                config.pqm.hidden = src.pqm.hidden.clone();
            }
            if let Some(n) = args.test_episodes {
                config.test_episodes = n;
            }
            if let Some(lr) = args.lr {
                config.pqm.adam.lr = lr;
                config.ddpg.adam.lr = lr;
            }
            if let Some(h) = &args.hidden {
                config.pqm.hidden = h.clone();
                config.ddpg.hidden = h.clone();
            }
            if let Some(h) = &args.aimer_hidden {
                config.pqm.aimer_hidden = h.clone();
            }
            if !task_turns.is_empty() {
                config.set_task_turns(1, &task_turns)?;
            }
            config.validate()?;
            FetchJob {
                label,
                out,
                start: Start::New(Box::new(config)),
                epochs,
                transfer,
                aimer_from: aimer_from.clone(),
            }
        };
        jobs.push(job);
    }
    let workers = args.jobs.unwrap_or_else(|| default_workers(jobs.len()));
    let results = in_parallel(
        &jobs,
        workers,
        |job| job.epochs as u64,
        |job| job.label.clone(),
        |job, bar| train_one(job, &factory, &device, bar),
    );
    let mut curves = Vec::new();
    for (job, result) in jobs.iter().zip(results) {
        curves.push(result.with_context(|| format!("run {} failed", job.label))?);
    }
    if multi {
        plot::write_mean_csv(&root.join("curve_mean.csv"), &curves)?;
        plot::band_curves(
            &root.join("curve.png"),
            task.name(),
            &[(args.algo_name().to_string(), curves)],
        )?;
    }
    Ok(())
}

/// Reads a `--pqm-config` file: the PQM's hyper-parameters in YAML.
fn read_pqm_config(path: &std::path::Path) -> Result<ContinuousPqmConfig> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("--pqm-config {}: cannot read it", path.display()))?;
    serde_norway::from_str(&text)
        .with_context(|| format!("--pqm-config {}: not a PQM configuration", path.display()))
}

/// Trains (or continues) one run to its planned epochs; the curve and the
/// checkpoint (with the resume state) are written after every epoch, so a
/// run cut short keeps its partial curve and resumes from its last epoch.
fn train_one(
    job: &FetchJob,
    factory: &EnvFactory,
    device: &candle_core::Device,
    bar: &ProgressBar,
) -> Result<Vec<EpochRecord>> {
    let mut trainer = match &job.start {
        Start::New(config) => {
            let mut trainer = ContinuousTrainer::new((**config).clone(), factory, device)?;
            if let Some(source) = &job.transfer {
                trainer
                    .transfer_with_aimers(source, &job.aimer_from)
                    .with_context(|| format!("--transfer-from {}", source.display()))?;
                tracing::info!(run = %job.label, from = %source.display(), "metric and actor transferred");
            }
            trainer
        }
        Start::Resume(overrides) => {
            let trainer = ContinuousTrainer::resume(&job.out, overrides.clone(), factory, device)
                .with_context(|| format!("cannot resume {}", job.out.display()))?;
            if let Some(lr) = overrides.lr {
                tracing::info!(run = %job.label, from_epoch = trainer.epoch() + 1, lr, "learning rate stepped");
            }
            if let Some(turns) = trainer.config().task_turns.last() {
                tracing::info!(run = %job.label, from_epoch = turns.from_epoch, turns = ?turns.turns, "optimisation turns per task");
            }
            trainer
        }
    };
    std::fs::create_dir_all(&job.out)
        .with_context(|| format!("cannot create {}", job.out.display()))?;
    let planned = trainer.config().epochs;
    bar.set_length(planned as u64);
    bar.set_position(trainer.epoch() as u64);
    if trainer.epoch() > 0 {
        tracing::info!(run = %job.label, epoch = trainer.epoch(), planned, "resumed");
    }
    while trainer.epoch() < planned {
        let rec = trainer.run_epoch()?;
        tracing::info!(
            run = %job.label,
            epoch = rec.epoch,
            success = rec.success_rate,
            time_to_goal = rec.median_time_to_goal,
            wall_s = format!("{:.1}", rec.wall_s),
            "epoch"
        );
        bar.set_message(format!("{} success {:.2}", job.label, rec.success_rate));
        bar.inc(1);
        write_csv(&job.out.join("curve.csv"), trainer.records())?;
        if !trainer.task_records().is_empty() {
            write_task_csv(&job.out.join("task_curve.csv"), trainer.task_records())?;
            let last: Vec<String> = trainer
                .task_records()
                .iter()
                .rev()
                .take(trainer.task_names().len())
                .rev()
                .map(|t| format!("{} {:.2}", t.task, t.success_rate))
                .collect();
            tracing::info!(run = %job.label, epoch = rec.epoch, tasks = %last.join(", "), "task success");
        }
        trainer.save(&job.out)?;
    }
    let records = trainer.records().to_vec();
    plot::single_curve(&job.out.join("curve.png"), &job.label, &records)?;
    if let Some(last) = records.last() {
        let (env_steps, opt_steps) = trainer.steps();
        println!(
            "{}: final success_rate={:.3} median_time_to_goal={:.1} env_steps={env_steps} opt_steps={opt_steps} wall_s={:.1} dropped_episodes={} -> {}",
            job.label,
            last.success_rate,
            last.median_time_to_goal,
            last.wall_s,
            trainer.dropped_episodes(),
            job.out.display()
        );
    }
    Ok(records)
}

/// The goal spaces `--tasks` names: built-in ones, or those of `--task-file`
/// (which may redefine a built-in name). The error names the unknown task.
fn resolve_tasks(
    names: &[String],
    task_file: Option<&std::path::Path>,
) -> Result<Vec<pqm_envs::GoalSpace>> {
    let defined = match task_file {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("--task-file {}: cannot read it", path.display()))?;
            pqm_envs::goal_space::parse_goal_spaces(&text, true)
                .with_context(|| format!("--task-file {}", path.display()))?
        }
        None => Vec::new(),
    };
    let spaces = pqm_envs::goal_space::resolve(names, &defined).context("--tasks")?;
    pqm_envs::goal_space::check_goal_spaces(&spaces, true).context("--tasks")?;
    Ok(spaces)
}

/// Writes the per-task test success of a multi-task run as CSV.
fn write_task_csv(
    path: &std::path::Path,
    records: &[pqm_core::continuous::trainer::TaskRecord],
) -> Result<()> {
    let mut s = String::from("epoch,task,success_rate,median_time_to_goal\n");
    for r in records {
        s.push_str(&format!(
            "{},{},{:.4},{:.2}\n",
            r.epoch, r.task, r.success_rate, r.median_time_to_goal
        ));
    }
    pqm_core::checkpoint::write_atomic(path, s.as_bytes())?;
    Ok(())
}

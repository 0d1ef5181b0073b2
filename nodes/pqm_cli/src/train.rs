//! `pqm train`: one run per seed, side by side on the available cores,
//! every run — bit-flip or Fetch, new or resumed — through one epoch
//! driver ([`train_one`]) over the core's one training loop.

use crate::plot;
pub use crate::train_args::{AlgoArg, TrainArgs};
use anyhow::{Context, Result};
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use pqm_core::continuous::trainer::{EnvFactory, TaskRecord};
use pqm_core::continuous::{ContinuousTrainConfig, ContinuousTrainer, ResumeOverrides};
use pqm_core::curve::{write_csv, EpochRecord};
use pqm_core::{BitFlipTrainer, TrainConfig};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// A run in progress, of either environment family: what the epoch
/// driver needs of it.
pub trait EpochRun {
    fn run_epoch(&mut self) -> pqm_core::Result<EpochRecord>;
    /// Epochs completed.
    fn epoch(&self) -> usize;
    /// Epochs the run is to have.
    fn planned(&self) -> usize;
    fn records(&self) -> &[EpochRecord];
    /// Per task, its success after each epoch (runs of several tasks).
    fn task_records(&self) -> &[TaskRecord] {
        &[]
    }
    fn save(&self, out: &Path) -> pqm_core::Result<()>;
    /// The closing line's figures after the run's `label` (the core's
    /// one `closing_line`).
    fn summary(&self, last: &EpochRecord) -> String;
    /// Whether each epoch is logged (Fetch epochs take minutes).
    fn logs_epochs(&self) -> bool {
        false
    }
}

impl EpochRun for BitFlipTrainer {
    fn run_epoch(&mut self) -> pqm_core::Result<EpochRecord> {
        BitFlipTrainer::run_epoch(self)
    }
    fn epoch(&self) -> usize {
        BitFlipTrainer::epoch(self)
    }
    fn planned(&self) -> usize {
        self.config().epochs
    }
    fn records(&self) -> &[EpochRecord] {
        BitFlipTrainer::records(self)
    }
    fn save(&self, out: &Path) -> pqm_core::Result<()> {
        BitFlipTrainer::save(self, out)
    }
    fn summary(&self, last: &EpochRecord) -> String {
        self.closing_line(last)
    }
}

impl EpochRun for ContinuousTrainer {
    fn run_epoch(&mut self) -> pqm_core::Result<EpochRecord> {
        ContinuousTrainer::run_epoch(self)
    }
    fn epoch(&self) -> usize {
        ContinuousTrainer::epoch(self)
    }
    fn planned(&self) -> usize {
        self.config().epochs
    }
    fn records(&self) -> &[EpochRecord] {
        ContinuousTrainer::records(self)
    }
    fn task_records(&self) -> &[TaskRecord] {
        ContinuousTrainer::task_records(self)
    }
    fn save(&self, out: &Path) -> pqm_core::Result<()> {
        ContinuousTrainer::save(self, out)
    }
    fn summary(&self, last: &EpochRecord) -> String {
        self.closing_line(last)
    }
    fn logs_epochs(&self) -> bool {
        true
    }
}

/// What the Fetch runs of one command line share: how their environments
/// are made and where their networks train.
pub struct FetchContext {
    pub factory: EnvFactory,
    pub device: candle_core::Device,
}

/// How a run starts.
#[derive(Clone)]
pub enum Start {
    BitFlip(Box<TrainConfig>),
    /// A Fetch run, with what the command line's Fetch runs share.
    Fetch(Arc<FetchContext>, FetchStart),
}

/// How a Fetch run starts.
#[derive(Clone)]
pub enum FetchStart {
    /// A new run, maybe from another run's metric (and aimers).
    New {
        config: Box<ContinuousTrainConfig>,
        transfer: Option<PathBuf>,
        aimer_from: Vec<(String, String)>,
    },
    /// A Fetch run folder continued.
    Resume(ResumeOverrides),
}

/// One run to train: how it starts, its output folder and name.
#[derive(Clone)]
pub struct Job {
    pub label: String,
    pub out: PathBuf,
    pub start: Start,
    /// Epochs planned, for the progress bar (a resumed run: from its folder).
    pub epochs: usize,
    /// Every this many epochs (and at the end) the checkpoint is written.
    pub checkpoint_every: usize,
}

impl Job {
    /// A bit-flip run of `config` into `out`.
    pub fn bitflip(config: TrainConfig, out: PathBuf, checkpoint_every: usize) -> Self {
        Self {
            label: format!(
                "{}-{}-seed{}",
                config.algo.name(),
                config.env.task,
                config.seed
            ),
            epochs: config.epochs,
            out,
            start: Start::BitFlip(Box::new(config)),
            checkpoint_every,
        }
    }

    /// A Fetch run (new or resumed), checkpointed with its resume state
    /// every epoch.
    pub fn fetch(label: String, out: PathBuf, start: FetchStart, ctx: Arc<FetchContext>) -> Self {
        let epochs = match &start {
            FetchStart::New { config, .. } => config.epochs,
            FetchStart::Resume(o) => o.epochs.unwrap_or(0),
        };
        Self {
            label,
            out,
            start: Start::Fetch(ctx, start),
            epochs,
            checkpoint_every: 1,
        }
    }

    /// The threads the run keeps busy beside its compute threads: one
    /// collecting ahead, one for the critic's parallel updates (its
    /// configuration, or for a resumed run its folder's).
    fn threads_beside(&self) -> usize {
        let beside = |c: &pqm_core::continuous::ContinuousTrainConfig| {
            let parallel = c.algo == pqm_core::ContinuousAlgo::Pqm && c.pqm.parallel_updates;
            usize::from(c.collect_ahead) + usize::from(parallel)
        };
        match &self.start {
            Start::BitFlip(_) => 0,
            Start::Fetch(_, FetchStart::New { config, .. }) => beside(config),
            Start::Fetch(_, FetchStart::Resume(_)) => {
                pqm_core::continuous::trainer::read_run_config(&self.out).map_or(0, |c| beside(&c))
            }
        }
    }

    /// The run, started or continued.
    fn open(&self) -> Result<Box<dyn EpochRun>> {
        Ok(match &self.start {
            Start::BitFlip(config) => Box::new(
                BitFlipTrainer::new((**config).clone(), &candle_core::Device::Cpu)
                    .with_context(|| format!("cannot start run {}", self.label))?,
            ),
            Start::Fetch(
                ctx,
                FetchStart::New {
                    config,
                    transfer,
                    aimer_from,
                },
            ) => {
                let mut t = ContinuousTrainer::new((**config).clone(), &ctx.factory, &ctx.device)?;
                use_recorded(&mut t)?;
                if let Some(source) = transfer {
                    t.transfer_with_aimers(source, aimer_from)
                        .with_context(|| format!("--transfer-from {}", source.display()))?;
                    tracing::info!(run = %self.label, from = %source.display(), "metric and actor transferred");
                }
                Box::new(t)
            }
            Start::Fetch(ctx, FetchStart::Resume(overrides)) => {
                Box::new(self.resume(overrides, ctx)?)
            }
        })
    }

    fn resume(&self, overrides: &ResumeOverrides, ctx: &FetchContext) -> Result<ContinuousTrainer> {
        let mut t =
            ContinuousTrainer::resume(&self.out, overrides.clone(), &ctx.factory, &ctx.device)
                .with_context(|| format!("cannot resume {}", self.out.display()))?;
        use_recorded(&mut t)?;
        if let Some(lr) = overrides.lr {
            tracing::info!(run = %self.label, from_epoch = t.epoch() + 1, lr, "learning rate stepped");
        }
        if let Some(turns) = t.config().task_turns.last() {
            tracing::info!(run = %self.label, from_epoch = turns.from_epoch, turns = ?turns.turns, "optimisation turns per task");
        }
        Ok(t)
    }
}

/// A run trained from a bag (`recorded_from`) takes its episodes.
fn use_recorded(t: &mut ContinuousTrainer) -> Result<()> {
    let Some(bag) = t.config().recorded_from.clone() else {
        return Ok(());
    };
    let episodes = crate::bag::episodes::read(std::path::Path::new(&bag), &t.config().env)
        .with_context(|| format!("--from-bag {bag}"))?;
    tracing::info!(bag = %bag, episodes = episodes.len(), "training from recorded episodes");
    t.use_recorded(episodes)
        .with_context(|| format!("--from-bag {bag}"))?;
    Ok(())
}

/// The mean curve of several seeds' runs: `root/curve_mean.csv` and
/// `root/curve.png`.
pub struct MeanPlot {
    pub root: PathBuf,
    pub title: String,
    pub label: String,
}

impl MeanPlot {
    fn write(self, curves: Vec<Vec<EpochRecord>>) -> Result<()> {
        plot::write_mean_csv(&self.root.join("curve_mean.csv"), &curves)?;
        plot::band_curves(
            &self.root.join("curve.png"),
            &self.title,
            &[(self.label, curves)],
        )?;
        println!("mean curve: {}", self.root.join("curve.png").display());
        Ok(())
    }
}

/// A progress bar (hidden when stdout is not a terminal).
pub fn progress_group() -> MultiProgress {
    if std::io::stdout().is_terminal() {
        MultiProgress::new()
    } else {
        MultiProgress::with_draw_target(ProgressDrawTarget::hidden())
    }
}

/// Trains (or continues) one run to its planned epochs: the curve
/// (`curve.csv`, and `task_curve.csv` of several tasks) and the checkpoint
/// are written every `checkpoint_every` epochs and at the end, so a run cut
/// short keeps its partial curve; then `curve.png` and the closing line.
pub fn train_one(job: &Job, bar: &ProgressBar) -> Result<Vec<EpochRecord>> {
    let mut run = job.open()?;
    std::fs::create_dir_all(&job.out)
        .with_context(|| format!("cannot create {}", job.out.display()))?;
    let planned = run.planned();
    bar.set_length(planned as u64);
    bar.set_position(run.epoch() as u64);
    if run.epoch() > 0 {
        tracing::info!(run = %job.label, epoch = run.epoch(), planned, "resumed");
    }
    while run.epoch() < planned {
        let rec = run.run_epoch()?;
        if run.logs_epochs() {
            tracing::info!(run = %job.label, epoch = rec.epoch, success = rec.success_rate, time_to_goal = rec.median_time_to_goal, wall_s = format!("{:.1}", rec.wall_s), "epoch");
        }
        bar.set_message(format!(
            "{} success {:.2} time-to-goal {:.1}",
            job.label, rec.success_rate, rec.median_time_to_goal
        ));
        bar.inc(1);
        if rec.epoch % job.checkpoint_every.max(1) == 0 || rec.epoch == planned {
            write_curves(job, run.as_ref())?;
            run.save(&job.out)?;
        }
    }
    let records = run.records().to_vec();
    plot::single_curve(&job.out.join("curve.png"), &job.label, &records)?;
    if let Some(last) = records.last() {
        println!(
            "{}: {} -> {}",
            job.label,
            run.summary(last),
            job.out.display()
        );
    }
    Ok(records)
}

/// `curve.csv`, and of several tasks `task_curve.csv` (with a log line of
/// the latest epoch's success per task).
fn write_curves(job: &Job, run: &dyn EpochRun) -> Result<()> {
    write_csv(&job.out.join("curve.csv"), run.records())?;
    let tasks = run.task_records();
    if tasks.is_empty() {
        return Ok(());
    }
    let mut s = String::from("epoch,task,success_rate,median_time_to_goal\n");
    for r in tasks {
        s.push_str(&format!(
            "{},{},{:.4},{:.2}\n",
            r.epoch, r.task, r.success_rate, r.median_time_to_goal
        ));
    }
    pqm_core::checkpoint::write_atomic(&job.out.join("task_curve.csv"), s.as_bytes())?;
    let epoch = run.epoch();
    let last: Vec<String> = tasks
        .iter()
        .filter(|t| t.epoch == epoch)
        .map(|t| format!("{} {:.2}", t.task, t.success_rate))
        .collect();
    tracing::info!(run = %job.label, epoch, tasks = %last.join(", "), "task success");
    Ok(())
}

/// Trains `jobs` with `workers` at a time; results are in job order.
pub fn train_many(jobs: &[Job], workers: usize) -> Vec<Result<Vec<EpochRecord>>> {
    in_parallel(
        jobs,
        workers,
        |job| job.epochs as u64,
        |job| job.label.clone(),
        train_one,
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

/// Default number of runs trained at once: one per `threads_per_run`
/// cores, at most one per run.
pub fn default_workers(runs: usize, threads_per_run: usize) -> usize {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    (cores / threads_per_run.max(1)).min(runs).max(1)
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

pub fn run(mut args: TrainArgs) -> Result<()> {
    crate::set_compute_threads(usize::from(args.threads));
    if let Some(path) = args.config.clone() {
        args.adopt_config(&path)?;
    }
    args.adopt_resumed_run();
    let (jobs, mean) = match pqm_envs::fetch::FetchModel::parse(&args.env) {
        Ok(task) => crate::train_jobs::fetch_jobs(&args, task)?,
        Err(_) => crate::train_jobs::bitflip_jobs(&args)?,
    };
    let beside = jobs.iter().map(Job::threads_beside).max().unwrap_or(0);
    let threads_per_run = usize::from(args.threads) + beside;
    let workers = args
        .jobs
        .unwrap_or_else(|| default_workers(jobs.len(), threads_per_run));
    let mut curves = Vec::new();
    for (job, result) in jobs.iter().zip(train_many(&jobs, workers)) {
        curves.push(result.with_context(|| format!("run {} failed", job.label))?);
    }
    if let Some(mean) = mean {
        mean.write(curves)?;
    }
    Ok(())
}

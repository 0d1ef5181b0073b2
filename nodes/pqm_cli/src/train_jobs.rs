//! The runs a `pqm train` command line asks for, one per seed: bit-flip
//! runs from [`TrainConfig::bitflip`], Fetch runs from
//! [`ContinuousTrainConfig::fetch`] or a run folder to resume, every flag
//! an override of its preset. Bad combinations are refused here, before
//! any training starts.

use crate::train::{transfer_source, FetchContext, FetchStart, Job, MeanPlot};
use crate::train_args::{AlgoArg, TrainArgs};
use anyhow::{bail, Context, Result};
use pqm_core::config::{BITFLIP_BITS, BITFLIP_EPOCHS};
use pqm_core::continuous::trainer::EnvFactory;
use pqm_core::continuous::{
    ContinuousPqmConfig, ContinuousTrainConfig, ResumeOverrides, FETCH_EPOCHS,
};
use pqm_core::run_folder::{RunConfig, RunFolder};
use pqm_core::{EnvSpec, TrainConfig};
use pqm_envs::fetch::{find_assets, FetchEnv, FetchModel};
use pqm_envs::GoalEnv;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// A seed's run folder: `root/seed<K>` of several seeds, else `root`.
pub fn seed_dir(root: &Path, seed: u64, multi: bool) -> PathBuf {
    if multi {
        root.join(format!("seed{seed}"))
    } else {
        root.to_path_buf()
    }
}

/// The bit-flip runs of the command line.
pub fn bitflip_jobs(args: &TrainArgs) -> Result<(Vec<Job>, Option<MeanPlot>)> {
    if args.resume.is_some() {
        bail!("--resume is for Fetch runs; a bit-flip run is short enough to run again");
    }
    if args.device != "cpu" {
        bail!(
            "--device {}: bit-flip trains on the CPU (its networks are too small for a GPU to help); --device is for Fetch runs",
            args.device
        );
    }
    if !EnvSpec::VALID.contains(&args.env.as_str()) {
        bail!(
            "unknown environment `{}`: valid environments are {}, {}",
            args.env,
            EnvSpec::VALID.join(", "),
            FetchModel::NAMES.join(", ")
        );
    }
    args.refuse_inapplicable(false)?;
    let algo = args.algo.discrete()?;
    let out = args
        .out
        .clone()
        .expect("clap requires --out without --resume");
    let multi = args.seeds.is_some();
    // The start: --config's configuration, else the preset; then the
    // flags given, the same for every seed.
    let mut base = match &args.base {
        Some(RunConfig::Bitflip(c)) => c.clone(),
        _ => TrainConfig::bitflip(BITFLIP_BITS, "first", algo, 1, BITFLIP_EPOCHS),
    };
    base.algo = algo;
    base.env.name = args.env.clone();
    base.env.bits = args.bits.unwrap_or(base.env.bits);
    base.env.task = args.task.clone().unwrap_or(base.env.task);
    base.epochs = args.epochs.unwrap_or(base.epochs);
    base.epsilon = args.epsilon.unwrap_or(base.epsilon);
    base.test_episodes = args.test_episodes.unwrap_or(base.test_episodes);
    let mut jobs = Vec::new();
    for seed in args.seed_list() {
        let mut config = base.clone();
        config.seed = seed;
        config.transfer_from = args
            .transfer_from
            .as_deref()
            .map(|d| transfer_source(d, seed));
        // Fail fast on bad configuration before any thread starts.
        config.validate()?;
        if let Some(src) = &config.transfer_from {
            RunFolder::new(src)
                .read_bitflip()
                .with_context(|| format!("--transfer-from {}", src.display()))?;
        }
        jobs.push(Job::bitflip(
            config,
            seed_dir(&out, seed, multi),
            args.checkpoint_every,
        ));
    }
    let mean = multi.then(|| MeanPlot {
        root: out,
        title: format!("bit-flip {} bits", base.env.bits),
        label: format!("{} {}", args.algo_name(), base.env.task),
    });
    Ok((jobs, mean))
}

/// `TASK=VALUE` pairs of a repeatable flag, each parsed by `value`.
fn pairs<T>(
    flag: &str,
    given: &[String],
    form: &str,
    value: impl Fn(&str) -> Option<T>,
) -> Result<Vec<(String, T)>> {
    given
        .iter()
        .map(|pair| match pair.split_once('=') {
            Some((t, v)) if !t.is_empty() => match value(v) {
                Some(v) => Ok((t.to_string(), v)),
                None => bail!("{flag} {pair}: expected {form}"),
            },
            _ => bail!("{flag} {pair}: expected {form}"),
        })
        .collect()
}

/// What every Fetch run of the command line shares.
struct FetchPlan {
    task: FetchModel,
    algo: pqm_core::ContinuousAlgo,
    tasks: Vec<pqm_envs::GoalSpace>,
    pqm_config: Option<ContinuousPqmConfig>,
    aimer_from: Vec<(String, String)>,
    task_turns: Vec<(String, u32)>,
}

/// The Fetch runs of the command line (new, or resumed from their folders).
pub fn fetch_jobs(args: &TrainArgs, task: FetchModel) -> Result<(Vec<Job>, Option<MeanPlot>)> {
    args.refuse_inapplicable(true)?;
    let plan = fetch_plan(args, task)?;
    let assets = find_assets(args.assets.as_deref())?;
    // The trainer sets the training aid (grasped starts) from the run's
    // configuration, so a resumed run keeps its own.
    let factory: EnvFactory = Box::new(move |space| {
        let env = match space {
            None => FetchEnv::new(task, &assets)?,
            Some(space) => FetchEnv::with_goal_space(task, space.clone(), &assets)?,
        };
        Ok(Box::new(env) as Box<dyn GoalEnv>)
    });
    let ctx = Arc::new(FetchContext {
        factory,
        device: pqm_core::device::parse_device(&args.device)?,
    });
    let root = args
        .resume
        .clone()
        .or_else(|| args.out.clone())
        .expect("clap requires --out or --resume");
    let multi = args.seeds.is_some();
    let mut jobs = Vec::new();
    for seed in args.seed_list() {
        let out = seed_dir(&root, seed, multi);
        let label = format!("{}-{}-seed{seed}", args.algo_name(), task.name());
        let start = if args.resume.is_some() {
            resume_start(args, &plan, &root, &out)?
        } else {
            new_start(args, &plan, seed)?
        };
        jobs.push(Job::fetch(label, out, start, Arc::clone(&ctx)));
    }
    let mean = multi.then(|| MeanPlot {
        root,
        title: task.name().to_string(),
        label: args.algo_name().to_string(),
    });
    Ok((jobs, mean))
}

/// The checks and parsed flags every Fetch run shares.
fn fetch_plan(args: &TrainArgs, task: FetchModel) -> Result<FetchPlan> {
    let pqm = matches!(args.algo, AlgoArg::Pqm);
    if args.transfer_from.is_some() && !pqm {
        bail!("--transfer-from needs --algo pqm: only PQM has a metric and actor to transfer");
    }
    let immutable: Vec<&str> = [
        ("--hidden", args.hidden.is_some()),
        ("--aimer-hidden", args.aimer_hidden.is_some()),
        ("--pqm-config", args.pqm_config.is_some()),
        ("--grasped-start", args.grasped_start.is_some()),
        (
            "--grasped-start-max-lift",
            args.grasped_start_max_lift.is_some(),
        ),
        ("--collect-ahead", args.collect_ahead),
        ("--parallel-updates", args.parallel_updates),
    ]
    .into_iter()
    .filter_map(|(flag, given)| given.then_some(flag))
    .collect();
    if args.resume.is_some() && !immutable.is_empty() {
        bail!(
            "{} cannot change with --resume: the run keeps its configuration",
            immutable.join(", ")
        );
    }
    if args.parallel_updates && !pqm {
        bail!("--parallel-updates needs --algo pqm: it runs PQM's critic update beside its actor's and aimer's");
    }
    if args.resume.is_some() && !args.knobs.is_empty() {
        bail!(
            "{} cannot change with --resume: the run keeps its configuration",
            args.knobs.flags().join(", ")
        );
    }
    let tasks = match &args.tasks {
        Some(_) if args.resume.is_some() => {
            bail!("--tasks cannot change with --resume: the run keeps its tasks")
        }
        Some(_) if !pqm => bail!("--tasks needs --algo pqm: one aimer per task on one metric"),
        Some(names) => resolve_tasks(names, args.task_file.as_deref())?,
        None => Vec::new(),
    };
    Ok(FetchPlan {
        task,
        algo: args.algo.continuous()?,
        tasks,
        pqm_config: args
            .pqm_config
            .as_deref()
            .map(read_pqm_config)
            .transpose()?,
        aimer_from: pairs(
            "--aimer-from",
            &args.aimer_from,
            "TASK=SOURCE_TASK, e.g. push=pick_and_place",
            |s| (!s.is_empty()).then(|| s.to_string()),
        )?,
        task_turns: pairs(
            "--task-turns",
            &args.task_turns,
            "TASK=N with N a whole number, e.g. pick_and_place=6",
            |n| n.parse::<u32>().ok(),
        )?,
    })
}

/// A run folder to continue, with what may change.
fn resume_start(args: &TrainArgs, plan: &FetchPlan, root: &Path, out: &Path) -> Result<FetchStart> {
    let folder = RunFolder::new(out);
    if !folder.has_resume() {
        bail!(
            "--resume {}: {} does not exist (a run folder written by `pqm train --env fetch-*` holds it)",
            root.display(),
            folder.resume_path().display()
        );
    }
    Ok(FetchStart::Resume(ResumeOverrides {
        epochs: args.epochs,
        lr: args.lr,
        task_turns: (!plan.task_turns.is_empty()).then(|| plan.task_turns.clone()),
    }))
}

/// A new Fetch run of `seed`: the preset with the flags given.
fn new_start(args: &TrainArgs, plan: &FetchPlan, seed: u64) -> Result<FetchStart> {
    // The start: --config's configuration, else the preset.
    let mut config = match &args.base {
        Some(RunConfig::Fetch(c)) => c.clone(),
        _ => ContinuousTrainConfig::fetch(plan.task.name(), plan.algo, seed, FETCH_EPOCHS),
    };
    config.seed = seed;
    config.algo = plan.algo;
    config.epochs = args.epochs.unwrap_or(config.epochs);
    config.episodes_per_cycle = args.episodes_per_cycle.unwrap_or(config.episodes_per_cycle);
    config.grasped_start_share = args.grasped_start.unwrap_or(config.grasped_start_share);
    config.grasped_start_max_lift = args
        .grasped_start_max_lift
        .unwrap_or(config.grasped_start_max_lift);
    config.collect_ahead |= args.collect_ahead;
    config.test_episodes = args.test_episodes.unwrap_or(config.test_episodes);
    if args.tasks.is_some() {
        config.tasks = plan.tasks.clone();
    }
    config.frozen_metric = args.freeze_metric;
    if let Some(bag) = &args.from_bag {
        let bag =
            std::fs::canonicalize(bag).with_context(|| format!("--from-bag {}", bag.display()))?;
        config.recorded_from = Some(bag.display().to_string());
    }
    if let Some(pqm) = &plan.pqm_config {
        config.pqm = pqm.clone();
    }
    config.pqm.parallel_updates |= args.parallel_updates;
    let transfer = args
        .transfer_from
        .as_deref()
        .map(|dir| transfer_source(dir, seed));
    if let Some(source) = &transfer {
        // The metric's sizes are the source's unless --hidden says otherwise.
        let src =
            pqm_core::continuous::trainer::read_run_config(source).context("--transfer-from")?;
        if src.algo != pqm_core::ContinuousAlgo::Pqm {
            bail!(
                "--transfer-from {}: a {} run has no metric to transfer (it needs a PQM run)",
                source.display(),
                src.algo.name()
            );
        }
        config.pqm.hidden = src.pqm.hidden.clone();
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
    // The learner settings given as flags win over --config's and
    // --pqm-config's (applied last, so that file cannot undo them).
    args.knobs.apply(&mut config)?;
    if !plan.task_turns.is_empty() {
        config.set_task_turns(1, &plan.task_turns)?;
    }
    config.validate()?;
    Ok(FetchStart::New {
        config: Box::new(config),
        transfer,
        aimer_from: plan.aimer_from.clone(),
    })
}

/// Reads a `--pqm-config` file: the PQM's hyper-parameters in YAML.
fn read_pqm_config(path: &std::path::Path) -> Result<ContinuousPqmConfig> {
    pqm_core::continuous::config::read_pqm_config(path).context("--pqm-config")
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

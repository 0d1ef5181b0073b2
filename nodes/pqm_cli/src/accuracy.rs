//! `pqm metric-accuracy`: the learned metric against the true distance.

use crate::plot;
use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use pqm_core::eval::{metric_accuracy, DistanceRow, Pairs};
use pqm_core::train::load_agent;
use pqm_core::AnyAgent;
use pqm_envs::GoalEnv;
use rand::SeedableRng;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum PairsArg {
    /// Pairs that differ only on the run's task bits (like the aimer's targets).
    InTask,
    /// Two independent uniform states.
    Random,
}

#[derive(Debug, Args)]
pub struct AccuracyArgs {
    /// A PQM run folder written by `pqm train` (holds model/).
    #[arg(long)]
    pub run: PathBuf,
    /// Which state pairs to draw.
    #[arg(long, value_enum, default_value = "in-task")]
    pub pairs: PairsArg,
    /// Number of state pairs (bit-flip, default 10000), or of greedy test
    /// episodes (Fetch, default 200).
    #[arg(long)]
    pub samples: Option<usize>,
    /// Fetch: folder holding fetch/*.xml (default: $PQM_FETCH_ASSETS, then .deps/assets).
    #[arg(long)]
    pub assets: Option<PathBuf>,
    /// Fetch, a run serving several tasks (`pqm train --tasks`): the task
    /// whose episodes and aimer are measured (default RUN/metric_accuracy_<task>_episodes).
    #[arg(long)]
    pub task: Option<String>,
    /// Seed of the pair sampler.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output prefix (default RUN/metric_accuracy_<pairs>): writes .csv and .png.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Writes the accuracy table as CSV.
pub fn write_csv(path: &Path, rows: &[DistanceRow]) -> Result<()> {
    let mut s = String::from("true_distance,count,mean_estimate,std_estimate\n");
    for r in rows {
        s.push_str(&format!(
            "{},{},{:.4},{:.4}\n",
            r.true_distance, r.count, r.mean, r.std
        ));
    }
    std::fs::write(path, s).with_context(|| format!("cannot write {}", path.display()))
}

/// Computes the table for a run; returns it with the task name.
pub fn table(
    run: &Path,
    pairs: Pairs,
    samples: usize,
    seed: u64,
) -> Result<(String, Vec<DistanceRow>)> {
    let (config, agent) = load_agent(run, &candle_core::Device::Cpu)
        .with_context(|| format!("cannot load run {}", run.display()))?;
    let AnyAgent::Pqm(pqm) = agent else {
        bail!(
            "run {} is a DQN run: metric accuracy needs a PQM run (--algo pqm)",
            run.display()
        );
    };
    let env = config.env.make()?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let rows = metric_accuracy(
        &pqm,
        env.state_dim(),
        &env.task().indices,
        pairs,
        samples,
        &mut rng,
    )?;
    Ok((config.env.task, rows))
}

/// The Fetch environment of a continuous-control run, if it is one.
fn fetch_env_of(run: &Path) -> Option<String> {
    pqm_core::continuous::trainer::read_run_config(run)
        .ok()
        .map(|c| c.env)
}

/// Figure 7 for a Fetch PQM run.
fn fetch(args: &AccuracyArgs, env_name: &str) -> Result<()> {
    use pqm_envs::fetch::{find_assets, FetchEnv, FetchModel};
    let task = FetchModel::parse(env_name)?;
    let aimer = args
        .task
        .clone()
        .unwrap_or_else(|| task.space_name().to_string());
    let model = pqm_nodes::serving::model::Model::load(&args.run, task, Some(&aimer))
        .with_context(|| format!("cannot load run {}", args.run.display()))?;
    let space = model.goal_space().clone();
    let mut env = FetchEnv::with_goal_space(task, space, &find_assets(args.assets.as_deref())?)?;
    let episodes = args.samples.unwrap_or(200);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(args.seed);
    let outcomes =
        pqm_core::eval::greedy_episodes(model.agent(), &mut env, episodes, false, &mut rng)?;
    let (rows, failed) = pqm_core::eval::episode_metric_accuracy(model.agent(), &outcomes)?;
    if rows.is_empty() {
        bail!(
            "no test episode of {} reached its goal ({failed} failed): nothing to compare",
            args.run.display()
        );
    }
    let prefix = args.out.clone().unwrap_or_else(|| match &args.task {
        Some(t) => args.run.join(format!("metric_accuracy_{t}_episodes")),
        None => args.run.join("metric_accuracy_episodes"),
    });
    let (csv, png) = (prefix.with_extension("csv"), prefix.with_extension("png"));
    write_csv(&csv, &rows)?;
    plot::accuracy(
        &png,
        &format!("metric accuracy, {env_name} ({aimer})"),
        plot::STEPS_AXES,
        &[("successful test episodes".to_string(), rows.clone())],
    )?;
    let reached: usize = rows.iter().map(|r| r.count).sum();
    let at_goal = outcomes.iter().filter(|o| o.started_at_goal).count();
    println!(
        "steps_taken count mean_estimate std_estimate   ({episodes} episodes: {at_goal} start at the goal, {reached} of the other {} reach it, {failed} fail)",
        reached + failed
    );
    for r in &rows {
        println!(
            "{:>11} {:>5} {:>13.3} {:>12.3}",
            r.true_distance, r.count, r.mean, r.std
        );
    }
    println!("wrote {} and {}", csv.display(), png.display());
    Ok(())
}

pub fn run(args: AccuracyArgs) -> Result<()> {
    crate::set_compute_threads(1);
    if args.samples == Some(0) {
        bail!("--samples must be at least 1");
    }
    if let Some(env) = fetch_env_of(&args.run) {
        return fetch(&args, &env);
    }
    let (pairs, name) = match args.pairs {
        PairsArg::InTask => (Pairs::InTask, "in-task"),
        PairsArg::Random => (Pairs::Random, "random"),
    };
    let (task, rows) = table(&args.run, pairs, args.samples.unwrap_or(10_000), args.seed)?;
    let prefix = args.out.unwrap_or_else(|| {
        args.run
            .join(format!("metric_accuracy_{}", name.replace('-', "_")))
    });
    let csv = prefix.with_extension("csv");
    let png = prefix.with_extension("png");
    write_csv(&csv, &rows)?;
    plot::accuracy(
        &png,
        &format!("metric accuracy, task {task}"),
        plot::HAMMING_AXES,
        &[(format!("{name} pairs"), rows.clone())],
    )?;
    println!("true_distance count mean_estimate std_estimate");
    for r in &rows {
        println!(
            "{:>13} {:>5} {:>13.3} {:>12.3}",
            r.true_distance, r.count, r.mean, r.std
        );
    }
    println!("wrote {} and {}", csv.display(), png.display());
    Ok(())
}

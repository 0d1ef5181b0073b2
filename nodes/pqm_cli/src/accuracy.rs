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
    /// Number of state pairs.
    #[arg(long, default_value_t = 10_000)]
    pub samples: usize,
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
    let (manifest, agent) = load_agent(run, &candle_core::Device::Cpu)
        .with_context(|| format!("cannot load run {}", run.display()))?;
    let AnyAgent::Pqm(pqm) = agent else {
        bail!(
            "run {} is a DQN run: metric accuracy needs a PQM run (--algo pqm)",
            run.display()
        );
    };
    let env = manifest.config.env.make()?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let rows = metric_accuracy(
        &pqm,
        env.state_dim(),
        &env.task().indices,
        pairs,
        samples,
        &mut rng,
    )?;
    Ok((manifest.config.env.task, rows))
}

pub fn run(args: AccuracyArgs) -> Result<()> {
    crate::set_compute_threads(1);
    if args.samples == 0 {
        bail!("--samples must be at least 1");
    }
    let (pairs, name) = match args.pairs {
        PairsArg::InTask => (Pairs::InTask, "in-task"),
        PairsArg::Random => (Pairs::Random, "random"),
    };
    let (task, rows) = table(&args.run, pairs, args.samples, args.seed)?;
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

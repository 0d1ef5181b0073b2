//! `pqm bench`: throughput of the learning core.

use crate::train::AlgoArg;
use anyhow::{bail, Result};
use clap::{Args, Subcommand};
use pqm_core::{TrainConfig, Trainer};
use std::time::Instant;

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Optimisation steps per second (sampling from the HER buffer, losses,
    /// backward, Adam, polyak) at batch 256; last line `steps_per_s=<n>`.
    TrainStep(TrainStepArgs),
}

#[derive(Debug, Args)]
pub struct TrainStepArgs {
    /// Environment (valid: bitflip).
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
    /// Episodes of random actions put in the buffer first.
    #[arg(long, default_value_t = 2000)]
    pub episodes: usize,
}

pub fn run(cmd: BenchCommand) -> Result<()> {
    match cmd {
        BenchCommand::TrainStep(args) => train_step(args),
    }
}

fn train_step(args: TrainStepArgs) -> Result<()> {
    if args.env != "bitflip" {
        bail!(
            "unknown environment `{}` for this benchmark: valid environments are bitflip",
            args.env
        );
    }
    if args.threads == 0 {
        bail!("--threads must be at least 1");
    }
    crate::set_compute_threads(args.threads);
    let config = TrainConfig::bitflip(args.bits, "first", args.algo.into(), 1, 0);
    let batch = config.pqm.batch_size;
    let mut trainer = Trainer::new(config, &candle_core::Device::Cpu)?;
    trainer.collect(args.episodes)?;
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

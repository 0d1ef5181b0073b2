//! `pqm compare`: several runs' learning curves on one plot (the paper's
//! figure 6: PQM with transfer against DDPG+HER and PQM from scratch), with
//! each run's mean and best test success over the epochs shown.

use crate::plot;
use anyhow::{bail, Context, Result};
use clap::Args;
use pqm_core::curve::{read_csv, EpochRecord};
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct CompareArgs {
    /// A run to draw, as LABEL=RUN_DIR (its curve.csv); repeat for each run.
    #[arg(long = "run", required = true, value_parser = parse_run)]
    pub runs: Vec<(String, PathBuf)>,
    /// Only the first N epochs of each run (e.g. 20 for figure 6).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Title of the plot.
    #[arg(long, default_value = "learning curves")]
    pub title: String,
    /// Output PNG.
    #[arg(long)]
    pub out: PathBuf,
}

fn parse_run(s: &str) -> Result<(String, PathBuf), String> {
    match s.split_once('=') {
        Some((label, dir)) if !label.is_empty() && !dir.is_empty() => {
            Ok((label.to_string(), PathBuf::from(dir)))
        }
        _ => Err(format!("`{s}` is not LABEL=RUN_DIR")),
    }
}

pub fn run(args: CompareArgs) -> Result<()> {
    if args.epochs == Some(0) {
        bail!("--epochs must be at least 1");
    }
    let mut series = Vec::new();
    println!("run epochs mean_success best_success");
    for (label, dir) in &args.runs {
        let path = dir.join("curve.csv");
        let mut records: Vec<EpochRecord> = read_csv(&path)
            .map_err(anyhow::Error::msg)
            .with_context(|| format!("run `{label}`"))?;
        if let Some(n) = args.epochs {
            records.truncate(n);
        }
        if records.is_empty() {
            bail!("run `{label}`: {} holds no epoch", path.display());
        }
        let n = records.len();
        let mean = records.iter().map(|r| r.success_rate).sum::<f64>() / n as f64;
        let best = records.iter().map(|r| r.success_rate).fold(0.0, f64::max);
        println!("{label} {n} {mean:.3} {best:.2}");
        series.push((label.clone(), vec![records]));
    }
    plot::band_curves(&args.out, &args.title, &series)?;
    println!("wrote {}", args.out.display());
    Ok(())
}

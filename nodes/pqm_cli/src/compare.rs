//! `pqm compare`: several runs' learning curves on one plot (the paper's
//! figures 5 and 6: PQM with transfer against DDPG+HER and PQM from
//! scratch). A series may hold several seeds; it is then drawn as the mean
//! with a ±1 std band over its seeds, as in the paper.

use crate::plot;
use anyhow::{bail, Context, Result};
use clap::Args;
use pqm_core::curve::{read_csv, EpochRecord};
use std::path::{Path, PathBuf};

#[derive(Debug, Args)]
pub struct CompareArgs {
    /// A series to draw, as LABEL=RUN_DIR[,RUN_DIR...] (each run's
    /// curve.csv); several folders are seeds of one series, drawn as mean
    /// ±1 std. A folder written by `pqm train --seeds` (RUN_DIR/seed<K>/)
    /// stands for all its seeds. Repeat for each series.
    #[arg(long = "run", required = true, value_parser = parse_run)]
    pub runs: Vec<(String, Vec<PathBuf>)>,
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

fn parse_run(s: &str) -> Result<(String, Vec<PathBuf>), String> {
    match s.split_once('=') {
        Some((label, dirs))
            if !label.is_empty() && !dirs.is_empty() && dirs.split(',').all(|d| !d.is_empty()) =>
        {
            Ok((
                label.to_string(),
                dirs.split(',').map(PathBuf::from).collect(),
            ))
        }
        _ => Err(format!("`{s}` is not LABEL=RUN_DIR[,RUN_DIR...]")),
    }
}

/// The run folders a given folder stands for: itself when it holds a
/// curve, else its `seed<K>` sub-folders (in seed order) when it has any.
fn expand_seeds(dir: &Path) -> Vec<PathBuf> {
    if dir.join("curve.csv").exists() {
        return vec![dir.to_path_buf()];
    }
    let mut seeds: Vec<(u64, PathBuf)> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().into_string().ok()?;
            let k = name.strip_prefix("seed")?.parse().ok()?;
            e.path().join("curve.csv").exists().then(|| (k, e.path()))
        })
        .collect();
    seeds.sort();
    if seeds.is_empty() {
        // Reading it then names the missing curve.csv.
        vec![dir.to_path_buf()]
    } else {
        seeds.into_iter().map(|(_, p)| p).collect()
    }
}

pub fn run(args: CompareArgs) -> Result<()> {
    if args.epochs == Some(0) {
        bail!("--epochs must be at least 1");
    }
    let mut series = Vec::new();
    println!("run runs epochs mean_success sd_over_runs best_success");
    for (label, dirs) in &args.runs {
        let mut runs = Vec::new();
        for dir in dirs.iter().flat_map(|d| expand_seeds(d)) {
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
            runs.push(records);
        }
        // Over the epochs every run of the series has, as the plot draws.
        let n = runs.iter().map(Vec::len).min().unwrap_or(0);
        let means: Vec<f64> = runs
            .iter()
            .map(|r| r[..n].iter().map(|e| e.success_rate).sum::<f64>() / n as f64)
            .collect();
        let (mean, sd) = plot::mean_std(&means);
        let best = runs
            .iter()
            .flat_map(|r| r[..n].iter().map(|e| e.success_rate))
            .fold(0.0, f64::max);
        println!("{label} {} {n} {mean:.3} {sd:.3} {best:.2}", runs.len());
        series.push((label.clone(), runs));
    }
    plot::band_curves(&args.out, &args.title, &series)?;
    println!("wrote {}", args.out.display());
    Ok(())
}

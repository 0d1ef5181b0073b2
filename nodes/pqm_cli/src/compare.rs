//! `pqm compare`: several runs' learning curves on one plot (the paper's
//! figures 5 and 6: PQM with transfer against DDPG+HER and PQM from
//! scratch). A series may hold several seeds; it is then drawn as the mean
//! with a ±1 std band over its seeds, as in the paper. Against wall time
//! (`--x wall`) it also draws online learning as the suite records it: a
//! simulator's episode CSV (`fetch_sim stats_file`), as the success over
//! its last `--window` test episodes (figure 6 made live).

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
    #[arg(long = "run", value_parser = parse_run, required_unless_present = "online")]
    pub runs: Vec<(String, Vec<PathBuf>)>,
    /// Online learning to draw against wall time, as LABEL=CSV: a
    /// simulator's episode file (`fetch_sim stats_file`; the columns
    /// `test`, `success` and `ended_s`, seconds from start-up to the
    /// episode's end, are read, in episode order). Drawn as the success
    /// over the last --window test episodes, from the file's first
    /// episode's end. Needs `--x wall`; repeat for each series.
    #[arg(long, value_parser = parse_online, value_name = "LABEL=CSV")]
    pub online: Vec<(String, PathBuf)>,
    /// The x axis: `epoch`, or `wall` (seconds of training: each epoch at
    /// its `wall_s`; one panel, success only).
    #[arg(long, value_enum, default_value_t = XAxis::Epoch)]
    pub x: XAxis,
    /// Test episodes per point of an --online series.
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u32).range(1..))]
    pub window: u32,
    /// Also print, per series, the first time (epoch, or wall seconds with
    /// `--x wall`) its success reaches this rate.
    #[arg(long)]
    pub reach: Option<f64>,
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

/// What `pqm compare` draws its curves against.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum XAxis {
    Epoch,
    Wall,
}

/// A `LABEL=...` argument that is not of its form.
#[derive(Debug, thiserror::Error)]
#[error("`{given}` is not {form}")]
struct NotLabelled {
    given: String,
    form: &'static str,
}

fn parse_online(s: &str) -> Result<(String, PathBuf), NotLabelled> {
    match s.split_once('=') {
        Some((label, csv)) if !label.is_empty() && !csv.is_empty() => {
            Ok((label.to_string(), PathBuf::from(csv)))
        }
        _ => Err(NotLabelled {
            given: s.into(),
            form: "LABEL=CSV",
        }),
    }
}

fn parse_run(s: &str) -> Result<(String, Vec<PathBuf>), NotLabelled> {
    match s.split_once('=') {
        Some((label, dirs))
            if !label.is_empty() && !dirs.is_empty() && dirs.split(',').all(|d| !d.is_empty()) =>
        {
            Ok((
                label.to_string(),
                dirs.split(',').map(PathBuf::from).collect(),
            ))
        }
        _ => Err(NotLabelled {
            given: s.into(),
            form: "LABEL=RUN_DIR[,RUN_DIR...]",
        }),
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

/// A series' line of the table: runs, epochs, mean success over the
/// epochs every run has (as the plot draws) and its spread over the runs,
/// best success. Epochs without a score (an online trainer's without test
/// episodes) are left out of the means.
fn summary(runs: &[Vec<EpochRecord>]) -> String {
    let n = runs.iter().map(Vec::len).min().unwrap_or(0);
    let means: Vec<f64> = runs
        .iter()
        .map(|r| {
            let scored: Vec<f64> = r[..n]
                .iter()
                .map(|e| e.success_rate)
                .filter(|s| s.is_finite())
                .collect();
            plot::mean_std(&scored).0
        })
        .collect();
    let (mean, sd) = plot::mean_std(&means);
    let best = runs
        .iter()
        .flat_map(|r| r[..n].iter().map(|e| e.success_rate))
        .fold(0.0, f64::max);
    format!("{} {n} {mean:.3} {sd:.3} {best:.2}", runs.len())
}

pub fn run(args: CompareArgs) -> Result<()> {
    if args.epochs == Some(0) {
        bail!("--epochs must be at least 1");
    }
    if !args.online.is_empty() && args.x != XAxis::Wall {
        bail!("--online draws against wall time: add --x wall");
    }
    let mut series = Vec::new();
    println!("run runs epochs mean_success sd_over_runs best_success");
    for (label, dirs) in &args.runs {
        let runs = read_series(label, dirs, args.epochs)?;
        println!("{label} {}", summary(&runs));
        series.push((label.clone(), runs));
    }
    match args.x {
        XAxis::Epoch => {
            if let Some(rate) = args.reach {
                for (label, runs) in &series {
                    let first = plot::mean_curves(runs)
                        .iter()
                        .find(|p| p.1 .0 >= rate)
                        .map(|p| p.0.to_string());
                    print_reach(label, rate, first, "epoch");
                }
            }
            plot::band_curves(&args.out, &args.title, &series)?;
        }
        XAxis::Wall => {
            let mut lines = Vec::new();
            for (label, runs) in &series {
                // Each seed's epochs at their wall times; several seeds
                // are drawn one line each.
                for (k, run) in runs.iter().enumerate() {
                    let name = if runs.len() > 1 {
                        format!("{label} ({})", k + 1)
                    } else {
                        label.clone()
                    };
                    let points = run
                        .iter()
                        .filter(|e| e.success_rate.is_finite())
                        .map(|e| (e.wall_s, e.success_rate))
                        .collect();
                    lines.push((name, points));
                }
            }
            for (label, csv) in &args.online {
                let points = read_online(csv, args.window as usize)
                    .with_context(|| format!("online series `{label}`"))?;
                let best = points.iter().map(|p| p.1).fold(0.0, f64::max);
                println!(
                    "{label} online {} test-windows best {best:.2} over {:.0} s",
                    points.len(),
                    points.last().map_or(0.0, |p| p.0)
                );
                lines.push((label.clone(), points));
            }
            if let Some(rate) = args.reach {
                for (label, points) in &lines {
                    let first = points
                        .iter()
                        .find(|p| p.1 >= rate)
                        .map(|p| format!("{:.0}", p.0));
                    print_reach(label, rate, first, "s");
                }
            }
            plot::wall_curves(&args.out, &args.title, &lines)?;
        }
    }
    println!("wrote {}", args.out.display());
    Ok(())
}

/// "push reaches 0.80 at epoch 12" (or "never").
fn print_reach(label: &str, rate: f64, first: Option<String>, unit: &str) {
    match first {
        Some(at) if unit == "epoch" => println!("{label} reaches {rate:.2} at epoch {at}"),
        Some(at) => println!("{label} reaches {rate:.2} at {at} {unit}"),
        None => println!("{label} never reaches {rate:.2}"),
    }
}

/// The curves of one series' run folders (seeds expanded), each cut to
/// `epochs`.
fn read_series(
    label: &str,
    dirs: &[PathBuf],
    epochs: Option<usize>,
) -> Result<Vec<Vec<EpochRecord>>> {
    let mut runs = Vec::new();
    for dir in dirs.iter().flat_map(|d| expand_seeds(d)) {
        let path = dir.join("curve.csv");
        let mut records: Vec<EpochRecord> = read_csv(&path)
            .map_err(anyhow::Error::msg)
            .with_context(|| format!("run `{label}`"))?;
        if let Some(n) = epochs {
            records.truncate(n);
        }
        if records.is_empty() {
            bail!("run `{label}`: {} holds no epoch", path.display());
        }
        runs.push(records);
    }
    Ok(runs)
}

/// An episode CSV as success over the last `window` test episodes, one
/// point per test episode from the `window`-th on: `(seconds since the
/// first episode, success rate)`.
fn read_online(path: &Path, window: usize) -> Result<Vec<(f64, f64)>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let column = |name: &str| {
        header
            .iter()
            .position(|h| h.trim() == name)
            .with_context(|| {
                format!(
                    "{}: no `{name}` column (an episode CSV has test, success and ended_s)",
                    path.display()
                )
            })
    };
    let (test, success, wall) = (column("test")?, column("success")?, column("ended_s")?);
    let mut start = None;
    let mut outcomes = Vec::new();
    let mut points = Vec::new();
    for (i, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let cells: Vec<&str> = line.split(',').collect();
        let cell = |k: usize, name: &str| -> Result<f64> {
            cells
                .get(k)
                .and_then(|c| c.trim().parse().ok())
                .with_context(|| {
                    format!(
                        "{} line {}: `{name}` is not a number",
                        path.display(),
                        i + 2
                    )
                })
        };
        let t = cell(wall, "ended_s")?;
        let t0 = *start.get_or_insert(t);
        if cell(test, "test")? != 0.0 {
            outcomes.push(cell(success, "success")? != 0.0);
            if outcomes.len() >= window {
                let last = &outcomes[outcomes.len() - window..];
                let rate = last.iter().filter(|&&s| s).count() as f64 / window as f64;
                points.push((t - t0, rate));
            }
        }
    }
    if points.is_empty() {
        bail!(
            "{}: {} test episodes, fewer than --window {window}",
            path.display(),
            outcomes.len()
        );
    }
    Ok(points)
}

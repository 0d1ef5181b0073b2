//! `pqm study`: the paper's bit-flip study (figures 3 and 4) in one command.
//!
//! Per seed: DQN+HER and PQM on `first` and on `last`, then PQM on `first`
//! with the metric transferred from that seed's PQM `last` run. Writes
//! per-run folders, figure PNGs, metric-accuracy tables and `summary.md`.

use crate::accuracy;
use crate::plot;
use crate::train::{default_workers, train_many, Job};
use anyhow::{Context, Result};
use clap::Args;
use pqm_core::curve::{epochs_to_reach, EpochRecord};
use pqm_core::eval::{DistanceRow, Pairs};
use pqm_core::{DiscreteAlgo, TrainConfig};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Debug, Args)]
pub struct StudyArgs {
    /// Output folder.
    #[arg(long, default_value = "runs/bitflip-study")]
    pub out: PathBuf,
    /// Seeds.
    #[arg(long, value_delimiter = ',', default_value = "1,2,3")]
    pub seeds: Vec<u64>,
    /// Epochs per run.
    #[arg(long, default_value_t = pqm_core::config::BITFLIP_EPOCHS)]
    pub epochs: usize,
    /// Bits.
    #[arg(long, default_value_t = pqm_core::config::BITFLIP_BITS)]
    pub bits: usize,
    /// Epsilon of the epsilon-greedy exploration.
    #[arg(long, default_value_t = pqm_core::config::BITFLIP_EPSILON)]
    pub epsilon: f64,
    /// Runs trained at once (default: one per core).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// State pairs per metric-accuracy table.
    #[arg(long, default_value_t = 10_000)]
    pub samples: usize,
}

/// The variants of the study, in plotting order.
const VARIANTS: [(&str, DiscreteAlgo, &str, bool); 5] = [
    ("dqn-first", DiscreteAlgo::Dqn, "first", false),
    ("pqm-first", DiscreteAlgo::Pqm, "first", false),
    ("pqm-transfer-first", DiscreteAlgo::Pqm, "first", true),
    ("dqn-last", DiscreteAlgo::Dqn, "last", false),
    ("pqm-last", DiscreteAlgo::Pqm, "last", false),
];

fn job(
    args: &StudyArgs,
    name: &str,
    algo: DiscreteAlgo,
    task: &str,
    transfer: bool,
    seed: u64,
) -> Job {
    let mut config = TrainConfig::bitflip(args.bits, task, algo, seed, args.epochs);
    config.epsilon = args.epsilon;
    if transfer {
        config.transfer_from = Some(run_dir(&args.out, "pqm-last", seed));
    }
    let mut job = Job::bitflip(config, run_dir(&args.out, name, seed), 50);
    job.label = format!("{name}-seed{seed}");
    job
}

fn run_dir(out: &Path, variant: &str, seed: u64) -> PathBuf {
    out.join(variant).join(format!("seed{seed}"))
}

/// Mean of the last `k` epochs' values.
fn tail_mean(records: &[EpochRecord], k: usize, f: impl Fn(&EpochRecord) -> f64) -> f64 {
    let tail = &records[records.len().saturating_sub(k)..];
    tail.iter().map(f).sum::<f64>() / tail.len().max(1) as f64
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// A seed and its in-task and random-pair accuracy tables.
type AccuracyTable = (u64, Vec<DistanceRow>, Vec<DistanceRow>);

/// Metric accuracy (figure 4) of every PQM `first` run: the tables of
/// both kinds of pairs, written beside each run, the first seed's plotted.
fn metric_accuracy(args: &StudyArgs) -> Result<Vec<AccuracyTable>> {
    let mut accuracy_tables: Vec<AccuracyTable> = Vec::new();
    for &seed in &args.seeds {
        let dir = run_dir(&args.out, "pqm-first", seed);
        let (_, in_task) = accuracy::table(&dir, Pairs::InTask, args.samples, seed)?;
        let (_, random) = accuracy::table(&dir, Pairs::Random, args.samples, seed)?;
        accuracy::write_csv(&dir.join("metric_accuracy_in_task.csv"), &in_task)?;
        accuracy::write_csv(&dir.join("metric_accuracy_random.csv"), &random)?;
        if seed == args.seeds[0] {
            plot::accuracy(
                &args.out.join("figure4_metric_accuracy.png"),
                &format!("metric accuracy, PQM `first`, seed {seed}"),
                plot::HAMMING_AXES,
                &[
                    ("in-task pairs".into(), in_task.clone()),
                    ("random pairs".into(), random.clone()),
                ],
            )?;
        }
        accuracy_tables.push((seed, in_task, random));
    }
    Ok(accuracy_tables)
}

pub fn run(args: StudyArgs) -> Result<()> {
    crate::set_compute_threads(1);
    let started = Instant::now();
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    // Phase 1: everything but the transfer runs, PQM `last` first so that
    // phase 2 never waits long. Phase 2: the transfer runs.
    let mut phase1 = Vec::new();
    for &(name, algo, task, transfer) in VARIANTS.iter().rev() {
        if !transfer {
            phase1.extend(
                args.seeds
                    .iter()
                    .map(|&s| job(&args, name, algo, task, false, s)),
            );
        }
    }
    let phase2: Vec<Job> = args
        .seeds
        .iter()
        .map(|&s| {
            job(
                &args,
                "pqm-transfer-first",
                DiscreteAlgo::Pqm,
                "first",
                true,
                s,
            )
        })
        .collect();
    let workers = args
        .jobs
        .unwrap_or_else(|| default_workers(phase1.len(), 1));
    let mut results: Vec<(Job, Vec<EpochRecord>)> = Vec::new();
    for phase in [phase1, phase2] {
        for (job, r) in phase.iter().zip(train_many(&phase, workers)) {
            let records = r.with_context(|| format!("run {} failed", job.label))?;
            results.push((job.clone(), records));
        }
    }
    let training_s = started.elapsed().as_secs_f64();
    let curves = |variant: &str| -> Vec<Vec<EpochRecord>> {
        results
            .iter()
            .filter(|(j, _)| {
                j.out
                    .parent()
                    .and_then(|p| p.file_name())
                    .is_some_and(|n| n == variant)
            })
            .map(|(_, r)| r.clone())
            .collect()
    };
    for task in ["first", "last"] {
        let series: Vec<(String, Vec<Vec<EpochRecord>>)> = VARIANTS
            .iter()
            .filter(|v| v.2 == task)
            .map(|v| (v.0.to_string(), curves(v.0)))
            .collect();
        plot::band_curves(
            &args.out.join(format!("figure3_{task}.png")),
            &format!(
                "bit-flip {} bits, task `{task}`, {} seeds",
                args.bits,
                args.seeds.len()
            ),
            &series,
        )?;
        for (name, seeds) in &series {
            plot::write_mean_csv(&args.out.join(name).join("curve_mean.csv"), seeds)?;
        }
    }
    let accuracy_tables = metric_accuracy(&args)?;
    let wall_s = started.elapsed().as_secs_f64();
    let summary = summarize(&args, &curves, &accuracy_tables, training_s, wall_s);
    std::fs::write(args.out.join("summary.md"), &summary)?;
    println!("{summary}");
    println!("study_wall_s={wall_s:.1}");
    Ok(())
}

/// Per variant: mean time to goal and success of the last 10 epochs, and
/// the epochs to 0.9 of each seed.
#[derive(Default)]
struct VariantStats {
    ttg: std::collections::HashMap<&'static str, f64>,
    to90: std::collections::HashMap<&'static str, Vec<Option<usize>>>,
    finals: std::collections::HashMap<&'static str, Vec<f64>>,
}

/// The variants' table rows (appended to `s`) and their statistics.
fn variant_table(s: &mut String, curves: &dyn Fn(&str) -> Vec<Vec<EpochRecord>>) -> VariantStats {
    let mut stats = VariantStats::default();
    for (name, ..) in VARIANTS {
        let runs = curves(name);
        let last: Vec<String> = runs
            .iter()
            .map(|r| format!("{:.2}", r.last().map_or(0.0, |x| x.success_rate)))
            .collect();
        let succ: Vec<f64> = runs
            .iter()
            .map(|r| tail_mean(r, 10, |x| x.success_rate))
            .collect();
        let t: Vec<f64> = runs
            .iter()
            .map(|r| tail_mean(r, 10, |x| x.median_time_to_goal))
            .collect();
        let e90: Vec<Option<usize>> = runs.iter().map(|r| epochs_to_reach(r, 0.9)).collect();
        let wall: Vec<f64> = runs
            .iter()
            .map(|r| r.last().map_or(0.0, |x| x.wall_s))
            .collect();
        let _ = writeln!(
            s,
            "| {name} | {} | {:.3} | {:.2} | {} | {:.0} |",
            last.join(", "),
            mean(&succ),
            mean(&t),
            e90.iter()
                .map(|e| e.map_or("-".into(), |e| e.to_string()))
                .collect::<Vec<_>>()
                .join(", "),
            mean(&wall)
        );
        stats.ttg.insert(name, mean(&t));
        stats.finals.insert(name, succ);
        stats.to90.insert(name, e90);
    }
    stats
}

fn check(ok: bool) -> &'static str {
    if ok {
        "PASS"
    } else {
        "FAIL"
    }
}

/// The learning targets: success, time to goal against DQN+HER, transfer.
fn learning_checks(s: &mut String, stats: &VariantStats, epochs: usize) {
    for name in ["dqn-first", "dqn-last", "pqm-first", "pqm-last"] {
        let ok = stats.finals[name].iter().all(|&x| x >= 0.95);
        let _ = writeln!(
            s,
            "- {}: {name} success (mean of last 10 epochs) >= 0.95 for every seed",
            check(ok)
        );
    }
    for task in ["first", "last"] {
        let (p, d) = (
            stats.ttg[format!("pqm-{task}").as_str()],
            stats.ttg[format!("dqn-{task}").as_str()],
        );
        let _ = writeln!(
            s,
            "- {}: PQM time to goal on `{task}` within 10% of DQN+HER's ({p:.2} vs {d:.2}, ratio {:.3})",
            check(p <= 1.1 * d),
            p / d
        );
    }
    let epochs_mean = |name: &str| {
        let v: Vec<f64> = stats.to90[name]
            .iter()
            .map(|e| e.map_or(epochs as f64, |e| e as f64))
            .collect();
        mean(&v)
    };
    let (tr, sc) = (epochs_mean("pqm-transfer-first"), epochs_mean("pqm-first"));
    let _ = writeln!(
        s,
        "- {}: PQM with transfer reaches 0.9 in at most a third of the epochs PQM from scratch needs (mean {tr:.1} vs {sc:.1}, ratio {:.3})",
        check(tr <= sc / 3.0),
        tr / sc
    );
}

/// The metric-accuracy targets of every seed.
fn accuracy_checks(s: &mut String, accuracy: &[AccuracyTable]) {
    let estimates = |rows: &[DistanceRow]| -> String {
        rows.iter()
            .map(|r| format!("{}:{:.2}", r.true_distance, r.mean))
            .collect::<Vec<_>>()
            .join(" ")
    };
    for (seed, in_task, random) in accuracy {
        let worst = in_task
            .iter()
            .filter(|r| (1..=15).contains(&r.true_distance))
            .map(|r| (r.mean - r.true_distance as f64).abs())
            .fold(0.0, f64::max);
        let monotonic = random.windows(2).all(|w| w[1].mean > w[0].mean);
        let _ = writeln!(
            s,
            "- {}: seed {seed} in-task |mean estimate - true distance| <= 1 for d = 1..15 (worst {worst:.3}); estimates {}",
            check(worst <= 1.0),
            estimates(in_task)
        );
        let _ = writeln!(
            s,
            "- {}: seed {seed} random pairs: mean estimate increases with the true distance; estimates {}",
            check(monotonic),
            estimates(random)
        );
    }
}

fn summarize(
    args: &StudyArgs,
    curves: &dyn Fn(&str) -> Vec<Vec<EpochRecord>>,
    accuracy: &[AccuracyTable],
    training_s: f64,
    wall_s: f64,
) -> String {
    let mut s = String::new();
    let seeds: Vec<String> = args.seeds.iter().map(u64::to_string).collect();
    let _ = writeln!(
        s,
        "# bit-flip study: {} bits, {} epochs, seeds {}, epsilon {}\n",
        args.bits,
        args.epochs,
        seeds.join(","),
        args.epsilon
    );
    let _ = writeln!(
        s,
        "| variant | final success (last epoch, per seed) | success, mean of last 10 epochs | median time to goal, mean of last 10 epochs | epochs to 0.9 (per seed) | wall s per run |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|");
    let stats = variant_table(&mut s, curves);
    let _ = writeln!(s, "\n## Checks against the issue's targets\n");
    learning_checks(&mut s, &stats, args.epochs);
    accuracy_checks(&mut s, accuracy);
    let _ = writeln!(
        s,
        "- {}: whole study within 15 minutes of wall time ({wall_s:.1} s; training {training_s:.1} s)",
        check(wall_s <= 900.0)
    );
    s
}

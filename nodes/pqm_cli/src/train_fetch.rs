//! `pqm train --env fetch-*`: continuous PQM or DDPG+HER on a Fetch task.

use crate::plot;
use crate::train::TrainArgs;
use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use pqm_core::continuous::trainer::EnvFactory;
use pqm_core::continuous::{ContinuousTrainConfig, ContinuousTrainer};
use pqm_core::curve::write_csv;
use pqm_envs::fetch::{find_assets, FetchEnv, FetchTask};
use pqm_envs::GoalEnv;
use std::io::IsTerminal;

pub fn run(args: &TrainArgs, task: FetchTask) -> Result<()> {
    if args.transfer_from.is_some() {
        anyhow::bail!("--transfer-from is not supported on Fetch yet (bit-flip only)");
    }
    let assets = find_assets(args.assets.as_deref())?;
    let factory: EnvFactory =
        Box::new(move || Ok(Box::new(FetchEnv::new(task, &assets)?) as Box<dyn GoalEnv>));
    let multi = args.seeds.is_some();
    let seeds = args.seeds.clone().unwrap_or_else(|| vec![args.seed]);
    let mut curves = Vec::new();
    for seed in seeds {
        let mut config =
            ContinuousTrainConfig::fetch(task.name(), args.algo.into(), seed, args.epochs);
        config.episodes_per_cycle = args.episodes_per_cycle;
        if let Some(n) = args.test_episodes {
            config.test_episodes = n;
        }
        let out = if multi {
            args.out.join(format!("seed{seed}"))
        } else {
            args.out.clone()
        };
        std::fs::create_dir_all(&out)
            .with_context(|| format!("cannot create {}", out.display()))?;
        let label = format!("{}-{}-seed{seed}", config.algo.name(), task.name());
        let mut trainer = ContinuousTrainer::new(config, &factory, &candle_core::Device::Cpu)?;
        let bar = if std::io::stdout().is_terminal() {
            ProgressBar::new(args.epochs as u64)
        } else {
            ProgressBar::hidden()
        };
        bar.set_style(
            ProgressStyle::with_template("{bar:30} {pos:>4}/{len} epochs {elapsed_precise} {msg}")
                .expect("template"),
        );
        let mut records = Vec::new();
        for _ in 0..args.epochs {
            let rec = trainer.run_epoch()?;
            tracing::info!(
                run = %label,
                epoch = rec.epoch,
                success = rec.success_rate,
                time_to_goal = rec.median_time_to_goal,
                wall_s = format!("{:.1}", rec.wall_s),
                "epoch"
            );
            bar.set_message(format!("success {:.2}", rec.success_rate));
            bar.inc(1);
            records.push(rec);
            // Curve and checkpoint after every epoch: a run cut short keeps its partial curve.
            write_csv(&out.join("curve.csv"), &records)?;
            trainer.save(&out)?;
        }
        bar.finish();
        plot::single_curve(&out.join("curve.png"), &label, &records)?;
        if let Some(last) = records.last() {
            println!(
                "{label}: final success_rate={:.3} median_time_to_goal={:.1} env_steps={} opt_steps={} wall_s={:.1} dropped_episodes={} -> {}",
                last.success_rate,
                last.median_time_to_goal,
                last.env_steps,
                last.opt_steps,
                last.wall_s,
                trainer.dropped_episodes(),
                out.display()
            );
        }
        curves.push(records);
    }
    if multi {
        plot::write_mean_csv(&args.out.join("curve_mean.csv"), &curves)?;
        plot::band_curves(
            &args.out.join("curve.png"),
            task.name(),
            &[(args.algo_name().to_string(), curves)],
        )?;
    }
    Ok(())
}

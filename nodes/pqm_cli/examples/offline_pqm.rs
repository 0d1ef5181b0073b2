//! Diagnostic (docs/RESULTS.md, "Why PQM does not learn Push here"): trains
//! a fresh continuous PQM for STEPS optimisation steps on the replay buffer
//! of another FetchPush run (its `model/resume.safetensors`, e.g. a DDPG+HER
//! run's) without collecting any data, target networks updated every 40
//! steps as in training. Every 2000 steps: 30 greedy test episodes (goals
//! met at reset skipped) and the weights under OUT_DIR/model/ (a run folder
//! `pqm metric-accuracy` and `push_probe` read). With STEPS = 0 it only
//! counts the buffer's episodes in which the puck moved more than 5 cm
//! (cumulative, per 1600 episodes, oldest stored episode first).
//!
//! usage: offline_pqm SOURCE_RUN PQM_YAML STEPS OUT_DIR [FIRST_EPISODES]
//! (FIRST_EPISODES: keep only the source's oldest that many stored episodes)
//! (PQM_YAML: the `pqm:` section, as for `pqm train --pqm-config`)
use anyhow::Result;
use pqm_core::checkpoint::load_tensors_with_metadata;
use pqm_core::continuous::{ContinuousPqm, ContinuousPqmConfig, ContinuousTrainConfig};
use pqm_core::replay::{Episode, ReplayBuffer, ReplayShape};
use pqm_core::run_folder::{Manifest, RunConfig, RunFolder, Written};
use pqm_core::Agent;
use pqm_envs::fetch::{find_assets, FetchEnv, FetchModel};
use pqm_envs::{Action, GoalEnv};
use rand::SeedableRng;
use std::path::Path;

/// Stored episode `e` of `buffer` (50 steps of FetchPush) as an [`Episode`].
fn episode(buffer: &ReplayBuffer, e: usize) -> Episode {
    Episode {
        states: (0..=50).flat_map(|t| buffer.state(e, t).to_vec()).collect(),
        actions: (0..50).flat_map(|t| buffer.action(e, t).to_vec()).collect(),
        goal: buffer.goal(e).to_vec(),
    }
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let (run, cfg_path, steps, out) = (&args[1], &args[2], args[3].parse::<usize>()?, &args[4]);
    let cfg: ContinuousPqmConfig = serde_norway::from_str(&std::fs::read_to_string(cfg_path)?)?;
    println!("config: {cfg:?}");
    let pqm_config = cfg.clone();
    let dev = candle_core::Device::Cpu;
    let (map, _) =
        load_tensors_with_metadata(&Path::new(run).join("model/resume.safetensors"), &dev)?;
    let shape = ReplayShape {
        state_dim: 25,
        action_dim: 4,
        goal_dim: 3,
        episode_len: 50,
    };
    let mut buffer = ReplayBuffer::new(shape, 1_000_000, 4.0, vec![3, 4, 5]);
    buffer
        .load_named(&map, "replay")
        .map_err(anyhow::Error::msg)?;
    drop(map);
    if let Some(first) = args.get(5) {
        let first: usize = first.parse()?;
        let mut kept = ReplayBuffer::new(shape, 1_000_000, 4.0, vec![3, 4, 5]);
        for e in buffer.oldest_first().take(first) {
            kept.push(&episode(&buffer, e));
        }
        buffer = kept;
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut pqm = ContinuousPqm::new(25, 4, vec![3, 4, 5], cfg, &mut rng, &dev)?
        .with_state_differences(FetchModel::Push.state_differences());
    let mut moved = 0;
    for (k, e) in buffer.oldest_first().enumerate() {
        let ep = episode(&buffer, e);
        let d: f32 = (3..6)
            .map(|i| (ep.states[50 * 25 + i] - ep.states[i]).powi(2))
            .sum::<f32>()
            .sqrt();
        moved += (d > 0.05) as usize;
        if (k + 1) % 1600 == 0 {
            print!("{moved} ");
        }
        pqm.observe_task(0, &ep);
    }
    println!(
        "buffer: {} episodes, {} with the puck moved > 5 cm",
        buffer.episodes(),
        moved
    );
    let mut env = FetchEnv::new(FetchModel::parse("fetch-push")?, &find_assets(None)?)?;
    let t0 = std::time::Instant::now();
    let (mut vsum, mut asum, mut n) = (0.0f64, 0.0f64, 0usize);
    for step in 1..=steps {
        let l = pqm.train_task_step(0, &buffer, &mut rng)?;
        vsum += f64::from(l.value);
        asum += f64::from(l.aimer);
        n += 1;
        if step % 40 == 0 {
            pqm.update_targets()?;
        }
        if step % 2000 == 0 {
            let mut test_rng = rand_chacha::ChaCha8Rng::seed_from_u64(99);
            let (mut ok, mut tried, mut moved, mut fsum) = (0, 0, 0, 0.0f32);
            let (mut hgap, mut mingap) = (0.0f32, 0.0f32);
            for _ in 0..30 {
                let (s0, g) = env.reset(&mut test_rng);
                if env.is_success(&s0, &g) {
                    continue;
                }
                tried += 1;
                let h = pqm.aim(&s0, &g)?;
                fsum += pqm.estimate(&s0, &h)?[0];
                hgap += (0..3)
                    .map(|i| (h[i] - h[3 + i]).powi(2))
                    .sum::<f32>()
                    .sqrt();
                let mut s = s0.clone();
                let mut m = f32::MAX;
                for _ in 0..50 {
                    let a = pqm.act_task(0, &s, &g)?;
                    s = env.step(&Action::Continuous(a))?.state;
                    m = m.min(
                        (0..3)
                            .map(|i| (s[i] - s[3 + i]).powi(2))
                            .sum::<f32>()
                            .sqrt(),
                    );
                }
                mingap += m;
                ok += env.is_success(&s, &g) as usize;
                let d: f32 = (3..6).map(|i| (s[i] - s0[i]).powi(2)).sum::<f32>().sqrt();
                moved += (d > 0.02) as usize;
            }
            println!(
                "step {step}: value {:.3} aimer {:.2} | success {ok}/{tried}, puck moved {moved}, mean f(s0,h) {:.1}, |h_grip-h_obj| {:.3}, closest grip-obj {:.3} | {:.0} s",
                vsum / n as f64, asum / n as f64, fsum / tried as f32, hgap / tried as f32, mingap / tried as f32, t0.elapsed().as_secs_f64()
            );
            (vsum, asum, n) = (0.0, 0.0, 0);
            let folder = RunFolder::new(out);
            folder.write_weights(&pqm.weights()?)?;
            let mut run =
                ContinuousTrainConfig::fetch("fetch-push", pqm_core::ContinuousAlgo::Pqm, 1, 0);
            run.pqm = pqm_config.clone();
            let written = Written::Train {
                epoch: 0,
                env_steps: 0,
                opt_steps: step as u64,
                dropped_episodes: 0,
            };
            folder.write_manifest(
                &Manifest::new(RunConfig::Fetch(run), written),
                "offline PQM on recorded push episodes",
            )?;
        }
    }
    Ok(())
}

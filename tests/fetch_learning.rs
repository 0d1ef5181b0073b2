//! Short learning test on FetchReach (in one process, no DDS): DDPG+HER must
//! pass a success threshold quickly. (The continuous PQM does not learn
//! FetchReach yet: see docs/RESULTS.md, "Fetch".)

use candle_core::Device;
use pqm_core::continuous::trainer::EnvFactory;
use pqm_core::continuous::{ContinuousTrainConfig, ContinuousTrainer};
use pqm_core::Algo;
use pqm_envs::fetch::{find_assets, FetchEnv, FetchTask};
use pqm_envs::GoalEnv;

fn reach_factory() -> EnvFactory {
    let assets = find_assets(None).expect("run ./scripts/setup.sh");
    Box::new(move || Ok(Box::new(FetchEnv::new(FetchTask::Reach, &assets)?) as Box<dyn GoalEnv>))
}

/// Small networks and short epochs: 10 cycles of 2 episodes and 40 steps.
fn small(algo: Algo, seed: u64) -> ContinuousTrainConfig {
    let mut c = ContinuousTrainConfig::fetch("fetch-reach", algo, seed, 3);
    c.cycles_per_epoch = 10;
    c.test_episodes = 20;
    c.ddpg.hidden = vec![64, 64];
    c.pqm.hidden = vec![64, 64];
    c.pqm.aimer_hidden = vec![64, 64];
    c
}

fn best_success(config: ContinuousTrainConfig) -> Vec<f64> {
    let mut t = ContinuousTrainer::new(config.clone(), &reach_factory(), &Device::Cpu).unwrap();
    (0..config.epochs)
        .map(|_| t.run_epoch().unwrap().success_rate)
        .collect()
}

#[test]
fn ddpg_learns_fetch_reach() {
    // An untrained policy reaches the goal in about 5-10 % of test episodes.
    let s = best_success(small(Algo::Ddpg, 1));
    assert!(
        s.iter().any(|&x| x >= 0.8),
        "DDPG+HER success per epoch {s:?}"
    );
}

#[test]
fn bad_configurations_are_refused_with_the_field_named() {
    let mut c = small(Algo::Ddpg, 1);
    c.random_eps = 2.0;
    let err = ContinuousTrainer::new(c, &reach_factory(), &Device::Cpu)
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("`random_eps` = 2") && err.contains("0.0..=1.0"),
        "{err}"
    );
    let c = small(Algo::Dqn, 1);
    let err = ContinuousTrainer::new(c, &reach_factory(), &Device::Cpu)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("dqn") && err.contains("ddpg"), "{err}");
}

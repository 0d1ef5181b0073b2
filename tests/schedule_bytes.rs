//! The sequential schedule gives the bytes it always gave: a small FetchReach
//! run of each learner, its weights, optimiser moments, normalisers and
//! curve hashed and compared against the hash committed here when the
//! schedules that put a run on both cores were added (issue 30: collecting
//! ahead, parallel updates), so that neither changes the sequential order's
//! results.
//!
//! Floating-point results depend on the matrix kernels the CPU runs (gemm
//! picks AVX2+FMA or AVX-512 ones at run time), so the expectation is kept
//! per kernel level; on a level with none recorded, the run is still checked
//! to reproduce itself, and the test says what to record.

use candle_core::Device;
use pqm_core::continuous::trainer::EnvFactory;
use pqm_core::continuous::{ContinuousTrainConfig, ContinuousTrainer};
use pqm_core::ContinuousAlgo;
use pqm_envs::fetch::{find_assets, FetchEnv, FetchModel};
use pqm_envs::GoalEnv;

/// The committed hashes: (learner, kernel level, FNV-1a 64 of the run).
const EXPECTED: &[(&str, &str, u64)] = &[
    ("pqm", "x86-v3", 0x3309_ed2d_9759_7ae3),
    ("ddpg", "x86-v3", 0xece2_4e9d_26b3_f2cb),
];

fn reach_factory() -> EnvFactory {
    let assets = find_assets(None).expect("run ./scripts/setup.sh");
    Box::new(move |_| Ok(Box::new(FetchEnv::new(FetchModel::Reach, &assets)?) as Box<dyn GoalEnv>))
}

/// Which matrix kernels this CPU runs.
fn kernel_level() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if is_x86_feature_detected!("avx512f") {
            return "x86-v4";
        }
        if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
            return "x86-v3";
        }
    }
    "other"
}

/// FNV-1a, 64 bits.
fn fnv(hash: &mut u64, bytes: &[u8]) {
    for b in bytes {
        *hash ^= u64::from(*b);
        *hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
    }
}

/// Two epochs of a small sequential run of `algo`: the hash of every named
/// tensor (weights, optimiser moments, normalisers; sorted by name, each
/// value's bits, widened to f64 exactly) and of the curve's success rates and losses.
fn run_hash(algo: ContinuousAlgo) -> u64 {
    let mut c = ContinuousTrainConfig::fetch("fetch-reach", algo, 7, 2);
    c.cycles_per_epoch = 3;
    c.opt_steps_per_cycle = 5;
    c.test_episodes = 3;
    c.ddpg.hidden = vec![64, 64];
    c.pqm.hidden = vec![64, 64];
    c.pqm.aimer_hidden = vec![64, 64];
    c.pqm.actor_aimer_weight = 1.0;
    let mut t = ContinuousTrainer::new(c, &reach_factory(), &Device::Cpu).unwrap();
    for _ in 0..2 {
        t.run_epoch().unwrap();
    }
    let agent = t.agent();
    let mut tensors: Vec<(String, candle_core::Tensor)> = agent
        .weights()
        .unwrap()
        .into_iter()
        .chain(agent.optimizer_state().unwrap())
        .collect();
    tensors.sort_by(|a, b| a.0.cmp(&b.0));
    let mut hash = 0xcbf2_9ce4_8422_2325u64;
    for (name, tensor) in tensors {
        fnv(&mut hash, name.as_bytes());
        let values = tensor
            .flatten_all()
            .unwrap()
            .to_dtype(candle_core::DType::F64)
            .unwrap()
            .to_vec1::<f64>()
            .unwrap();
        for v in values {
            fnv(&mut hash, &v.to_bits().to_le_bytes());
        }
    }
    for r in t.records() {
        for x in [r.success_rate, r.value_loss, r.aimer_loss] {
            fnv(&mut hash, &x.to_bits().to_le_bytes());
        }
    }
    hash
}

#[test]
fn the_sequential_schedule_gives_the_committed_bytes() {
    let level = kernel_level();
    for (algo, name) in [(ContinuousAlgo::Pqm, "pqm"), (ContinuousAlgo::Ddpg, "ddpg")] {
        let hash = run_hash(algo);
        assert_eq!(hash, run_hash(algo), "{name}: a run reproduces itself");
        match EXPECTED.iter().find(|(n, l, _)| *n == name && *l == level) {
            Some((_, _, expected)) => assert_eq!(
                hash, *expected,
                "{name} on {level}: the sequential schedule's bytes changed (hash {hash:#018x})"
            ),
            None => eprintln!(
                "{name}: no committed hash for kernel level {level}; this CPU's is {hash:#018x} \
                 (record it in EXPECTED from a build known to give the old bytes)"
            ),
        }
    }
}

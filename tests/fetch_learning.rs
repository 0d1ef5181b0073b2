//! Short learning tests on FetchReach (in one process, no DDS): DDPG+HER and
//! the continuous PQM must pass a success threshold quickly; exact resume.

use candle_core::Device;
use pqm_core::continuous::trainer::EnvFactory;
use pqm_core::continuous::{ContinuousTrainConfig, ContinuousTrainer, LrStep, ResumeOverrides};
use pqm_core::ContinuousAlgo;
use pqm_envs::fetch::{find_assets, FetchEnv, FetchModel};
use pqm_envs::{Action, ActionSpace, EnvError, GoalEnv, GraspedStarts, Step, Task};
use rand_chacha::ChaCha8Rng;
use std::sync::{Arc, Mutex};

fn reach_factory() -> EnvFactory {
    let assets = find_assets(None).expect("run ./scripts/setup.sh");
    Box::new(move |_| Ok(Box::new(FetchEnv::new(FetchModel::Reach, &assets)?) as Box<dyn GoalEnv>))
}

/// Small networks and short epochs: 10 cycles of 2 episodes and 40 steps.
fn small(algo: ContinuousAlgo, seed: u64) -> ContinuousTrainConfig {
    let mut c = ContinuousTrainConfig::fetch("fetch-reach", algo, seed, 3);
    c.cycles_per_epoch = 10;
    c.test_episodes = 20;
    c.ddpg.hidden = vec![64, 64];
    c.pqm.hidden = vec![64, 64];
    c.pqm.aimer_hidden = vec![64, 64];
    c
}

/// The success rate on the test episodes that counts a small Reach run as
/// learned: the bar of every learning test here.
const LEARNED: f64 = 0.8;

/// Success per epoch, up to the first epoch at `LEARNED` or more (the
/// epochs after it would only cost the test command time).
fn success_until_learned(config: ContinuousTrainConfig) -> Vec<f64> {
    let mut t = ContinuousTrainer::new(config.clone(), &reach_factory(), &Device::Cpu).unwrap();
    let mut rates = Vec::new();
    while rates.len() < config.epochs && !rates.iter().any(|&x| x >= LEARNED) {
        rates.push(t.run_epoch().unwrap().success_rate);
    }
    rates
}

#[test]
fn ddpg_learns_fetch_reach() {
    // An untrained policy reaches the goal in about 5-10 % of test episodes.
    let s = success_until_learned(small(ContinuousAlgo::Ddpg, 1));
    assert!(
        s.iter().any(|&x| x >= LEARNED),
        "DDPG+HER success per epoch {s:?}"
    );
}

#[test]
fn ddpg_learns_fetch_reach_collecting_ahead() {
    // The episodes act with weights one cycle older: a run of its own,
    // which must learn as the sequential one does.
    let mut c = small(ContinuousAlgo::Ddpg, 1);
    c.collect_ahead = true;
    let s = success_until_learned(c);
    assert!(
        s.iter().any(|&x| x >= LEARNED),
        "DDPG+HER collecting ahead, success per epoch {s:?}"
    );
    assert_ne!(
        one_short_epoch(ContinuousAlgo::Ddpg, |c| c.collect_ahead = true),
        one_short_epoch(ContinuousAlgo::Ddpg, |_| ()),
        "the schedules differ"
    );
}

/// PQM needs more optimisation steps than DDPG here (about 4000 at 3 x 256):
/// larger networks and 6 epochs of 25 cycles.
fn pqm_reach() -> ContinuousTrainConfig {
    let mut c = small(ContinuousAlgo::Pqm, 1);
    c.pqm.hidden = vec![128, 128, 128];
    c.pqm.aimer_hidden = vec![128, 128];
    c.cycles_per_epoch = 25;
    c.epochs = 6;
    c
}

#[test]
fn pqm_learns_fetch_reach() {
    let s = success_until_learned(pqm_reach());
    assert!(
        s.iter().any(|&x| x >= LEARNED),
        "PQM success per epoch {s:?}"
    );
}

#[test]
fn bad_configurations_are_refused_with_the_field_named() {
    let mut c = small(ContinuousAlgo::Ddpg, 1);
    c.random_eps = 2.0;
    let err = ContinuousTrainer::new(c, &reach_factory(), &Device::Cpu)
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("`random_eps` = 2") && err.contains("0.0..=1.0"),
        "{err}"
    );
    // A Fetch configuration cannot name a learner of discrete actions: it
    // is refused where it is read, naming the variants it may take.
    let yaml = serde_norway::to_string(&small(ContinuousAlgo::Pqm, 1))
        .unwrap()
        .replace("algo: pqm", "algo: dqn");
    let err = serde_norway::from_str::<ContinuousTrainConfig>(&yaml)
        .unwrap_err()
        .to_string();
    assert!(err.contains("dqn") && err.contains("ddpg"), "{err}");
}

/// Named tensors of a run as values, sorted by name.
fn values(tensors: Vec<(String, candle_core::Tensor)>) -> Vec<(String, Vec<f64>)> {
    let mut all: Vec<(String, Vec<f64>)> = tensors
        .into_iter()
        .map(|(name, tensor)| {
            let v = tensor
                .flatten_all()
                .unwrap()
                .to_dtype(candle_core::DType::F64)
                .unwrap()
                .to_vec1::<f64>()
                .unwrap();
            (name, v)
        })
        .collect();
    all.sort_by(|a, b| a.0.cmp(&b.0));
    all
}

/// All weights, optimiser moments and normalisers of a run as values,
/// sorted by name.
fn named_values(t: &ContinuousTrainer) -> Vec<(String, Vec<f64>)> {
    let agent = t.agent();
    let tensors = agent
        .weights()
        .unwrap()
        .into_iter()
        .chain(agent.optimizer_state().unwrap())
        .collect();
    values(tensors)
}

/// All weights, optimiser moments and normalisers of a run, bit for bit.
fn fingerprint(t: &ContinuousTrainer) -> Vec<(String, Vec<u32>)> {
    named_values(t)
        .into_iter()
        .map(|(name, v)| (name, v.iter().map(|x| (*x as f32).to_bits()).collect()))
        .collect()
}

#[test]
fn pqm_learns_fetch_reach_with_parallel_updates() {
    // The actor and aimer read the critic one update older: a run of its
    // own, which must learn as the sequential one does (pqm_learns_fetch_reach)
    // and take other steps.
    let mut c = pqm_reach();
    c.pqm.parallel_updates = true;
    let s = success_until_learned(c);
    assert!(
        s.iter().any(|&x| x >= LEARNED),
        "PQM with parallel updates, success per epoch {s:?}"
    );
    assert_ne!(
        one_short_epoch(ContinuousAlgo::Pqm, |c| c.pqm.parallel_updates = true),
        one_short_epoch(ContinuousAlgo::Pqm, |_| ()),
        "the schedules differ"
    );
}

/// The weights' bits after one short epoch of a small run on the schedule
/// `set` gives it: two schedules that take other steps differ here.
fn one_short_epoch(
    algo: ContinuousAlgo,
    set: impl Fn(&mut ContinuousTrainConfig),
) -> Vec<(String, Vec<u32>)> {
    let mut c = small(algo, 1);
    (c.cycles_per_epoch, c.opt_steps_per_cycle, c.test_episodes) = (3, 5, 1);
    set(&mut c);
    let mut t = ContinuousTrainer::new(c, &reach_factory(), &Device::Cpu).unwrap();
    t.run_epoch().unwrap();
    fingerprint(&t)
}

/// N epochs in one go and N/2 + resume + N/2 take exactly the same steps,
/// in every schedule: sequential, collecting ahead, parallel updates and
/// both (runs on two threads: their timing does not enter the numbers).
#[test]
fn resumed_runs_match_uninterrupted_ones_bit_for_bit() {
    // (algo, collect ahead, parallel updates): every schedule.
    let runs = [ContinuousAlgo::Pqm, ContinuousAlgo::Ddpg]
        .into_iter()
        .flat_map(|algo| [(algo, false, false), (algo, true, false)])
        .chain([
            (ContinuousAlgo::Pqm, false, true),
            (ContinuousAlgo::Pqm, true, true),
        ]);
    for (algo, collect_ahead, parallel) in runs {
        let algo_ahead =
            format!("{algo:?}, collect_ahead {collect_ahead}, parallel_updates {parallel}");
        let mut c = small(algo, 7);
        c.collect_ahead = collect_ahead;
        c.pqm.parallel_updates = parallel;
        c.cycles_per_epoch = 3;
        c.opt_steps_per_cycle = 5;
        c.test_episodes = 3;
        c.epochs = 4;
        let factory = reach_factory();
        let mut whole = ContinuousTrainer::new(c.clone(), &factory, &Device::Cpu).unwrap();
        for _ in 0..4 {
            whole.run_epoch().unwrap();
        }
        let dir = tempfile::tempdir().unwrap();
        let mut first = ContinuousTrainer::new(c.clone(), &factory, &Device::Cpu).unwrap();
        for _ in 0..2 {
            first.run_epoch().unwrap();
        }
        first.save(dir.path()).unwrap();
        drop(first);
        let mut second = resume_plain(dir.path(), &factory).unwrap();
        assert_eq!(second.epoch(), 2);
        for _ in 0..2 {
            second.run_epoch().unwrap();
        }
        assert_eq!(second.steps(), whole.steps(), "{algo_ahead}: env/opt steps");
        assert_eq!(
            fingerprint(&second),
            fingerprint(&whole),
            "{algo_ahead}: weights"
        );
        let curve = |t: &ContinuousTrainer| -> Vec<(usize, f64, f64)> {
            t.records()
                .iter()
                .map(|r| (r.epoch, r.success_rate, r.value_loss))
                .collect()
        };
        assert_eq!(
            curve(&second),
            curve(&whole),
            "{algo_ahead}: the curve continues"
        );
    }
}

/// The largest change of any trained weight (normalisers and the target
/// networks, which follow by polyak averaging, left out) between two
/// snapshots of the same run.
fn largest_weight_change(before: &ContinuousTrainer, after: &ContinuousTrainer) -> f64 {
    let trained = |t: &ContinuousTrainer| {
        let mut v = values(t.agent().weights().unwrap());
        v.retain(|(name, _)| !name.contains("norm") && !name.contains("target"));
        v
    };
    let (a, b) = (trained(before), trained(after));
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(&b)
        .flat_map(|((_, x), (_, y))| x.iter().zip(y).map(|(p, q)| (p - q).abs()))
        .fold(0.0, f64::max)
}

/// `--resume --lr`: the new rate drives the optimiser from the next epoch
/// on (a rate near 0 leaves the networks where they were, the run's own
/// rate moves them), is recorded in the configuration, and an invalid rate
/// is refused with the field named.
#[test]
fn a_resumed_run_can_step_its_learning_rate() {
    for algo in [ContinuousAlgo::Pqm, ContinuousAlgo::Ddpg] {
        let mut c = small(algo, 3);
        c.cycles_per_epoch = 2;
        c.opt_steps_per_cycle = 5;
        c.test_episodes = 1;
        let factory = reach_factory();
        let dir = tempfile::tempdir().unwrap();
        let mut first = ContinuousTrainer::new(c, &factory, &Device::Cpu).unwrap();
        first.run_epoch().unwrap();
        first.save(dir.path()).unwrap();
        let resume = |lr: Option<f64>| {
            ContinuousTrainer::resume(
                dir.path(),
                ResumeOverrides {
                    epochs: None,
                    lr,
                    ..Default::default()
                },
                &factory,
                &Device::Cpu,
            )
        };
        let mut same = resume(None).unwrap();
        let mut slow = resume(Some(1e-12)).unwrap();
        assert!(same.config().lr_steps.is_empty());
        assert_eq!(
            slow.config().lr_steps,
            vec![LrStep {
                from_epoch: 2,
                lr: 1e-12
            }]
        );
        let lr = match algo {
            ContinuousAlgo::Ddpg => slow.config().ddpg.adam.lr,
            _ => slow.config().pqm.adam.lr,
        };
        assert_eq!(lr, 1e-12, "{algo:?}");
        same.run_epoch().unwrap();
        slow.run_epoch().unwrap();
        let moved = largest_weight_change(&first, &same);
        let held = largest_weight_change(&first, &slow);
        assert!(
            moved > 1e-4,
            "{algo:?}: the run's own rate moved weights by {moved}"
        );
        assert!(held < 1e-9, "{algo:?}: rate 1e-12 moved weights by {held}");
        let err = resume(Some(0.0)).err().unwrap().to_string();
        assert!(
            err.contains("adam.lr") && err.contains("0 < lr <= 1"),
            "{err}"
        );
    }
}

/// A FetchEnv that records the grasped-start share it is given.
struct Recording {
    inner: FetchEnv,
    shares: Arc<Mutex<Vec<f64>>>,
}

impl GoalEnv for Recording {
    fn state_dim(&self) -> usize {
        self.inner.state_dim()
    }
    fn action_space(&self) -> ActionSpace {
        self.inner.action_space()
    }
    fn task(&self) -> &Task {
        self.inner.task()
    }
    fn episode_len(&self) -> usize {
        self.inner.episode_len()
    }
    fn reset(&mut self, rng: &mut ChaCha8Rng) -> (Vec<f32>, Vec<f32>) {
        self.inner.reset(rng)
    }
    fn reset_for_training(&mut self, rng: &mut ChaCha8Rng) -> (Vec<f32>, Vec<f32>) {
        self.inner.reset_for_training(rng)
    }
    fn set_grasped_starts(&mut self, starts: GraspedStarts) -> Result<(), EnvError> {
        self.shares.lock().unwrap().push(starts.share);
        self.inner.set_grasped_starts(starts)
    }
    fn step(&mut self, action: &Action) -> Result<Step, EnvError> {
        self.inner.step(action)
    }
    fn is_success(&self, state: &[f32], goal: &[f32]) -> bool {
        self.inner.is_success(state, goal)
    }
    fn hold_action(&self, action: &[f32]) -> Option<Vec<f32>> {
        self.inner.hold_action(action)
    }
}

/// The trainer gives every environment it makes the run's grasped-start
/// share, a resumed run its own recorded one (the command line cannot
/// change it), so no caller has to remember to.
#[test]
fn the_trainer_sets_the_runs_grasped_starts_on_its_environments_and_keeps_them_on_resume() {
    let assets = find_assets(None).expect("run ./scripts/setup.sh");
    let shares = Arc::new(Mutex::new(Vec::new()));
    let recorded = shares.clone();
    let factory: EnvFactory = Box::new(move |_| {
        Ok(Box::new(Recording {
            inner: FetchEnv::new(FetchModel::PickAndPlace, &assets)?,
            shares: recorded.clone(),
        }) as Box<dyn GoalEnv>)
    });
    let mut c = ContinuousTrainConfig::fetch("fetch-pick-and-place", ContinuousAlgo::Ddpg, 5, 2);
    c.cycles_per_epoch = 1;
    c.opt_steps_per_cycle = 1;
    c.episodes_per_cycle = 2;
    c.test_episodes = 3;
    c.ddpg.hidden = vec![16];
    c.grasped_start_share = 0.25;
    let mut first = ContinuousTrainer::new(c, &factory, &Device::Cpu).unwrap();
    assert_eq!(
        *shares.lock().unwrap(),
        vec![0.25; 3],
        "one per environment"
    );
    first.run_epoch().unwrap();
    let dir = tempfile::tempdir().unwrap();
    first.save(dir.path()).unwrap();
    shares.lock().unwrap().clear();
    let resumed = resume_plain(dir.path(), &factory).unwrap();
    assert_eq!(resumed.config().grasped_start_share, 0.25);
    assert_eq!(*shares.lock().unwrap(), vec![0.25; 3], "kept on resume");
    // An environment without grasped starts refuses a share, by name.
    let task = Task::parse_bitflip("first", 4).unwrap();
    let mut bitflip = pqm_envs::BitFlip::new(4, task).unwrap();
    assert!(bitflip
        .set_grasped_starts(GraspedStarts::share(0.0))
        .is_ok());
    let err = bitflip
        .set_grasped_starts(GraspedStarts::share(0.5))
        .unwrap_err()
        .to_string();
    assert!(err.contains("grasped_start_share"), "{err}");
}

/// Resumes the run in `dir` as it was saved (no overrides), on the CPU.
fn resume_plain(
    dir: &std::path::Path,
    factory: &EnvFactory,
) -> pqm_core::Result<ContinuousTrainer> {
    ContinuousTrainer::resume(dir, ResumeOverrides::default(), factory, &Device::Cpu)
}

/// A small reach run of one epoch (one cycle, one test episode), saved
/// in `dir`.
fn one_epoch_saved(
    algo: ContinuousAlgo,
    seed: u64,
    factory: &EnvFactory,
    dir: &std::path::Path,
) -> ContinuousTrainer {
    let mut c = small(algo, seed);
    c.cycles_per_epoch = 1;
    c.test_episodes = 1;
    let mut t = ContinuousTrainer::new(c, factory, &Device::Cpu).unwrap();
    t.run_epoch().unwrap();
    t.save(dir).unwrap();
    t
}

/// A damaged resume file is refused with its path named, and nothing is
/// started from it.
#[test]
fn a_corrupt_resume_file_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let factory = reach_factory();
    one_epoch_saved(ContinuousAlgo::Ddpg, 1, &factory, dir.path());
    let path = pqm_core::run_folder::RunFolder::new(dir.path()).resume_path();
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let err = resume_plain(dir.path(), &factory)
        .err()
        .expect("a truncated resume file must be refused")
        .to_string();
    assert!(
        err.contains("resume.safetensors") && err.contains("corrupt"),
        "{err}"
    );
    let missing = tempfile::tempdir().unwrap();
    let err = resume_plain(missing.path(), &factory)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("does not exist"), "{err}");
}

/// A run checkpointed twice keeps the checkpoint before the last: when
/// the last is damaged, resume takes the previous one, exactly (its epoch,
/// weights and optimiser moments), and says which it refused.
#[test]
fn a_damaged_last_checkpoint_falls_back_to_the_previous_one() {
    let dir = tempfile::tempdir().unwrap();
    let folder = pqm_core::run_folder::RunFolder::new(dir.path());
    let factory = reach_factory();
    let mut t = one_epoch_saved(ContinuousAlgo::Pqm, 3, &factory, dir.path());
    let at_first = fingerprint(&t);
    assert!(!folder.previous_resume_path().exists());
    t.run_epoch().unwrap();
    t.save(dir.path()).unwrap();
    assert!(folder.previous_resume_path().exists());
    assert_ne!(fingerprint(&t), at_first);
    let bytes = std::fs::read(folder.resume_path()).unwrap();
    std::fs::write(folder.resume_path(), &bytes[..bytes.len() / 3]).unwrap();
    let resumed = resume_plain(dir.path(), &factory).unwrap();
    assert_eq!(resumed.epoch(), 1);
    assert_eq!(fingerprint(&resumed), at_first);
    // Both damaged: refused, both files named.
    std::fs::write(folder.previous_resume_path(), b"not safetensors").unwrap();
    let err = resume_plain(dir.path(), &factory)
        .err()
        .expect("two damaged checkpoints must be refused")
        .to_string();
    assert!(
        err.contains("resume.safetensors refused")
            && err.contains("resume.previous.safetensors refused"),
        "{err}"
    );
}

/// Transfer (figure 6): a push run started from a pick-and-place run has
/// its metric, actor, their targets and normalisers, and a fresh aimer;
/// a DDPG source or a trained run is refused.
#[test]
fn transfer_starts_push_from_the_pick_and_place_metric_and_actor() {
    let assets = find_assets(None).expect("run ./scripts/setup.sh");
    let factory_for = |task: FetchModel| -> EnvFactory {
        let assets = assets.clone();
        Box::new(move |_| Ok(Box::new(FetchEnv::new(task, &assets)?) as Box<dyn GoalEnv>))
    };
    let tiny = |env: &str, algo: ContinuousAlgo| {
        let mut c = ContinuousTrainConfig::fetch(env, algo, 3, 1);
        c.cycles_per_epoch = 2;
        c.opt_steps_per_cycle = 5;
        c.test_episodes = 1;
        c.pqm.hidden = vec![32, 32];
        c.pqm.aimer_hidden = vec![32];
        c.ddpg.hidden = vec![32, 32];
        c
    };
    let pnp_dir = tempfile::tempdir().unwrap();
    let pnp_factory = factory_for(FetchModel::PickAndPlace);
    let mut pnp = ContinuousTrainer::new(
        tiny("fetch-pick-and-place", ContinuousAlgo::Pqm),
        &pnp_factory,
        &Device::Cpu,
    )
    .unwrap();
    pnp.run_epoch().unwrap();
    pnp.save(pnp_dir.path()).unwrap();
    let push_factory = factory_for(FetchModel::Push);
    let mut c = tiny("fetch-push", ContinuousAlgo::Pqm);
    c.seed = 4; // other initial weights than the source's
    let mut push = ContinuousTrainer::new(c.clone(), &push_factory, &Device::Cpu).unwrap();
    let fresh_aimer: Vec<_> = fingerprint(&push)
        .into_iter()
        .filter(|(n, _)| n.starts_with("aimer."))
        .collect();
    push.transfer_from(pnp_dir.path()).unwrap();
    let source = fingerprint(&pnp);
    let after = fingerprint(&push);
    let of = |all: &[(String, Vec<u32>)], prefix: &str| -> Vec<(String, Vec<u32>)> {
        all.iter()
            .filter(|(n, _)| n.starts_with(prefix))
            .cloned()
            .collect()
    };
    for prefix in [
        "critic.",
        "actor.",
        "critic_target.",
        "actor_target.",
        "state_norm.",
        "goal_norm.",
    ] {
        assert!(!of(&source, prefix).is_empty(), "{prefix}");
        assert_eq!(
            of(&after, prefix),
            of(&source, prefix),
            "{prefix} transferred"
        );
    }
    assert_eq!(of(&after, "aimer."), fresh_aimer, "the aimer stays fresh");
    assert_ne!(of(&after, "aimer."), of(&source, "aimer."));
    assert_eq!(
        push.config().transferred_from.as_deref(),
        Some(pnp_dir.path().display().to_string().as_str())
    );
    // It trains on from there, and a trained run cannot take a transfer.
    push.run_epoch().unwrap();
    let err = push.transfer_from(pnp_dir.path()).unwrap_err().to_string();
    assert!(err.contains("fresh run"), "{err}");
    // A DDPG run has no metric to give.
    let ddpg_dir = tempfile::tempdir().unwrap();
    let ddpg = ContinuousTrainer::new(
        tiny("fetch-pick-and-place", ContinuousAlgo::Ddpg),
        &pnp_factory,
        &Device::Cpu,
    )
    .unwrap();
    ddpg.save(ddpg_dir.path()).unwrap();
    let mut push = ContinuousTrainer::new(c, &push_factory, &Device::Cpu).unwrap();
    let err = push.transfer_from(ddpg_dir.path()).unwrap_err().to_string();
    assert!(err.contains("weights.safetensors"), "{err}");
}

/// The arm of pick-and-place taking the goals of each task of a run.
fn arm_factory() -> EnvFactory {
    let assets = find_assets(None).expect("run ./scripts/setup.sh");
    Box::new(move |space| {
        let space = space.expect("a multi-task run names each lane's goal space");
        let env = FetchEnv::with_goal_space(FetchModel::PickAndPlace, space.clone(), &assets)?;
        Ok(Box::new(env) as Box<dyn GoalEnv>)
    })
}

/// One arm, one metric, an aimer per task: each task is tested on its own
/// goals, its aimer has its own goal normaliser, and the run resumes
/// exactly with a replay buffer per task.
#[test]
fn a_run_of_several_tasks_on_one_arm_tests_each_and_resumes_exactly() {
    let mut c = ContinuousTrainConfig::fetch("fetch-pick-and-place", ContinuousAlgo::Pqm, 3, 2);
    c.tasks = ["reach", "push"]
        .map(|t| pqm_envs::GoalSpace::builtin(t).unwrap())
        .to_vec();
    c.cycles_per_epoch = 2;
    c.opt_steps_per_cycle = 4;
    c.test_episodes = 3;
    c.pqm.hidden = vec![32, 32];
    c.pqm.aimer_hidden = vec![32];
    let factory = arm_factory();
    let mut whole = ContinuousTrainer::new(c.clone(), &factory, &Device::Cpu).unwrap();
    assert_eq!(whole.task_names(), ["reach", "push"]);
    let dir = tempfile::tempdir().unwrap();
    let mut first = ContinuousTrainer::new(c.clone(), &factory, &Device::Cpu).unwrap();
    whole.run_epoch().unwrap();
    first.run_epoch().unwrap();
    first.save(dir.path()).unwrap();
    drop(first);
    whole.run_epoch().unwrap();
    let mut second = resume_plain(dir.path(), &factory).unwrap();
    second.run_epoch().unwrap();
    // 2 tasks x 2 cycles x 2 episodes x 50 steps per epoch.
    assert_eq!(whole.steps(), (800, 16));
    assert_eq!(second.steps(), whole.steps());
    assert_eq!(fingerprint(&second), fingerprint(&whole));
    let tasks: Vec<(usize, String)> = whole
        .task_records()
        .iter()
        .map(|r| (r.epoch, r.task.clone()))
        .collect();
    assert_eq!(
        tasks,
        [(1, "reach"), (1, "push"), (2, "reach"), (2, "push")].map(|(e, t)| (e, t.to_string()))
    );
    assert_eq!(second.task_records(), whole.task_records());
    let r = whole.records()[1];
    let mean = (whole.task_records()[2].success_rate + whole.task_records()[3].success_rate) / 2.0;
    assert_eq!(r.success_rate, mean);
    // Reach's goals are gripper positions, push's the object's: two goal
    // normalisers, saved apart, and each task's aimer and normaliser served.
    let names: Vec<String> = whole
        .agent()
        .weights()
        .unwrap()
        .into_iter()
        .map(|(n, _)| n)
        .collect();
    for key in [
        "aimer@reach.0.weight",
        "aimer@push.0.weight",
        "goal_norm.sum",
        "goal_norm@push.sum",
    ] {
        assert!(
            names.iter().any(|n| n == key),
            "{key} missing from {names:?}"
        );
    }
    second.save(dir.path()).unwrap();
    let config = pqm_core::continuous::trainer::read_run_config(dir.path()).unwrap();
    assert_eq!(config.tasks, c.tasks);
    let map = pqm_core::checkpoint::load_tensors(
        &dir.path().join("model/weights.safetensors"),
        &Device::Cpu,
    )
    .unwrap();
    let push = pqm_core::continuous::pqm::aimer_for(&map, "push").unwrap();
    let mean_of = |m: &pqm_core::checkpoint::TensorMap, k: &str| {
        m[k].flatten_all().unwrap().to_vec1::<f64>().unwrap()
    };
    assert_eq!(
        mean_of(&push, "goal_norm.sum"),
        mean_of(&map, "goal_norm@push.sum")
    );
    let reach = pqm_core::continuous::pqm::aimer_for(&map, "reach").unwrap();
    assert_eq!(
        mean_of(&reach, "goal_norm.sum"),
        mean_of(&map, "goal_norm.sum")
    );
    assert_ne!(
        mean_of(&reach, "goal_norm.sum"),
        mean_of(&push, "goal_norm.sum")
    );
}

/// A new task on a trained metric, in one process (`--freeze-metric`):
/// its aimer and goal normaliser learn, while the critic, the actor, their
/// targets and the state normaliser stay the source's bit for bit; with
/// `new_task_critic_lr` the critic and its target learn on too, and the
/// actor, its target and the state normaliser still stay; either resumes
/// exactly.
#[test]
fn a_new_task_trains_its_aimer_alone_on_a_frozen_metric() {
    let mut c = ContinuousTrainConfig::fetch("fetch-pick-and-place", ContinuousAlgo::Pqm, 5, 1);
    c.tasks = vec![pqm_envs::GoalSpace::builtin("reach").unwrap()];
    c.cycles_per_epoch = 2;
    c.opt_steps_per_cycle = 4;
    c.test_episodes = 2;
    c.pqm.hidden = vec![32, 32];
    c.pqm.aimer_hidden = vec![32];
    let factory = arm_factory();
    let source_dir = tempfile::tempdir().unwrap();
    let mut source = ContinuousTrainer::new(c.clone(), &factory, &Device::Cpu).unwrap();
    source.run_epoch().unwrap();
    source.save(source_dir.path()).unwrap();
    let source_weights: std::collections::HashMap<String, Vec<u32>> =
        fingerprint(&source).into_iter().collect();
    for critic_lr in [0.0, 1e-3] {
        let mut new = c.clone();
        new.seed = 6;
        new.tasks = vec![pqm_envs::GoalSpace::builtin("push").unwrap()];
        new.frozen_metric = true;
        new.pqm.new_task_critic_lr = critic_lr;
        new.epochs = 2;
        let mut run = ContinuousTrainer::new(new, &factory, &Device::Cpu).unwrap();
        run.transfer_from(source_dir.path()).unwrap();
        let before: std::collections::HashMap<String, Vec<u32>> =
            fingerprint(&run).into_iter().collect();
        run.run_epoch().unwrap();
        assert_eq!(run.steps(), (200, 8));
        let after: std::collections::HashMap<String, Vec<u32>> =
            fingerprint(&run).into_iter().collect();
        let critic = ["critic.", "critic_target."];
        let mut kept = vec!["actor.", "actor_target.", "state_norm."];
        let mut learning = vec!["aimer.0.weight", "goal_norm.sum"];
        if critic_lr > 0.0 {
            learning.extend(["critic.0.weight", "critic_target.0.weight"]);
        } else {
            kept.extend(critic);
        }
        let mut checked = 0;
        for (name, v) in &after {
            if kept.iter().any(|p| name.starts_with(p)) {
                assert_eq!(Some(v), before.get(name), "{name} changed");
                assert_eq!(
                    Some(v),
                    source_weights.get(name),
                    "{name} is not the source's"
                );
                checked += 1;
            }
        }
        assert!(checked >= 10, "only {checked} shared tensors");
        for key in learning {
            assert_ne!(
                after.get(key),
                before.get(key),
                "{key} did not learn (critic rate {critic_lr})"
            );
        }
        // It resumes exactly, the learning critic's optimiser included.
        let dir = tempfile::tempdir().unwrap();
        run.save(dir.path()).unwrap();
        let mut resumed = resume_plain(dir.path(), &factory).unwrap();
        run.run_epoch().unwrap();
        resumed.run_epoch().unwrap();
        assert_eq!(
            fingerprint(&resumed),
            fingerprint(&run),
            "resumed on a frozen metric (critic rate {critic_lr})"
        );
    }
}

// The sequential schedule gives the bytes it always gave: a small FetchReach
// run of each learner hashed (weights, optimiser moments, normalisers and
// curve) against the hash committed when the two-core schedules came
// (issue 30: collecting ahead, parallel updates; the hashes were checked
// against the code before them, b15b076). Floating-point results depend on
// the matrix kernels the CPU runs (gemm picks AVX2+FMA or AVX-512 ones at
// run time), so the expectation is kept per kernel level; on a level with
// none recorded the run is still checked to reproduce itself, and the test
// says what to record.

/// The committed hashes: (learner, kernel level, FNV-1a 64 of the run).
const EXPECTED: &[(&str, &str, u64)] = &[
    ("pqm", "x86-v3", 0x3309_ed2d_9759_7ae3),
    ("ddpg", "x86-v3", 0xece2_4e9d_26b3_f2cb),
];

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
    let mut c = small(algo, 7);
    (
        c.epochs,
        c.cycles_per_epoch,
        c.opt_steps_per_cycle,
        c.test_episodes,
    ) = (2, 3, 5, 3);
    c.pqm.actor_aimer_weight = 1.0;
    let mut t = ContinuousTrainer::new(c, &reach_factory(), &Device::Cpu).unwrap();
    for _ in 0..2 {
        t.run_epoch().unwrap();
    }
    let mut hash = 0xcbf2_9ce4_8422_2325u64;
    for (name, values) in named_values(&t) {
        fnv(&mut hash, name.as_bytes());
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

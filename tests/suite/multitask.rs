//! Several tasks on one arm: an aimer per task, one metric serving them, a new task learned on the frozen metric.

use super::*;

/// Multi-task: one trainer, a push and a pick-and-place simulator; the
/// trainer keeps a replay and an aimer per task on one critic and actor,
/// publishes weights naming each aimer, and every aimer_node takes its own
/// task's (an aimer of a task not trained refuses them).
#[test]
fn one_trainer_trains_an_aimer_per_task_from_their_simulators() {
    use pqm_envs::fetch::FetchModel;
    use pqm_nodes::serving::model::Model;
    let scenario = Scenario::new();
    let ckpt = scenario.path("trainer");
    let trainer_node = Node::trainer()
        .tiny()
        .param("env", "fetch-push")
        .param("tasks", "[pick_and_place]")
        .path("checkpoint_dir", &ckpt)
        .param("opt_steps_per_episode", 2)
        .param("publish_period_s", 0.5);
    let mut trainer = scenario.start(&trainer_node);
    let aimers: Vec<Proc> = [
        ("push", "fetch-push"),
        ("pick_and_place", "fetch-pick-and-place"),
        ("slide", "fetch-slide"),
    ]
    .iter()
    .map(|(task, env)| scenario.start(&Node::aimer(task).tiny().param("env", env)))
    .collect();
    std::thread::sleep(Duration::from_secs(2));
    let mut sims: Vec<Proc> = ["fetch-push", "fetch-pick-and-place"]
        .iter()
        .map(|env| scenario.start(&Node::sim_of_several(env).feeding(15)))
        .collect();
    for s in &mut sims {
        let status = s.wait(Duration::from_secs(300));
        assert_eq!(status.map(|s| s.success()), Some(true), "{}", s.log());
    }
    std::thread::sleep(Duration::from_secs(2));
    assert_eq!(trainer.stop().map(|s| s.success()), Some(true));
    let log = trainer.log();
    assert!(
        log.contains("received=30") && log.contains("lost=0"),
        "{log}"
    );
    for a in &aimers {
        let alog = a.log();
        if a.name == "aimer_slide" {
            assert!(
                alog.contains("hold aimers for") && alog.contains("not for `slide`"),
                "{alog}"
            );
            assert!(!alog.contains("weights swapped"), "{alog}");
        } else {
            assert!(alog.contains("weights swapped"), "{}: {alog}", a.name);
        }
    }
    // The checkpoint: one aimer per task, each trained on its own episodes.
    let map = pqm_core::checkpoint::load_tensors(
        &ckpt.join("model/weights.safetensors"),
        &candle_core::Device::Cpu,
    )
    .unwrap();
    let w = |name: &str| -> Vec<f32> { map[name].flatten_all().unwrap().to_vec1().unwrap() };
    assert_ne!(w("aimer@push.0.weight"), w("aimer@pick_and_place.0.weight"));
    let pnp = Model::load(&ckpt, FetchModel::PickAndPlace, Some("pick_and_place")).unwrap();
    let served: pqm_core::checkpoint::TensorMap = pqm_core::Agent::weights(pnp.agent())
        .unwrap()
        .into_iter()
        .collect();
    let get = |m: &pqm_core::checkpoint::TensorMap, k: &str| -> Vec<f32> {
        m[k].flatten_all().unwrap().to_vec1().unwrap()
    };
    assert_eq!(
        get(&served, "aimer.0.weight"),
        w("aimer@pick_and_place.0.weight")
    );
    let err = Model::load(&ckpt, FetchModel::Slide, Some("slide"))
        .err()
        .unwrap();
    assert!(
        format!("{err:#}").contains("fetch-push, fetch-pick-and-place"),
        "{err:#}"
    );
    // The run folder: each task's replay under its task's name, the
    // manifest naming the trainer and its counts; a restart restores both.
    let folder = pqm_core::run_folder::RunFolder::new(&ckpt);
    let resume =
        pqm_core::checkpoint::load_tensors(&folder.resume_path(), &candle_core::Device::Cpu)
            .unwrap();
    for key in ["replay@push", "replay@pick_and_place"] {
        let cursor: Vec<f64> = resume[&format!("{key}.cursor")].to_vec1().unwrap();
        assert_eq!(cursor[0], 15.0, "{key}: episodes stored");
    }
    let manifest = folder.read_manifest().unwrap();
    assert!(
        matches!(
            manifest.written_by,
            Some(pqm_core::run_folder::Written::TrainerNode { episodes: 30, .. })
        ),
        "{manifest:?}"
    );
    let mut again = scenario.start(&trainer_node.labelled("trainer_again"));
    let deadline = Instant::now() + Duration::from_secs(60);
    while !again.log().contains("resumed") && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(100));
    }
    assert_eq!(again.stop().map(|s| s.success()), Some(true));
    let log = again.log();
    assert!(
        log.contains("resumed") && log.contains("replay_episodes=30"),
        "{log}"
    );
}

/// One arm serving two tasks: `fetch_sim` on the pick-and-place model with
/// `tasks:=[reach, push]` takes a reach goal and then a push goal; each
/// episode's states carry that task's goal and achieved coordinates (the
/// gripper's, then the object's), each is answered by its own task's aimer
/// only, and a goal of a task the arm does not serve is refused and counted.
#[test]
fn one_arm_serves_the_goals_of_two_tasks_each_answered_by_its_own_aimer() {
    use pqm_msgs::msg::{Goal, State, Target};
    let scenario = Scenario::new();
    let on_the_arm = |node: Node| node.tiny().param("env", "fetch-pick-and-place");
    let _pqm = scenario.start(&on_the_arm(Node::pqm()));
    let _aimers: Vec<Proc> = ["reach", "push"]
        .iter()
        .map(|task| scenario.start(&on_the_arm(Node::aimer(task))))
        .collect();
    let mut peer = scenario.peer();
    let goals = peer.publisher::<Goal>(&pqm_nodes::topics::GOAL).unwrap();
    let states = peer
        .subscription::<State>(&pqm_nodes::topics::STATE)
        .unwrap();
    let targets = peer
        .subscription::<Target>(&pqm_nodes::topics::TARGET)
        .unwrap();
    let diag = diagnostics(&mut peer);
    let stats = scenario.path("episodes.csv");
    let serving_sim = Node::sim("fetch-pick-and-place")
        .param("mode", "serve")
        .param("tasks", "[reach, push]")
        .param("episode_len", 20)
        .param("max_episodes", 2)
        .param("action_timeout_s", 5.0)
        .path("stats_file", &stats);
    let mut sim = scenario.start(&serving_sim);
    await_reader(&peer, &goals);
    std::thread::sleep(Duration::from_secs(2));
    let send = |task: &str, values: Vec<f64>| {
        goals
            .publish(Goal {
                stamp: pqm_msgs::builtin_interfaces::Time::now(),
                task: task.into(),
                values,
            })
            .unwrap();
    };
    let (reach_goal, push_goal) = (vec![1.3, 0.75, 0.6], vec![1.25, 0.8, 0.42]);
    send("pick_and_place", vec![1.3, 0.7, 0.6]);
    send("reach", reach_goal.clone());
    let (mut seen_states, mut seen_targets) = (Vec::new(), Vec::new());
    let mut diagnostics = Diagnostics::default();
    let started = Instant::now();
    let mut pushed = false;
    while sim.alive() && started.elapsed() < Duration::from_secs(120) {
        while let Ok(Some((s, _))) = states.take() {
            seen_states.push(s);
        }
        while let Ok(Some((t, _))) = targets.take() {
            seen_targets.push(t);
        }
        diagnostics.update(&diag);
        // The push goal once the reach episode is under way.
        if !pushed && seen_targets.iter().any(|t| t.task == "reach") {
            send("push", push_goal.clone());
            pushed = true;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let status = sim.wait(Duration::from_secs(10));
    // The simulator's last counts, published as it ends its run.
    diagnostics.update(&diag);
    let log = sim.log();
    assert_eq!(status.map(|s| s.success()), Some(true), "{log}");
    let as_f32 = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
    let (reach32, push32) = (as_f32(&reach_goal), as_f32(&push_goal));
    // The states of each episode name its goal; the achieved coordinates
    // are the gripper's for reach, the object's for push.
    let of = |g: &Vec<f32>| {
        seen_states
            .iter()
            .filter(|s| s.desired_goal == *g)
            .collect::<Vec<_>>()
    };
    let (reach_states, push_states) = (of(&reach32), of(&push32));
    assert!(!reach_states.is_empty() && !push_states.is_empty(), "{log}");
    assert!(reach_states
        .iter()
        .all(|s| s.achieved_goal == s.observation[0..3]));
    assert!(push_states
        .iter()
        .all(|s| s.achieved_goal == s.observation[3..6]));
    // Each goal's states are answered by its own task's aimer, and only by it.
    for t in &seen_targets {
        let expected = if t.goal == reach32 { "reach" } else { "push" };
        assert_eq!(
            t.task, expected,
            "a target of {:?} from aimer {}",
            t.goal, t.task
        );
    }
    for task in ["reach", "push"] {
        assert!(
            seen_targets.iter().any(|t| t.task == task),
            "no {task} target"
        );
    }
    let rows = std::fs::read_to_string(&stats).unwrap();
    assert_eq!(rows.lines().count(), 3, "two episodes: {rows}");
    assert!(
        diagnostics.get("fetch_sim", Counter::GoalsUnknownTask) >= 1,
        "the pick-and-place goal was refused and counted\n{log}"
    );
    assert!(log.contains("unknown task `pick_and_place`"), "{log}");
}

/// A small one-arm run of reach and push (one epoch of tiny networks),
/// written to `dir` as `pqm train --tasks reach,push` would.
fn tiny_one_arm_run(dir: &Path) {
    use pqm_core::continuous::{ContinuousTrainConfig, ContinuousTrainer};
    use pqm_envs::fetch::{find_assets, FetchEnv, FetchModel};
    let assets = find_assets(None).expect("run ./scripts/setup.sh");
    let factory: pqm_core::continuous::trainer::EnvFactory = Box::new(move |space| {
        let space = space.expect("a lane per task").clone();
        let env = FetchEnv::with_goal_space(FetchModel::PickAndPlace, space, &assets)?;
        Ok(Box::new(env) as Box<dyn pqm_envs::GoalEnv>)
    });
    let mut c =
        ContinuousTrainConfig::fetch("fetch-pick-and-place", pqm_core::ContinuousAlgo::Pqm, 5, 1);
    c.tasks = ["reach", "push"]
        .map(|t| pqm_envs::GoalSpace::builtin(t).unwrap())
        .to_vec();
    (
        c.cycles_per_epoch,
        c.episodes_per_cycle,
        c.opt_steps_per_cycle,
        c.test_episodes,
    ) = (2, 1, 4, 1);
    c.pqm.hidden = vec![32];
    c.pqm.aimer_hidden = vec![32];
    // As the served one arm's run: push takes two turns of every round.
    c.set_task_turns(1, &[("push".into(), 2)]).unwrap();
    let mut t = ContinuousTrainer::new(c, &factory, &candle_core::Device::Cpu).unwrap();
    t.run_epoch().unwrap();
    t.save(dir).unwrap();
}

/// A new task online (issue: one arm, one metric, every task): `lift`,
/// defined only in params/tasks.yaml, goes live beside a one-arm run of
/// reach and push. Its simulator's transitions name it; trainer_node
/// `new_task:=lift` trains its aimer alone on the run's frozen metric and
/// actor (critic, actor, their targets, the state normaliser and the other
/// aimers stay bit-identical); the lift aimer_node starts from the run's
/// metric with a fresh aimer and swaps in the trainer's weights.
#[test]
fn a_new_task_learns_its_aimer_online_on_a_frozen_metric() {
    let scenario = Scenario::new();
    let (init, ckpt) = (scenario.path("init"), scenario.path("trainer"));
    tiny_one_arm_run(&init);
    let tasks_file = format!("{ROOT}/params/tasks.yaml");
    let on_the_arm = |node: Node| {
        node.param("env", "fetch-pick-and-place")
            .param("task_file", &tasks_file)
    };
    let trainer_node = Node::trainer()
        .param("new_task", "lift")
        .path("init_weights", &init)
        .path("checkpoint_dir", &ckpt)
        .param("opt_steps_per_episode", 5)
        .param("publish_period_s", 0.3)
        .param("batch_size", 32);
    let mut trainer = scenario.start(&on_the_arm(trainer_node));
    let lift_aimer = Node::aimer("lift").path("weights", &init);
    let mut aimer = scenario.start(&on_the_arm(lift_aimer));
    std::thread::sleep(Duration::from_secs(2));
    let lift_sim = Node::sim("fetch-pick-and-place")
        .param("tasks", "[lift]")
        .feeding(6);
    let mut sim = scenario.start(&on_the_arm(lift_sim));
    let status = sim.wait(Duration::from_secs(120));
    assert_eq!(status.map(|s| s.success()), Some(true), "{}", sim.log());
    std::thread::sleep(Duration::from_secs(2));
    assert_eq!(trainer.stop().map(|s| s.success()), Some(true));
    let log = trainer.log();
    assert!(
        log.contains("received=6") && log.contains("lost=0"),
        "{log}"
    );
    assert!(log.contains("opt_steps=30"), "6 episodes x 5 steps: {log}");
    let alog = aimer.log();
    aimer.stop();
    assert!(
        alog.contains("a new task") && alog.contains("weights swapped"),
        "{alog}"
    );
    // The metric, the actor and the other tasks' aimers are the run's, bit
    // for bit; the new aimer and its goal normaliser are there, trained.
    let load = |run: &Path| {
        pqm_core::checkpoint::load_tensors(
            &run.join("model/weights.safetensors"),
            &candle_core::Device::Cpu,
        )
        .unwrap()
    };
    let (before, after) = (load(&init), load(&ckpt));
    let bits = |m: &pqm_core::checkpoint::TensorMap, k: &str| -> Vec<u64> {
        let t = m[k].to_dtype(candle_core::DType::F64).unwrap();
        t.flatten_all()
            .unwrap()
            .to_vec1::<f64>()
            .unwrap()
            .iter()
            .map(|x| x.to_bits())
            .collect()
    };
    let mut shared = 0;
    for k in before.keys() {
        assert_eq!(bits(&before, k), bits(&after, k), "{k} changed");
        shared += 1;
    }
    assert!(before.contains_key("critic.0.weight") && before.contains_key("aimer@push.0.weight"));
    assert!(shared > 20, "{shared} tensors compared");
    let count = bits(&after, "goal_norm@lift.count");
    assert_eq!(
        f64::from_bits(count[0]),
        6.0 * 51.0 + 6.0,
        "6 episodes' goals observed"
    );
    let config = pqm_core::continuous::trainer::read_run_config(&ckpt).unwrap();
    let names: Vec<&str> = config.tasks.iter().map(|t| t.name.as_str()).collect();
    assert_eq!(names, ["reach", "push", "lift"]);
    // A consistent run: the run's turns (two tasks) are not carried over.
    config.validate().unwrap();
    // A bad start: new_task without the run it learns on.
    let without_a_run = Node::trainer()
        .labelled("bad")
        .param("new_task", "lift")
        .param("env", "fetch-pick-and-place");
    let mut bad = scenario.start(&without_a_run);
    let status = bad.wait(Duration::from_secs(30)).expect("exits");
    assert_eq!(status.code(), Some(2), "{}", bad.log());
    assert!(bad.log().contains("init_weights"), "{}", bad.log());
}

//! The node suite end to end, through the topics only: each test starts the
//! node executables as separate processes on its own DDS domain (so tests
//! running side by side never hear each other) and stops them with SIGINT.

#[path = "common/mod.rs"]
mod common;

use common::*;
use pqm_nodes::counters::Counter;
use std::path::Path;
use std::time::{Duration, Instant};

/// Success rate of the last `n` test episodes in a sim's stats file.
fn test_success(stats: &Path, n: usize) -> (usize, f64) {
    let text = std::fs::read_to_string(stats).unwrap_or_default();
    let tests: Vec<bool> = text
        .lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f.get(1) == Some(&"1")).then(|| f.get(2) == Some(&"1"))
        })
        .collect();
    let last = &tests[tests.len().saturating_sub(n)..];
    let rate = last.iter().filter(|&&s| s).count() as f64 / last.len().max(1) as f64;
    (tests.len(), rate)
}

/// Success rate of the first `n` test episodes.
fn test_success_first(stats: &Path, n: usize) -> (usize, f64) {
    let text = std::fs::read_to_string(stats).unwrap_or_default();
    let tests: Vec<bool> = text
        .lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f.get(1) == Some(&"1")).then(|| f.get(2) == Some(&"1"))
        })
        .take(n)
        .collect();
    let rate = tests.iter().filter(|&&s| s).count() as f64 / tests.len().max(1) as f64;
    (tests.len(), rate)
}

/// Small networks so that the suite learns within a CI budget.
const SMALL: [&str; 6] = [
    "-p",
    "hidden:=[128, 128, 128]",
    "-p",
    "aimer_hidden:=[128, 128]",
    "-p",
    "env:=fetch-reach",
];

#[test]
fn the_suite_learns_fetch_reach_online_from_scratch() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let domain = domain_id();
    let ckpt = d.join("trainer");
    let ckpt_arg = format!("checkpoint_dir:={}", ckpt.display());
    let mut trainer_args = SMALL.to_vec();
    trainer_args.extend([
        "-p",
        &ckpt_arg,
        "-p",
        "publish_period_s:=1.0",
        "-p",
        "cycles_per_epoch:=5",
    ]);
    let mut trainer = Proc::start(TRAINER, domain, d, "trainer", &trainer_args);
    let _pqm = Proc::start(PQM, domain, d, "pqm", &SMALL);
    let mut aimer_args = SMALL.to_vec();
    aimer_args.extend(["-p", "task:=reach"]);
    let _aimer = Proc::start(AIMER, domain, d, "aimer", &aimer_args);
    std::thread::sleep(Duration::from_secs(2));
    let stats = d.join("episodes.csv");
    let stats_arg = format!("stats_file:={}", stats.display());
    let mut sim = Proc::start(
        SIM,
        domain,
        d,
        "sim",
        &[
            "-p",
            "env:=fetch-reach",
            "-p",
            "clock_mode:=lockstep",
            "-p",
            "mode:=training",
            "-p",
            "test_every:=5",
            "-p",
            &stats_arg,
        ],
    );
    // Until the simulator's count and the trainer's curve both show it
    // learned (a curve row closes after its cycles train, so it lags the
    // simulator's count by up to an epoch). Bounded: at most 800 episodes
    // (160 of them greedy tests) or 20 minutes.
    let curve_rose = || {
        pqm_core::curve::read_csv(&ckpt.join("curve.csv"))
            .is_ok_and(|c| c.iter().any(|r| r.success_rate >= 0.5))
    };
    let started = Instant::now();
    let limit = Duration::from_secs(1200);
    let (mut tests, mut rate) = (0, 0.0);
    while started.elapsed() < limit {
        std::thread::sleep(Duration::from_secs(5));
        (tests, rate) = test_success(&stats, 10);
        if tests >= 10 && rate >= 0.9 && curve_rose() || tests >= 160 {
            break;
        }
        assert!(
            sim.child.try_wait().unwrap().is_none(),
            "fetch_sim died:\n{}",
            sim.log()
        );
    }
    sim.stop();
    assert_eq!(
        trainer.stop().map(|s| s.success()),
        Some(true),
        "{}",
        trainer.log()
    );
    assert!(
        tests >= 10 && rate >= 0.9,
        "success over the last 10 test episodes {rate} after {tests} test episodes ({:.0} s)\nsim:\n{}\ntrainer:\n{}",
        started.elapsed().as_secs_f64(),
        sim.log().lines().rev().take(20).collect::<Vec<_>>().join("\n"),
        trainer.log()
    );
    let (_, first) = test_success_first(&stats, 10);
    eprintln!(
        "learned: success {first} over the first 10 test episodes, {rate} over the last 10 of {tests}, in {:.0} s",
        started.elapsed().as_secs_f64()
    );
    // It learned: the untrained policy did not already succeed.
    assert!(
        first < 0.5,
        "the first test episodes already succeeded: {first}"
    );
    // The trainer checkpointed on shutdown, in the format pqm_node serves.
    assert!(ckpt.join("model/weights.safetensors").exists());
    assert!(ckpt.join("model/resume.safetensors").exists());
    // Its curve, in the offline runs' format: a row per 5 cycles of 2
    // episodes and 40 optimisation steps, scored on the test episodes that
    // came meanwhile (episodes go on arriving while the cycles train: at
    // least the epoch's own are counted).
    let curve = pqm_core::curve::read_csv(&ckpt.join("curve.csv")).unwrap();
    assert!(curve.len() >= 5, "{curve:?}");
    for (k, r) in curve.iter().enumerate() {
        assert_eq!(
            (r.epoch, r.opt_steps),
            (k + 1, 200 * (k as u64 + 1)),
            "{r:?}"
        );
        assert!(r.env_steps >= 500 * (k as u64 + 1), "{r:?}");
    }
    let scored: Vec<f64> = curve
        .iter()
        .map(|r| r.success_rate)
        .filter(|s| !s.is_nan())
        .collect();
    assert!(scored.len() >= curve.len() / 2, "{curve:?}");
    // It rises as the simulator's own count does.
    let best = scored.iter().copied().fold(0.0, f64::max);
    assert!(scored[0] < 0.5 && best >= 0.5, "{curve:?}");
}

#[test]
fn two_simulators_feed_one_trainer_without_losing_a_transition() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let domain = domain_id();
    let mut trainer = tiny_trainer(domain, d, &["-p", "opt_steps_per_episode:=1"]);
    std::thread::sleep(Duration::from_secs(2));
    let mut sims: Vec<Proc> = [("a", "lockstep"), ("b", "realtime")]
        .iter()
        .map(|(id, clock)| {
            Proc::start(
                SIM,
                domain,
                d,
                &format!("sim_{id}"),
                &[
                    "-r",
                    &format!("__node:=sim_{id}"),
                    "-p",
                    "policy:=random",
                    "-p",
                    &format!("clock_mode:={clock}"),
                    "-p",
                    "rate_hz:=500.0",
                    "-p",
                    "max_episodes:=40",
                    "-p",
                    "test_every:=0",
                    "-p",
                    &format!("sim_id:={id}"),
                ],
            )
        })
        .collect();
    for s in &mut sims {
        let status = s.wait(Duration::from_secs(300));
        assert_eq!(status.map(|s| s.success()), Some(true), "{}", s.log());
    }
    std::thread::sleep(Duration::from_secs(2));
    assert_eq!(trainer.stop().map(|s| s.success()), Some(true));
    let log = trainer.log();
    assert!(
        log.contains("received=80") && log.contains("lost=0") && log.contains("duplicates=0"),
        "{log}"
    );
}

#[test]
fn parameters_come_from_files_and_overrides_and_bad_ones_stop_start_up() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let params = d.join("p.yaml");
    std::fs::write(
        &params,
        "/**:\n  ros__parameters:\n    seed: 5\nfetch_sim:\n  ros__parameters:\n    episode_len: 7\n    max_episodes: 1\n    policy: zero\n    colour: blue\n",
    )
    .unwrap();
    let p = params.display().to_string();
    // The runner's own parameters reach every node too: pinned to one CPU.
    let cpu = *pqm_nodes::scheduling::allowed_cpus().last().unwrap();
    let affinity = format!("cpu_affinity:=[{cpu}]");
    let mut sim = Proc::start(
        SIM,
        63,
        d,
        "sim",
        &[
            "--params-file",
            &p,
            "-p",
            "max_episodes:=2",
            "-p",
            &affinity,
            "--log-level",
            "debug",
        ],
    );
    let status = sim.wait(Duration::from_secs(60));
    let log = sim.log();
    assert_eq!(status.map(|s| s.success()), Some(true), "{log}");
    assert!(log.contains("unknown parameter `colour`"), "{log}");
    // Each value with where it came from: file, `-p`, `/**` section.
    assert!(
        log.contains("parameter=\"episode_len\" value=7 source=\"") && log.contains("p.yaml\""),
        "{log}"
    );
    assert!(
        log.contains("parameter=\"max_episodes\" value=2 source=\"-p\""),
        "{log}"
    );
    assert!(log.contains("parameter=\"seed\" value=5 source="), "{log}");
    assert!(log.contains(&format!("cpus=[{cpu}]")), "{log}");
    assert_eq!(log.matches("episode finished").count(), 2, "{log}");
    assert!(log.contains("steps=7"), "{log}");
    // A bad value: start-up refused with the parameter and the allowed range.
    let mut bad = Proc::start(SIM, 63, d, "bad", &["-p", "rate_hz:=-5.0"]);
    let status = bad.wait(Duration::from_secs(30)).expect("exits");
    let log = bad.log();
    assert_eq!(status.code(), Some(2), "{log}");
    assert!(
        log.contains("`rate_hz`") && log.contains("1..=1000"),
        "{log}"
    );
    // A CPU the process may not use: refused the same way.
    let mut off = Proc::start(SIM, 63, d, "off", &["-p", "cpu_affinity:=[1023]"]);
    let status = off.wait(Duration::from_secs(30)).expect("exits");
    let log = off.log();
    assert_eq!(status.code(), Some(2), "{log}");
    assert!(
        log.contains("`cpu_affinity`") && log.contains("1023"),
        "{log}"
    );
    let mut missing = Proc::start(
        SIM,
        63,
        d,
        "missing",
        &["--params-file", "/nonexistent.yaml"],
    );
    let status = missing.wait(Duration::from_secs(30)).expect("exits");
    assert_eq!(status.code(), Some(2));
    assert!(
        missing.log().contains("/nonexistent.yaml"),
        "{}",
        missing.log()
    );
}

/// Eclipse Cyclone DDS (PyPI `cyclonedds`, the DDS under rmw_cyclonedds) as
/// the user: it publishes a goal on `rt/pqm/goal` as `pqm_msgs::msg::dds_::Goal_`,
/// the aimer answers with a target for exactly that goal, the arm (serving
/// the repository's trained checkpoint, real time) reaches it, and the same
/// peer decodes `/pqm/state`, `/pqm/target`, `/pqm/action` and `/clock`.
#[test]
fn a_cyclone_dds_peer_sends_a_goal_and_the_arm_reaches_it() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let domain = domain_id();
    let [_pqm, _aimer, _sim] = serve_reach(domain, d, &[]);
    let goal = ["reach", "1.30", "0.80", "0.55", "--timeout", "60"];
    let summary = python_peer("cyclone_peer.py", domain, &goal, &[&_sim, &_aimer]);
    let goal: Vec<f64> = summary["target"]["goal"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    for (g, want) in goal.iter().zip([1.30, 0.80, 0.55]) {
        assert!(
            (g - want).abs() < 1e-5,
            "target answers another goal: {goal:?}"
        );
    }
    assert_eq!(
        summary["target"]["target_state"].as_array().unwrap().len(),
        10
    );
    assert!(
        summary["min_distance"].as_f64().unwrap() < 0.05,
        "{summary}"
    );
    // The nodes' log lines on /rosout and their health on /diagnostics,
    // as rqt_console and rqt_runtime_monitor would read them.
    for key in ["rosout_names", "diagnostics_names"] {
        let names: Vec<&str> = summary[key]
            .as_array()
            .unwrap()
            .iter()
            .filter_map(|v| v.as_str())
            .collect();
        for node in ["aimer_node", "pqm_node", "fetch_sim"] {
            assert!(names.contains(&node), "{key}: {names:?}");
        }
    }
}

/// The serving suite as ROS 2 tools on rmw_cyclonedds see it, with Eclipse
/// Cyclone DDS as the peer (tests/python/ros2_conformance.py) and
/// `RMW_IMPLEMENTATION=rmw_cyclonedds_cpp` for the nodes: the idle robot
/// publishes state, `/joint_states` (URDF names), `/tf` and `/clock` before
/// any goal, `/tf_static` its fixed frames; `/robot_description` read as a
/// late joiner parses (yourdfpy) and its kinematics from `/joint_states`
/// is `/tf`'s link frames of the same stamp; one type per topic, a type hash
/// in every endpoint's USER_DATA, every endpoint in some node's
/// `ros_discovery_info`; the parameter services answer list, get, set and
/// describe in Cyclone's request layout; across two goals `/clock` and the
/// state stamps never go back, each target carries its state's stamp,
/// `/diagnostics`, `/rosout` and the markers carry simulation time, the
/// second goal starts where the first left the arm; `~/reset` answers.
#[test]
fn ros2_tools_on_cyclone_see_one_clock_type_hashes_tf_markers_and_parameters() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let domain = domain_id();
    let cyclone = [("RMW_IMPLEMENTATION", "rmw_cyclonedds_cpp")];
    let [_pqm, _aimer, _sim] = serve_reach(domain, d, &cyclone);
    let seen = python_peer(
        "ros2_conformance.py",
        domain,
        &["--timeout", "80"],
        &[&_sim, &_aimer],
    );
    assert_eq!(seen["failed"], serde_json::json!([]), "{seen}");
    assert_eq!(
        seen["nodes"],
        serde_json::json!(["aimer_node", "fetch_sim", "pqm_node"])
    );
    eprintln!("{seen}");
}

/// The parameter services, called as `ros2 param get/set` would: values
/// read back, a dynamic parameter changed, an out-of-range value and a
/// read-only parameter refused with the reason.
#[test]
fn parameters_are_served_and_read_only_or_bad_values_are_refused() {
    use ros2_client::rcl_interfaces::{
        GetParametersRequest, GetParametersResponse, SetParametersRequest, SetParametersResponse,
    };
    use ros2_client::{Name, Parameter, ParameterValue, ServiceMapping, ServiceTypeName};
    let dir = tempfile::tempdir().unwrap();
    let domain = domain_id();
    let _pqm = Proc::start(
        PQM,
        domain,
        dir.path(),
        "pqm",
        &[
            "-p",
            "hidden:=[32]",
            "-p",
            "aimer_hidden:=[32]",
            "-p",
            "random_eps:=0.3",
        ],
    );
    let mut peer = peer(domain);
    let qos = pqm_nodes::topics::reliable(1);
    let node = peer.ros2();
    let get = node
        .create_client::<GetParametersRequest, GetParametersResponse>(
            ServiceMapping::Enhanced,
            &Name::new("/pqm_node", "get_parameters").unwrap(),
            &ServiceTypeName::new("rcl_interfaces", "GetParameters"),
            qos.clone(),
            qos.clone(),
        )
        .unwrap();
    let set = node
        .create_client::<SetParametersRequest, SetParametersResponse>(
            ServiceMapping::Enhanced,
            &Name::new("/pqm_node", "set_parameters").unwrap(),
            &ServiceTypeName::new("rcl_interfaces", "SetParameters"),
            qos.clone(),
            qos,
        )
        .unwrap();
    let node = &*peer.ros2();
    fn call<T>(f: impl std::future::Future<Output = T>) -> T {
        smol::block_on(smol::future::or(f, async {
            smol::Timer::after(Duration::from_secs(20)).await;
            panic!("no answer from the parameter service within 20 s")
        }))
    }
    let read = |names: &[&str]| -> Vec<ParameterValue> {
        let names: Vec<String> = names.iter().map(|s| s.to_string()).collect();
        call(async {
            get.wait_for_service(node).await;
            let id = get
                .async_send_request(GetParametersRequest { names })
                .await
                .unwrap();
            get.async_receive_response(id).await.unwrap()
        })
        .values
        .into_iter()
        .map(ParameterValue::from)
        .collect()
    };
    let write = |name: &str, value: ParameterValue| -> (bool, String) {
        let parameter = vec![Parameter {
            name: name.to_string(),
            value,
        }
        .into()];
        let r = call(async {
            set.wait_for_service(node).await;
            let id = set
                .async_send_request(SetParametersRequest { parameter })
                .await
                .unwrap();
            set.async_receive_response(id).await.unwrap()
        });
        (r.results[0].successful, r.results[0].reason.clone())
    };
    assert_eq!(
        read(&["random_eps", "hidden"]),
        [
            ParameterValue::Double(0.3),
            ParameterValue::IntegerArray(vec![32])
        ]
    );
    let (ok, why) = write("random_eps", ParameterValue::Double(0.1));
    assert!(ok, "{why}");
    assert_eq!(read(&["random_eps"]), [ParameterValue::Double(0.1)]);
    let (ok, why) = write("random_eps", ParameterValue::Double(5.0));
    assert!(!ok && why.contains("random_eps"), "{why}");
    let (ok, why) = write("hidden", ParameterValue::IntegerArray(vec![64]));
    assert!(!ok && why.contains("read-only"), "{why}");
    assert_eq!(read(&["random_eps"]), [ParameterValue::Double(0.1)]);
}

/// Multi-task: one trainer, a push and a pick-and-place simulator; the
/// trainer keeps a replay and an aimer per task on one critic and actor,
/// publishes weights naming each aimer, and every aimer_node takes its own
/// task's (an aimer of a task not trained refuses them).
#[test]
fn one_trainer_trains_an_aimer_per_task_from_their_simulators() {
    use pqm_envs::fetch::FetchTask;
    use pqm_nodes::model::Model;
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let domain = domain_id();
    let ckpt = d.join("trainer");
    let ckpt_arg = format!("checkpoint_dir:={}", ckpt.display());
    let mut trainer_args = TINY.to_vec();
    trainer_args.extend([
        "-p",
        "env:=fetch-push",
        "-p",
        "tasks:=[pick_and_place]",
        "-p",
        &ckpt_arg,
        "-p",
        "opt_steps_per_episode:=2",
        "-p",
        "publish_period_s:=0.5",
    ]);
    let mut trainer = Proc::start(TRAINER, domain, d, "trainer", &trainer_args);
    let aimers: Vec<Proc> = [
        ("push", "fetch-push"),
        ("pick_and_place", "fetch-pick-and-place"),
        ("slide", "fetch-slide"),
    ]
    .iter()
    .map(|(task, env)| {
        let mut args = TINY.to_vec();
        let (t, e, n) = (
            format!("task:={task}"),
            format!("env:={env}"),
            format!("__node:=aimer_{task}"),
        );
        args.extend(["-p", &t, "-p", &e, "-r", &n]);
        Proc::start(AIMER, domain, d, &format!("aimer_{task}"), &args)
    })
    .collect();
    std::thread::sleep(Duration::from_secs(2));
    let mut sims: Vec<Proc> = ["fetch-push", "fetch-pick-and-place"]
        .iter()
        .map(|env| {
            Proc::start(
                SIM,
                domain,
                d,
                &format!("sim_{env}"),
                &[
                    "-r",
                    &format!("__node:=sim_{}", env.replace('-', "_")),
                    "-p",
                    &format!("env:={env}"),
                    "-p",
                    "policy:=random",
                    "-p",
                    "clock_mode:=realtime",
                    "-p",
                    "rate_hz:=500.0",
                    "-p",
                    "max_episodes:=15",
                    "-p",
                    "test_every:=0",
                ],
            )
        })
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
    let pnp = Model::load(&ckpt, FetchTask::PickAndPlace, Some("pick_and_place")).unwrap();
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
    let err = Model::load(&ckpt, FetchTask::Slide, Some("slide"))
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
    let mut again = Proc::start(TRAINER, domain, d, "trainer_again", &trainer_args);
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

/// `fetch_sim` with two lanes: episodes run side by side with their own
/// goals, and the aimer and pqm_node answer each with its own episode's
/// goal, so the trained reach checkpoint succeeds in greedy episodes as it
/// does one episode at a time; every step is driven by an action (none
/// times out). Lanes outside lockstep training stop start-up, naming the
/// parameter.
#[test]
fn a_simulator_runs_episodes_side_by_side_each_to_its_own_goal() {
    let weights = format!("weights:={ROOT}/checkpoints/fetch-reach-pqm");
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let domain = domain_id();
    let _pqm = Proc::start(PQM, domain, d, "pqm", &["-p", &weights]);
    let _aimer = Proc::start(
        AIMER,
        domain,
        d,
        "aimer",
        &["-p", &weights, "-p", "task:=reach"],
    );
    // The episode of each action, in order of arrival.
    let mut peer = peer(domain);
    let action_sub = peer
        .subscription::<pqm_msgs::msg::Action>(&pqm_nodes::topics::ACTION)
        .unwrap();
    std::thread::sleep(Duration::from_secs(2));
    let stats = d.join("episodes.csv");
    let stats_arg = format!("stats_file:={}", stats.display());
    let mut sim = Proc::start(
        SIM,
        domain,
        d,
        "sim",
        &[
            "-p",
            "lanes:=2",
            "-p",
            "test_every:=1",
            "-p",
            "max_episodes:=12",
            "-p",
            "action_timeout_s:=5.0",
            "-p",
            &stats_arg,
        ],
    );
    let mut episodes: Vec<u64> = Vec::new();
    let started = Instant::now();
    while sim.alive() && started.elapsed() < Duration::from_secs(300) {
        while let Ok(Some((a, _))) = action_sub.take() {
            episodes.push(a.episode);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let status = sim.wait(Duration::from_secs(10));
    let log = sim.log();
    assert_eq!(status.map(|s| s.success()), Some(true), "{log}");
    assert!(!log.contains("applying zero"), "{log}");
    // Side by side: the actions alternate between episodes (one episode
    // at a time would switch 11 times in 12 episodes).
    let switches = episodes.windows(2).filter(|w| w[0] != w[1]).count();
    assert!(
        switches > 100,
        "{switches} switches between episodes in {} actions",
        episodes.len()
    );
    let text = std::fs::read_to_string(&stats).unwrap();
    let rows: Vec<Vec<&str>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(rows.len(), 12, "{text}");
    assert!(
        rows.iter().all(|r| r[4] == "50"),
        "every episode runs 50 steps: {text}"
    );
    let successes = rows.iter().filter(|r| r[2] == "1").count();
    assert!(
        successes >= 10,
        "{successes} of 12 reached their goal:\n{text}"
    );
    assert!(log.contains("lanes=2"), "{log}");
    eprintln!("two lanes: {successes}/12 successes, {switches} switches");
    let mut bad = Proc::start(
        SIM,
        domain,
        d,
        "bad",
        &["-p", "lanes:=2", "-p", "mode:=serve"],
    );
    let status = bad.wait(Duration::from_secs(30)).expect("exits");
    let log = bad.log();
    assert_eq!(status.code(), Some(2), "{log}");
    assert!(
        log.contains("`lanes` = 2") && log.contains("mode:=training"),
        "{log}"
    );
}

/// fetch_sim's camera while serving: `sensor_msgs/Image` frames (rgb8,
/// `step == 3 * width`, `width * height * 3` bytes) with a `CameraInfo` of
/// the same stamp, stamped on the simulator's clock; off by default, when
/// it creates no renderer and publishes no frame; a bad camera stops
/// start-up naming the model's cameras.
#[test]
fn the_serving_simulator_publishes_camera_frames_on_its_clock() {
    use pqm_msgs::sensor_msgs::{CameraInfo, Image};
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let domain = domain_id();
    let mut peer = peer(domain);
    let images = peer
        .subscription::<Image>(&pqm_nodes::topics::CAMERA_IMAGE)
        .unwrap();
    let infos = peer
        .subscription::<CameraInfo>(&pqm_nodes::topics::CAMERA_INFO)
        .unwrap();
    let clock = peer
        .subscription::<pqm_msgs::rosgraph_msgs::Clock>(&pqm_nodes::topics::CLOCK)
        .unwrap();
    let goals = peer
        .publisher::<pqm_msgs::msg::Goal>(&pqm_nodes::topics::GOAL)
        .unwrap();
    let serve = |label: &str, extra: &[&str]| {
        let mut args = vec![
            "-p",
            "env:=fetch-push",
            "-p",
            "mode:=serve",
            "-p",
            "clock_mode:=realtime",
            "-p",
            "policy:=zero",
            "-p",
            "episode_len:=1000",
        ];
        args.extend_from_slice(extra);
        Proc::start(SIM, domain, d, label, &args)
    };
    let mut sim = serve(
        "sim",
        &[
            "-p",
            "camera_hz:=10.0",
            "-p",
            "camera_width:=200",
            "-p",
            "camera_height:=150",
        ],
    );
    await_reader(&peer, &goals);
    goals
        .publish(pqm_msgs::msg::Goal {
            stamp: pqm_msgs::builtin_interfaces::Time::now(),
            task: "push".into(),
            values: vec![1.3, 0.75, 0.42],
        })
        .unwrap();
    let (mut frames, mut info_stamps, mut clock_stamps) = (Vec::new(), Vec::new(), Vec::new());
    let started = Instant::now();
    while frames.len() < 5 && started.elapsed() < Duration::from_secs(60) {
        while let Ok(Some((m, _))) = images.take() {
            frames.push(m);
        }
        while let Ok(Some((m, _))) = infos.take() {
            info_stamps.push((m.header.stamp.as_nanos(), m));
        }
        while let Ok(Some((c, _))) = clock.take() {
            clock_stamps.push(c.clock.as_nanos());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(300));
    while let Ok(Some((m, _))) = infos.take() {
        info_stamps.push((m.header.stamp.as_nanos(), m));
    }
    while let Ok(Some((c, _))) = clock.take() {
        clock_stamps.push(c.clock.as_nanos());
    }
    let log = sim.log();
    sim.stop();
    assert!(frames.len() >= 5, "{} frames in 60 s\n{log}", frames.len());
    for f in &frames {
        assert_eq!((f.width, f.height, f.encoding.as_str()), (200, 150, "rgb8"));
        assert_eq!(f.step, 3 * f.width);
        assert_eq!(f.data.len(), (f.width * f.height * 3) as usize);
        assert_eq!(f.header.frame_id, "camera");
        assert!(f.data.iter().any(|&v| v != f.data[0]), "a blank frame");
        let stamp = f.header.stamp.as_nanos();
        assert!(
            clock_stamps.contains(&stamp),
            "frame stamp {stamp} is not a /clock time ({} clock samples)",
            clock_stamps.len()
        );
        let (_, info) = info_stamps
            .iter()
            .find(|(s, _)| *s == stamp)
            .unwrap_or_else(|| panic!("no camera_info stamped {stamp}"));
        assert_eq!((info.width, info.height), (200, 150));
        assert!(
            info.k[0] > 0.0 && (info.k[2] - 100.0).abs() < 1.0 && (info.k[5] - 75.0).abs() < 1.0,
            "{:?}",
            info.k
        );
    }
    assert!(log.contains("camera on"), "{log}");
    // The first simulator's last frames, still in flight when it stopped,
    // are its own: taken before the quiet one starts.
    std::thread::sleep(Duration::from_millis(300));
    while let Ok(Some(_)) = images.take() {}

    // Off (the default): no renderer, no frame. The quiet simulator also
    // gets the latched first goal when it joins; each new goal ends the
    // episode and is pursued next (it keeps stepping after every goal).
    let mut quiet = serve("quiet", &[]);
    let goal = |values: Vec<f64>| {
        goals
            .publish(pqm_msgs::msg::Goal {
                stamp: pqm_msgs::builtin_interfaces::Time::now(),
                task: "push".into(),
                values,
            })
            .unwrap()
    };
    // Steps heard on /clock (and no image) within `limit`.
    let steps_within = |limit: Duration| -> usize {
        let started = Instant::now();
        let mut steps = 0;
        while started.elapsed() < limit {
            assert!(
                images.take().unwrap().is_none(),
                "a frame with the camera off"
            );
            while let Ok(Some(_)) = clock.take() {
                steps += 1;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        steps
    };
    goal(vec![1.25, 0.8, 0.42]);
    let first = steps_within(Duration::from_secs(4));
    goal(vec![1.35, 0.7, 0.42]);
    steps_within(Duration::from_millis(500));
    let after_new_goal = steps_within(Duration::from_secs(1));
    let log = quiet.log();
    quiet.stop();
    assert!(first > 0, "the quiet simulator never stepped\n{log}");
    assert!(
        after_new_goal > 5,
        "{after_new_goal} steps in the second after a new goal: it was dropped\n{log}"
    );
    assert!(log.contains("new goal: ending episode"), "{log}");
    assert!(!log.contains("camera on"), "{log}");

    let mut bad = serve(
        "bad",
        &["-p", "camera_hz:=5.0", "-p", "camera_name:=ceiling"],
    );
    let status = bad.wait(Duration::from_secs(30)).expect("exits");
    let log = bad.log();
    assert_eq!(status.code(), Some(2), "{log}");
    assert!(
        log.contains("unknown camera `ceiling`") && log.contains("head_camera_rgb"),
        "{log}"
    );
}

/// fetch_sim's camera as ROS 2 image tools on rmw_cyclonedds see it: a
/// Cyclone DDS peer decodes the fragmented `sensor_msgs/Image` samples and
/// their `CameraInfo` with types written from the upstream definitions.
#[test]
fn a_cyclone_dds_peer_decodes_the_camera_images() {
    let dir = tempfile::tempdir().unwrap();
    let domain = domain_id();
    let mut sim = Proc::start(
        SIM,
        domain,
        dir.path(),
        "sim",
        &[
            "-p",
            "env:=fetch-push",
            "-p",
            "mode:=serve",
            "-p",
            "clock_mode:=realtime",
            "-p",
            "policy:=zero",
            "-p",
            "episode_len:=1000",
            "-p",
            "camera_hz:=10.0",
        ],
    );
    std::thread::sleep(Duration::from_secs(1));
    let summary = python_peer(
        "cyclone_camera.py",
        domain,
        &["3", "--timeout", "60"],
        &[&sim],
    );
    sim.stop();
    let infos = summary["infos"].as_array().unwrap();
    let info_stamps: Vec<u64> = infos
        .iter()
        .filter_map(|i| i["stamp_ns"].as_u64())
        .collect();
    let (first_info, last_info) = (
        *info_stamps.iter().min().unwrap(),
        *info_stamps.iter().max().unwrap(),
    );
    for image in summary["images"].as_array().unwrap() {
        assert_eq!(image["encoding"], "rgb8");
        assert_eq!(
            (image["width"].as_u64(), image["height"].as_u64()),
            (Some(320), Some(240))
        );
        assert_eq!(image["step"], 960);
        assert_eq!(image["bytes"], 320 * 240 * 3);
        assert_eq!(image["frame_id"], "camera");
        assert!(image["distinct_values"].as_u64().unwrap() > 5, "{image}");
        // Each image's camera_info follows it; the last image taken may be
        // ahead of its info, and one sent before the info writer matched
        // the peer (each topic matches on its own) has none.
        let stamp = image["stamp_ns"].as_u64().unwrap();
        assert!(
            stamp > last_info || stamp < first_info || info_stamps.contains(&stamp),
            "no camera_info with the stamp of {image}; infos stamped {info_stamps:?}"
        );
    }
    // The default view's fovy is 45 degrees: fy = 120 / tan(22.5 deg).
    let k = infos[0]["k"].as_array().unwrap();
    let fy = k[4].as_f64().unwrap();
    assert!(
        (fy - 120.0 / 22.5f64.to_radians().tan()).abs() < 0.5,
        "{k:?}"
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
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let domain = domain_id();
    let arm = ["-p", "env:=fetch-pick-and-place"];
    let mut node_args = TINY.to_vec();
    node_args.extend(arm);
    let _pqm = Proc::start(PQM, domain, d, "pqm", &node_args);
    let _aimers: Vec<Proc> = ["reach", "push"]
        .iter()
        .map(|task| {
            let (t, n) = (format!("task:={task}"), format!("__node:=aimer_{task}"));
            let mut args = node_args.clone();
            args.extend(["-p", &t, "-r", &n]);
            Proc::start(AIMER, domain, d, &format!("aimer_{task}"), &args)
        })
        .collect();
    let mut peer = peer(domain);
    let goals = peer.publisher::<Goal>(&pqm_nodes::topics::GOAL).unwrap();
    let states = peer
        .subscription::<State>(&pqm_nodes::topics::STATE)
        .unwrap();
    let targets = peer
        .subscription::<Target>(&pqm_nodes::topics::TARGET)
        .unwrap();
    let diag = diagnostics(&mut peer);
    let stats = d.join("episodes.csv");
    let stats_arg = format!("stats_file:={}", stats.display());
    let mut sim = Proc::start(
        SIM,
        domain,
        d,
        "sim",
        &[
            arm[0],
            arm[1],
            "-p",
            "mode:=serve",
            "-p",
            "tasks:=[reach, push]",
            "-p",
            "episode_len:=20",
            "-p",
            "max_episodes:=2",
            "-p",
            "action_timeout_s:=5.0",
            "-p",
            &stats_arg,
        ],
    );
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
    use pqm_envs::fetch::{find_assets, FetchEnv, FetchTask};
    let assets = find_assets(None).expect("run ./scripts/setup.sh");
    let factory: pqm_core::continuous::trainer::EnvFactory = Box::new(move |space| {
        let space = space.expect("a lane per task").clone();
        let env = FetchEnv::with_goal_space(FetchTask::PickAndPlace, space, &assets)?;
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
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let domain = domain_id();
    let init = d.join("init");
    tiny_one_arm_run(&init);
    let tasks_file = format!("task_file:={ROOT}/params/tasks.yaml");
    let init_arg = format!("init_weights:={}", init.display());
    let weights_arg = format!("weights:={}", init.display());
    let ckpt = d.join("trainer");
    let ckpt_arg = format!("checkpoint_dir:={}", ckpt.display());
    let arm = ["-p", "env:=fetch-pick-and-place"];
    let mut trainer_args = vec![
        "-p",
        "new_task:=lift",
        "-p",
        &init_arg,
        "-p",
        &tasks_file,
        "-p",
        &ckpt_arg,
        "-p",
        "opt_steps_per_episode:=5",
        "-p",
        "publish_period_s:=0.3",
        "-p",
        "batch_size:=32",
    ];
    trainer_args.extend(arm);
    let mut trainer = Proc::start(TRAINER, domain, d, "trainer", &trainer_args);
    let mut aimer_args = vec!["-p", "task:=lift", "-p", &tasks_file, "-p", &weights_arg];
    aimer_args.extend(arm);
    let mut aimer = Proc::start(AIMER, domain, d, "aimer_lift", &aimer_args);
    std::thread::sleep(Duration::from_secs(2));
    let mut sim_args = vec![
        "-p",
        "tasks:=[lift]",
        "-p",
        &tasks_file,
        "-p",
        "policy:=random",
        "-p",
        "clock_mode:=realtime",
        "-p",
        "rate_hz:=500.0",
        "-p",
        "max_episodes:=6",
        "-p",
        "test_every:=0",
    ];
    sim_args.extend(arm);
    let mut sim = Proc::start(SIM, domain, d, "sim", &sim_args);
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
    // A bad start: new_task without the run it learns on.
    let mut bad = Proc::start(
        TRAINER,
        domain,
        d,
        "bad",
        &["-p", "new_task:=lift", arm[0], arm[1]],
    );
    let status = bad.wait(Duration::from_secs(30)).expect("exits");
    assert_eq!(status.code(), Some(2), "{}", bad.log());
    assert!(bad.log().contains("init_weights"), "{}", bad.log());
}

/// `use_sim_time` chooses the time base of every stamp: on (the default),
/// states and `/diagnostics` carry fetch_sim's running simulated time (the
/// same as `/clock`); off, wall time, while `/clock` still carries the
/// simulated time.
#[test]
fn use_sim_time_picks_simulated_or_wall_time_for_every_stamp() {
    use pqm_msgs::diagnostic_msgs::DiagnosticArray;
    use pqm_msgs::msg::State;
    use pqm_msgs::rosgraph_msgs::Clock;
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for sim_time in [true, false] {
        let domain = domain_id();
        let mut peer = peer(domain);
        let states = peer
            .subscription::<State>(&pqm_nodes::topics::STATE)
            .unwrap();
        let clock = peer
            .subscription::<Clock>(&pqm_nodes::topics::CLOCK)
            .unwrap();
        let diag = peer
            .subscription::<DiagnosticArray>(&pqm_nodes::topics::DIAGNOSTICS)
            .unwrap();
        let flag = format!("use_sim_time:={sim_time}");
        let label = format!("sim_{sim_time}");
        let args = [
            "-p",
            "mode:=serve",
            "-p",
            "clock_mode:=realtime",
            "-p",
            flag.as_str(),
        ];
        let mut sim = Proc::start(SIM, domain, d, &label, &args);
        let (mut state_stamps, mut clocks, mut diag_stamps) = (Vec::new(), Vec::new(), Vec::new());
        let deadline = Instant::now() + Duration::from_secs(30);
        while Instant::now() < deadline && (state_stamps.len() < 20 || diag_stamps.len() < 2) {
            while let Ok(Some((s, _))) = states.take() {
                state_stamps.push(s.header.stamp.as_nanos());
            }
            while let Ok(Some((c, _))) = clock.take() {
                clocks.push(c.clock.as_nanos());
            }
            while let Ok(Some((a, _))) = diag.take() {
                if a.status.iter().any(|s| s.name == "fetch_sim") {
                    diag_stamps.push(a.header.stamp.as_nanos());
                }
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        sim.stop();
        assert!(
            state_stamps.len() >= 20 && diag_stamps.len() >= 2 && !clocks.is_empty(),
            "use_sim_time {sim_time}: {} states, {} diagnostics, {} clocks\n{}",
            state_stamps.len(),
            diag_stamps.len(),
            clocks.len(),
            sim.log()
        );
        let now = pqm_msgs::builtin_interfaces::Time::now().as_nanos();
        let wall = |t: u64| now.abs_diff(t) < 60_000_000_000;
        // Simulated time: seconds since start-up, far from the wall clock.
        let simulated = |t: u64| t < 3_600_000_000_000;
        assert!(clocks.iter().all(|&t| simulated(t)), "{clocks:?}");
        let expect: &dyn Fn(u64) -> bool = if sim_time { &simulated } else { &wall };
        assert!(
            state_stamps.iter().chain(&diag_stamps).all(|&t| expect(t)),
            "use_sim_time {sim_time}: states {state_stamps:?}, diagnostics {diag_stamps:?}"
        );
        if sim_time {
            // The states' stamps are /clock times.
            assert!(state_stamps.iter().any(|t| clocks.contains(t)));
        }
    }
}

/// The test binaries' domain ranges do not overlap, stay below 102 (RTPS
/// ports of higher domains are ephemeral ones) and miss the default domain
/// and those of the CLI tests and the benchmark.
#[test]
fn each_test_binary_has_domain_ids_of_its_own() {
    let binaries = ["compose", "suite", "reliability", "security", "two_hosts"];
    let mut ids: Vec<u16> = binaries
        .iter()
        .flat_map(|b| {
            let base = domain_range(b);
            base..base + DOMAINS_PER_BINARY
        })
        .collect();
    let n = ids.len();
    ids.sort_unstable();
    ids.dedup();
    assert_eq!(ids.len(), n, "overlapping ranges");
    assert!(
        ids.iter()
            .all(|&d| d > 0 && d < 102 && !(85..=88).contains(&d) && d != 91 && d != 97),
        "{ids:?}"
    );
    let (a, b) = (domain_id(), domain_id());
    assert_ne!(a, b);
    assert!((domain_range("suite")..domain_range("suite") + DOMAINS_PER_BINARY).contains(&a));
}

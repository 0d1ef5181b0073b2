//! Hardening of the node suite, through the topics: bad input is rejected
//! with a log line naming what was wrong and a counter on `/diagnostics`
//! while the node keeps serving; `kill -9` of any node loses only what
//! the figures printed here say. Each test has its own DDS domain (65..=70, 76, 95)
//! and prints its figures (`docs/RELIABILITY.md` records them).

#[path = "common/mod.rs"]
mod common;

use common::*;
use pqm_core::continuous::ContinuousPqmConfig;
use pqm_envs::fetch::FetchTask;
use pqm_msgs::builtin_interfaces::Time;
use pqm_msgs::msg::{Action, Goal, State, Target, TransitionBatch, WeightsChunk};
use pqm_msgs::std_msgs::Header;
use pqm_nodes::counters::Counter;
use pqm_nodes::model::{to_chunks, weights_bytes, Model};
use pqm_nodes::node::take_timeout;
use pqm_nodes::topics;
use std::collections::BTreeSet;
use std::time::{Duration, Instant};

fn goal(task: &str, values: Vec<f64>) -> Goal {
    Goal {
        stamp: Time::now(),
        task: task.into(),
        values,
    }
}

fn state(episode: u64, step: u32, dim: usize) -> State {
    State {
        header: Header::new(Time::now(), "world"),
        episode,
        step,
        observation: (0..dim).map(|i| 0.1 * i as f32).collect(),
        achieved_goal: vec![],
        desired_goal: vec![],
        explore: false,
    }
}

/// Goals that are wrong in every way the aimer must catch, then a flood
/// of 1 kHz for 10 s mixing valid and invalid goals: the aimer answers
/// only valid goals, the latest one in the end, and keeps serving.
#[test]
fn bad_goals_are_refused_and_counted_and_a_flood_leaves_only_the_latest_valid_goal() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let domain = domain_id();
    let mut args = TINY.to_vec();
    args.extend(["-p", "env:=fetch-push", "-p", "task:=push"]);
    let mut aimer = Proc::start(AIMER, domain, d, "aimer", &args);
    let mut peer = peer(domain);
    let goal_pub = peer.publisher::<Goal>(&topics::GOAL).unwrap();
    let big_pub = peer.publisher::<Goal>(&topics::GOAL).unwrap();
    let state_pub = peer.publisher::<State>(&topics::STATE).unwrap();
    let target_sub = peer.subscription::<Target>(&topics::TARGET).unwrap();
    let diag_sub = diagnostics(&mut peer);
    let mut diag = Diagnostics::default();
    assert!(
        diag.wait_for(&diag_sub, Duration::from_secs(20), |d| d
            .level("aimer_node")
            .is_some()),
        "the aimer never reported on /diagnostics:\n{}",
        aimer.log()
    );
    await_reader(&peer, &goal_pub);
    await_reader(&peer, &big_pub);
    await_reader(&peer, &state_pub);
    let dim = FetchTask::Push.obs_dim();
    let mut step = 0u32;
    let mut targets: Vec<Target> = Vec::new();
    let mut send = |g: Goal, targets: &mut Vec<Target>| {
        goal_pub.publish(g).unwrap();
        std::thread::sleep(Duration::from_millis(30));
        state_pub.publish(state(1, step, dim)).unwrap();
        step += 1;
        std::thread::sleep(Duration::from_millis(30));
        while let Some(Ok((t, _))) = take_timeout(&target_sub, Duration::ZERO) {
            targets.push(t);
        }
    };
    let bad = [
        goal("teleport", vec![1.3, 0.75, 0.42]),
        goal("push", vec![1.3, 0.75]),
        goal("push", vec![1.3, f64::NAN, 0.42]),
        goal("push", vec![1.3, 0.75, f64::INFINITY]),
        goal("push", vec![9.0, 0.75, 0.42]),
        goal("push", vec![]),
    ];
    for g in bad {
        send(g, &mut targets);
    }
    // Oversized goals, from a writer of their own: DDS delivers a writer's
    // samples in order, so a slow reassembly must not hold up the others.
    // 100 000 values (800 kB) must arrive and be refused; 1 000 000 (8 MB)
    // is refused too when RustDDS delivers it, which under load it may not
    // within the test's time: either way the aimer keeps serving.
    big_pub.publish(goal("push", vec![1.0; 100_000])).unwrap();
    big_pub.publish(goal("push", vec![1.0; 1_000_000])).unwrap();
    // Another task's goal is not an error: it is simply not ours.
    send(goal("reach", vec![1.3, 0.75, 0.42]), &mut targets);
    assert!(
        targets.is_empty(),
        "the aimer answered a goal it should have refused: {:?}",
        targets[0].goal
    );
    let valid = vec![1.3f32, 0.75, 0.42];
    let deadline = Instant::now() + Duration::from_secs(30);
    while !targets.iter().any(|t| t.goal == valid) && Instant::now() < deadline {
        send(
            goal("push", valid.iter().map(|&v| f64::from(v)).collect()),
            &mut targets,
        );
    }
    assert!(
        targets.iter().all(|t| t.goal == valid),
        "targets for other goals: {:?}",
        targets.iter().map(|t| &t.goal).collect::<Vec<_>>()
    );
    assert!(
        !targets.is_empty(),
        "no target for a valid goal:\n{}",
        aimer.log()
    );
    assert!(
        diag.wait_for(&diag_sub, Duration::from_secs(30), |d| d
            .get("aimer_node", Counter::GoalsRejected)
            >= 6),
        "{} goals rejected:\n{}",
        diag.get("aimer_node", Counter::GoalsRejected),
        aimer.log()
    );
    assert_eq!(diag.get("aimer_node", Counter::GoalsUnknownTask), 1);
    assert_eq!(diag.get("aimer_node", Counter::GoalsOtherTask), 1);
    let log = aimer.log();
    for needle in [
        "unknown task `teleport`",
        "has 2 values, expected 3",
        "value 1 is NaN",
        "value 2 is inf",
        "outside the workspace",
        "has 0 values",
        "has 100000 values",
    ] {
        assert!(log.contains(needle), "no log line with `{needle}`:\n{log}");
    }
    let rejected = diag.get("aimer_node", Counter::GoalsRejected);
    assert!(
        rejected == 6 || rejected == 7 && log.contains("has 1000000 values"),
        "{rejected} goals rejected:\n{log}"
    );
    let huge = if rejected == 7 {
        "arrived and was refused"
    } else {
        "was not delivered by DDS in time"
    };
    eprintln!("bad goals: 6 refused, 1 unknown task, 1 other task; the 8 MB goal {huge}");

    // The flood: 1 kHz for 10 s, every other goal invalid (NaN), states at 25 Hz.
    targets.clear();
    diag.update(&diag_sub);
    let judged_before = diag.get("aimer_node", Counter::GoalsAccepted)
        + diag.get("aimer_node", Counter::GoalsRejected);
    let mut sent_valid = BTreeSet::new();
    let started = Instant::now();
    let (mut sent, mut k) = (0u64, 0u64);
    while started.elapsed() < Duration::from_secs(10) {
        let y = 0.5 + 0.4 * (k % 1000) as f64 / 1000.0;
        let g = if k % 2 == 0 {
            sent_valid.insert((y as f32).to_bits());
            goal("push", vec![1.3, y, 0.42])
        } else {
            goal("push", vec![1.3, f64::NAN, 0.42])
        };
        goal_pub.publish(g).unwrap();
        sent += 1;
        if k % 40 == 0 {
            state_pub.publish(state(2, step, dim)).unwrap();
            step += 1;
        }
        while let Some(Ok((t, _))) = take_timeout(&target_sub, Duration::ZERO) {
            targets.push(t);
        }
        k += 1;
        let next = started + Duration::from_micros(1000 * k);
        if let Some(wait) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
    let flood_s = started.elapsed().as_secs_f64();
    let last = vec![1.3f32, 0.6, 0.45];
    let asked = Instant::now();
    goal_pub
        .publish(goal("push", last.iter().map(|&v| f64::from(v)).collect()))
        .unwrap();
    let mut answered = None;
    while answered.is_none() && asked.elapsed() < Duration::from_secs(10) {
        state_pub.publish(state(3, step, dim)).unwrap();
        step += 1;
        std::thread::sleep(Duration::from_millis(20));
        while let Some(Ok((t, _))) = take_timeout(&target_sub, Duration::ZERO) {
            if t.goal == last {
                answered = Some(asked.elapsed());
            }
            targets.push(t);
        }
    }
    let answered = answered.unwrap_or_else(|| {
        panic!(
            "no target for the goal after the flood:\n{}",
            aimer.tail(30)
        )
    });
    for t in &targets {
        assert!(
            t.goal == last || (t.goal[0] == 1.3 && sent_valid.contains(&t.goal[1].to_bits())),
            "a target for a goal that was never valid: {:?}",
            t.goal
        );
    }
    // After the last goal, nothing but the last goal is answered.
    let after = targets.iter().skip_while(|t| t.goal != last);
    assert!(after.clone().all(|t| t.goal == last));
    diag.update(&diag_sub);
    std::thread::sleep(Duration::from_millis(1200));
    diag.update(&diag_sub);
    let accepted = diag.get("aimer_node", Counter::GoalsAccepted);
    let rejected = diag.get("aimer_node", Counter::GoalsRejected);
    assert!(aimer.alive(), "the aimer died:\n{}", aimer.tail(30));
    eprintln!(
        "flood: {sent} goals in {flood_s:.1} s ({:.0} Hz, half invalid); aimer judged {} of them (accepted {accepted}, rejected {rejected} in all), answered {} targets during and after it; the goal after the flood answered in {:.1} ms",
        sent as f64 / flood_s,
        (accepted + rejected).saturating_sub(judged_before),
        targets.len(),
        answered.as_secs_f64() * 1e3
    );
    assert_eq!(aimer.stop().map(|s| s.success()), Some(true));
}

/// Hot swap under control: a state every 10 ms, each answered with an
/// action; weights versions swapped in mid-stream; corrupt, truncated,
/// wrongly sized, non-finite and older weights refused with the previous
/// version kept, and not one control step dropped.
#[test]
fn weights_swap_without_dropping_a_step_and_bad_weights_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let domain = domain_id();
    let mut pqm = Proc::start(
        PQM,
        domain,
        d,
        "pqm",
        &[
            "-p",
            "env:=fetch-reach",
            "-p",
            "hidden:=[32]",
            "-p",
            "aimer_hidden:=[32]",
        ],
    );
    let mut peer = peer(domain);
    let state_pub = peer.publisher::<State>(&topics::STATE).unwrap();
    let target_pub = peer.publisher::<Target>(&topics::TARGET).unwrap();
    let weights_pub = peer.publisher::<WeightsChunk>(&topics::WEIGHTS).unwrap();
    let action_sub = peer.subscription::<Action>(&topics::ACTION).unwrap();
    let diag_sub = diagnostics(&mut peer);
    let mut diag = Diagnostics::default();
    assert!(diag.wait_for(&diag_sub, Duration::from_secs(20), |d| d
        .level("pqm_node")
        .is_some()));
    await_reader(&peer, &state_pub);
    await_reader(&peer, &target_pub);
    await_reader(&peer, &weights_pub);
    let task = FetchTask::Reach;
    let dim = task.obs_dim();
    let small = |hidden: usize, seed: u64| {
        let config = ContinuousPqmConfig {
            hidden: vec![hidden],
            aimer_hidden: vec![32],
            ..ContinuousPqmConfig::default()
        };
        weights_bytes(Model::fresh(task, config, seed).unwrap().agent()).unwrap()
    };
    let good = small(32, 7);
    let mut truncated = good.clone();
    truncated.truncate(good.len() / 2);
    let mut garbage = good.clone();
    garbage[..64].fill(0xff);
    let mut bad_hash = to_chunks(5, "pqm", &good);
    bad_hash.iter_mut().for_each(|c| c.hash ^= 1);
    // Non-finite weights: the same file with one f32 of the payload set to NaN.
    let mut nan = good.clone();
    let at = nan.len() - 8;
    nan[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    let wrong_size = small(64, 7);
    let newer = small(32, 8);
    // (the state before which it is sent, what is sent)
    let plan: Vec<(usize, Vec<WeightsChunk>)> = vec![
        (50, to_chunks(2, "pqm", &good)),
        (100, to_chunks(3, "pqm", &truncated)),
        (130, to_chunks(4, "pqm", &garbage)),
        (160, bad_hash),
        (190, to_chunks(6, "pqm", &nan)),
        (220, to_chunks(7, "pqm", &wrong_size)),
        (250, to_chunks(1, "pqm", &newer)),
        (300, to_chunks(8, "pqm", &newer)),
    ];
    // Lockstep, as fetch_sim trains: state k is sent once action k-1 came.
    let steps = 400usize;
    let mut versions = Vec::with_capacity(steps);
    let mut worst = Duration::ZERO;
    for k in 0..steps {
        if let Some((_, chunks)) = plan.iter().find(|(at, _)| *at == k) {
            for c in chunks {
                weights_pub.publish(c.clone()).unwrap();
            }
        }
        let s = state(1, k as u32, dim);
        target_pub
            .publish(Target {
                header: s.header.clone(),
                task: "reach".into(),
                goal: vec![],
                episode: 1,
                step: k as u32,
                target_state: s.observation.clone(),
                steps_to_go: 0.0,
            })
            .unwrap();
        std::thread::sleep(Duration::from_millis(1));
        let sent = Instant::now();
        state_pub.publish(s).unwrap();
        let version = loop {
            let left = Duration::from_secs(5).saturating_sub(sent.elapsed());
            match take_timeout(&action_sub, left) {
                Some(Ok((a, _))) if a.step as usize == k => break Some(a.weights_version),
                Some(_) => {}
                None => break None,
            }
        };
        worst = worst.max(sent.elapsed());
        let Some(v) = version else {
            panic!("no action for step {k} within 5 s:\n{}", pqm.tail(30));
        };
        versions.push(v);
    }
    // The version in service at each step: never a refused one, swaps in order.
    assert!(versions.windows(2).all(|w| w[0] <= w[1]), "{versions:?}");
    assert_eq!(versions[0], 0);
    assert!(
        versions.iter().all(|v| [0, 2, 8].contains(v)),
        "{versions:?}"
    );
    assert_eq!(versions[299], 2, "{versions:?}");
    assert_eq!(*versions.last().unwrap(), 8, "{versions:?}");
    assert!(diag.wait_for(&diag_sub, Duration::from_secs(5), |d| d
        .get("pqm_node", Counter::WeightsRefused)
        >= 6));
    assert_eq!(diag.get("pqm_node", Counter::WeightsSwapped), 2);
    let log = pqm.log();
    for needle in [
        "is corrupt",
        "does not fit",
        "non-finite",
        "older than version 7",
        "hash",
    ] {
        assert!(log.contains(needle), "no log line with `{needle}`:\n{log}");
    }
    eprintln!(
        "hot swap: {steps} lockstep control steps, 2 swaps and 6 refused weights files, every step answered; slowest state-to-action {:.1} ms",
        worst.as_secs_f64() * 1e3
    );
    assert_eq!(pqm.stop().map(|s| s.success()), Some(true));
}

fn batch(sim: &str, seq: u64, t: usize) -> TransitionBatch {
    let d = FetchTask::Reach.obs_dim();
    TransitionBatch {
        header: Header::new(Time::now(), "world"),
        sim_id: sim.into(),
        seq,
        episode: seq,
        env: "fetch-reach".into(),
        task: String::new(),
        test: false,
        success: false,
        weights_version: 0,
        state_dim: d as u32,
        action_dim: 4,
        states: (0..(t + 1) * d).map(|i| (i % 7) as f32 * 0.1).collect(),
        actions: vec![0.5; t * 4],
        goal: vec![1.3, 0.75, 0.5],
    }
}

/// Greedy test episodes score the weights that drove them and are never
/// trained on; with `hold_success`, a window of them at the threshold
/// stops training on the weights they ran on: those are republished as
/// the next version, training stops while episodes keep coming, and a
/// restart keeps the hold.
#[test]
fn test_episodes_score_the_weights_and_a_hold_keeps_the_tested_ones() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let domain = domain_id();
    let t = 5;
    let args = [
        "-p",
        "episode_len:=5",
        "-p",
        "opt_steps_per_episode:=2",
        "-p",
        "batch_size:=8",
        "-p",
        "publish_period_s:=0.2",
        "-p",
        "hold_success:=0.75",
        "-p",
        "hold_window:=4",
        "-p",
        "lr:=0.0005",
    ];
    let mut trainer = tiny_trainer(domain, d, &args);
    let mut peer = peer(domain);
    let pub_ = peer
        .publisher::<TransitionBatch>(&topics::TRANSITIONS)
        .unwrap();
    let weights_sub = peer.subscription::<WeightsChunk>(&topics::WEIGHTS).unwrap();
    let diag_sub = diagnostics(&mut peer);
    let mut diag = Diagnostics::default();
    assert!(diag.wait_for(&diag_sub, Duration::from_secs(20), |d| d
        .level("trainer_node")
        .is_some()));
    await_reader(&peer, &pub_);
    let mut assembler = pqm_nodes::model::Assembler::default();
    let mut versions: Vec<(u64, Vec<u8>)> = Vec::new();
    let mut take_weights = |versions: &mut Vec<(u64, Vec<u8>)>| {
        while let Ok(Some((c, _))) = weights_sub.take() {
            if let Ok(Some(v)) = assembler.push(c) {
                versions.push(v);
            }
        }
    };
    let test_batch = |seq: u64, version: u64, success: bool| {
        let mut b = batch("s", seq, t);
        b.test = true;
        b.success = success;
        b.weights_version = version;
        b
    };
    // Training episodes until a few versions are out.
    let mut seq = 0;
    let deadline = Instant::now() + Duration::from_secs(30);
    while versions.len() < 3 && Instant::now() < deadline {
        pub_.publish(batch("s", seq, t)).unwrap();
        seq += 1;
        std::thread::sleep(Duration::from_millis(100));
        take_weights(&mut versions);
    }
    assert!(versions.len() >= 3, "{versions:?}\n{}", trainer.log());
    let tested = versions[versions.len() - 2].clone();
    // Two of four (0.5): no hold; then three of the last four (0.75) on
    // `tested`: hold. Test episodes are not trained on.
    for success in [false, true, false, true, true] {
        pub_.publish(test_batch(seq, tested.0, success)).unwrap();
        seq += 1;
        std::thread::sleep(Duration::from_millis(60));
    }
    let held = |d: &Diagnostics| d.get("trainer_node", Counter::HeldVersion);
    assert!(
        diag.wait_for(&diag_sub, Duration::from_secs(10), |d| held(d) == tested.0),
        "held {}:\n{}",
        held(&diag),
        trainer.log()
    );
    assert_eq!(diag.get("trainer_node", Counter::TestEpisodesReceived), 5);
    assert_eq!(diag.get("trainer_node", Counter::TestSuccessPercent), 75);
    let trained = diag.get("trainer_node", Counter::EpisodesTrainedOn);
    assert_eq!(trained, seq - 5);
    // The held weights come out again as the newest version, byte for
    // byte (versions trained before the hold may come out before them).
    let deadline = Instant::now() + Duration::from_secs(10);
    let republished = |versions: &[(u64, Vec<u8>)]| {
        versions
            .last()
            .is_some_and(|(v, bytes)| *v > tested.0 + 1 && *bytes == tested.1)
    };
    while !republished(&versions) && Instant::now() < deadline {
        take_weights(&mut versions);
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(
        republished(&versions),
        "the held weights (version {}) did not come out again as the newest: versions {:?}",
        tested.0,
        versions.iter().map(|v| v.0).collect::<Vec<_>>()
    );
    // Held: episodes are stored, no more optimisation steps or versions.
    let steps = diag.get("trainer_node", Counter::OptSteps);
    for _ in 0..5 {
        pub_.publish(batch("s", seq, t)).unwrap();
        seq += 1;
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(diag.wait_for(&diag_sub, Duration::from_secs(10), |d| d
        .get("trainer_node", Counter::EpisodesTrainedOn)
        == trained + 5));
    assert_eq!(diag.get("trainer_node", Counter::OptSteps), steps);
    std::thread::sleep(Duration::from_millis(500));
    let before = versions.len();
    take_weights(&mut versions);
    assert_eq!(versions.len(), before, "no version after the hold");
    // A restart keeps the hold, and serves the held weights.
    trainer.stop();
    drop(trainer);
    while let Ok(Some(_)) = diag_sub.take() {}
    let mut diag = Diagnostics::default();
    let _trainer = tiny_trainer(domain, d, &args);
    assert!(
        diag.wait_for(&diag_sub, Duration::from_secs(20), |d| held(d) == tested.0),
        "the hold is lost on restart"
    );
    let deadline = Instant::now() + Duration::from_secs(10);
    let count = versions.len();
    while versions.len() == count && Instant::now() < deadline {
        take_weights(&mut versions);
        std::thread::sleep(Duration::from_millis(20));
    }
    assert_eq!(versions.last().map(|v| &v.1), Some(&tested.1));
    // The rate set by `lr` is the learner's (and the checkpoint's).
    let config = std::fs::read_to_string(d.join("trainer/model/config.yaml")).unwrap();
    assert!(config.contains("lr: 0.0005"), "{config}");
}

/// Transitions with wrong sizes, NaN, out-of-range actions, another env,
/// duplicate and out-of-order sequence numbers: dropped and counted,
/// never trained on; gaps counted as lost.
#[test]
fn bad_transitions_are_dropped_and_counted_never_trained_on() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let domain = domain_id();
    let t = 5;
    let mut trainer = tiny_trainer(
        domain,
        d,
        &[
            "-p",
            &format!("episode_len:={t}"),
            "-p",
            "opt_steps_per_episode:=1",
            "-p",
            "batch_size:=8",
        ],
    );
    let mut peer = peer(domain);
    let pub_ = peer
        .publisher::<TransitionBatch>(&topics::TRANSITIONS)
        .unwrap();
    let diag_sub = diagnostics(&mut peer);
    let mut diag = Diagnostics::default();
    assert!(diag.wait_for(&diag_sub, Duration::from_secs(20), |d| d
        .level("trainer_node")
        .is_some()));
    await_reader(&peer, &pub_);
    let mut nan = batch("b", 0, t);
    nan.states[3] = f32::NAN;
    let mut short = batch("b", 0, t);
    short.actions.pop();
    let mut other_env = batch("b", 0, t);
    other_env.env = "fetch-push".into();
    let mut wild = batch("b", 0, t);
    wild.actions[0] = 7.0;
    let mut dims = batch("b", 0, t);
    dims.state_dim = 3;
    let sequence = [
        batch("a", 0, t),
        batch("a", 1, t),
        batch("a", 1, t), // duplicate
        batch("a", 0, t), // out of order
        batch("a", 3, t), // 2 was lost
        nan,
        short,
        other_env,
        wild,
        dims,
        batch("b", 0, t),
    ];
    for b in sequence {
        pub_.publish(b).unwrap();
        std::thread::sleep(Duration::from_millis(50));
    }
    let ok = diag.wait_for(&diag_sub, Duration::from_secs(10), |d| {
        d.get("trainer_node", Counter::EpisodesTrainedOn) == 4
            && d.get("trainer_node", Counter::TransitionsRejected) == 5
    });
    let get = |k: Counter| diag.get("trainer_node", k);
    assert!(
        ok,
        "trained on {} episodes, rejected {}:\n{}",
        get(Counter::EpisodesTrainedOn),
        get(Counter::TransitionsRejected),
        trainer.log()
    );
    assert_eq!(get(Counter::TransitionsDuplicate), 2);
    assert_eq!(get(Counter::TransitionsLost), 1);
    assert_eq!(get(Counter::TransitionsReceived), 4);
    assert_eq!(get(Counter::ReplayEpisodes), 4);
    let log = trainer.log();
    for needle in [
        "non-finite values",
        "expected",
        "is for fetch-push",
        "outside [-1, 1]",
        "duplicate or out-of-order",
    ] {
        assert!(log.contains(needle), "no log line with `{needle}`:\n{log}");
    }
    assert_eq!(trainer.stop().map(|s| s.success()), Some(true));
}

/// `kill -9` of the trainer mid-training: the restarted trainer resumes
/// from its last checkpoint (never half-written), and what it missed is
/// counted; `kill -9` of the simulator: the trainer keeps its data and a
/// restarted simulator goes on with new episode ids.
#[test]
fn killed_trainer_resumes_from_its_checkpoint_and_a_killed_sim_loses_nothing_trained() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let domain = domain_id();
    let ckpt_dir = d.join("trainer");
    let ckpt = format!("checkpoint_dir:={}", ckpt_dir.display());
    let trainer_args = [
        "-p",
        "hidden:=[32]",
        "-p",
        "aimer_hidden:=[32]",
        "-p",
        &ckpt,
        "-p",
        "opt_steps_per_episode:=2",
        "-p",
        "checkpoint_period_s:=1.0",
    ];
    let sim_args = [
        "-p",
        "policy:=random",
        "-p",
        "clock_mode:=realtime",
        "-p",
        "rate_hz:=500.0",
        "-p",
        "test_every:=0",
        // An explicit id, so the restarted sim is the same stream name and
        // the trainer must tell its new sequence from repeats.
        "-p",
        "sim_id:=sim_a",
    ];
    let mut trainer = Proc::start(TRAINER, domain, d, "trainer", &trainer_args);
    let mut peer = peer(domain);
    let diag_sub = diagnostics(&mut peer);
    let state_sub = peer.subscription::<State>(&topics::STATE).unwrap();
    let mut diag = Diagnostics::default();
    let mut sim = Proc::start(SIM, domain, d, "sim", &sim_args);
    let resume = ckpt_dir.join("model/resume.safetensors");
    assert!(
        diag.wait_for(&diag_sub, Duration::from_secs(60), |d| d
            .get("trainer_node", Counter::EpisodesTrainedOn)
            >= 30),
        "the trainer got no episodes:\n{}\n{}",
        trainer.tail(20),
        sim.tail(20)
    );
    let at_kill = diag.get("trainer_node", Counter::EpisodesTrainedOn);
    trainer.kill9();
    // The checkpoint on disk is whole: it loads.
    let (_, meta) =
        pqm_core::checkpoint::load_tensors_with_metadata(&resume, &candle_core::Device::Cpu)
            .expect("the checkpoint left by kill -9 loads");
    let meta: serde_json::Value = serde_json::from_str(&meta["pqm.trainer_node"]).unwrap();
    let in_checkpoint = meta["episodes"].as_u64().unwrap();
    assert!(in_checkpoint > 0 && in_checkpoint <= at_kill + 10);
    // Damage the last checkpoint: it is refused and the one before it used.
    let previous = ckpt_dir.join("model/resume.previous.safetensors");
    let (_, meta) =
        pqm_core::checkpoint::load_tensors_with_metadata(&previous, &candle_core::Device::Cpu)
            .expect("the previous checkpoint loads");
    let meta: serde_json::Value = serde_json::from_str(&meta["pqm.trainer_node"]).unwrap();
    let in_previous = meta["episodes"].as_u64().unwrap();
    let bytes = std::fs::read(&resume).unwrap();
    std::fs::write(&resume, &bytes[..bytes.len() / 2]).unwrap();
    std::thread::sleep(Duration::from_secs(1));
    let mut trainer = Proc::start(TRAINER, domain, d, "trainer", &trainer_args);
    diag.nodes.remove("trainer_node");
    assert!(
        diag.wait_for(&diag_sub, Duration::from_secs(30), |d| d
            .get("trainer_node", Counter::EpisodesTrainedOn)
            > in_previous + 10),
        "the restarted trainer does not train:\n{}",
        trainer.tail(20)
    );
    let log = trainer.log();
    assert!(
        log.contains("checkpoint refused")
            && log.contains(&format!("episodes={in_previous}"))
            && log.contains("resume.previous.safetensors"),
        "{log}"
    );
    // Replay restored: the restarted trainer holds the checkpoint's episodes and more.
    assert!(diag.get("trainer_node", Counter::ReplayEpisodes) > in_previous);
    // Episodes the sim published while the trainer was down are counted as lost.
    let lost = diag.get("trainer_node", Counter::TransitionsLost);
    assert!(lost > 0, "a second without a trainer, yet nothing lost?");

    // kill -9 of the simulator: the trainer keeps its data and runs on.
    let mut first_ids = BTreeSet::new();
    while let Some(Ok((s, _))) = take_timeout(&state_sub, Duration::ZERO) {
        first_ids.insert(s.episode);
    }
    sim.kill9();
    diag.update(&diag_sub);
    let kept = diag.get("trainer_node", Counter::ReplayEpisodes);
    std::thread::sleep(Duration::from_millis(1500));
    diag.update(&diag_sub);
    assert!(trainer.alive(), "{}", trainer.tail(20));
    assert!(diag.get("trainer_node", Counter::ReplayEpisodes) >= kept);
    let mut sim = Proc::start(SIM, domain, d, "sim2", &sim_args);
    assert!(diag.wait_for(&diag_sub, Duration::from_secs(30), |d| d
        .get("trainer_node", Counter::ReplayEpisodes)
        >= kept + 10));
    let mut second_ids = BTreeSet::new();
    while let Some(Ok((s, _))) = take_timeout(&state_sub, Duration::ZERO) {
        second_ids.insert(s.episode);
    }
    let newest_first = first_ids.iter().max().copied().unwrap_or(0);
    assert!(
        second_ids.iter().filter(|&&e| e > newest_first).count() > 0
            && second_ids
                .iter()
                .all(|e| !first_ids.contains(e) || *e <= newest_first),
        "restarted sim reused episode ids"
    );
    sim.stop();
    std::thread::sleep(Duration::from_millis(500));
    diag.update(&diag_sub);
    let (received, lost, dup) = (
        diag.get("trainer_node", Counter::TransitionsReceived),
        diag.get("trainer_node", Counter::TransitionsLost),
        diag.get("trainer_node", Counter::TransitionsDuplicate),
    );
    assert_eq!(
        diag.get("trainer_node", Counter::SimRestarts),
        1,
        "the restarted sim_a was not seen as a new stream"
    );
    assert_eq!(trainer.stop().map(|s| s.success()), Some(true));
    eprintln!(
        "kill -9 trainer at {at_kill} episodes: last checkpoint held {in_checkpoint} (not in it: {}); that file damaged, the previous one ({in_previous} episodes) resumed; after the sim's kill -9 and restart: received {received}, lost {lost} (published while no trainer ran, or after the checkpoint resumed from), duplicates {dup}",
        at_kill.saturating_sub(in_checkpoint)
    );
}

/// Real time, serving a trained checkpoint: `kill -9` of the pqm node,
/// then of the aimer. The sim holds a zero action after its timeout, says
/// so on `/diagnostics`, and control resumes when the node is back.
#[test]
fn the_sim_holds_still_while_the_pqm_node_or_the_aimer_is_dead_and_control_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let domain = domain_id();
    let weights = format!("weights:={ROOT}/checkpoints/fetch-reach-pqm");
    let pqm_args = ["-p", weights.as_str()];
    let aimer_args = ["-p", weights.as_str(), "-p", "task:=reach"];
    let mut pqm = Proc::start(PQM, domain, d, "pqm", &pqm_args);
    let mut aimer = Proc::start(AIMER, domain, d, "aimer", &aimer_args);
    let _sim = Proc::start(
        SIM,
        domain,
        d,
        "sim",
        &[
            "-p",
            "clock_mode:=realtime",
            "-p",
            "action_timeout_s:=0.3",
            "-p",
            "test_every:=1",
        ],
    );
    let mut peer = peer(domain);
    let diag_sub = diagnostics(&mut peer);
    let mut diag = Diagnostics::default();
    let held = |d: &Diagnostics| d.get("fetch_sim", Counter::HeldZeroSteps);
    let controlled = |d: &Diagnostics| d.get("fetch_sim", Counter::ControlledSteps);
    // Control established: steps driven by actions.
    assert!(
        diag.wait_for(&diag_sub, Duration::from_secs(30), |d| controlled(d) > 50),
        "no control:\n{}",
        _sim.tail(20)
    );
    for (label, which) in [("pqm_node", 0), ("aimer_node", 1)] {
        let (c0, h0) = (controlled(&diag), held(&diag));
        if which == 0 {
            pqm.kill9();
        } else {
            aimer.kill9();
        }
        // Holding: zero actions, a warning on /diagnostics.
        assert!(
            diag.wait_for(&diag_sub, Duration::from_secs(10), |d| held(d) >= h0 + 25
                && d.level("fetch_sim").map(|l| l.0) == Some(1)),
            "after kill -9 of {label} the sim does not hold still: {:?}\n{}",
            diag.level("fetch_sim"),
            _sim.tail(20)
        );
        let (_, msg) = diag.level("fetch_sim").unwrap();
        assert!(msg.contains("holding"), "{msg}");
        let during = controlled(&diag) - c0;
        assert!(
            during <= 15,
            "{during} steps controlled although {label} is dead"
        );
        if which == 0 {
            pqm = Proc::start(PQM, domain, d, "pqm", &pqm_args);
        } else {
            aimer = Proc::start(AIMER, domain, d, "aimer", &aimer_args);
        }
        let back = Instant::now();
        let c1 = controlled(&diag);
        assert!(
            diag.wait_for(&diag_sub, Duration::from_secs(30), |d| controlled(d)
                > c1 + 25
                && d.level("fetch_sim").map(|l| l.0) == Some(0)),
            "control does not resume after {label} restarted: {:?}\n{}",
            diag.level("fetch_sim"),
            _sim.tail(20)
        );
        eprintln!(
            "kill -9 {label}: the sim held still for {} steps; control back {:.1} s after the restart",
            held(&diag) - h0,
            back.elapsed().as_secs_f64()
        );
    }
    assert_eq!(pqm.stop().map(|s| s.success()), Some(true));
    assert_eq!(aimer.stop().map(|s| s.success()), Some(true));
}

/// The serving simulator judges goals as the aimers do: with
/// `out_of_workspace:=clamp` on both, a goal beyond the workspace becomes
/// the same clamped goal in the simulator's states and the aimer's targets,
/// so the pqm node acts on it; a non-finite goal is refused by the
/// simulator with a counter and it goes on serving.
#[test]
fn the_serving_sim_and_the_aimer_clamp_or_refuse_the_same_goals() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let domain = domain_id();
    let weights = format!("weights:={ROOT}/checkpoints/fetch-reach-pqm");
    let clamp = ["-p", "out_of_workspace:=clamp"];
    let _pqm = Proc::start(PQM, domain, d, "pqm", &["-p", weights.as_str()]);
    let mut aimer_args = vec!["-p", weights.as_str(), "-p", "task:=reach"];
    aimer_args.extend(clamp);
    let _aimer = Proc::start(AIMER, domain, d, "aimer", &aimer_args);
    let mut sim_args = vec!["-p", "mode:=serve", "-p", "clock_mode:=realtime"];
    sim_args.extend(clamp);
    let sim = Proc::start(SIM, domain, d, "sim", &sim_args);
    let mut peer = peer(domain);
    let goal_pub = peer.publisher::<Goal>(&topics::GOAL).unwrap();
    let state_sub = peer.subscription::<State>(&topics::STATE).unwrap();
    let diag_sub = diagnostics(&mut peer);
    let mut diag = Diagnostics::default();
    assert!(
        diag.wait_for(&diag_sub, Duration::from_secs(20), |d| d
            .level("fetch_sim")
            .is_some()),
        "the sim never reported on /diagnostics:\n{}",
        sim.log()
    );
    await_reader(&peer, &goal_pub);
    // x = 2.5 m is beyond workspace_max (1.7 m).
    let far = goal("reach", vec![2.5, 0.75, 0.6]);
    let clamped = vec![1.7f32, 0.75, 0.6];
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut seen = None;
    while seen.is_none() && Instant::now() < deadline {
        goal_pub.publish(far.clone()).unwrap();
        // Episode 0 is the idle robot, before the goal.
        if let Some(Ok((s, _))) = take_timeout(&state_sub, Duration::from_millis(200)) {
            if s.episode != 0 {
                seen = Some(s.desired_goal);
            }
        }
    }
    assert_eq!(seen, Some(clamped), "the sim's goal:\n{}", sim.tail(20));
    let controlled = |d: &Diagnostics| d.get("fetch_sim", Counter::ControlledSteps);
    assert!(
        diag.wait_for(&diag_sub, Duration::from_secs(30), |d| controlled(d) > 20
            && d.get("fetch_sim", Counter::GoalsClamped) >= 1),
        "the pqm node does not act on the clamped goal: {} steps controlled\n{}",
        controlled(&diag),
        sim.tail(20)
    );
    goal_pub
        .publish(goal("reach", vec![1.3, f64::NAN, 0.6]))
        .unwrap();
    assert!(
        diag.wait_for(&diag_sub, Duration::from_secs(20), |d| d
            .get("fetch_sim", Counter::GoalsRejected)
            >= 1),
        "the sim did not refuse a NaN goal:\n{}",
        sim.tail(20)
    );
    // Still serving: the next valid goal is taken (an episode is 50 steps
    // per goal, so the clamped one may be over by now).
    let next = goal("reach", vec![1.3, 0.8, 0.55]);
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut taken = false;
    while !taken && Instant::now() < deadline {
        goal_pub.publish(next.clone()).unwrap();
        // States keep coming (an idle robot publishes too): read for a while.
        let until = Instant::now() + Duration::from_millis(500);
        while !taken && Instant::now() < until {
            if let Some(Ok((s, _))) = take_timeout(&state_sub, Duration::from_millis(100)) {
                taken |= s.desired_goal == vec![1.3f32, 0.8, 0.55];
            }
        }
    }
    assert!(taken, "no state for the next goal:\n{}", sim.tail(20));
}

/// An unstable simulation step (MuJoCo warning, non-finite state, here
/// injected by `fault_every`) ends the episode with a logged reason and a
/// reset; the trainer never sees it.
#[test]
fn unstable_episodes_are_dropped_before_the_trainer_sees_them() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let domain = domain_id();
    let mut trainer = tiny_trainer(domain, d, &["-p", "opt_steps_per_episode:=1"]);
    std::thread::sleep(Duration::from_secs(2));
    let mut sim = Proc::start(
        SIM,
        domain,
        d,
        "sim",
        &[
            "-p",
            "policy:=random",
            "-p",
            "clock_mode:=realtime",
            "-p",
            "rate_hz:=500.0",
            "-p",
            "max_episodes:=20",
            "-p",
            "test_every:=0",
            "-p",
            "fault_every:=4",
        ],
    );
    assert_eq!(
        sim.wait(Duration::from_secs(120)).map(|s| s.success()),
        Some(true),
        "{}",
        sim.log()
    );
    std::thread::sleep(Duration::from_secs(1));
    assert_eq!(trainer.stop().map(|s| s.success()), Some(true));
    let log = sim.log();
    assert_eq!(
        log.matches("simulation unstable: episode dropped").count(),
        5,
        "{log}"
    );
    assert!(log.contains("reason=MuJoCo raised"), "{log}");
    let tlog = trainer.log();
    assert!(
        tlog.contains("received=15") && tlog.contains("lost=0"),
        "{tlog}"
    );
    assert!(!tlog.contains("transitions dropped"), "{tlog}");
}

/// The UDP and TCP ports a process holds: (protocol, port).
fn sockets_of(pid: u32) -> Vec<(String, u16)> {
    let inodes: BTreeSet<String> = std::fs::read_dir(format!("/proc/{pid}/fd"))
        .unwrap()
        .filter_map(|e| std::fs::read_link(e.ok()?.path()).ok())
        .filter_map(|t| {
            let t = t.to_string_lossy();
            Some(t.strip_prefix("socket:[")?.strip_suffix(']')?.to_string())
        })
        .collect();
    let mut out = Vec::new();
    for proto in ["udp", "udp6", "tcp", "tcp6"] {
        let table = std::fs::read_to_string(format!("/proc/net/{proto}")).unwrap_or_default();
        for line in table.lines().skip(1) {
            let f: Vec<&str> = line.split_whitespace().collect();
            if f.len() > 9 && inodes.contains(f[9]) {
                let port = u16::from_str_radix(f[1].rsplit(':').next().unwrap(), 16).unwrap();
                out.push((proto.to_string(), port));
            }
        }
    }
    out
}

/// No node opens a port beyond DDS's own: no TCP at all; UDP on the
/// domain's RTPS ports (7400 + 250 x domain + offsets) and RustDDS's
/// unbound send sockets (ephemeral ports).
#[test]
fn nodes_open_no_port_beyond_dds() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let domain = domain_id();
    let mut nodes = vec![
        Proc::start(AIMER, domain, d, "aimer", &TINY),
        Proc::start(PQM, domain, d, "pqm", &TINY),
        tiny_trainer(domain, d, &[]),
        Proc::start(SIM, domain, d, "sim", &["-p", "policy:=zero"]),
    ];
    std::thread::sleep(Duration::from_secs(3));
    let rtps = 7400 + 250 * domain..7400 + 250 * (domain + 1);
    let (lo, hi): (u16, u16) = {
        let r = std::fs::read_to_string("/proc/sys/net/ipv4/ip_local_port_range").unwrap();
        let v: Vec<u16> = r.split_whitespace().map(|x| x.parse().unwrap()).collect();
        (v[0], v[1])
    };
    for n in &mut nodes {
        assert!(n.alive(), "{} died:\n{}", n.name, n.tail(20));
        let socks = sockets_of(n.child.id());
        assert!(!socks.is_empty(), "{}: no sockets seen", n.name);
        let tcp: Vec<_> = socks.iter().filter(|(p, _)| p.starts_with("tcp")).collect();
        assert!(tcp.is_empty(), "{} opened TCP: {tcp:?}", n.name);
        let others: Vec<u16> = socks
            .iter()
            .map(|(_, port)| *port)
            .filter(|port| !rtps.contains(port))
            .collect();
        assert!(
            others.len() <= 2 && others.iter().all(|p| (lo..=hi).contains(p)),
            "{}: UDP ports outside the RTPS range of domain {domain} ({rtps:?}): {others:?}",
            n.name
        );
        eprintln!(
            "{}: UDP {:?} (RTPS range {rtps:?}, ephemeral send sockets {others:?})",
            n.name,
            socks.iter().map(|s| s.1).collect::<Vec<_>>()
        );
    }
}

/// `hold_at_goal`: a greedy state already at its goal gets no gripper
/// motion (the actor's finger command kept), a state away from it or a
/// training state the actor's own action.
#[test]
fn pqm_node_holds_the_gripper_still_at_the_goal_when_asked() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let domain = domain_id();
    let mut args = vec![
        "-p",
        "env:=fetch-reach",
        "-p",
        "hidden:=[32]",
        "-p",
        "aimer_hidden:=[32]",
    ];
    args.extend(["-p", "hold_at_goal:=true"]);
    let pqm = Proc::start(PQM, domain, d, "pqm", &args);
    let mut peer = peer(domain);
    let state_pub = peer.publisher::<State>(&topics::STATE).unwrap();
    let target_pub = peer.publisher::<Target>(&topics::TARGET).unwrap();
    let action_sub = peer.subscription::<Action>(&topics::ACTION).unwrap();
    await_reader(&peer, &state_pub);
    await_reader(&peer, &target_pub);
    let dim = FetchTask::Reach.obs_dim();
    // The same observation three times: at its goal, 0.2 m from it, and at
    // its goal in a training (exploring) episode.
    let act = |episode: u64, offset: f32, explore: bool| -> Vec<f32> {
        let mut s = state(episode, 0, dim);
        s.achieved_goal = s.observation[..3].to_vec();
        s.desired_goal = s.achieved_goal.iter().map(|x| x + offset).collect();
        s.explore = explore;
        target_pub
            .publish(Target {
                header: s.header.clone(),
                task: "reach".into(),
                goal: s.desired_goal.clone(),
                episode,
                step: 0,
                target_state: s.observation.iter().map(|x| x + 0.05).collect(),
                steps_to_go: 0.0,
            })
            .unwrap();
        std::thread::sleep(Duration::from_millis(20));
        state_pub.publish(s).unwrap();
        loop {
            match take_timeout(&action_sub, Duration::from_secs(5)) {
                Some(Ok((a, _))) if a.episode == episode => break a.action,
                Some(_) => {}
                None => panic!("no action for episode {episode}:\n{}", pqm.tail(20)),
            }
        }
    };
    let held = act(1, 0.0, false);
    let free = act(2, 0.2, false);
    assert_eq!(&held[..3], &[0.0, 0.0, 0.0], "at the goal: {held:?}");
    assert_eq!(held[3], free[3], "the finger command is the actor's");
    assert!(
        free[..3].iter().any(|x| *x != 0.0),
        "away from the goal: {free:?}"
    );
    let exploring = act(3, 0.0, true);
    assert!(
        exploring[..3].iter().any(|x| *x != 0.0),
        "training states are never held: {exploring:?}"
    );
}

/// `grasped_start_share` in fetch_sim's training mode: training episodes
/// start with the block held above the table, test episodes as the
/// paper's, on the table.
#[test]
fn a_training_simulator_starts_pick_and_place_episodes_with_the_block_held() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let domain = domain_id();
    let mut peer = peer(domain);
    let state_sub = peer.subscription::<State>(&topics::STATE).unwrap();
    let mut sim = Proc::start(
        SIM,
        domain,
        d,
        "sim",
        &[
            "-p",
            "env:=fetch-pick-and-place",
            "-p",
            "policy:=zero",
            "-p",
            "grasped_start_share:=1.0",
            "-p",
            "test_every:=2",
            "-p",
            "episode_len:=5",
            "-p",
            "max_episodes:=40",
        ],
    );
    // The block's height in each episode's first state, by whether it is a
    // training (explore) episode.
    let (mut training, mut test) = (Vec::new(), Vec::new());
    let deadline = Instant::now() + Duration::from_secs(60);
    while Instant::now() < deadline && (training.len() < 5 || test.len() < 5) {
        if let Some(Ok((s, _))) = take_timeout(&state_sub, Duration::from_millis(200)) {
            if s.step == 0 {
                let z = s.observation[5];
                if s.explore {
                    training.push(z);
                } else {
                    test.push(z);
                }
            }
        }
    }
    let status = sim.wait(Duration::from_secs(60));
    assert_eq!(status.map(|s| s.success()), Some(true), "{}", sim.log());
    assert!(
        training.len() >= 5 && test.len() >= 5,
        "{training:?} {test:?}"
    );
    // The table top holds the block's centre at ~0.425 m.
    let held = training.iter().filter(|&&z| z > 0.435).count();
    assert!(
        held * 10 >= training.len() * 8,
        "held in {held} of {training:?}"
    );
    assert!(test.iter().all(|&z| z < 0.43), "test episodes: {test:?}");
}

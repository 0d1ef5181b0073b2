//! Bad input refused, counted on `/diagnostics` and logged by name while the nodes keep serving: goals, transitions, unstable episodes.

use super::*;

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
    let dim = FetchModel::Push.obs_dim();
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

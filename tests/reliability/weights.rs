//! Weights on the wire: swapped without a dropped step, bad ones refused; the test episodes and the hold.

use super::*;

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
    let task = FetchModel::Reach;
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
    let mut args = QUICK_TRAINER.to_vec();
    args.extend([
        "-p",
        "hold_success:=0.75",
        "-p",
        "hold_window:=4",
        "-p",
        "lr:=0.0005",
    ]);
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
    let mut assembler = pqm_nodes::serving::model::Assembler::default();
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

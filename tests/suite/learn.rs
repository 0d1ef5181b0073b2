//! The suite learning online: FetchReach from scratch, two simulators feeding one trainer.

use super::*;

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
    let scenario = Scenario::new();
    let trainer_node = Node::trainer()
        .tiny()
        .path("checkpoint_dir", &scenario.path("trainer"))
        .param("opt_steps_per_episode", 1);
    let mut trainer = scenario.start(&trainer_node);
    std::thread::sleep(Duration::from_secs(2));
    // One simulator in lockstep, one in real time, each with its own id.
    let mut sims: Vec<Proc> = [("a", "lockstep"), ("b", "realtime")]
        .iter()
        .map(|(id, clock)| {
            let name = format!("sim_{id}");
            let sim = Node::sim("fetch-reach")
                .named(&name)
                .labelled(&name)
                .param("policy", "random")
                .param("clock_mode", clock)
                .param("rate_hz", 500.0)
                .param("max_episodes", 40)
                .param("test_every", 0)
                .param("sim_id", id);
            scenario.start(&sim)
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

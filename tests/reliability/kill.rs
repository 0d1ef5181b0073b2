//! `kill -9` of a node: what the others keep doing and what is lost.

use super::*;

/// The training episodes a trainer_node checkpoint counts: its resume
/// file loads whole, and its metadata's node section says.
fn episodes_in(resume: &std::path::Path) -> u64 {
    let (_, meta) =
        pqm_core::checkpoint::load_tensors_with_metadata(resume, &candle_core::Device::Cpu)
            .unwrap_or_else(|e| panic!("{} does not load: {e}", resume.display()));
    let meta: serde_json::Value = serde_json::from_str(&meta["pqm.resume"]).unwrap();
    meta["node"]["episodes"].as_u64().unwrap()
}

/// `kill -9` of the trainer mid-training: the restarted trainer resumes
/// from its last checkpoint (never half-written), and what it missed is
/// counted; `kill -9` of the simulator: the trainer keeps its data and a
/// restarted simulator goes on with new episode ids.
#[test]
fn killed_trainer_resumes_from_its_checkpoint_and_a_killed_sim_loses_nothing_trained() {
    let scenario = Scenario::new();
    let ckpt_dir = scenario.path("trainer");
    let trainer_node = Node::trainer()
        .tiny()
        .path("checkpoint_dir", &ckpt_dir)
        .param("opt_steps_per_episode", 2)
        .param("checkpoint_period_s", 1.0);
    // An explicit id, so the restarted sim is the same stream name and
    // the trainer must tell its new sequence from repeats.
    let sim_node = Node::sim("fetch-reach")
        .param("policy", "random")
        .param("clock_mode", "realtime")
        .param("rate_hz", 500.0)
        .param("test_every", 0)
        .param("sim_id", "sim_a");
    let mut trainer = scenario.start(&trainer_node);
    let mut peer = scenario.peer();
    let diag_sub = diagnostics(&mut peer);
    let state_sub = peer.subscription::<State>(&topics::STATE).unwrap();
    let mut diag = Diagnostics::default();
    let mut sim = scenario.start(&sim_node);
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
    let in_checkpoint = episodes_in(&resume);
    assert!(in_checkpoint > 0 && in_checkpoint <= at_kill + 10);
    // Damage the last checkpoint: it is refused and the one before it used.
    let previous = ckpt_dir.join("model/resume.previous.safetensors");
    let in_previous = episodes_in(&previous);
    let bytes = std::fs::read(&resume).unwrap();
    std::fs::write(&resume, &bytes[..bytes.len() / 2]).unwrap();
    std::thread::sleep(Duration::from_secs(1));
    let mut trainer = scenario.start(&trainer_node);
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
    let mut sim = scenario.start(&sim_node.labelled("sim2"));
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

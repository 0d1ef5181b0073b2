//! The arm's control details: held still at the goal, pick-and-place episodes started with the block held.

use super::*;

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
    let dim = FetchModel::Reach.obs_dim();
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

//! One simulator running episodes side by side, each to its own goal.

use super::*;

/// `fetch_sim` with two lanes: episodes run side by side with their own
/// goals, and the aimer and pqm_node answer each with its own episode's
/// goal, so the trained reach checkpoint succeeds in greedy episodes as it
/// does one episode at a time; every step is driven by an action (none
/// times out). Lanes outside lockstep training stop start-up, naming the
/// parameter.
#[test]
fn a_simulator_runs_episodes_side_by_side_each_to_its_own_goal() {
    let scenario = Scenario::new();
    let weights = format!("{ROOT}/checkpoints/fetch-reach-pqm");
    let _pqm = scenario.start(&Node::pqm().param("weights", &weights));
    let _aimer = scenario.start(&Node::aimer("reach").param("weights", &weights));
    // The episode of each action, in order of arrival.
    let mut peer = scenario.peer();
    let action_sub = peer
        .subscription::<pqm_msgs::msg::Action>(&pqm_nodes::topics::ACTION)
        .unwrap();
    std::thread::sleep(Duration::from_secs(2));
    let stats = scenario.path("episodes.csv");
    let two_lanes = Node::sim("fetch-reach")
        .param("lanes", 2)
        .param("test_every", 1)
        .param("max_episodes", 12)
        .param("action_timeout_s", 5.0)
        .path("stats_file", &stats);
    let mut sim = scenario.start(&two_lanes);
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
    let serving_lanes = Node::sim("fetch-reach")
        .labelled("bad")
        .param("lanes", 2)
        .param("mode", "serve");
    let mut bad = scenario.start(&serving_lanes);
    let status = bad.wait(Duration::from_secs(30)).expect("exits");
    let log = bad.log();
    assert_eq!(status.code(), Some(2), "{log}");
    assert!(
        log.contains("`lanes` = 2") && log.contains("mode:=training"),
        "{log}"
    );
}

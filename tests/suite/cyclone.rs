//! The serving suite with Eclipse Cyclone DDS as the peer: goals, and what ROS 2 tools see.

use super::*;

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
/// `ros_discovery_info`, each node's `/parameter_events` writer reliable and
/// volatile as ROS's profile; the parameter services answer list, get, set and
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
    assert_eq!(seen["parameter_events_writers"], 3, "{seen}");
    eprintln!("{seen}");
}

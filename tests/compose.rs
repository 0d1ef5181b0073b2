//! The suite composed into a ROS 2 system the standard ways: the goal
//! action `pqm/achieve_goal`, from a Cyclone DDS client in rmw_cyclonedds'
//! layout and from Rust in Fast DDS's.

mod common;

use common::*;
use pqm_msgs::action::achieve_goal::{error_code, Goal as ActionGoal};
use pqm_nodes::goal_action::{self, Client, Wire};
use ros2_client::action_msgs::GoalStatusEnum;
use std::time::{Duration, Instant};

/// An rclpy-style action client on Cyclone DDS (tests/python/action_client.py)
/// against the served reach arm on rmw_cyclonedds' layout: a goal reached
/// with feedback every step, a goal preempted by a second, a cancel after
/// which the arm holds still, an unknown task and a NaN goal refused with
/// their codes, a late `get_result`, cancels of ended and unknown goals,
/// and a late joiner of the status topic.
#[test]
fn a_cyclone_action_client_reaches_preempts_cancels_and_is_refused_with_codes() {
    let dir = tempfile::tempdir().unwrap();
    let domain = domain_id();
    let cyclone = [("RMW_IMPLEMENTATION", "rmw_cyclonedds_cpp")];
    let [_pqm, _aimer, sim] = serve_reach(domain, dir.path(), &cyclone);
    let seen = python_peer("action_client.py", domain, &["--timeout", "60"], &[&sim]);
    assert_eq!(seen["failed"], serde_json::json!([]), "{seen}");
    eprintln!("{seen}");
}

/// The same action from Rust (ros2-client's action client, Fast DDS's
/// layout, as `pqm goal --action` sends it): a goal reached with feedback
/// and SUCCEEDED; a goal of a task no aimer serves refused at once, its
/// code UNKNOWN_TASK through `get_result`.
#[test]
fn a_rust_action_client_in_the_fast_dds_layout_reaches_a_goal_and_learns_why_one_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let domain = domain_id();
    let [_pqm, _aimer, sim] = serve_reach(domain, dir.path(), &[]);
    let mut peer = peer(domain);
    let name = peer.name_of(goal_action::NAME).unwrap();
    let mapping = peer.service_mapping();
    let client: Client = peer
        .ros2()
        .create_action_client(
            mapping,
            &name,
            &goal_action::type_name(),
            goal_action::client_qos(),
        )
        .unwrap();
    {
        let ros2 = &*peer.ros2();
        smol::block_on(async {
            client.goal_client().wait_for_service(ros2).await;
            client.result_client().wait_for_service(ros2).await;
        });
    }
    let send = |task: &str, values: Vec<f64>| {
        let goal = ActionGoal {
            task: task.into(),
            values,
            tolerance: 0.02,
            timeout_s: 0.0,
        };
        let (req, id) = client.send_goal(Wire(goal)).unwrap();
        let accepted = poll(10, || client.receive_goal_response(req).ok().flatten()).accepted;
        let result_req = client.request_result(id).unwrap();
        (id, accepted, result_req)
    };
    let (id, accepted, result_req) = send("reach", vec![1.2, 0.6, 0.7]);
    assert!(accepted, "{}", sim.tail(20));
    let mut feedback = Vec::new();
    let (status, Wire(outcome)) = poll(30, || {
        while let Ok(Some(Wire(f))) = client.receive_feedback(id) {
            feedback.push(f);
        }
        client.receive_result(result_req).ok().flatten()
    });
    assert_eq!(status, GoalStatusEnum::Succeeded, "{outcome:?}");
    assert!(outcome.success && outcome.distance <= 0.02, "{outcome:?}");
    assert!(feedback.len() >= 3, "{feedback:?}");
    assert!(feedback.last().unwrap().distance < feedback[0].distance - 0.1);

    let (_, accepted, result_req) = send("teleport", vec![1.2, 0.6, 0.7]);
    assert!(!accepted);
    let (_, Wire(outcome)) = poll(5, || client.receive_result(result_req).ok().flatten());
    assert_eq!(outcome.error_code, error_code::UNKNOWN_TASK, "{outcome:?}");
    assert!(outcome.message.contains("teleport"), "{outcome:?}");
}

/// Calls `f` until it gives something; panics after `secs` seconds.
fn poll<T>(secs: u64, mut f: impl FnMut() -> Option<T>) -> T {
    let deadline = Instant::now() + Duration::from_secs(secs);
    while Instant::now() < deadline {
        if let Some(v) = f() {
            return v;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    panic!("nothing within {secs} s")
}

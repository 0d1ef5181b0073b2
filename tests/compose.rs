//! The suite composed into a ROS 2 system the standard ways: the goal
//! action `pqm/achieve_goal` (from a Cyclone DDS client in rmw_cyclonedds'
//! layout and from Rust in Fast DDS's), goals from rviz2's inputs, the
//! actions as `TwistStamped` commands, and teleop in.

mod common;

use common::*;
use pqm_envs::fetch::pose::Pose;
use pqm_msgs::action::achieve_goal::{error_code, Goal as ActionGoal};
use pqm_msgs::builtin_interfaces::Time;
use pqm_msgs::geometry_msgs::{
    Point, PointStamped, Pose as Pose3, PoseStamped, Quaternion, Twist, TwistStamped, Vector3,
};
use pqm_msgs::msg::{Action, Goal, State, Target};
use pqm_msgs::std_msgs::Header;
use pqm_msgs::tf2_msgs::TFMessage;
use pqm_nodes::achieve_goal::{self, Client};
use pqm_nodes::counters::Counter;
use pqm_nodes::runtime::actions::Wire;
use pqm_nodes::runtime::take::take_timeout;
use pqm_nodes::topics;
use ros2_client::action_msgs::GoalStatusEnum;
use std::path::Path;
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
    let client: Client = achieve_goal::client(&mut peer).unwrap();
    assert!(achieve_goal::wait_for_server(
        &mut peer,
        &client,
        Duration::from_secs(20)
    ));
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

/// The first `pqm/target` answering `goal` (within 1 mm) in `secs`.
fn target_for(
    sub: &ros2_client::Subscription<Target>,
    goal: [f64; 3],
    secs: u64,
) -> Option<Target> {
    let deadline = Instant::now() + Duration::from_secs(secs);
    while Instant::now() < deadline {
        if let Some(Ok((t, _))) = take_timeout(sub, Duration::from_millis(50)) {
            let close = t.goal.len() == 3
                && t.goal
                    .iter()
                    .zip(goal)
                    .all(|(a, b)| (f64::from(*a) - b).abs() < 1e-3);
            if close {
                return Some(t);
            }
        }
    }
    None
}

/// `base_link`'s pose in `world`, from `/tf_static`.
fn base_link_pose(peer: &mut pqm_nodes::runtime::node::RosNode) -> Pose {
    let sub = peer.subscription::<TFMessage>(&topics::TF_STATIC).unwrap();
    let (m, _) = poll(10, || sub.take().ok().flatten());
    let t = m
        .transforms
        .iter()
        .find(|t| t.header.frame_id == "world" && t.child_frame_id == "base_link")
        .expect("base_link on /tf_static")
        .transform
        .clone();
    let (v, q) = (t.translation, t.rotation);
    Pose::new([v.x, v.y, v.z], [q.w, q.x, q.y, q.z])
}

/// rviz2's goal inputs: a `PointStamped` on `/clicked_point` in `world` and
/// a `PoseStamped` on `/goal_pose` in `base_link` each become a goal of
/// their configured task that the aimer answers at the point (in `world`);
/// a point in a frame the suite does not know is refused and counted.
#[test]
fn clicked_points_and_goal_poses_in_world_and_base_link_become_goals_an_unknown_frame_does_not() {
    let dir = tempfile::tempdir().unwrap();
    let domain = domain_id();
    let extra = [
        "-p",
        "clicked_point_task:=reach",
        "-p",
        "goal_pose_task:=reach",
    ];
    let extra = Extra {
        sim: &extra,
        ..Extra::default()
    };
    let [_pqm, _aimer, sim] = serve_reach_with(domain, dir.path(), &[], &extra);
    let mut peer = peer(domain);
    let targets = peer.subscription::<Target>(&topics::TARGET).unwrap();
    let diagnostics = diagnostics(&mut peer);
    let points = peer
        .publisher::<PointStamped>(&topics::CLICKED_POINT)
        .unwrap();
    let poses = peer.publisher::<PoseStamped>(&topics::GOAL_POSE).unwrap();
    await_reader(&peer, &points);
    await_reader(&peer, &poses);
    let point = |frame: &str, p: [f64; 3]| PointStamped {
        header: Header::new(Time::default(), frame),
        point: Point {
            x: p[0],
            y: p[1],
            z: p[2],
        },
    };

    let clicked = [1.30, 0.75, 0.60];
    points.publish(point("world", clicked)).unwrap();
    assert!(
        target_for(&targets, clicked, 10).is_some(),
        "{}",
        sim.tail(20)
    );

    let base = base_link_pose(&mut peer);
    let goal = [1.25, 0.70, 0.55];
    let [x, y, z] = base.inverse().apply(goal);
    poses
        .publish(PoseStamped {
            header: Header::new(Time::default(), "base_link"),
            pose: Pose3 {
                position: Point { x, y, z },
                orientation: Quaternion::IDENTITY,
            },
        })
        .unwrap();
    assert!(target_for(&targets, goal, 10).is_some(), "{}", sim.tail(20));

    points.publish(point("camera_optical", clicked)).unwrap();
    let mut d = Diagnostics::default();
    let refused = d.wait_for(&diagnostics, Duration::from_secs(10), |d| {
        d.get("fetch_sim", Counter::GoalsUnknownFrame) >= 1
    });
    assert!(refused, "{}", sim.tail(20));
}

/// pqm_node's `pqm/cmd_twist`: for each action a `TwistStamped` in
/// `base_link` with the action's state stamp, its linear velocity the
/// action's step over the control period (capped at 0.5 m/s), angular zero.
#[test]
fn every_action_goes_out_as_a_twist_in_base_link_with_its_state_stamp_and_speed() {
    let dir = tempfile::tempdir().unwrap();
    let domain = domain_id();
    let [_pqm, _aimer, sim] = serve_reach(domain, dir.path(), &[]);
    let mut peer = peer(domain);
    let actions = peer.subscription::<Action>(&topics::ACTION).unwrap();
    let twists = peer
        .subscription::<TwistStamped>(&topics::PQM_CMD_TWIST)
        .unwrap();
    let goals = peer.publisher::<Goal>(&topics::GOAL).unwrap();
    await_reader(&peer, &goals);
    goals
        .publish(Goal {
            stamp: Time::default(),
            task: "reach".into(),
            values: vec![1.2, 0.6, 0.7],
        })
        .unwrap();
    let (mut by_stamp, mut seen) = (std::collections::HashMap::new(), Vec::new());
    let deadline = Instant::now() + Duration::from_secs(15);
    while Instant::now() < deadline && seen.len() < 20 {
        while let Ok(Some((a, _))) = actions.take() {
            by_stamp.insert(a.header.stamp.as_nanos(), a.action);
        }
        while let Ok(Some((t, _))) = twists.take() {
            seen.push(t);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    while let Ok(Some((a, _))) = actions.take() {
        by_stamp.insert(a.header.stamp.as_nanos(), a.action);
    }
    assert!(seen.len() >= 20, "{} twists: {}", seen.len(), sim.tail(20));
    let mut fastest = 0.0f64;
    for t in &seen {
        assert_eq!(t.header.frame_id, "base_link");
        let a = by_stamp
            .get(&t.header.stamp.as_nanos())
            .expect("an action of the twist's stamp");
        let step: f64 = a[..3]
            .iter()
            .map(|&x| f64::from(x.clamp(-1.0, 1.0)).powi(2))
            .sum::<f64>()
            .sqrt();
        let v = &t.twist.linear;
        let speed = (v.x * v.x + v.y * v.y + v.z * v.z).sqrt();
        assert!(
            (speed - (step * 0.05 / 0.04).min(0.5)).abs() < 1e-4,
            "{speed} for {a:?}"
        );
        let w = &t.twist.angular;
        assert_eq!((w.x, w.y, w.z), (0.0, 0.0, 0.0));
        fastest = fastest.max(speed);
    }
    assert!(fastest > 0.1, "the arm barely moved: {fastest} m/s");
}

/// Teleop in: `TwistStamped` on `cmd_twist` (teleop_twist_keyboard's,
/// remapped) moves the idle arm's gripper the way it says, then it holds.
#[test]
fn a_teleop_twist_moves_the_idle_gripper_in_the_commanded_direction() {
    let dir = tempfile::tempdir().unwrap();
    let domain = domain_id();
    let [_pqm, _aimer, sim] = serve_reach(domain, dir.path(), &[]);
    let mut peer = peer(domain);
    let states = peer.subscription::<State>(&topics::STATE).unwrap();
    let cmds = peer.publisher::<TwistStamped>(&topics::CMD_TWIST).unwrap();
    await_reader(&peer, &cmds);
    let gripper = || {
        let mut last = None;
        let deadline = Instant::now() + Duration::from_millis(300);
        while Instant::now() < deadline || last.is_none() {
            if let Some(Ok((s, _))) = take_timeout(&states, Duration::from_millis(50)) {
                last = Some([s.observation[0], s.observation[1], s.observation[2]].map(f64::from));
            }
        }
        last.unwrap()
    };
    let before = gripper();
    for _ in 0..20 {
        let cmd = TwistStamped {
            header: Header::new(Time::default(), "base_link"),
            twist: Twist {
                linear: Vector3 {
                    x: 0.0,
                    y: 0.1,
                    z: 0.05,
                },
                angular: Vector3::default(),
            },
        };
        cmds.publish(cmd).unwrap();
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(700));
    let after = gripper();
    let held = gripper();
    let moved: Vec<f64> = (0..3).map(|i| after[i] - before[i]).collect();
    // About 1 s at 0.1 m/s along y and 0.05 m/s up (the base's axes are world's).
    assert!(
        moved[1] > 0.05 && moved[2] > 0.02 && moved[0].abs() < 0.02,
        "{moved:?}: {}",
        sim.tail(20)
    );
    let drift: f64 = (0..3)
        .map(|i| (held[i] - after[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(
        drift < 0.005,
        "the gripper kept moving after the commands: {drift} m"
    );
}

/// The finger command for a ros2_control gripper controller: with
/// `gripper_action` set, pqm_node sends `control_msgs/action/GripperCommand`
/// goals there (a stand-in server here), each a gap within the configured
/// range with the configured effort, not one per step.
#[test]
fn the_finger_command_goes_to_a_gripper_controller_as_gripper_command_goals() {
    use pqm_msgs::control_msgs::gripper_command::{
        Feedback, Goal as GripperGoal, Result as GripperResult,
    };
    let dir = tempfile::tempdir().unwrap();
    let domain = domain_id();
    let pqm_extra = [
        "-p",
        "gripper_action:=/gripper_controller/gripper_cmd",
        "-p",
        "gripper_max_effort:=42.0",
    ];
    let extra = Extra {
        pqm: &pqm_extra,
        ..Extra::default()
    };
    let [pqm, _aimer, _sim] = serve_reach_with(domain, dir.path(), &[], &extra);
    let mut peer = peer(domain);
    let name = ros2_client::Name::new("/gripper_controller", "gripper_cmd").unwrap();
    let mapping = peer.service_mapping();
    let server: ros2_client::ActionServer<Wire<GripperGoal>, Wire<GripperResult>, Wire<Feedback>> =
        peer.ros2()
            .create_action_server(
                mapping,
                &name,
                &ros2_client::ActionTypeName::new("control_msgs", "GripperCommand"),
                pqm_nodes::runtime::actions::server_qos(),
            )
            .unwrap();
    let goals = peer.publisher::<Goal>(&topics::GOAL).unwrap();
    await_reader(&peer, &goals);
    let (mut received, mut actions) = (Vec::new(), 0);
    let action_sub = peer.subscription::<Action>(&topics::ACTION).unwrap();
    for g in [[1.2, 0.6, 0.7], [1.4, 0.9, 0.5]] {
        goals
            .publish(Goal {
                stamp: Time::default(),
                task: "reach".into(),
                values: g.to_vec(),
            })
            .unwrap();
        let until = Instant::now() + Duration::from_secs(4);
        while Instant::now() < until {
            while let Ok(Some((_, req))) = server.receive_goal() {
                received.push(req.goal.0.command);
            }
            while let Ok(Some(_)) = action_sub.take() {
                actions += 1;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
    assert!(!received.is_empty(), "no gripper goal: {}", pqm.tail(20));
    assert!(
        received.len() < actions / 2,
        "{} goals for {actions} actions",
        received.len()
    );
    for c in &received {
        assert!(
            (0.0..=0.1).contains(&c.position) && c.max_effort == 42.0,
            "{c:?}"
        );
    }
}

/// Lifecycle-managed nodes, driven as Nav2's lifecycle manager (bond off)
/// drives them, from Cyclone DDS in rmw_cyclonedds' layout
/// (tests/python/lifecycle_manager.py): unconfigured and silent at start;
/// wrong transitions refused; configure (inactive, silent, goals refused
/// NOT_ACTIVE); activate (a goal reached); deactivate (silent); cleanup;
/// configure and activate again (a goal reached); shutdown, after which
/// each process exits 0; every step on `~/transition_event`.
#[test]
fn managed_nodes_follow_a_lifecycle_manager_through_every_transition() {
    let dir = tempfile::tempdir().unwrap();
    let domain = domain_id();
    let managed = ["-p", "managed:=true"];
    let cyclone = [("RMW_IMPLEMENTATION", "rmw_cyclonedds_cpp")];
    let extra = Extra {
        pqm: &managed,
        aimer: &managed,
        sim: &managed,
    };
    let [mut pqm, mut aimer, mut sim] = serve_reach_with(domain, dir.path(), &cyclone, &extra);
    let seen = python_peer("lifecycle_manager.py", domain, &[], &[&pqm, &aimer, &sim]);
    assert_eq!(seen["failed"], serde_json::json!([]), "{seen}");
    for node in [&mut pqm, &mut aimer, &mut sim] {
        let status = node.wait(Duration::from_secs(10));
        assert!(
            status.is_some_and(|s| s.success()),
            "{} after shutdown: {status:?}\n{}",
            node.name,
            node.tail(10)
        );
    }
}

/// Every goal answered (the CI-sized soak): the served one arm of the
/// multi-task checkpoint with a learning arm training `lift` (its hold set
/// to fire early), and two Cyclone DDS clients (tests/python/goal_soak.py)
/// each sending 20 goals of mixed tasks, alternately on `/pqm/goal` and
/// through the action, one a second: every goal gets its target, every
/// action goal its result (or, when malformed, its refusal), none lost.
/// `scripts/soak_goals.sh` is the 10-minute, 300-goal version.
#[test]
fn every_goal_of_two_clients_is_answered_while_a_new_task_learns() {
    let dir = tempfile::tempdir().unwrap();
    let domain = domain_id().to_string();
    let bin = Path::new(SIM).parent().unwrap();
    let run = dir.path().join("suite");
    let suite = std::process::Command::new(format!("{ROOT}/launch_scripts/suite.sh"))
        .args([
            "--serve",
            "--tasks",
            "reach,push,pick_and_place",
            "--learn-task",
            "lift",
        ])
        .args([
            "--hold-success",
            "0.01",
            "--hold-window",
            "2",
            "--camera-hz",
            "0",
        ])
        .args(["--domain-id", &domain, "--run"])
        .arg(&run)
        .env("PQM_BIN_DIR", bin)
        // The clients are Cyclone DDS in rmw_cyclonedds' service layout.
        .env("RMW_IMPLEMENTATION", "rmw_cyclonedds_cpp")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let suite = Launched(suite);
    std::thread::sleep(Duration::from_secs(6));
    let python = format!("{ROOT}/.deps/venv/bin/python");
    let client = |seed: &str| {
        std::process::Command::new(&python)
            .arg(format!("{ROOT}/tests/python/goal_soak.py"))
            .args([
                domain.as_str(),
                "--goals",
                "20",
                "--period",
                "1.0",
                "--seed",
                seed,
            ])
            .output()
            .unwrap()
    };
    let (a, b) = std::thread::scope(|s| {
        let a = s.spawn(|| client("1"));
        let b = s.spawn(|| client("2"));
        (a.join().unwrap(), b.join().unwrap())
    });
    drop(suite);
    let logs = || {
        std::fs::read_dir(&run)
            .map(|d| {
                d.filter_map(|e| e.ok())
                    .map(|e| {
                        let text = std::fs::read_to_string(e.path()).unwrap_or_default();
                        let tail: Vec<&str> = text.lines().rev().take(8).collect();
                        format!("{}: {}", e.file_name().to_string_lossy(), tail.join(" | "))
                    })
                    .collect::<Vec<_>>()
                    .join("\n")
            })
            .unwrap_or_default()
    };
    for out in [&a, &b] {
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{stdout}\n{}\n{}",
            String::from_utf8_lossy(&out.stderr),
            logs()
        );
        eprintln!("{stdout}");
    }
    let trainer = std::fs::read_to_string(run.join("trainer.log")).unwrap_or_default();
    eprintln!(
        "hold fired: {}",
        trainer.contains("training stops, these weights are held")
    );
}

/// A launch script's process: SIGTERM on drop (suite.sh then stops every
/// node it started), and waited for.
struct Launched(std::process::Child);

impl Drop for Launched {
    fn drop(&mut self) {
        let _ = std::process::Command::new("kill")
            .args(["-TERM", &self.0.id().to_string()])
            .status();
        let _ = self.0.wait();
    }
}

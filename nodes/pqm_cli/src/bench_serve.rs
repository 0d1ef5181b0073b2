//! `pqm bench suite`'s serving phase: fetch_sim in serve mode at 25 Hz
//! (as `suite.sh --serve` runs it), driven by goals sent alternately on
//! `pqm/goal` and through the goal action (its feedback every step), with
//! pqm_node's `pqm/cmd_twist` output on: the state-to-action latency the
//! simulator measures while serving, and goal to first target per path.

use crate::bench_suite::{field, quantiles, stop, Nodes};
use anyhow::{anyhow, bail, Result};
use pqm_envs::fetch::FetchEnv;
use pqm_envs::GoalEnv;
use pqm_msgs::action::achieve_goal::Goal as ActionGoal;
use pqm_msgs::msg::{Goal, Target};
use pqm_nodes::achieve_goal::{self, Client};
use pqm_nodes::runtime::actions::Wire;
use pqm_nodes::runtime::node::{NodeSpec, RosNode};
use pqm_nodes::runtime::take::take_timeout;
use pqm_nodes::topics;
use rand_chacha::ChaCha8Rng;
use std::time::{Duration, Instant};

/// How long each goal is pursued before the next one preempts it.
const PURSUIT: Duration = Duration::from_millis(1200);

/// Runs the phase against the running aimer of `task`, `goals` goals in
/// all, and prints its figures.
pub(crate) fn run(
    nodes: &Nodes,
    pqm_params: &[&str],
    sim_params: &[&str],
    env: &mut FetchEnv,
    rng: &mut ChaCha8Rng,
    task: &str,
    goals: usize,
) -> Result<()> {
    let mut pqm = nodes.spawn("pqm_node", pqm_params)?;
    let mut sim = nodes.spawn("fetch_sim", sim_params)?;
    let timed = drive(env, rng, task, goals, nodes.domain_id);
    stop(&mut sim);
    stop(&mut pqm);
    let (topic, action) = timed?;
    let log = nodes.log("fetch_sim")?;
    let (Some(p50), Some(p99), Some(max)) = (
        field(&log, "latency_p50_us"),
        field(&log, "latency_p99_us"),
        field(&log, "latency_max_us"),
    ) else {
        let pqm_log = nodes.log("pqm_node").unwrap_or_default();
        bail!("no state-to-action summary in the serving simulator's log:\n{log}\npqm_node:\n{pqm_log}");
    };
    println!(
        "serving (fetch_sim serve, 25 Hz; pqm_node with pqm/cmd_twist; {} goals, {} of them through the action with feedback every step): state-to-action p50 {p50:.0} us, p99 {p99:.0} us, max {max:.0} us",
        topic.len() + action.len(),
        action.len()
    );
    for (path, lat) in [("pqm/goal", topic), ("the goal action", action)] {
        if lat.is_empty() {
            bail!("no goal through {path} got a target");
        }
        let n = lat.len();
        let (g50, g99, gmax) = quantiles(lat);
        println!("  goal to first target through {path} ({n} goals): p50 {g50:.0} us, p99 {g99:.0} us, max {gmax:.0} us");
    }
    Ok(())
}

/// Sends the goals, alternating the paths, each pursued for [`PURSUIT`];
/// goal-to-first-target times in us (topic, action).
fn drive(
    env: &mut FetchEnv,
    rng: &mut ChaCha8Rng,
    task: &str,
    goals: usize,
    domain_id: u16,
) -> Result<(Vec<f64>, Vec<f64>)> {
    std::env::set_var("ROS_DOMAIN_ID", domain_id.to_string());
    let spec = NodeSpec {
        name: "pqm_bench_serve",
        about: "benchmark client",
        params: vec![],
        topics: vec![],
    };
    let mut client = RosNode::start(&spec, &[])?;
    let goal_pub = client.publisher::<Goal>(&topics::GOAL)?;
    let targets = client.subscription::<Target>(&topics::TARGET)?;
    let action: Client = achieve_goal::client(&mut client)?;
    if !achieve_goal::wait_for_server(&mut client, &action, Duration::from_secs(30)) {
        bail!("no goal action server within 30 s");
    }
    std::thread::sleep(Duration::from_secs(1));
    let (mut topic, mut through_action) = (Vec::new(), Vec::new());
    // The first two goals also wait for discovery: not timed.
    for i in 0..goals + 2 {
        let (_, g) = env.reset(rng);
        let values: Vec<f64> = g.iter().map(|&x| f64::from(x)).collect();
        let sent = Instant::now();
        let by_action = i % 2 == 1;
        if by_action {
            let goal = ActionGoal {
                task: task.to_string(),
                values: values.clone(),
                tolerance: 0.0,
                timeout_s: 0.0,
            };
            action
                .send_goal(Wire(goal))
                .map_err(|e| anyhow!("cannot send the goal: {e:?}"))?;
        } else {
            let _ = goal_pub.publish(Goal {
                task: task.to_string(),
                values: values.clone(),
                ..Default::default()
            });
        }
        let first = first_target(&targets, &g, sent);
        if let (Some(us), true) = (first, i >= 2) {
            if by_action {
                through_action.push(us);
            } else {
                topic.push(us);
            }
        }
        while sent.elapsed() < PURSUIT {
            let _ = action.goal_client().receive_response();
            let _ = targets.take();
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    Ok((topic, through_action))
}

/// Microseconds from `sent` to the first target for goal `g` (within 2 s).
fn first_target(
    targets: &pqm_nodes::Subscription<Target>,
    g: &[f32],
    sent: Instant,
) -> Option<f64> {
    while sent.elapsed() < Duration::from_secs(2) {
        if let Some(Ok((t, _))) = take_timeout(targets, Duration::from_millis(20)) {
            if t.goal == g {
                return Some(sent.elapsed().as_secs_f64() * 1e6);
            }
        }
    }
    None
}

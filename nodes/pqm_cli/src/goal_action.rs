//! `pqm goal TASK X Y Z --action`: the goal through the action
//! `pqm/achieve_goal`, as an rclcpp or rclpy action client sends it (in
//! the service layout `RMW_IMPLEMENTATION` names): feedback lines, the
//! result, exit status by success; Ctrl-C cancels the goal.

use crate::ros::{client, GoalArgs};
use anyhow::{anyhow, bail, Result};
use pqm_msgs::action::achieve_goal::{error_code, Goal as ActionGoal, Result as Outcome};
use pqm_nodes::achieve_goal::{self, Client};
use pqm_nodes::runtime::actions::Wire;
use pqm_nodes::runtime::node::RosNode;
use ros2_client::action_msgs::{GoalId, GoalStatusEnum};
use std::time::{Duration, Instant};

/// Sends `args`' goal through the action and follows it to its result.
pub fn send(args: &GoalArgs) -> Result<()> {
    let mut node = client("pqm_goal", &args.dds)?;
    let action: Client = achieve_goal::client(&mut node)?;
    let deadline = Instant::now() + Duration::from_secs_f64(args.timeout);
    wait_for_server(&mut node, &action, deadline)?;
    let goal = ActionGoal {
        task: args.task.clone(),
        values: args.values.clone(),
        tolerance: args.tolerance,
        timeout_s: args.time_limit,
    };
    let (request, id) = action
        .send_goal(Wire(goal))
        .map_err(|e| anyhow!("cannot send the goal: {e:?}"))?;
    let accepted = poll_until(&node, deadline, || {
        action.receive_goal_response(request).ok().flatten()
    })
    .ok_or_else(|| {
        anyhow!(
            "fetch_sim did not answer the goal within {:.0} s",
            args.timeout
        )
    })?
    .accepted;
    let result_request = action
        .request_result(id)
        .map_err(|e| anyhow!("cannot ask for the result: {e:?}"))?;
    if !accepted {
        // fetch_sim keeps a refused goal's reason for get_result.
        let why = poll_until(&node, Instant::now() + Duration::from_secs(3), || {
            action.receive_result(result_request).ok().flatten()
        })
        .map_or_else(|| "no reason given".to_string(), |(_, r)| describe(&r.0));
        bail!("goal refused: {why}");
    }
    println!("goal accepted ({id:?})");
    let (status, outcome) = follow(&node, &action, id, result_request, args.every)?;
    println!("result: {status:?}: {}", describe(&outcome));
    if outcome.success {
        Ok(())
    } else {
        bail!("goal not achieved: {}", describe(&outcome))
    }
}

/// Waits until the action's goal and result services are matched.
fn wait_for_server(node: &mut RosNode, action: &Client, deadline: Instant) -> Result<()> {
    let left = deadline.saturating_duration_since(Instant::now());
    if !achieve_goal::wait_for_server(node, action, left) {
        bail!(
            "no server of the action {} within {:.0} s (is fetch_sim running with mode:=serve on domain {}?)",
            achieve_goal::NAME,
            left.as_secs_f64(),
            node.domain_id()
        );
    }
    Ok(())
}

/// Prints the goal's feedback until its result comes; on Ctrl-C cancels
/// it and waits for that result.
fn follow(
    node: &RosNode,
    action: &Client,
    id: GoalId,
    result_request: ros2_client::service::request_id::RmwRequestId,
    every: u32,
) -> Result<(GoalStatusEnum, Outcome)> {
    let started = Instant::now();
    let mut canceled_at: Option<Instant> = None;
    loop {
        while let Ok(Some(Wire(f))) = action.receive_feedback(id) {
            if f.step % every.max(1) == 0 {
                let achieved: Vec<String> = f.achieved.iter().map(|x| format!("{x:.3}")).collect();
                println!(
                    "t={:5.2}s step {:3}: distance {:.3} m, steps to go {:.1}, at ({})",
                    started.elapsed().as_secs_f64(),
                    f.step,
                    f.distance,
                    f.steps_to_go,
                    achieved.join(", ")
                );
            }
        }
        if let Ok(Some((status, Wire(outcome)))) = action.receive_result(result_request) {
            return Ok((status, outcome));
        }
        match canceled_at {
            None if !node.running() => {
                eprintln!("Ctrl-C: canceling the goal");
                action
                    .cancel_goal(id)
                    .map_err(|e| anyhow!("cannot cancel the goal: {e:?}"))?;
                canceled_at = Some(Instant::now());
            }
            Some(at) if at.elapsed() > Duration::from_secs(5) => {
                bail!("the goal was canceled, but no result came within 5 s")
            }
            _ => {}
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Calls `poll` until it gives something or `deadline` passes.
fn poll_until<T>(
    node: &RosNode,
    deadline: Instant,
    mut poll: impl FnMut() -> Option<T>,
) -> Option<T> {
    while Instant::now() < deadline && node.running() {
        if let Some(v) = poll() {
            return Some(v);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    None
}

/// A result for people: its code's name, distance, steps and message.
fn describe(r: &Outcome) -> String {
    let code = match r.error_code {
        error_code::NONE => "NONE",
        error_code::UNKNOWN_TASK => "UNKNOWN_TASK",
        error_code::BAD_GOAL => "BAD_GOAL",
        error_code::TIMEOUT => "TIMEOUT",
        error_code::PREEMPTED => "PREEMPTED",
        error_code::CANCELED => "CANCELED",
        error_code::NOT_ACTIVE => "NOT_ACTIVE",
        _ => "unknown code",
    };
    format!(
        "success={} error_code={} ({code}) distance={:.3} steps={}: {}",
        r.success, r.error_code, r.distance, r.steps, r.message
    )
}

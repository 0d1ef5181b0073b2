//! fetch_sim's server of the goal action `pqm/achieve_goal`
//! ([`crate::achieve_goal`]): "go there and tell me when you are done", as
//! every ROS 2 tool asks it (Nav2's `NavigateToPose`). The server's
//! bookkeeping ([`GoalServer`]):
//! which goals are known, their statuses on `_action/status`, the results
//! kept for late `get_result` calls, and the cancel policy of
//! `action_msgs/srv/CancelGoal`. The simulator decides when a goal ends.

use crate::achieve_goal::{type_name, Server, NAME};
use crate::counters::Counter;
use crate::runtime::actions::{server_qos, Wire};
use crate::runtime::node::{Health, RosNode};
use crate::serving::goal_policy::Refusal;
use anyhow::{anyhow, Result};
use pqm_msgs::action::achieve_goal::{error_code, Feedback, Goal as ActionGoal, Result as Outcome};
use ros2_client::action::{GetResultResponse, SendGoalResponse};
use ros2_client::action_msgs::{
    CancelGoalResponse, CancelGoalResponseEnum, GoalId, GoalInfo, GoalStatus, GoalStatusArray,
    GoalStatusEnum,
};
use ros2_client::service::request_id::RmwRequestId;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// A goal the server knows: accepted (or refused), and how it ended.
struct Record {
    info: GoalInfo,
    status: GoalStatusEnum,
    /// Set when it ended (refused goals at once).
    outcome: Option<Outcome>,
    ended: Option<Instant>,
    /// Refused at the door: answered by `get_result`, never in the status list.
    refused: bool,
}

/// What a client asked that the simulator must act on.
#[derive(Debug, Clone, PartialEq)]
pub enum Request {
    /// A new goal, accepted: end the goal pursued (PREEMPTED), then
    /// [`GoalServer::begin`] this one.
    Goal {
        /// The served task's index and the goal's values.
        goal: (usize, Vec<f32>),
        /// Success distance (0: the task's own).
        tolerance: f64,
        /// Seconds of simulated time (0: the episode's length).
        timeout_s: f64,
    },
    /// The executing goal is to stop: end it with [`GoalServer::finish`]
    /// (CANCELED) and hold the arm still.
    Cancel,
}

/// The action server's state: its endpoints and every goal it knows.
pub struct GoalServer {
    server: Server,
    goals: BTreeMap<GoalId, Record>,
    /// `get_result` calls for goals that have not ended yet.
    waiting: Vec<(RmwRequestId, GoalId)>,
    /// The goal being pursued.
    executing: Option<GoalId>,
    /// A goal accepted and not yet begun ([`GoalServer::begin`]): the
    /// simulator first ends the one it preempts.
    accepted: Option<GoalId>,
    /// How long an ended goal's result is kept.
    keep: Duration,
    /// The service layout the server reads (for the undecodable-request warning).
    mapping: ros2_client::ServiceMapping,
}

/// Results kept at most (the oldest ended ones go first).
const MAX_KEPT: usize = 1000;

impl GoalServer {
    /// Offers the action on `node` in its service layout, keeping each
    /// ended goal's result for `keep`.
    pub fn start(node: &mut RosNode, keep: Duration) -> Result<Self> {
        let name = node.name_of(NAME)?;
        let mapping = node.service_mapping();
        let server = node
            .ros2()
            .create_action_server(mapping, &name, &type_name(), server_qos())
            .map_err(|e| anyhow!("action {NAME}: {e:?}"))?;
        let me = Self {
            server,
            goals: BTreeMap::new(),
            waiting: Vec::new(),
            executing: None,
            accepted: None,
            keep,
            mapping,
        };
        me.publish_statuses();
        Ok(me)
    }

    /// Answers what needs no decision (results, cancels of ended goals)
    /// and returns the next request the simulator must act on; `judge`
    /// checks a goal as `pqm/goal`'s goals are checked.
    pub fn poll(
        &mut self,
        stamp: &pqm_msgs::builtin_interfaces::Time,
        health: &Health,
        judge: impl Fn(&pqm_msgs::msg::Goal) -> std::result::Result<(usize, Vec<f32>), Refusal>,
    ) -> Option<Request> {
        self.prune();
        self.answer_results();
        if self.serve_cancels() {
            return Some(Request::Cancel);
        }
        loop {
            let (req_id, req) = match self.server.receive_goal() {
                Ok(Some(r)) => r,
                Ok(None) => break,
                // A request this layout cannot read: most likely a client
                // on another RMW's service layout, which would wait forever.
                Err(e) => {
                    health.warn(
                        Counter::GoalsUndecodable,
                        format_args!(
                            "undecodable goal request on {NAME} ({e:?}): is the client on another RMW? this server reads {:?}'s layout (RMW_IMPLEMENTATION)",
                            self.mapping
                        ),
                    );
                    continue;
                }
            };
            let ActionGoal {
                task,
                values,
                tolerance,
                timeout_s,
            } = req.goal.0;
            let checked = judge(&pqm_msgs::msg::Goal {
                stamp: stamp.clone(),
                task,
                values,
            })
            .and_then(|goal| check_limits(tolerance, timeout_s).map(|()| goal));
            let info = GoalInfo {
                goal_id: req.goal_id,
                stamp: ros_time(stamp),
            };
            let accepted = checked.is_ok();
            let _ = self.server.send_goal_response(
                req_id,
                SendGoalResponse {
                    accepted,
                    stamp: info.stamp,
                },
            );
            match checked {
                Ok(goal) => {
                    self.goals.insert(
                        req.goal_id,
                        Record {
                            info,
                            status: GoalStatusEnum::Accepted,
                            outcome: None,
                            ended: None,
                            refused: false,
                        },
                    );
                    self.accepted = Some(req.goal_id);
                    self.publish_statuses();
                    return Some(Request::Goal {
                        goal,
                        tolerance,
                        timeout_s,
                    });
                }
                Err(refusal) => self.refuse(info, &refusal),
            }
        }
        None
    }

    /// The goal accepted last starts executing (the one it preempted has
    /// ended).
    pub fn begin(&mut self) {
        let Some(id) = self.accepted.take() else {
            return;
        };
        if let Some(r) = self.goals.get_mut(&id) {
            r.status = GoalStatusEnum::Executing;
        }
        self.executing = Some(id);
        self.publish_statuses();
    }

    /// Feedback of the executing goal after a step.
    pub fn feedback(&self, feedback: Feedback) {
        if let Some(id) = self.executing {
            let _ = self.server.send_feedback(id, Wire(feedback));
        }
    }

    /// Ends the executing goal with `outcome` (its status from the error
    /// code), answering the `get_result` calls waiting for it.
    pub fn finish(&mut self, outcome: Outcome) {
        let Some(id) = self.executing.take() else {
            return;
        };
        let status = match outcome.error_code {
            error_code::NONE => GoalStatusEnum::Succeeded,
            error_code::CANCELED => GoalStatusEnum::Canceled,
            _ => GoalStatusEnum::Aborted,
        };
        tracing::info!(target: "pqm", goal = ?id, success = outcome.success, code = outcome.error_code, message = %outcome.message, "action goal ended");
        if let Some(r) = self.goals.get_mut(&id) {
            r.status = status;
            r.outcome = Some(outcome);
            r.ended = Some(Instant::now());
        }
        self.publish_statuses();
        self.answer_results();
    }

    /// Keeps a refused goal's reason for `get_result` (it is never in the
    /// status list: it was not accepted).
    fn refuse(&mut self, info: GoalInfo, refusal: &Refusal) {
        let code = match refusal {
            Refusal::BadGoal(_) => error_code::BAD_GOAL,
            Refusal::OtherTask(_) | Refusal::UnknownTask(_) => error_code::UNKNOWN_TASK,
            Refusal::NotActive(_) => error_code::NOT_ACTIVE,
        };
        tracing::info!(target: "pqm", goal = ?info.goal_id, reason = refusal.reason(), "action goal refused");
        let id = info.goal_id;
        self.goals.insert(
            id,
            Record {
                info,
                status: GoalStatusEnum::Aborted,
                outcome: Some(Outcome {
                    success: false,
                    error_code: code,
                    distance: f64::NAN,
                    steps: 0,
                    message: refusal.reason().to_string(),
                }),
                ended: Some(Instant::now()),
                refused: true,
            },
        );
        self.answer_results();
    }

    /// Takes the cancel requests: answers each by the CancelGoal policy
    /// (zero id and stamp: all goals; zero id: those accepted at or before
    /// the stamp; else that goal); true when the executing goal is to stop.
    fn serve_cancels(&mut self) -> bool {
        let mut cancel = false;
        while let Ok(Some((req_id, req))) = self.server.receive_cancel_request() {
            let asked = req.goal_info;
            let all = asked.goal_id == GoalId::ZERO;
            let before = ros_nanos(&asked.stamp);
            let matches = |r: &Record| {
                if all {
                    before == 0 || ros_nanos(&r.info.stamp) <= before
                } else {
                    r.info.goal_id == asked.goal_id
                }
            };
            let mut canceling = Vec::new();
            let mut known = false;
            for r in self.goals.values_mut().filter(|r| !r.refused && matches(r)) {
                known = true;
                if Some(r.info.goal_id) == self.executing {
                    r.status = GoalStatusEnum::Canceling;
                    canceling.push(r.info.clone());
                    cancel = true;
                }
            }
            // As rclcpp answers: nothing to cancel is a rejection of a
            // request for all goals, else the named goal is unknown or over.
            let return_code = if !canceling.is_empty() {
                CancelGoalResponseEnum::None
            } else if all {
                CancelGoalResponseEnum::Rejected
            } else if known {
                CancelGoalResponseEnum::GoalTerminated
            } else {
                CancelGoalResponseEnum::UnknownGoal
            };
            let _ = self.server.send_cancel_response(
                req_id,
                CancelGoalResponse {
                    return_code,
                    goals_canceling: canceling,
                },
            );
        }
        if cancel {
            self.publish_statuses();
        }
        cancel
    }

    /// Answers every `get_result` whose goal has ended (or is unknown: an
    /// empty result with status UNKNOWN and a message saying so); the
    /// others wait.
    fn answer_results(&mut self) {
        while let Ok(Some((req_id, req))) = self.server.receive_result_request() {
            self.waiting.push((req_id, req.goal_id));
        }
        let goals = &self.goals;
        let server = &self.server;
        self.waiting.retain(|(req_id, id)| {
            let (status, outcome) = match goals.get(id) {
                Some(Record {
                    status,
                    outcome: Some(o),
                    ..
                }) => (*status, o.clone()),
                Some(_) => return true,
                None => (
                    GoalStatusEnum::Unknown,
                    Outcome {
                        message: format!(
                            "unknown goal id {id:?} (or its result is older than kept)"
                        ),
                        ..Outcome::default()
                    },
                ),
            };
            let _ = server.send_result(
                *req_id,
                GetResultResponse {
                    status,
                    result: Wire(outcome),
                },
            );
            false
        });
    }

    /// Forgets results older than `keep`, and the oldest beyond [`MAX_KEPT`].
    fn prune(&mut self) {
        let keep = self.keep;
        let before = self.goals.len();
        self.goals
            .retain(|_, r| r.ended.is_none_or(|t| t.elapsed() < keep));
        while self.goals.len() > MAX_KEPT {
            let oldest = self
                .goals
                .iter()
                .filter_map(|(id, r)| Some((r.ended?, *id)))
                .min();
            match oldest {
                Some((_, id)) => self.goals.remove(&id),
                None => break,
            };
        }
        if self.goals.len() != before {
            self.publish_statuses();
        }
    }

    /// `_action/status`: every accepted goal still kept, with its status.
    fn publish_statuses(&self) {
        let status_list = self
            .goals
            .values()
            .filter(|r| !r.refused)
            .map(|r| GoalStatus {
                goal_info: r.info.clone(),
                status: r.status,
            })
            .collect();
        let _ = self
            .server
            .send_goal_statuses(GoalStatusArray { status_list });
    }
}

/// A goal's own limits: a tolerance and a time limit that are finite and
/// not negative.
fn check_limits(tolerance: f64, timeout_s: f64) -> std::result::Result<(), Refusal> {
    for (name, v) in [("tolerance", tolerance), ("timeout_s", timeout_s)] {
        if !v.is_finite() || v < 0.0 {
            return Err(Refusal::BadGoal(format!(
                "goal rejected: {name} is {v} (0 or more, 0 meaning the default)"
            )));
        }
    }
    Ok(())
}

fn ros_time(t: &pqm_msgs::builtin_interfaces::Time) -> ros2_client::builtin_interfaces::Time {
    ros2_client::builtin_interfaces::Time::new(t.sec, t.nanosec)
}

fn ros_nanos(t: &ros2_client::builtin_interfaces::Time) -> u64 {
    u64::try_from(t.to_nanos()).unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_goal_s_own_limits_must_be_finite_and_not_negative() {
        assert_eq!(check_limits(0.0, 0.0), Ok(()));
        assert_eq!(check_limits(0.02, 3.5), Ok(()));
        for (t, s, needle) in [
            (f64::NAN, 0.0, "tolerance is NaN"),
            (-0.1, 0.0, "tolerance is -0.1"),
            (0.0, f64::INFINITY, "timeout_s is inf"),
        ] {
            match check_limits(t, s) {
                Err(Refusal::BadGoal(why)) => assert!(why.contains(needle), "{why}"),
                other => panic!("expected {needle}, got {other:?}"),
            }
        }
    }
}

//! Managed nodes (`managed: true`), as rclcpp_lifecycle serves them:
//! `~/change_state`, `~/get_state`, `~/get_available_states`,
//! `~/get_available_transitions`, `~/get_transition_graph` (lifecycle_msgs,
//! in the node's service layout) and `~/transition_event`, on a thread of
//! their own, so a lifecycle manager (Nav2's, bond off) is answered while
//! the node configures.
//!
//! The node's own thread does the work: [`crate::runtime::node::main`] waits in
//! [`Lifecycle::await_configure`], then runs the node, whose set-up is the
//! `configure` transition; its loops call [`Lifecycle::gate`], which holds
//! them while the node is inactive (nothing published) and ends them on
//! `cleanup` or `shutdown`. The default state machine's primary states and
//! transitions: unconfigured -configure-> inactive -activate-> active
//! -deactivate-> inactive -cleanup-> unconfigured, and shutdown from each
//! to finalized; any other request is refused (`success: false`).

use crate::runtime::node::RosNode;
use crate::topics::reliable;
use anyhow::{anyhow, Result};
use pqm_msgs::lifecycle_msgs::{
    state, transition, State, Transition, TransitionDescription, TransitionEvent,
};
use ros2_client::service::request_id::RmwRequestId;
use ros2_client::{Name, Publisher, Server, ServiceTypeName};
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

/// `lifecycle_msgs/srv/ChangeState_Request`.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct ChangeStateRequest {
    pub transition: Transition,
}
impl ros2_client::Message for ChangeStateRequest {}

/// `lifecycle_msgs/srv/ChangeState_Response`.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct ChangeStateResponse {
    pub success: bool,
}
impl ros2_client::Message for ChangeStateResponse {}

/// The request of the services without arguments (ROS sends one placeholder byte).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct EmptyRequest {
    pub structure_needs_at_least_one_member: u8,
}
impl ros2_client::Message for EmptyRequest {}

/// `lifecycle_msgs/srv/GetState_Response`.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct GetStateResponse {
    pub current_state: State,
}
impl ros2_client::Message for GetStateResponse {}

/// `lifecycle_msgs/srv/GetAvailableStates_Response`.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct StatesResponse {
    pub available_states: Vec<State>,
}
impl ros2_client::Message for StatesResponse {}

/// `GetAvailableTransitions_Response` and `GetTransitionGraph_Response`.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct TransitionsResponse {
    pub available_transitions: Vec<TransitionDescription>,
}
impl ros2_client::Message for TransitionsResponse {}

/// A state's label, as rcl_lifecycle's default state machine names it.
pub fn state_label(id: u8) -> &'static str {
    match id {
        state::UNCONFIGURED => "unconfigured",
        state::INACTIVE => "inactive",
        state::ACTIVE => "active",
        state::FINALIZED => "finalized",
        state::CONFIGURING => "configuring",
        state::CLEANINGUP => "cleaningup",
        state::SHUTTINGDOWN => "shuttingdown",
        state::ACTIVATING => "activating",
        state::DEACTIVATING => "deactivating",
        state::ERRORPROCESSING => "errorprocessing",
        _ => "unknown",
    }
}

fn state_msg(id: u8) -> State {
    State {
        id,
        label: state_label(id).into(),
    }
}

/// The transitions a client may ask for: id, label, from, via
/// (transitional state), to.
const REQUESTABLE: [(u8, &str, u8, u8, u8); 7] = [
    (
        transition::CONFIGURE,
        "configure",
        state::UNCONFIGURED,
        state::CONFIGURING,
        state::INACTIVE,
    ),
    (
        transition::CLEANUP,
        "cleanup",
        state::INACTIVE,
        state::CLEANINGUP,
        state::UNCONFIGURED,
    ),
    (
        transition::ACTIVATE,
        "activate",
        state::INACTIVE,
        state::ACTIVATING,
        state::ACTIVE,
    ),
    (
        transition::DEACTIVATE,
        "deactivate",
        state::ACTIVE,
        state::DEACTIVATING,
        state::INACTIVE,
    ),
    (
        transition::UNCONFIGURED_SHUTDOWN,
        "shutdown",
        state::UNCONFIGURED,
        state::SHUTTINGDOWN,
        state::FINALIZED,
    ),
    (
        transition::INACTIVE_SHUTDOWN,
        "shutdown",
        state::INACTIVE,
        state::SHUTTINGDOWN,
        state::FINALIZED,
    ),
    (
        transition::ACTIVE_SHUTDOWN,
        "shutdown",
        state::ACTIVE,
        state::SHUTTINGDOWN,
        state::FINALIZED,
    ),
];

/// The transition a request names (by id, or by label when the id is 0,
/// as rclcpp_lifecycle accepts) from state `from`.
fn requested(t: &Transition, from: u8) -> Option<(u8, &'static str, u8, u8, u8)> {
    REQUESTABLE.into_iter().find(|(id, label, start, _, _)| {
        *start == from && (t.id == *id || (t.id == 0 && !t.label.is_empty() && t.label == *label))
    })
}

/// The success transition out of transitional state `via`.
fn success_of(via: u8) -> u8 {
    match via {
        state::CONFIGURING => transition::ON_CONFIGURE_SUCCESS,
        state::CLEANINGUP => transition::ON_CLEANUP_SUCCESS,
        state::ACTIVATING => transition::ON_ACTIVATE_SUCCESS,
        state::DEACTIVATING => transition::ON_DEACTIVATE_SUCCESS,
        _ => transition::ON_SHUTDOWN_SUCCESS,
    }
}

fn describe(id: u8, label: &str, start: u8, goal: u8) -> TransitionDescription {
    TransitionDescription {
        transition: Transition {
            id,
            label: label.into(),
        },
        start_state: state_msg(start),
        goal_state: state_msg(goal),
    }
}

/// Where the state machine is.
#[derive(Debug)]
struct Machine {
    /// The current state: primary, or transitional while the node's
    /// thread works on it.
    state: u8,
    /// The state a transitional one goes to on success.
    target: u8,
    /// The `change_state` call waiting for the transition to finish.
    pending: Option<RmwRequestId>,
    /// Whether the transition waiting for the node's thread has finished
    /// (its outcome), for the service thread to answer and announce.
    finished: Option<bool>,
}

/// The state machine shared by the node's thread and the service thread.
pub struct Lifecycle {
    machine: Mutex<Machine>,
    changed: Condvar,
    stop: Arc<AtomicBool>,
}

/// How often the service thread looks for requests.
const POLL: Duration = Duration::from_millis(5);

impl Lifecycle {
    /// Offers the lifecycle services and topic of `node` and starts
    /// serving them; the node starts unconfigured.
    pub fn start(node: &mut RosNode) -> Result<Arc<Self>> {
        let endpoints = Endpoints::new(node)?;
        let me = Arc::new(Self {
            machine: Mutex::new(Machine {
                state: state::UNCONFIGURED,
                target: state::UNCONFIGURED,
                pending: None,
                finished: None,
            }),
            changed: Condvar::new(),
            stop: node.shutdown_flag(),
        });
        let shared = Arc::clone(&me);
        std::thread::Builder::new()
            .name("lifecycle".into())
            .spawn(move || endpoints.serve(&shared))
            .map_err(|e| anyhow!("lifecycle thread: {e}"))?;
        tracing::info!(target: "pqm", "managed node: unconfigured, waiting for `configure` on ~/change_state");
        Ok(me)
    }

    /// The current state's id.
    pub fn state(&self) -> u8 {
        self.lock().state
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Machine> {
        self.machine.lock().expect("lifecycle state")
    }

    /// Blocks until `configure` is asked (true: set the node up) or the
    /// node is to end (shutdown, SIGINT: false).
    pub fn await_configure(&self) -> bool {
        let mut m = self.lock();
        loop {
            if self.stop.load(Ordering::Relaxed) || m.state == state::FINALIZED {
                return false;
            }
            if m.state == state::CONFIGURING {
                return true;
            }
            m = self
                .changed
                .wait_timeout(m, POLL * 20)
                .expect("lifecycle state")
                .0;
        }
    }

    /// The node's set-up ended (`ok`) or failed: inactive, or back to
    /// unconfigured.
    pub fn configured(&self, ok: bool) {
        self.finish_if(state::CONFIGURING, ok);
    }

    /// The node's run returned: a cleanup or shutdown it was asked for is
    /// done (or, when it ended on its own, the node is finalized).
    pub fn returned(&self) {
        let mut m = self.lock();
        match m.state {
            state::CLEANINGUP | state::SHUTTINGDOWN => {
                m.finished = Some(true);
            }
            // A set-up that failed before the node reached its loop.
            state::CONFIGURING => m.finished = Some(false),
            _ => m.state = state::FINALIZED,
        }
        self.changed.notify_all();
    }

    /// Called by the node's loops: true at once while active; while
    /// inactive, holds the loop (calling `idle` every few ms: answering
    /// what must be refused) until activated (true) or cleaned up / shut
    /// down (false). A deactivation takes effect here: its answer waits
    /// until the loop stopped.
    pub fn gate(&self, mut idle: impl FnMut()) -> bool {
        let mut m = self.lock();
        loop {
            if self.stop.load(Ordering::Relaxed) {
                return false;
            }
            match m.state {
                state::ACTIVE => return true,
                state::INACTIVE | state::ACTIVATING => {}
                state::DEACTIVATING => {
                    m.finished = Some(true);
                    self.changed.notify_all();
                }
                state::CONFIGURING => {
                    // The set-up reached its loop: configured.
                    m.finished = Some(true);
                    self.changed.notify_all();
                }
                _ => return false,
            }
            drop(m);
            idle();
            std::thread::sleep(POLL);
            m = self.lock();
        }
    }

    /// Waits (at most 2 s) until no transition is in progress.
    pub fn wait_settled(&self) {
        let deadline = std::time::Instant::now() + Duration::from_secs(2);
        let mut m = self.lock();
        while m.state >= state::CONFIGURING && std::time::Instant::now() < deadline {
            m = self
                .changed
                .wait_timeout(m, POLL)
                .expect("lifecycle state")
                .0;
        }
    }

    fn finish_if(&self, via: u8, ok: bool) {
        let mut m = self.lock();
        if m.state == via {
            m.finished = Some(ok);
            self.changed.notify_all();
        }
    }
}

/// The services and the transition event writer.
struct Endpoints {
    change: Server<ChangeStateRequest, ChangeStateResponse>,
    get: Server<EmptyRequest, GetStateResponse>,
    states: Server<EmptyRequest, StatesResponse>,
    transitions: Server<EmptyRequest, TransitionsResponse>,
    graph: Server<EmptyRequest, TransitionsResponse>,
    events: Publisher<TransitionEvent>,
}

impl Endpoints {
    fn new(node: &mut RosNode) -> Result<Self> {
        let fqn = node.fqn();
        let mapping = node.service_mapping();
        let qos = reliable(10);
        let name = |base: &str| -> Result<Name> {
            Name::new(&fqn, base).map_err(|e| anyhow!("lifecycle service {fqn}/{base}: {e:?}"))
        };
        macro_rules! server {
            ($base:literal, $srv:literal) => {
                node.ros2()
                    .create_server(
                        mapping,
                        &name($base)?,
                        &ServiceTypeName::new("lifecycle_msgs", $srv),
                        qos.clone(),
                        qos.clone(),
                    )
                    .map_err(|e| anyhow!("lifecycle service {fqn}/{}: {e:?}", $base))?
            };
        }
        Ok(Self {
            change: server!("change_state", "ChangeState"),
            get: server!("get_state", "GetState"),
            states: server!("get_available_states", "GetAvailableStates"),
            transitions: server!("get_available_transitions", "GetAvailableTransitions"),
            graph: server!("get_transition_graph", "GetTransitionGraph"),
            events: node.publisher_named(&format!("{fqn}/transition_event"), &qos)?,
        })
    }

    /// Answers requests and announces transitions until the node stops.
    fn serve(self, lc: &Lifecycle) {
        while !lc.stop.load(Ordering::Relaxed) {
            self.settle(lc);
            self.answer_change(lc);
            self.answer_queries(lc);
            std::thread::sleep(POLL);
        }
    }

    /// A transition the node's thread finished: its end state, event and answer.
    fn settle(&self, lc: &Lifecycle) {
        let mut m = lc.lock();
        let Some(ok) = m.finished.take() else {
            return;
        };
        let via = m.state;
        let (to, id, label) = match ok {
            true => (m.target, success_of(via), "transition_success"),
            false => (
                state::UNCONFIGURED,
                transition::ON_CONFIGURE_FAILURE,
                "transition_failure",
            ),
        };
        m.state = to;
        let pending = m.pending.take();
        lc.changed.notify_all();
        drop(m);
        self.announce(id, label, via, to);
        tracing::info!(target: "pqm", state = state_label(to), "lifecycle: {}", state_label(to));
        if let Some(req) = pending {
            let _ = self
                .change
                .send_response(req, ChangeStateResponse { success: ok });
        }
    }

    fn answer_change(&self, lc: &Lifecycle) {
        while let Ok(Some((req, r))) = self.change.receive_request() {
            let mut m = lc.lock();
            let Some((id, label, start, via, to)) = requested(&r.transition, m.state) else {
                let now = state_label(m.state);
                drop(m);
                tracing::warn!(target: "pqm", "lifecycle: transition {} `{}` refused in state {now}", r.transition.id, r.transition.label);
                let _ = self
                    .change
                    .send_response(req, ChangeStateResponse { success: false });
                continue;
            };
            m.state = via;
            m.target = to;
            m.pending = Some(req);
            // Activation and a shutdown from unconfigured need nothing of
            // the node's thread.
            if via == state::ACTIVATING
                || (via == state::SHUTTINGDOWN && start == state::UNCONFIGURED)
            {
                m.finished = Some(true);
            }
            lc.changed.notify_all();
            drop(m);
            self.announce(id, label, start, via);
        }
    }

    fn answer_queries(&self, lc: &Lifecycle) {
        while let Ok(Some((req, _))) = self.get.receive_request() {
            let current_state = state_msg(lc.state());
            let _ = self
                .get
                .send_response(req, GetStateResponse { current_state });
        }
        while let Ok(Some((req, _))) = self.states.receive_request() {
            let available_states = [0, 1, 2, 3, 4, 10, 11, 12, 13, 14, 15]
                .map(state_msg)
                .to_vec();
            let _ = self
                .states
                .send_response(req, StatesResponse { available_states });
        }
        while let Ok(Some((req, _))) = self.transitions.receive_request() {
            let now = lc.state();
            let available_transitions = REQUESTABLE
                .iter()
                .filter(|t| t.2 == now)
                .map(|&(id, label, start, via, _)| describe(id, label, start, via))
                .collect();
            let _ = self.transitions.send_response(
                req,
                TransitionsResponse {
                    available_transitions,
                },
            );
        }
        while let Ok(Some((req, _))) = self.graph.receive_request() {
            let _ = self.graph.send_response(
                req,
                TransitionsResponse {
                    available_transitions: graph(),
                },
            );
        }
    }

    fn announce(&self, id: u8, label: &str, start: u8, goal: u8) {
        let d = describe(id, label, start, goal);
        let timestamp = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        let _ = self.events.publish(TransitionEvent {
            timestamp,
            transition: d.transition,
            start_state: d.start_state,
            goal_state: d.goal_state,
        });
    }
}

/// Every transition of the default state machine: the requestable ones
/// (into their transitional states) and each transitional state's success.
fn graph() -> Vec<TransitionDescription> {
    let mut all: Vec<TransitionDescription> = REQUESTABLE
        .iter()
        .map(|&(id, label, start, via, _)| describe(id, label, start, via))
        .collect();
    for (via, to) in [
        (state::CONFIGURING, state::INACTIVE),
        (state::CLEANINGUP, state::UNCONFIGURED),
        (state::ACTIVATING, state::ACTIVE),
        (state::DEACTIVATING, state::INACTIVE),
        (state::SHUTTINGDOWN, state::FINALIZED),
    ] {
        all.push(describe(success_of(via), "transition_success", via, to));
    }
    all.push(describe(
        transition::ON_CONFIGURE_FAILURE,
        "transition_failure",
        state::CONFIGURING,
        state::UNCONFIGURED,
    ));
    all
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(id: u8, label: &str) -> Transition {
        Transition {
            id,
            label: label.into(),
        }
    }

    #[test]
    fn transitions_are_taken_from_their_own_state_by_id_or_label() {
        assert_eq!(
            requested(&t(1, ""), state::UNCONFIGURED).unwrap().4,
            state::INACTIVE
        );
        assert_eq!(
            requested(&t(0, "activate"), state::INACTIVE).unwrap().4,
            state::ACTIVE
        );
        // shutdown's id depends on the state it leaves.
        assert_eq!(
            requested(&t(0, "shutdown"), state::ACTIVE).unwrap().0,
            transition::ACTIVE_SHUTDOWN
        );
        assert!(requested(&t(transition::ACTIVATE, ""), state::UNCONFIGURED).is_none());
        assert!(requested(&t(transition::CLEANUP, ""), state::ACTIVE).is_none());
        assert!(requested(&t(0, "fly"), state::INACTIVE).is_none());
        assert!(requested(&t(transition::ACTIVE_SHUTDOWN, ""), state::INACTIVE).is_none());
    }

    #[test]
    fn the_graph_reaches_every_primary_state() {
        let g = graph();
        for s in [
            state::UNCONFIGURED,
            state::INACTIVE,
            state::ACTIVE,
            state::FINALIZED,
        ] {
            assert!(g.iter().any(|d| d.goal_state.id == s), "{}", state_label(s));
        }
    }
}

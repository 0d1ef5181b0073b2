//! The transition stream as the trainer takes it: per-simulator sequence
//! accounting (gaps, repeats, restarts) and the checks a batch must pass
//! before it is stored.

use pqm_core::replay::ReplayShape;
use pqm_msgs::msg::TransitionBatch;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Per-simulator sequence accounting.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct SeqBook {
    /// Next expected sequence number per simulator.
    pub next: BTreeMap<String, u64>,
    /// Latest episode id accepted per simulator (ids grow across restarts:
    /// they start from the simulator's start time).
    #[serde(default)]
    pub last_episode: BTreeMap<String, u64>,
    pub received: u64,
    pub lost: u64,
    pub duplicates: u64,
    /// Simulators seen starting their sequence again (restarted with the
    /// same `sim_id`).
    #[serde(default)]
    pub restarts: u64,
}

impl SeqBook {
    /// Whether to accept batch `seq` of `episode` from `sim`; counts gaps
    /// and repeats. A sequence number already passed with a newer episode
    /// than any before is a restarted simulator: a new stream, accepted.
    pub fn accept(&mut self, sim: &str, seq: u64, episode: u64) -> bool {
        let next = self.next.entry(sim.to_string()).or_insert(0);
        let last = self.last_episode.entry(sim.to_string()).or_insert(0);
        if seq < *next {
            if episode <= *last {
                self.duplicates += 1;
                return false;
            }
            self.restarts += 1;
            *next = 0;
        }
        self.lost += seq - *next;
        *next = seq + 1;
        *last = (*last).max(episode);
        self.received += 1;
        true
    }
}

/// A transition batch the trainer refuses (counted and logged, never stored).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BadBatch {
    #[error("batch {seq} from {sim} is for {env}{}, this trainer trains {trains}", task_text(.task))]
    NoLane {
        seq: u64,
        sim: String,
        env: String,
        task: String,
        trains: String,
    },
    #[error("batch from {sim} is for {env}, this trainer trains {trains}")]
    OtherEnv {
        sim: String,
        env: String,
        trains: String,
    },
    #[error("batch {seq} from {sim}: {states} states / {actions} actions / {goal} goal values (dims {state_dim}x{action_dim}), expected {want_states} / {want_actions} / {want_goal} for {steps} steps")]
    Shape {
        seq: u64,
        sim: String,
        states: usize,
        actions: usize,
        goal: usize,
        state_dim: u32,
        action_dim: u32,
        want_states: usize,
        want_actions: usize,
        want_goal: usize,
        steps: usize,
    },
    #[error("batch {seq} from {sim}: non-finite values")]
    NotFinite { seq: u64, sim: String },
    #[error("batch {seq} from {sim}: actions outside [-1, 1]")]
    ActionRange { seq: u64, sim: String },
}

/// ` task `name`` of a named task, nothing for an environment's own.
fn task_text(task: &str) -> String {
    if task.is_empty() {
        String::new()
    } else {
        format!(" task `{task}`")
    }
}

/// Checks a batch against the replay's shapes.
pub fn check_batch(b: &TransitionBatch, env: &str, shape: ReplayShape) -> Result<(), BadBatch> {
    let ReplayShape {
        state_dim: d,
        action_dim: da,
        goal_dim: dg,
        episode_len: t,
    } = shape;
    if b.env != env {
        return Err(BadBatch::OtherEnv {
            sim: b.sim_id.clone(),
            env: b.env.clone(),
            trains: env.to_string(),
        });
    }
    if b.state_dim as usize != d
        || b.action_dim as usize != da
        || b.states.len() != (t + 1) * d
        || b.actions.len() != t * da
        || b.goal.len() != dg
    {
        return Err(BadBatch::Shape {
            seq: b.seq,
            sim: b.sim_id.clone(),
            states: b.states.len(),
            actions: b.actions.len(),
            goal: b.goal.len(),
            state_dim: b.state_dim,
            action_dim: b.action_dim,
            want_states: (t + 1) * d,
            want_actions: t * da,
            want_goal: dg,
            steps: t,
        });
    }
    let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
    if !finite(&b.states) || !finite(&b.actions) || !finite(&b.goal) {
        return Err(BadBatch::NotFinite {
            seq: b.seq,
            sim: b.sim_id.clone(),
        });
    }
    if b.actions.iter().any(|a| a.abs() > 1.0) {
        return Err(BadBatch::ActionRange {
            seq: b.seq,
            sim: b.sim_id.clone(),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sequence_numbers_count_gaps_and_refuse_repeats() {
        let mut b = SeqBook::default();
        assert!(b.accept("a", 0, 100) && b.accept("a", 1, 101) && b.accept("b", 0, 50));
        assert!(b.accept("a", 4, 104)); // 2 and 3 lost
        assert!(!b.accept("a", 3, 103)); // late: dropped, not trained on
        assert!(!b.accept("a", 4, 104)); // duplicate
        assert_eq!((b.received, b.lost, b.duplicates), (4, 2, 2));
    }

    #[test]
    fn a_restarted_simulator_with_the_same_id_starts_a_new_stream() {
        let mut b = SeqBook::default();
        for seq in 0..5 {
            assert!(b.accept("sim", seq, 1000 + seq));
        }
        // Restarted later: its episode ids start from its new start time.
        assert!(b.accept("sim", 0, 9000));
        assert!(b.accept("sim", 1, 9001));
        assert!(!b.accept("sim", 1, 9001)); // a repeat of the new stream
        assert!(!b.accept("sim", 0, 1000)); // a repeat from the old one
        assert!(b.accept("sim", 3, 9003)); // 2 lost in the new stream
        assert_eq!((b.received, b.lost, b.duplicates, b.restarts), (8, 1, 2, 1));
    }

    #[test]
    fn malformed_batches_are_named() {
        let shape = ReplayShape {
            state_dim: 2,
            action_dim: 1,
            goal_dim: 1,
            episode_len: 2,
        };
        let good = TransitionBatch {
            sim_id: "s".into(),
            env: "fetch-reach".into(),
            task: String::new(),
            state_dim: 2,
            action_dim: 1,
            states: vec![0.0; 6],
            actions: vec![0.5, -0.5],
            goal: vec![1.0],
            ..Default::default()
        };
        assert!(check_batch(&good, "fetch-reach", shape).is_ok());
        let mut b = good.clone();
        b.states.pop();
        assert!(check_batch(&b, "fetch-reach", shape)
            .unwrap_err()
            .to_string()
            .contains("5 states"));
        let mut b = good.clone();
        b.actions[0] = f32::NAN;
        assert!(check_batch(&b, "fetch-reach", shape)
            .unwrap_err()
            .to_string()
            .contains("non-finite"));
        let mut b = good.clone();
        b.env = "fetch-push".into();
        assert!(check_batch(&b, "fetch-reach", shape)
            .unwrap_err()
            .to_string()
            .contains("fetch-push"));
    }
}

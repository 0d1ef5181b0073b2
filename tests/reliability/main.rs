//! Hardening of the node suite, through the topics: bad input is rejected
//! with a log line naming what was wrong and a counter on `/diagnostics`
//! while the node keeps serving; `kill -9` of any node loses only what
//! the figures printed here say. Each test has its own DDS domain (from
//! this binary's range in tests/common) and prints its figures
//! (`docs/RELIABILITY.md` records them). One module per kind of hardening.

#[path = "../common/mod.rs"]
mod common;

use common::*;
use pqm_core::continuous::ContinuousPqmConfig;
use pqm_envs::fetch::FetchModel;
use pqm_msgs::builtin_interfaces::Time;
use pqm_msgs::msg::{Action, Goal, State, Target, TransitionBatch, WeightsChunk};
use pqm_msgs::std_msgs::Header;
use pqm_nodes::counters::Counter;
use pqm_nodes::runtime::take::take_timeout;
use pqm_nodes::serving::model::{to_chunks, weights_bytes, Model};
use pqm_nodes::topics;
use std::collections::BTreeSet;
use std::time::{Duration, Instant};

mod bad_input;
mod control;
mod kill;
mod lifecycle;
mod ports;
mod weights;

fn goal(task: &str, values: Vec<f64>) -> Goal {
    Goal {
        stamp: Time::now(),
        task: task.into(),
        values,
    }
}

fn state(episode: u64, step: u32, dim: usize) -> State {
    State {
        header: Header::new(Time::now(), "world"),
        episode,
        step,
        observation: (0..dim).map(|i| 0.1 * i as f32).collect(),
        achieved_goal: vec![],
        desired_goal: vec![],
        explore: false,
    }
}

/// A trainer that trains and publishes at once: 5-step episodes, 2
/// optimisation steps each on batches of 8, weights out every 0.2 s.
const QUICK_TRAINER: [&str; 8] = [
    "-p",
    "episode_len:=5",
    "-p",
    "opt_steps_per_episode:=2",
    "-p",
    "batch_size:=8",
    "-p",
    "publish_period_s:=0.2",
];

fn batch(sim: &str, seq: u64, t: usize) -> TransitionBatch {
    let d = FetchModel::Reach.obs_dim();
    TransitionBatch {
        header: Header::new(Time::now(), "world"),
        sim_id: sim.into(),
        seq,
        episode: seq,
        env: "fetch-reach".into(),
        task: String::new(),
        test: false,
        success: false,
        weights_version: 0,
        state_dim: d as u32,
        action_dim: 4,
        states: (0..(t + 1) * d).map(|i| (i % 7) as f32 * 0.1).collect(),
        actions: vec![0.5; t * 4],
        goal: vec![1.3, 0.75, 0.5],
    }
}

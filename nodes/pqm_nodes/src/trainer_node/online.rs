//! The trainer's online loop: batches taken as they come (checked,
//! de-duplicated, test scores kept), optimisation steps owed to the
//! episodes received and taken in slices, weights published and
//! checkpoints written on their periods.

use super::{hold_weights, lanes_text, publish_weights, Trainer, TrainerParams};
use crate::counters::Counter;
use crate::model::weights_bytes;
use crate::node::RosNode;
use crate::transitions::{check_batch, BadBatch};
use anyhow::Result;
use pqm_core::replay::{Episode, ReplayShape};
use pqm_core::Agent;
use pqm_msgs::msg::{TransitionBatch, WeightsChunk};
use std::time::{Duration, Instant};

/// The online loop's schedule and where it stands: optimisation steps
/// owed to the episodes received, weights publication and checkpoints.
pub(super) struct Online {
    pub(super) shape: ReplayShape,
    /// Each replay lane's environment and task name (what batches name).
    pub(super) envs: Vec<String>,
    pub(super) names: Vec<String>,
    pub(super) per_episode: u64,
    pub(super) per_cycle: u64,
    pub(super) publish_every: Duration,
    pub(super) checkpoint_every: Duration,
    pub(super) owed: u64,
    /// The optimisation step count of the last weights published.
    pub(super) published_at: u64,
    pub(super) last_publish: Instant,
    pub(super) last_checkpoint: Instant,
}

impl Online {
    pub(super) fn new(tp: &TrainerParams, t: &Trainer, shape: ReplayShape) -> Self {
        Self {
            shape,
            envs: t.tasks.iter().map(|r| r.env.clone()).collect(),
            names: t.tasks.iter().map(|r| r.task.clone()).collect(),
            per_episode: tp.opt_steps_per_episode as u64,
            per_cycle: tp.episodes_per_cycle as u64,
            publish_every: Duration::from_secs_f64(tp.publish_period_s),
            checkpoint_every: Duration::from_secs_f64(tp.checkpoint_period_s),
            owed: 0,
            published_at: u64::MAX,
            last_publish: Instant::now(),
            last_checkpoint: Instant::now(),
        }
    }

    /// The replay lane a batch is for, checked.
    pub(super) fn lane_of(&self, b: &TransitionBatch) -> Result<usize, BadBatch> {
        let k = (0..self.envs.len())
            .position(|k| self.envs[k] == b.env && self.names[k] == b.task)
            .ok_or_else(|| BadBatch::NoLane {
                seq: b.seq,
                sim: b.sim_id.clone(),
                env: b.env.clone(),
                task: b.task.clone(),
                trains: lanes_text(&self.envs, &self.names),
            })?;
        check_batch(b, &self.envs[k], self.shape)?;
        Ok(k)
    }

    /// Takes one batch: refused (counted), a duplicate, a test episode's
    /// score (which may hold the weights), or a training episode stored and
    /// observed, owing its optimisation steps.
    pub(super) fn receive(
        &mut self,
        t: &mut Trainer,
        b: TransitionBatch,
        weights_pub: &ros2_client::Publisher<WeightsChunk>,
        node: &RosNode,
    ) -> Result<()> {
        match self.lane_of(&b) {
            Err(e) => node.health.warn(
                Counter::TransitionsRejected,
                format_args!("transitions dropped: {e}"),
            ),
            Ok(_) if !t.seq.accept(&b.sim_id, b.seq, b.episode) => {
                tracing::warn!(target: "pqm", sim = %b.sim_id, seq = b.seq, "duplicate or out-of-order batch dropped");
            }
            Ok(_) if b.test => {
                node.health.count(Counter::TestEpisodesReceived, 1);
                if let Some(hold) = t.score.record(b.weights_version, b.success) {
                    hold_weights(t, &hold, weights_pub, node.now())?;
                    self.owed = 0;
                    self.published_at = t.opt_steps;
                }
            }
            Ok(k) => {
                let ep = Episode {
                    states: b.states,
                    actions: b.actions,
                    goal: b.goal,
                };
                t.tasks[k].buffer.push(&ep);
                t.episodes += 1;
                // Held weights stay as tested: normalisers and targets included.
                if t.score.held().is_none() {
                    t.agent.observe(t.tasks[k].aimer, &ep)?;
                    self.owed += self.per_episode;
                    if t.episodes.is_multiple_of(self.per_cycle) {
                        t.agent.end_cycle()?;
                    }
                }
            }
        }
        Ok(())
    }

    /// A slice of the owed optimisation steps (at most 10, so that new
    /// transitions are taken up promptly), the tasks with episodes in turn.
    pub(super) fn train(&mut self, t: &mut Trainer) -> Result<()> {
        let slice = self.owed.min(10);
        for _ in 0..slice {
            let ready: Vec<usize> = (0..t.tasks.len())
                .filter(|&k| t.tasks[k].buffer.episodes() > 0)
                .collect();
            let Some(&k) = ready.get(t.opt_steps as usize % ready.len().max(1)) else {
                break;
            };
            let (aimer, buffer) = (t.tasks[k].aimer, &t.tasks[k].buffer);
            t.agent.train_step(aimer, buffer, &mut t.rng)?;
            t.opt_steps += 1;
        }
        self.owed -= slice;
        Ok(())
    }

    /// New weights every `publish_period_s` (when they changed), a
    /// checkpoint every `checkpoint_period_s`.
    pub(super) fn publish_and_save(
        &mut self,
        t: &mut Trainer,
        weights_pub: &ros2_client::Publisher<WeightsChunk>,
        node: &RosNode,
    ) -> Result<()> {
        let changed = t.opt_steps != self.published_at;
        if changed && self.last_publish.elapsed() >= self.publish_every && t.episodes > 0 {
            t.version += 1;
            let bytes = weights_bytes(&t.agent)?;
            publish_weights(weights_pub, t.version, &bytes, node.now())?;
            tracing::debug!(target: "pqm", version = t.version, bytes = bytes.len(), "weights published");
            t.score.published(t.version, bytes);
            self.published_at = t.opt_steps;
            self.last_publish = Instant::now();
        }
        if self.last_checkpoint.elapsed() >= self.checkpoint_every && t.episodes > 0 {
            t.save()?;
            self.last_checkpoint = Instant::now();
        }
        Ok(())
    }
}

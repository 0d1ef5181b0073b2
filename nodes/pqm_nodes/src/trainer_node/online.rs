//! The trainer's online loop: batches taken as they come (checked,
//! de-duplicated, test scores kept), their episodes handed to the core's
//! [`Stream`](pqm_core::train::stream::Stream) (stored at once; a cycle's
//! optimisation steps owed once its episodes have come, taken in slices,
//! then its target update, as offline), weights published and checkpoints
//! written on their periods.

use super::{hold_weights, lanes_text, publish_weights, Lane, Trainer, TrainerParams};
use crate::counters::Counter;
use crate::runtime::node::RosNode;
use crate::serving::model::weights_bytes;
use crate::trainer_node::transitions::{check_batch, BadBatch};
use anyhow::Result;
use pqm_core::replay::{Episode, ReplayShape};
use pqm_msgs::msg::{TransitionBatch, WeightsChunk};
use std::time::{Duration, Instant};

/// The online loop's checks and periods: the episodes' shape, weights
/// publication and checkpoints.
pub(super) struct Online {
    pub(super) shape: ReplayShape,
    pub(super) publish_every: Duration,
    pub(super) checkpoint_every: Duration,
    /// The optimisation step count of the last weights published.
    pub(super) published_at: u64,
    pub(super) last_publish: Instant,
    pub(super) last_checkpoint: Instant,
}

impl Online {
    pub(super) fn new(tp: &TrainerParams, shape: ReplayShape) -> Self {
        Self {
            shape,
            publish_every: Duration::from_secs_f64(tp.publish_period_s),
            checkpoint_every: Duration::from_secs_f64(tp.checkpoint_period_s),
            published_at: u64::MAX,
            last_publish: Instant::now(),
            last_checkpoint: Instant::now(),
        }
    }

    /// The replay lane of `lanes` a batch is for, checked.
    pub(super) fn lane_of(&self, lanes: &[Lane], b: &TransitionBatch) -> Result<usize, BadBatch> {
        let k = lanes
            .iter()
            .position(|l| l.env == b.env && l.task == b.task)
            .ok_or_else(|| BadBatch::NoLane {
                seq: b.seq,
                sim: b.sim_id.clone(),
                env: b.env.clone(),
                task: b.task.clone(),
                trains: lanes_text(lanes),
            })?;
        check_batch(b, &lanes[k].env, self.shape)?;
        Ok(k)
    }

    /// Takes one batch: refused (counted), a duplicate, a test episode's
    /// score (which may hold the weights), or a training episode stored and
    /// observed (the last of a cycle owing the cycle's steps).
    pub(super) fn receive(
        &mut self,
        t: &mut Trainer,
        b: TransitionBatch,
        weights_pub: &ros2_client::Publisher<WeightsChunk>,
        node: &RosNode,
    ) -> Result<()> {
        match self.lane_of(&t.lanes, &b) {
            Err(e) => node.health.warn(
                Counter::TransitionsRejected,
                format_args!("transitions dropped: {e}"),
            ),
            Ok(_) if !t.seq.accept(&b.sim_id, b.seq, b.episode) => {
                tracing::warn!(target: "pqm", sim = %b.sim_id, seq = b.seq, "duplicate or out-of-order batch dropped");
            }
            Ok(k) if b.test => {
                node.health.count(Counter::TestEpisodesReceived, 1);
                t.tests.record(&t.lanes[k].goal, &b);
                if let Some(hold) = t.score.record(b.weights_version, b.success) {
                    hold_weights(t, &hold, weights_pub, node.now())?;
                    t.stream.stop();
                    self.published_at = t.learner.steps().1;
                }
            }
            Ok(k) => {
                let ep = Episode {
                    states: b.states,
                    actions: b.actions,
                    goal: b.goal,
                };
                t.take_episode(k, &ep, self.shape.episode_len as u64)?;
            }
        }
        Ok(())
    }

    /// A slice of the owed optimisation steps (at most 10, so that new
    /// transitions are taken up promptly).
    pub(super) fn train(&mut self, t: &mut Trainer) -> Result<()> {
        t.stream.train(&mut t.learner, 10)?;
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
        let opt_steps = t.learner.steps().1;
        let changed = opt_steps != self.published_at;
        if changed && self.last_publish.elapsed() >= self.publish_every && t.episodes > 0 {
            t.version += 1;
            let bytes = weights_bytes(t.learner.agent())?;
            publish_weights(weights_pub, t.version, &bytes, node.now())?;
            tracing::debug!(target: "pqm", version = t.version, bytes = bytes.len(), "weights published");
            t.score.published(t.version, bytes);
            self.published_at = opt_steps;
            self.last_publish = Instant::now();
        }
        if self.last_checkpoint.elapsed() >= self.checkpoint_every && t.episodes > 0 {
            t.save()?;
            self.last_checkpoint = Instant::now();
        }
        Ok(())
    }
}

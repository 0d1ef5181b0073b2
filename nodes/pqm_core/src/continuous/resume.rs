//! What a continuous-control run's resume file holds, for `pqm train`'s
//! runs and trainer_node's alike: the tensors exact resume needs
//! ([`resume_tensors`]: networks, optimiser moments, every replay), and in
//! its metadata one [`ResumeMeta`] (the configuration and the learner's
//! progress, and a node's own section where a node wrote it).

use super::{ContinuousAgent, ContinuousTrainConfig};
use crate::checkpoint::{CheckpointError, LoadError};
use crate::curve::EpochRecord;
use crate::replay::ReplayBuffer;
use crate::train::{Progress, TaskRecord};
use crate::Result;
use rand_chacha::ChaCha8Rng;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Metadata key of the resume file.
pub const RESUME_KEY: &str = "pqm.resume";
/// Current resume-file format.
pub const RESUME_FORMAT: u32 = 1;

/// What the resume file's metadata holds beside the tensors: the
/// configuration, the learner's progress (its fields in line, not
/// `serde(flatten)`: that cannot carry the RNG's 128-bit counter), and,
/// in a node's checkpoint, the node's own state `N` (trainer_node: its
/// counters, sequence book, hold, place in the stream); absent in `pqm
/// train`'s, whose files are as before it existed.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(bound(serialize = "N: Serialize", deserialize = "N: Deserialize<'de>"))]
pub struct ResumeMeta<N = ()> {
    format: u32,
    pub config: ContinuousTrainConfig,
    epoch: usize,
    env_steps: u64,
    opt_steps: u64,
    dropped_episodes: u64,
    wall_s: f64,
    rng: ChaCha8Rng,
    test_rng: ChaCha8Rng,
    records: Vec<EpochRecord>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    task_records: Vec<TaskRecord>,
    /// The node's section, when a node wrote the file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub node: Option<N>,
}

impl<N> ResumeMeta<N> {
    /// The metadata of a run of `config` at `p`, with a node's section.
    pub fn new(config: ContinuousTrainConfig, p: Progress, node: Option<N>) -> Self {
        Self {
            format: RESUME_FORMAT,
            config,
            epoch: p.epoch,
            env_steps: p.env_steps,
            opt_steps: p.opt_steps,
            dropped_episodes: p.dropped_episodes,
            wall_s: p.wall_s,
            rng: p.rng,
            test_rng: p.test_rng,
            records: p.records,
            task_records: p.task_records,
            node,
        }
    }

    /// The learner's progress as saved.
    pub fn progress(&self) -> Progress {
        Progress {
            epoch: self.epoch,
            env_steps: self.env_steps,
            opt_steps: self.opt_steps,
            dropped_episodes: self.dropped_episodes,
            wall_s: self.wall_s,
            rng: self.rng.clone(),
            test_rng: self.test_rng.clone(),
            records: self.records.clone(),
            task_records: self.task_records.clone(),
        }
    }
}

impl<N: DeserializeOwned> ResumeMeta<N> {
    /// The metadata of the resume file `path` from its JSON, of this
    /// build's format; the error names the file and what is wrong.
    pub fn parse(path: &Path, json: &str) -> Result<Self> {
        let corrupt = |reason: String| CheckpointError::Corrupt {
            path: path.to_path_buf(),
            reason,
        };
        let meta: Self = serde_json::from_str(json)
            .map_err(|e| corrupt(format!("`{RESUME_KEY}` metadata: {e}")))?;
        if meta.format != RESUME_FORMAT {
            return Err(corrupt(format!(
                "format {} (this build reads {RESUME_FORMAT})",
                meta.format
            ))
            .into());
        }
        Ok(meta)
    }
}

/// What exact resume needs of a learner and its replay buffers: networks
/// and normalisers, optimiser moments, and each buffer's stored episodes
/// under its key (`keys[k]`: [`crate::run_folder::replay_key`]).
pub fn resume_tensors(
    agent: &dyn ContinuousAgent,
    keys: &[String],
    buffers: &[ReplayBuffer],
) -> Result<Vec<(String, candle_core::Tensor)>> {
    let mut out = agent.weights()?;
    out.extend(agent.optimizer_state()?);
    for (key, buffer) in keys.iter().zip(buffers) {
        out.extend(buffer.named_tensors(key)?);
    }
    Ok(out)
}

/// Restores what [`resume_tensors`] saved; the error says what did not
/// fit. The buffers are checked into copies first, so a checkpoint whose
/// replay does not fit leaves them unchanged.
pub fn load_resume_tensors(
    agent: &mut dyn ContinuousAgent,
    keys: &[String],
    buffers: &mut [ReplayBuffer],
    map: &crate::checkpoint::TensorMap,
) -> std::result::Result<(), LoadError> {
    let mut loaded = Vec::with_capacity(buffers.len());
    for (key, buffer) in keys.iter().zip(buffers.iter()) {
        let mut copy = buffer.clone();
        copy.load_named(map, key)?;
        loaded.push(copy);
    }
    agent.load_weights(map)?;
    agent.load_optimizer_state(map)?;
    for (buffer, copy) in buffers.iter_mut().zip(loaded) {
        *buffer = copy;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agent::ContinuousAlgo;
    use crate::run_folder::to_json;

    #[test]
    fn a_run_without_a_node_has_no_node_section_and_a_nodes_round_trips() {
        let config = ContinuousTrainConfig::fetch("fetch-push", ContinuousAlgo::Pqm, 1, 1);
        let progress = Progress::new(4);
        let offline = to_json(&ResumeMeta::<()>::new(
            config.clone(),
            progress.clone(),
            None,
        ));
        let offline = offline.unwrap();
        assert!(offline.starts_with("{\"format\":1,") && !offline.contains("\"node\""));
        let path = Path::new("RUN/model/resume.safetensors");
        let back = ResumeMeta::<u32>::parse(path, &offline).unwrap();
        assert_eq!(
            (back.node, back.progress().rng),
            (None, progress.rng.clone())
        );
        let online = to_json(&ResumeMeta::new(config, progress, Some(7u32))).unwrap();
        assert_eq!(
            ResumeMeta::<u32>::parse(path, &online).unwrap().node,
            Some(7)
        );
        let other = offline.replacen("\"format\":1,", "\"format\":9,", 1);
        let err = ResumeMeta::<()>::parse(path, &other)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("format 9 (this build reads 1)") && err.contains("RUN/model"),
            "{err}"
        );
    }
}

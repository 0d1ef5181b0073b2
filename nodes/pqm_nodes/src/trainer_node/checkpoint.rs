//! trainer_node's checkpoint in its run folder: the resume file (the
//! learner's tensors and replay; in its metadata the counters, sequence
//! book, RNG, the stream's place in its cycle and the epoch's tests), the
//! weights served and the manifest, each written atomically and the last
//! resume file kept as the previous one ([`RunFolder::write_resume`]).

use super::curve::EpochTests;
use super::Trainer;
use crate::trainer_node::transitions::SeqBook;
use anyhow::Result;
use candle_core::Device;
use pqm_core::checkpoint::{CheckpointError, LoadError, TensorMap};
use pqm_core::continuous::trainer::{load_resume_tensors, resume_tensors};
use pqm_core::continuous::ContinuousTrainConfig;
use pqm_core::run_folder::{replay_key, to_json, Manifest, RunConfig, Written};
use pqm_core::train::stream::Stream;
use pqm_core::Agent;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Serialize, Deserialize)]
struct Meta {
    format: u32,
    config: ContinuousTrainConfig,
    episodes: u64,
    opt_steps: u64,
    /// The curve's counts: environment steps of the training episodes
    /// received and the run's wall time (absent before the curve).
    #[serde(default)]
    env_steps: u64,
    #[serde(default)]
    wall_s: f64,
    version: u64,
    seq: SeqBook,
    rng: ChaCha8Rng,
    /// The weights version held (`hold_success`), once training stopped.
    #[serde(default)]
    held: Option<u64>,
    /// Where the stream stands in its cycles, and the turns taken of the
    /// cycle being trained (absent before checkpoints kept them).
    #[serde(default)]
    stream: Stream,
    #[serde(default)]
    cycle_step: usize,
    /// The current epoch's test episodes.
    #[serde(default)]
    tests: EpochTests,
}

/// The resume file's metadata key.
const META_KEY: &str = "pqm.trainer_node";

/// The key under which a checkpoint holds a lane's replay: `key`, or the
/// old spelling `legacy` in a checkpoint written before the one spelling.
pub(super) fn saved_key(key: String, legacy: String, map: &TensorMap) -> String {
    let saved = |key: &str| map.contains_key(&format!("{key}.cursor"));
    if !saved(&key) && saved(&legacy) {
        legacy
    } else {
        key
    }
}

/// The replay key of lane `k` (of the simulators' `env`) that trainers
/// before the one spelling wrote: `replay`, then `replay@<env>`.
pub(super) fn legacy_replay_key(k: usize, env: &str) -> String {
    if k == 0 {
        replay_key(None)
    } else {
        format!("replay@{env}")
    }
}

impl Trainer {
    /// Writes the run folder: the resume file (the last one kept as the
    /// previous), the weights served and the manifest.
    pub(super) fn save(&self) -> Result<()> {
        let progress = self.learner.progress();
        let meta = Meta {
            format: 1,
            config: self.config.clone(),
            episodes: self.episodes,
            opt_steps: progress.opt_steps,
            env_steps: progress.env_steps,
            wall_s: progress.wall_s,
            version: self.version,
            seq: self.seq.clone(),
            rng: progress.rng,
            held: self.score.held(),
            stream: self.stream,
            cycle_step: self.learner.cycle_step(),
            tests: self.tests.clone(),
        };
        let agent = self.learner.agent();
        let tensors = resume_tensors(agent, &self.replay_keys(), self.learner.buffers())?;
        self.folder
            .write_resume(&tensors, META_KEY, to_json(&meta)?)?;
        self.folder.write_weights(&agent.weights()?)?;
        let written = Written::TrainerNode {
            episodes: self.episodes,
            opt_steps: progress.opt_steps,
            weights_version: self.version,
        };
        self.folder.write_manifest(
            &Manifest::new(RunConfig::Fetch(self.config.clone()), written),
            "trainer_node checkpoint: weights.safetensors (served), resume.safetensors (what a restart continues from)",
        )?;
        Ok(())
    }

    /// Each lane's replay key, in lane order: `replay` for a trainer of
    /// one lane, else `replay@<task>`.
    pub(super) fn replay_keys(&self) -> Vec<String> {
        if let [_] = &self.lanes[..] {
            return vec![replay_key(None)];
        }
        self.lanes
            .iter()
            .map(|t| replay_key(Some(&t.goal.name)))
            .collect()
    }

    /// Restores the last checkpoint of the run folder, or the one before
    /// it when the last is refused (truncated, corrupt, another network);
    /// `Ok(None)` when there is none; the error names both files when
    /// neither loads.
    pub(super) fn resume(&mut self) -> Result<Option<PathBuf>> {
        let folder = self.folder.clone();
        let restored = folder.resume_with(META_KEY, &Device::Cpu, |path, map, json| {
            self.load(path, &map, json)
        })?;
        if restored.is_some() && folder.curve_path().exists() {
            self.learner
                .restore_records(pqm_core::curve::read_csv(&folder.curve_path())?);
        }
        Ok(restored.map(|(path, ())| path))
    }

    /// Restores a checkpoint's tensors and metadata; nothing is changed
    /// unless the whole file checks out.
    fn load(&mut self, path: &Path, map: &TensorMap, json: &str) -> pqm_core::Result<()> {
        let corrupt = |reason: String| CheckpointError::Corrupt {
            path: path.to_path_buf(),
            reason,
        };
        let meta: Meta = serde_json::from_str(json)
            .map_err(|e| corrupt(format!("`{META_KEY}` metadata: {e}")))?;
        let (got, want) = (&meta.config, &self.config);
        if got.pqm != want.pqm
            || got.env != want.env
            || got.extra_tasks != want.extra_tasks
            || got.tasks != want.tasks
        {
            let reason = format!(
                "it is for {} (further tasks {:?}) with {:?}, the parameters say {} (tasks {:?}) with {:?}",
                got.env, got.extra_tasks, got.pqm.hidden, want.env, want.extra_tasks, want.pqm.hidden
            );
            return Err(CheckpointError::mismatch(path, LoadError::Unfit(reason)).into());
        }
        let keys: Vec<String> = self
            .replay_keys()
            .into_iter()
            .zip(&self.lanes)
            .enumerate()
            .map(|(k, (key, t))| saved_key(key, legacy_replay_key(k, &t.env), map))
            .collect();
        let (agent, buffers) = self.learner.agent_and_buffers_mut();
        load_resume_tensors(agent, &keys, buffers, map)
            .map_err(|e| CheckpointError::mismatch(path, e))?;
        let mut progress = self.learner.progress();
        progress.opt_steps = meta.opt_steps;
        progress.env_steps = meta.env_steps;
        progress.wall_s = meta.wall_s;
        progress.rng = meta.rng;
        self.learner.restore(progress);
        self.learner.restore_cycle_step(meta.cycle_step);
        self.stream = meta.stream;
        self.tests = meta.tests;
        self.episodes = meta.episodes;
        self.version = meta.version;
        self.seq = meta.seq;
        if let Some(v) = meta.held {
            self.score.restore_hold(v);
        }
        Ok(())
    }
}

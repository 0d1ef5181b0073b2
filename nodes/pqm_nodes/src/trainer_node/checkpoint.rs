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
use pqm_core::continuous::resume::{load_resume_tensors, resume_tensors, ResumeMeta, RESUME_KEY};
use pqm_core::continuous::ContinuousTrainConfig;
use pqm_core::run_folder::{replay_key, to_json, Manifest, RunConfig, Written};
use pqm_core::train::stream::Stream;
use pqm_core::train::Progress;
use pqm_core::Agent;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// What trainer_node keeps in its checkpoint beside the learner's
/// progress: the node section of the one resume metadata
/// ([`ResumeMeta`]).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(super) struct NodeState {
    /// Training episodes received.
    episodes: u64,
    /// The last weights version published.
    version: u64,
    seq: SeqBook,
    /// The weights version held (`hold_success`), once training stopped.
    held: Option<u64>,
    /// Where the stream stands in its cycles, and the turns taken of the
    /// cycle being trained.
    stream: Stream,
    cycle_step: usize,
    /// The current epoch's test episodes.
    tests: EpochTests,
}

/// trainer_node's resume metadata before the one format, under
/// [`LEGACY_KEY`]: still read.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(super) struct LegacyMeta {
    format: u32,
    config: ContinuousTrainConfig,
    episodes: u64,
    opt_steps: u64,
    #[serde(default)]
    env_steps: u64,
    #[serde(default)]
    wall_s: f64,
    version: u64,
    seq: SeqBook,
    rng: ChaCha8Rng,
    #[serde(default)]
    held: Option<u64>,
    #[serde(default)]
    stream: Stream,
    #[serde(default)]
    cycle_step: usize,
    #[serde(default)]
    tests: EpochTests,
}

/// The key of trainer_node's resume metadata before the one format.
pub(super) const LEGACY_KEY: &str = "pqm.trainer_node";

impl LegacyMeta {
    /// The one format's metadata of this checkpoint: the progress the
    /// legacy file kept (counts, wall time, the training stream's RNG) on
    /// `fresh`'s (the trainer as built).
    fn into_current(self, fresh: Progress) -> ResumeMeta<NodeState> {
        let progress = Progress {
            opt_steps: self.opt_steps,
            env_steps: self.env_steps,
            wall_s: self.wall_s,
            rng: self.rng,
            ..fresh
        };
        let node = NodeState {
            episodes: self.episodes,
            version: self.version,
            seq: self.seq,
            held: self.held,
            stream: self.stream,
            cycle_step: self.cycle_step,
            tests: self.tests,
        };
        ResumeMeta::new(self.config, progress, Some(node))
    }
}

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
        // The epoch records stay in curve.csv, read back on resume: an
        // epoch without test episodes scores NaN, which JSON cannot hold.
        let progress = Progress {
            records: Vec::new(),
            ..self.learner.progress()
        };
        let (opt_steps, node) = (progress.opt_steps, self.node_state());
        let meta = ResumeMeta::new(self.config.clone(), progress, Some(node));
        let agent = self.learner.agent();
        let tensors = resume_tensors(agent, &self.replay_keys(), self.learner.buffers())?;
        self.folder
            .write_resume(&tensors, RESUME_KEY, to_json(&meta)?)?;
        self.folder.write_weights(&agent.weights()?)?;
        let written = Written::TrainerNode {
            episodes: self.episodes,
            opt_steps,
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

    /// What [`Self::save`] keeps of the node beside the learner.
    fn node_state(&self) -> NodeState {
        NodeState {
            episodes: self.episodes,
            version: self.version,
            seq: self.seq.clone(),
            held: self.score.held(),
            stream: self.stream,
            cycle_step: self.learner.cycle_step(),
            tests: self.tests.clone(),
        }
    }

    /// Restores the last checkpoint of the run folder, or the one before
    /// it when the last is refused (truncated, corrupt, another network);
    /// `Ok(None)` when there is none; the error names both files when
    /// neither loads. The curve so far is read from `curve.csv`.
    pub(super) fn resume(&mut self) -> Result<Option<PathBuf>> {
        let folder = self.folder.clone();
        let keys = [RESUME_KEY, LEGACY_KEY];
        let restored = folder.resume_with(&keys, &Device::Cpu, |path, map, key, json| {
            let meta = self.read_meta(path, key, json)?;
            self.load(path, &map, meta)
        })?;
        if restored.is_some() && folder.curve_path().exists() {
            self.learner
                .restore_records(pqm_core::curve::read_csv(&folder.curve_path())?);
        }
        Ok(restored.map(|(path, ())| path))
    }

    /// A checkpoint's metadata in the one format (a legacy one's
    /// converted), with its node section; the error names the file.
    fn read_meta(
        &self,
        path: &Path,
        key: &str,
        json: &str,
    ) -> pqm_core::Result<ResumeMeta<NodeState>> {
        let corrupt = |reason: String| CheckpointError::Corrupt {
            path: path.to_path_buf(),
            reason,
        };
        if key == LEGACY_KEY {
            let legacy: LegacyMeta = serde_json::from_str(json)
                .map_err(|e| corrupt(format!("`{LEGACY_KEY}` metadata: {e}")))?;
            return Ok(legacy.into_current(self.learner.progress()));
        }
        let meta = ResumeMeta::<NodeState>::parse(path, json)?;
        if meta.node.is_none() {
            return Err(corrupt(
                "a `pqm train` run's resume file, not a trainer_node checkpoint: continue it with `pqm train --resume`, or give this trainer a checkpoint_dir of its own".into(),
            )
            .into());
        }
        Ok(meta)
    }

    /// Restores a checkpoint's tensors and metadata; nothing is changed
    /// unless the whole file checks out.
    fn load(
        &mut self,
        path: &Path,
        map: &TensorMap,
        meta: ResumeMeta<NodeState>,
    ) -> pqm_core::Result<()> {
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
        self.learner.restore(meta.progress());
        let node = meta.node.expect("read_meta gives a node section");
        self.learner.restore_cycle_step(node.cycle_step);
        self.stream = node.stream;
        self.tests = node.tests;
        self.episodes = node.episodes;
        self.version = node.version;
        self.seq = node.seq;
        if let Some(v) = node.held {
            self.score.restore_hold(v);
        }
        Ok(())
    }
}

#[cfg(test)]
impl Trainer {
    /// This trainer's checkpoint metadata as trainer_node wrote it before
    /// the one format.
    pub(super) fn legacy_meta(&self) -> LegacyMeta {
        let p = self.learner.progress();
        LegacyMeta {
            format: 1,
            config: self.config.clone(),
            episodes: self.episodes,
            opt_steps: p.opt_steps,
            env_steps: p.env_steps,
            wall_s: p.wall_s,
            version: self.version,
            seq: self.seq.clone(),
            rng: p.rng,
            held: self.score.held(),
            stream: self.stream,
            cycle_step: self.learner.cycle_step(),
            tests: self.tests.clone(),
        }
    }
}

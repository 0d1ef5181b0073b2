//! A run folder: the one place that knows where a run's files lie and
//! what its manifest says. Every run (`pqm train` of bit-flip or Fetch,
//! and trainer_node) writes the same layout:
//!
//! ```text
//! RUN/curve.csv                          one row per epoch
//! RUN/model/config.yaml                  the manifest: who wrote it and how far
//!                                        the run got, the run's configuration
//! RUN/model/weights.safetensors          networks and normalisers (serving,
//!                                        transfer, evaluation)
//! RUN/model/optimizer.safetensors        Adam moments (bit-flip runs)
//! RUN/model/resume.safetensors           everything exact resume needs (Fetch
//!                                        runs, trainer_node)
//! RUN/model/resume.previous.safetensors  the resume file before it: the
//!                                        fallback when the last is refused
//! RUN/model/resume.next.safetensors      a resume file being put in place
//!                                        (left only by a kill; never read)
//! ```
//!
//! Older folders still read: bit-flip manifests of format 1 and the bare
//! Fetch configurations that `pqm train` and trainer_node wrote before
//! format 2; anything else is refused with the file and what is wrong.

use crate::checkpoint::{
    load_tensors, load_tensors_with_metadata, save_tensors_with_metadata, write_atomic,
    CheckpointError, TensorMap,
};
use crate::config::TrainConfig;
use crate::continuous::ContinuousTrainConfig;
use crate::{CoreError, Result};
use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The manifest format this build writes.
pub const MANIFEST_FORMAT: u32 = 2;

/// A run folder's paths, and reading and writing its files.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunFolder {
    root: PathBuf,
}

/// Which run a manifest describes: the learner family and its configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "family", content = "config", rename_all = "snake_case")]
pub enum RunConfig {
    /// A bit-flip run (discrete actions).
    Bitflip(TrainConfig),
    /// A Fetch run (continuous actions), of `pqm train` or trainer_node.
    Fetch(ContinuousTrainConfig),
}

/// Who wrote a run folder, and how far the run had got.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "program", rename_all = "snake_case")]
pub enum Written {
    /// `pqm train`: epochs of local episodes.
    Train {
        epoch: usize,
        env_steps: u64,
        opt_steps: u64,
        #[serde(default)]
        dropped_episodes: u64,
    },
    /// trainer_node: episodes received from simulators.
    TrainerNode {
        episodes: u64,
        opt_steps: u64,
        weights_version: u64,
    },
}

/// What `RUN/model/config.yaml` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// [`MANIFEST_FORMAT`] when written by this build.
    pub format: u32,
    /// Who wrote the folder and how far the run got; `None` for a folder
    /// of a format that did not record it (a bare Fetch configuration).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub written_by: Option<Written>,
    #[serde(flatten)]
    pub run: RunConfig,
}

/// Why a run folder's manifest or resume file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum RunFolderError {
    #[error("{path} does not exist: not a run folder written by `pqm train` or trainer_node (it holds model/config.yaml and model/weights.safetensors)")]
    NoManifest { path: PathBuf },
    #[error("cannot read {path}: {source}")]
    Unreadable {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path} is not a run manifest: {reason}")]
    NotAManifest { path: PathBuf, reason: String },
    #[error("{path} has manifest format {found}; this build reads formats 1 and {MANIFEST_FORMAT} and the bare Fetch configuration written before them")]
    Format { path: PathBuf, found: u64 },
    #[error("{path} describes a {found} run; {wanted} run is needed here")]
    Family {
        path: PathBuf,
        found: &'static str,
        wanted: &'static str,
    },
    #[error("no usable resume file in {}: {}", dir.display(), refused_text(refused))]
    NoUsableResume {
        dir: PathBuf,
        refused: Vec<(PathBuf, Box<CoreError>)>,
    },
}

fn refused_text(refused: &[(PathBuf, Box<CoreError>)]) -> String {
    refused
        .iter()
        .map(|(path, e)| format!("{} refused: {e}", path.display()))
        .collect::<Vec<_>>()
        .join("; ")
}

/// The bit-flip manifest before format 2.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ManifestV1 {
    #[allow(dead_code)]
    format: u32,
    config: TrainConfig,
    epoch: usize,
    env_steps: u64,
    opt_steps: u64,
}

impl RunConfig {
    /// The environment the run trains on (`bitflip`, `fetch-push`, ...).
    pub fn env(&self) -> &str {
        match self {
            RunConfig::Bitflip(c) => &c.env.name,
            RunConfig::Fetch(c) => &c.env,
        }
    }

    /// The configuration as a new run's start: what the run did (its
    /// transfer, its resumed learning-rate steps) is not carried over.
    pub fn for_new_run(mut self) -> Self {
        match &mut self {
            RunConfig::Bitflip(c) => c.transfer_from = None,
            RunConfig::Fetch(c) => {
                c.transferred_from = None;
                c.transferred_aimers.clear();
                c.lr_steps.clear();
                c.frozen_metric = false;
            }
        }
        self
    }

    /// The family's name, as errors and the manifest say it.
    pub fn family(&self) -> &'static str {
        match self {
            RunConfig::Bitflip(_) => "bit-flip",
            RunConfig::Fetch(_) => "Fetch",
        }
    }
}

impl Manifest {
    /// A manifest of this build's format.
    pub fn new(run: RunConfig, written_by: Written) -> Self {
        Self {
            format: MANIFEST_FORMAT,
            written_by: Some(written_by),
            run,
        }
    }

    /// Epochs completed, where the writer counts them.
    pub fn epoch(&self) -> Option<usize> {
        match self.written_by {
            Some(Written::Train { epoch, .. }) => Some(epoch),
            _ => None,
        }
    }
}

impl RunFolder {
    /// The run folder at `root`.
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self { root: root.into() }
    }

    /// The folder itself.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `RUN/curve.csv`: one row per epoch.
    pub fn curve_path(&self) -> PathBuf {
        self.root.join("curve.csv")
    }

    /// `RUN/model`: the checkpoint's files.
    pub fn model_dir(&self) -> PathBuf {
        self.root.join("model")
    }

    /// `RUN/model/config.yaml`.
    pub fn manifest_path(&self) -> PathBuf {
        self.model_dir().join("config.yaml")
    }

    /// `RUN/model/weights.safetensors`.
    pub fn weights_path(&self) -> PathBuf {
        self.model_dir().join("weights.safetensors")
    }

    /// `RUN/model/optimizer.safetensors`.
    pub fn optimizer_path(&self) -> PathBuf {
        self.model_dir().join("optimizer.safetensors")
    }

    /// `RUN/model/resume.safetensors`.
    pub fn resume_path(&self) -> PathBuf {
        self.model_dir().join("resume.safetensors")
    }

    /// `RUN/model/resume.previous.safetensors`.
    pub fn previous_resume_path(&self) -> PathBuf {
        self.model_dir().join("resume.previous.safetensors")
    }

    /// `RUN/model/resume.next.safetensors`: where [`Self::write_resume`]
    /// writes a new resume file whole before renaming it the last one.
    fn next_resume_path(&self) -> PathBuf {
        self.model_dir().join("resume.next.safetensors")
    }

    /// Whether the folder holds a resume file (the last or the previous).
    pub fn has_resume(&self) -> bool {
        self.resume_path().exists() || self.previous_resume_path().exists()
    }

    /// Reads the manifest, of this format or an older one.
    pub fn read_manifest(&self) -> std::result::Result<Manifest, RunFolderError> {
        read_manifest_file(&self.manifest_path())
    }

    /// The configuration of a bit-flip run folder.
    pub fn read_bitflip(&self) -> std::result::Result<(Manifest, TrainConfig), RunFolderError> {
        let manifest = self.read_manifest()?;
        match &manifest.run {
            RunConfig::Bitflip(c) => {
                let config = c.clone();
                Ok((manifest, config))
            }
            other => Err(self.wrong_family(other, "a bit-flip")),
        }
    }

    /// The configuration of a Fetch run folder (the sizes serving and
    /// transfer build their networks with).
    pub fn read_fetch(&self) -> std::result::Result<ContinuousTrainConfig, RunFolderError> {
        match self.read_manifest()?.run {
            RunConfig::Fetch(c) => Ok(c),
            other => Err(self.wrong_family(&other, "a Fetch")),
        }
    }

    fn wrong_family(&self, found: &RunConfig, wanted: &'static str) -> RunFolderError {
        RunFolderError::Family {
            path: self.manifest_path(),
            found: found.family(),
            wanted,
        }
    }

    /// Writes the manifest atomically, under a comment line `headline`.
    pub fn write_manifest(&self, manifest: &Manifest, headline: &str) -> Result<()> {
        let yaml =
            serde_norway::to_string(manifest).map_err(|e| CoreError::Config(e.to_string()))?;
        let text = format!("# {headline}\n{yaml}");
        write_atomic(&self.manifest_path(), text.as_bytes())?;
        Ok(())
    }

    /// Writes the weights (networks and normalisers) atomically.
    pub fn write_weights(&self, tensors: &[(String, Tensor)]) -> Result<()> {
        Ok(crate::checkpoint::save_tensors(
            &self.weights_path(),
            tensors,
        )?)
    }

    /// Reads the weights.
    pub fn read_weights(&self, device: &Device) -> Result<TensorMap> {
        Ok(load_tensors(&self.weights_path(), device)?)
    }

    /// Writes the resume file (tensors, and JSON metadata under `key`): the
    /// new one is written whole beside it first (`resume.next.safetensors`),
    /// then the last one is renamed the previous one and the new one the
    /// last, so that at every instant a whole resume file is on disk (the
    /// last one but for the instant between the two renames, when the
    /// previous one is: [`Self::resume_with`] tries both), and the two never
    /// share their bytes (a hard link did: a kill -9 before the new file was
    /// in place left one inode under both names, and damage to one was
    /// damage to both).
    pub fn write_resume(
        &self,
        tensors: &[(String, Tensor)],
        key: &str,
        json: String,
    ) -> Result<()> {
        let (current, previous) = (self.resume_path(), self.previous_resume_path());
        let next = self.next_resume_path();
        save_tensors_with_metadata(&next, tensors, [(key.to_string(), json)].into())?;
        if current.exists() {
            std::fs::rename(&current, &previous)?;
        }
        std::fs::rename(&next, &current)?;
        Ok(())
    }

    /// Restores from the last resume file that `restore` accepts (it gets
    /// the file's path, tensors, and the first of `keys` the file's
    /// metadata has (a current key first, then older spellings) with the
    /// JSON under it, and must change nothing unless it accepts): the last, else the previous one.
    /// `Ok(None)` when the folder has neither; the error names every file
    /// refused and why.
    pub fn resume_with<T>(
        &self,
        keys: &[&str],
        device: &Device,
        mut restore: impl FnMut(&Path, TensorMap, &str, &str) -> Result<T>,
    ) -> std::result::Result<Option<(PathBuf, T)>, RunFolderError> {
        let mut refused = Vec::new();
        for path in [self.resume_path(), self.previous_resume_path()] {
            if !path.exists() {
                continue;
            }
            let attempt = read_resume(&path, keys, device)
                .and_then(|(map, key, json)| restore(&path, map, key, &json));
            match attempt {
                Ok(t) => return Ok(Some((path, t))),
                Err(e) => {
                    tracing::error!(target: "pqm", path = %path.display(), "checkpoint refused: {e}");
                    refused.push((path, Box::new(e)));
                }
            }
        }
        if refused.is_empty() {
            Ok(None)
        } else {
            Err(RunFolderError::NoUsableResume {
                dir: self.model_dir(),
                refused,
            })
        }
    }
}

/// A resume file's tensors, and the first of `keys` its metadata has with
/// the JSON under it.
fn read_resume<'k>(
    path: &Path,
    keys: &[&'k str],
    device: &Device,
) -> Result<(TensorMap, &'k str, String)> {
    let (map, mut metadata) = load_tensors_with_metadata(path, device)?;
    let found = keys
        .iter()
        .find_map(|&key| metadata.remove(key).map(|json| (key, json)));
    let (key, json) = found.ok_or_else(|| CheckpointError::Corrupt {
        path: path.to_path_buf(),
        reason: format!(
            "no `{}` metadata (not this program's resume file)",
            keys.join("` or `")
        ),
    })?;
    Ok((map, key, json))
}

/// Reads a manifest from its file (a run folder's `model/config.yaml`,
/// or a configuration written by hand: a bare configuration of either
/// family is taken too).
pub fn read_manifest_file(path: &Path) -> std::result::Result<Manifest, RunFolderError> {
    let text = std::fs::read_to_string(path).map_err(|source| {
        if source.kind() == std::io::ErrorKind::NotFound {
            RunFolderError::NoManifest {
                path: path.to_path_buf(),
            }
        } else {
            RunFolderError::Unreadable {
                path: path.to_path_buf(),
                source,
            }
        }
    })?;
    parse_manifest(&text, path)
}

/// A manifest from its text: format 2, the bit-flip format 1, or a bare
/// configuration (the Fetch one written before them, or either written by
/// hand).
fn parse_manifest(text: &str, path: &Path) -> std::result::Result<Manifest, RunFolderError> {
    let not_manifest = |reason: String| RunFolderError::NotAManifest {
        path: path.to_path_buf(),
        reason,
    };
    let value: serde_norway::Value =
        serde_norway::from_str(text).map_err(|e| not_manifest(e.to_string()))?;
    let Some(fields) = value.as_mapping() else {
        return Err(not_manifest("not a YAML mapping".into()));
    };
    let format = fields.get("format").map(|f| f.as_u64());
    match format {
        Some(Some(2)) => serde_norway::from_value(value).map_err(|e| not_manifest(e.to_string())),
        Some(Some(1)) => {
            let v1: ManifestV1 =
                serde_norway::from_value(value).map_err(|e| not_manifest(e.to_string()))?;
            Ok(Manifest {
                format: 1,
                written_by: Some(Written::Train {
                    epoch: v1.epoch,
                    env_steps: v1.env_steps,
                    opt_steps: v1.opt_steps,
                    dropped_episodes: 0,
                }),
                run: RunConfig::Bitflip(v1.config),
            })
        }
        Some(Some(found)) => Err(RunFolderError::Format {
            path: path.to_path_buf(),
            found,
        }),
        Some(None) => Err(not_manifest("`format` is not a whole number".into())),
        None if fields.get("env").is_some_and(|e| e.is_mapping()) => {
            let config: TrainConfig = serde_norway::from_value(value).map_err(|e| {
                not_manifest(format!(
                    "neither a manifest nor a bit-flip configuration: {e}"
                ))
            })?;
            Ok(Manifest {
                format: 0,
                written_by: None,
                run: RunConfig::Bitflip(config),
            })
        }
        None if fields.contains_key("env") => {
            let config: ContinuousTrainConfig = serde_norway::from_value(value).map_err(|e| {
                not_manifest(format!("neither a manifest nor a Fetch configuration: {e}"))
            })?;
            Ok(Manifest {
                format: 0,
                written_by: None,
                run: RunConfig::Fetch(config),
            })
        }
        None => Err(not_manifest(
            "no `format` (and no `env` of a Fetch configuration)".into(),
        )),
    }
}

/// The resume-file and checkpoint prefix of a task's replay: `replay` for
/// a run's single task, `replay@<task>` for a task of a run of several
/// (`<task>` its goal space name: `replay@push`).
pub fn replay_key(task: Option<&str>) -> String {
    match task {
        None => "replay".into(),
        Some(t) => format!("replay@{t}"),
    }
}

/// Metadata of a resume file, JSON under its key.
pub fn to_json<T: Serialize>(meta: &T) -> Result<String> {
    serde_json::to_string(meta).map_err(|e| CoreError::Config(e.to_string()))
}

#[cfg(test)]
mod tests;

//! The networks the policy nodes serve, and how weights travel: a
//! safetensors file cut into `WeightsChunk`s, reassembled, checked (size,
//! FNV-1a hash, tensor names and shapes) and swapped in whole, or refused
//! with the previous weights kept.

use crate::runtime::params::{ParamSpec, Params, Range};
use anyhow::{anyhow, Result};
use candle_core::Device;
use pqm_core::checkpoint::{load_tensors, tensors_from_bytes, tensors_to_bytes};
use pqm_core::continuous::inference::PqmInference;
use pqm_core::continuous::pqm::aimer_for;
use pqm_core::continuous::{
    assemble_pqm, ContinuousAgent, ContinuousPqm, ContinuousPqmConfig, ContinuousTrainConfig,
    EnvFacts,
};
use pqm_core::replay::ReplayShape;
use pqm_core::run_folder::RunFolder;
use pqm_core::Agent;
use pqm_core::ContinuousAlgo;
use pqm_envs::fetch::{FetchModel, ACTION_DIM};
use pqm_envs::GoalSpace;
use pqm_msgs::builtin_interfaces::Time;
use pqm_msgs::msg::WeightsChunk;
use pqm_msgs::std_msgs::Header;
use rand::SeedableRng;
use std::path::Path;

/// Bytes per `WeightsChunk` (under RustDDS's comfortable sample size).
pub const CHUNK_BYTES: usize = 60_000;

crate::declare_params! {
    /// The networks' parameters of every node that holds them.
    pub struct NetParams {
        /// Fetch task the networks are for (sets the state size)
        env: String = "fetch-reach", Range::OneOf(&FetchModel::NAMES);
        /// critic and actor hidden layers (fresh networks)
        hidden: Vec<usize> = ContinuousPqmConfig::default().hidden, Range::Int(1, 8192);
        /// aimer hidden layers (fresh networks)
        aimer_hidden: Vec<usize> = ContinuousPqmConfig::default().aimer_hidden, Range::Int(1, 8192);
        /// seed of fresh networks and exploration
        seed: u64 = 1u64, Range::Int(0, i64::MAX);
    }
}

crate::declare_params! {
    /// Where a serving node's first weights come from.
    pub struct ServedWeights {
        /// run folder written by `pqm train` or trainer_node (its
        /// model/weights.safetensors and model/config.yaml); empty: fresh
        /// networks, updated from pqm/weights
        weights: String = "", Range::Any;
    }
}

/// The learner's Fetch preset (the HER baselines' set-up): where the
/// nodes' learning and exploration parameters take their defaults.
pub fn learner_preset() -> ContinuousTrainConfig {
    ContinuousTrainConfig::fetch_defaults()
}

/// What a learner needs to know of the Fetch arm `task` ([`EnvFacts`]),
/// for goals of `space` (`None`: the task's own), episodes of the
/// environment's length.
pub fn fetch_facts(task: FetchModel, space: Option<&GoalSpace>) -> EnvFacts {
    let goal_indices = space.map_or_else(|| task.goal_indices(), GoalSpace::obs_indices);
    EnvFacts {
        shape: ReplayShape {
            state_dim: task.obs_dim(),
            action_dim: ACTION_DIM,
            goal_dim: goal_indices.len(),
            episode_len: pqm_envs::fetch::EPISODE_STEPS,
        },
        goal_indices,
        differences: task.state_differences(),
    }
}

/// Parameters shared by every node that serves the networks.
pub fn model_params() -> Vec<ParamSpec> {
    [NetParams::specs(), ServedWeights::specs()].concat()
}

impl NetParams {
    /// The network configuration these parameters describe (the other
    /// hyper-parameters at their defaults).
    pub fn pqm_config(&self) -> ContinuousPqmConfig {
        ContinuousPqmConfig {
            hidden: self.hidden.clone(),
            aimer_hidden: self.aimer_hidden.clone(),
            ..ContinuousPqmConfig::default()
        }
    }
}

/// The Fetch environments a run trained on: its `env` and those of its
/// `extra_tasks` (a trainer_node run with one aimer per task).
pub fn trained_envs(config: &ContinuousTrainConfig) -> Vec<String> {
    std::iter::once(config.env.clone())
        .chain(
            config
                .extra_tasks
                .iter()
                .map(|t| FetchModel::of_space(t).map_or_else(|_| t.clone(), |k| k.name().into())),
        )
        .collect()
}

/// The goal space of the aimer a node serving `aimer_task` (`None`:
/// `pqm_node`, which needs the actor only) loads of a run: of a run on one
/// arm serving several tasks, that task's (the first for `None`); else the
/// built-in space of that task, or of the environment's.
pub fn served_space(
    config: &ContinuousTrainConfig,
    task: FetchModel,
    aimer_task: Option<&str>,
) -> std::result::Result<GoalSpace, WeightsError> {
    if config.tasks.is_empty() {
        return Ok(aimer_task
            .and_then(GoalSpace::builtin)
            .unwrap_or_else(|| task.goal_space()));
    }
    let names: Vec<&str> = config.tasks.iter().map(|s| s.name.as_str()).collect();
    match aimer_task {
        None => Ok(config.tasks[0].clone()),
        Some(t) => config
            .tasks
            .iter()
            .find(|s| s.name == t)
            .cloned()
            .ok_or_else(|| WeightsError::NotServed {
                task: t.to_string(),
                served: names.join(", "),
            }),
    }
}

/// A served continuous PQM and the version of its weights.
pub struct Model {
    /// Read through [`Model::agent`]: weights change only through this
    /// type, which re-takes `fast` each time.
    agent: ContinuousPqm,
    /// `agent`'s snapshot for the control loop's single-sample inference,
    /// taken again whenever weights are loaded or swapped in.
    fast: PqmInference,
    pub version: u64,
    /// An aimer_node's task: of weights with an aimer per task, its own is
    /// the one loaded (see [`aimer_for`]).
    pub aimer_task: Option<String>,
    /// The goal space of the loaded aimer: its goal coordinates.
    space: GoalSpace,
}

impl Model {
    /// The served networks (read-only: weights change through
    /// [`Model::apply`] and the loaders, which keep the fast snapshot in step).
    pub fn agent(&self) -> &ContinuousPqm {
        &self.agent
    }

    /// The goal space the loaded aimer answers goals of.
    pub fn goal_space(&self) -> &GoalSpace {
        &self.space
    }

    /// From the node's parameters: the `weights` run folder, or fresh
    /// networks; for an aimer_node, its task and the `task_file` that may
    /// define it.
    ///
    /// An aimer_node's task may be one the run has no aimer for (a task of
    /// `task_file`, learned online by a trainer_node `new_task`): it then
    /// starts with the run's metric and actor and a fresh aimer, at version
    /// 0, so the trainer's first weights replace it.
    pub fn from_params(p: &Params, aimer: Option<(&str, &str)>) -> Result<Self> {
        let aimer_task = aimer.map(|(task, _)| task);
        let net = NetParams::read(p);
        let weights = ServedWeights::read(p).weights;
        let task = FetchModel::parse(&net.env)?;
        let own_space = || -> Result<GoalSpace> {
            match aimer {
                Some((t, task_file)) => Ok(crate::serving::task_file::resolve_spaces(
                    &[t.to_string()],
                    task_file,
                    task.obs_dim() > 10,
                )?
                .remove(0)),
                None => Ok(task.goal_space()),
            }
        };
        let mut model = if weights.is_empty() {
            Self::fresh_on(task, own_space()?, net.pqm_config(), net.seed)?
        } else {
            let run = Path::new(&weights);
            let config = pqm_core::continuous::trainer::read_run_config(run)
                .map_err(|e| anyhow!("weights: {e}"))?;
            let new = aimer_task
                .filter(|t| !config.tasks.is_empty() && !config.tasks.iter().any(|s| s.name == *t));
            match new {
                Some(_) => Self::with_new_aimer(run, &config, task, own_space()?)?,
                None => Self::load(run, task, aimer_task)?,
            }
        };
        model.aimer_task = aimer_task.map(str::to_string);
        Ok(model)
    }

    /// The metric and actor of the one-arm run `run` with a fresh aimer of
    /// `space` (a task the run has none for), at version 0.
    fn with_new_aimer(
        run: &Path,
        config: &ContinuousTrainConfig,
        task: FetchModel,
        space: GoalSpace,
    ) -> Result<Self> {
        if config.env != task.name() {
            anyhow::bail!(
                "weights: {} is an arm of {}, this node runs {}",
                run.display(),
                config.env,
                task.name()
            );
        }
        let mut model = Self::fresh_on(task, space, config.pqm.clone(), config.seed)?;
        let path = RunFolder::new(run).weights_path();
        let map = load_tensors(&path, &Device::Cpu)?;
        model
            .agent
            .load_shared(&map)
            .map_err(|e| anyhow!("weights: {}: {e}", path.display()))?;
        model.fast = model.agent.inference();
        tracing::info!(target: "pqm", run = %run.display(), task = %model.space.name, "a new task: the run's metric and actor, a fresh aimer (awaiting the trainer's weights)");
        Ok(model)
    }

    /// Fresh networks for `task`.
    pub fn fresh(task: FetchModel, config: ContinuousPqmConfig, seed: u64) -> Result<Self> {
        Self::fresh_on(task, task.goal_space(), config, seed)
    }

    /// Fresh networks for the arm of `task` with an aimer of `space`.
    pub fn fresh_on(
        task: FetchModel,
        space: GoalSpace,
        config: ContinuousPqmConfig,
        seed: u64,
    ) -> Result<Self> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let run = ContinuousTrainConfig {
            pqm: config,
            ..ContinuousTrainConfig::fetch(task.name(), ContinuousAlgo::Pqm, seed, 0)
        };
        let facts = fetch_facts(task, Some(&space));
        let agent = assemble_pqm(&run, &facts, &mut rng, &Device::Cpu)?;
        Ok(Self {
            fast: agent.inference(),
            agent,
            version: 0,
            aimer_task: None,
            space,
        })
    }

    /// A run folder's networks (its manifest gives their sizes), with
    /// `aimer_task`'s aimer when the run trained one per task.
    pub fn load(run: &Path, task: FetchModel, aimer_task: Option<&str>) -> Result<Self> {
        let config = pqm_core::continuous::trainer::read_run_config(run)
            .map_err(|e| anyhow!("weights: {e}"))?;
        let trained = trained_envs(&config);
        if !trained.iter().any(|e| e == task.name()) {
            anyhow::bail!(
                "weights: {} was trained on {}, this node runs {}",
                run.display(),
                trained.join(", "),
                task.name()
            );
        }
        let space = served_space(&config, task, aimer_task)
            .map_err(|e| anyhow!("weights: {}: {e}", run.display()))?;
        let mut model = Self::fresh_on(task, space, config.pqm.clone(), config.seed)?;
        let path = RunFolder::new(run).weights_path();
        let mut map = load_tensors(&path, &Device::Cpu)?;
        if let Some(t) = aimer_task {
            map = aimer_for(&map, t).map_err(|e| anyhow!("weights: {}: {e}", path.display()))?;
        }
        model
            .agent
            .load_weights(&map)
            .map_err(|e| anyhow!("weights: {}: {e}", run.display()))?;
        model.fast = model.agent.inference();
        model.version = 1;
        Ok(model)
    }

    /// Swaps in a weights file received as bytes, if it is newer and fits;
    /// otherwise the current weights stay and the error says why.
    pub fn apply(&mut self, version: u64, bytes: &[u8]) -> Result<(), WeightsError> {
        if version <= self.version {
            return Err(WeightsError::NotNewer {
                version,
                in_use: self.version,
            });
        }
        let mut map = tensors_from_bytes(bytes, &Device::Cpu)
            .map_err(|source| WeightsError::Corrupt { version, source })?;
        if let Some(t) = &self.aimer_task {
            map = aimer_for(&map, t).map_err(|source| WeightsError::Unfit { version, source })?;
        }
        for (name, t) in &map {
            let finite = t
                .to_dtype(candle_core::DType::F64)
                .and_then(|t| t.flatten_all())
                .and_then(|t| t.to_vec1::<f64>())
                .map(|v| v.iter().all(|x| x.is_finite()));
            if !matches!(finite, Ok(true)) {
                return Err(WeightsError::NotFinite {
                    version,
                    tensor: name.clone(),
                });
            }
        }
        self.agent
            .load_weights(&map)
            .map_err(|source| WeightsError::Unfit { version, source })?;
        self.fast = self.agent.inference();
        self.version = version;
        Ok(())
    }

    /// The served networks for one control step (plain arrays: see
    /// [`PqmInference`]).
    pub fn fast(&self) -> &PqmInference {
        &self.fast
    }
}

/// FNV-1a, 64 bits: the integrity check of a reassembled weights file.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// Cuts a weights file into chunks for `pqm/weights`.
pub fn to_chunks(version: u64, part: &str, bytes: &[u8]) -> Vec<WeightsChunk> {
    let count = bytes.len().div_ceil(CHUNK_BYTES).max(1) as u32;
    let hash = fnv1a(bytes);
    (0..count)
        .map(|i| {
            let lo = i as usize * CHUNK_BYTES;
            let hi = (lo + CHUNK_BYTES).min(bytes.len());
            WeightsChunk {
                header: Header::new(Time::now(), ""),
                version,
                part: part.to_string(),
                index: i,
                count,
                total_bytes: bytes.len() as u64,
                hash,
                data: bytes[lo..hi].to_vec(),
            }
        })
        .collect()
}

/// The agent's networks as one weights file.
pub fn weights_bytes(agent: &dyn ContinuousAgent) -> Result<Vec<u8>> {
    tensors_to_bytes(&agent.weights()?).map_err(|e| anyhow!("cannot serialise weights: {e}"))
}

/// Weights refused by a serving node (the weights in use stay).
#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    #[error("the run serves {served}, not `{task}`")]
    NotServed { task: String, served: String },
    #[error("weights version {version} is not newer than the one in use ({in_use})")]
    NotNewer { version: u64, in_use: u64 },
    #[error("weights version {version} is corrupt: {source}")]
    Corrupt {
        version: u64,
        source: pqm_core::checkpoint::LoadError,
    },
    #[error("weights version {version} does not fit: {source}")]
    Unfit {
        version: u64,
        source: pqm_core::checkpoint::LoadError,
    },
    #[error("weights version {version}: tensor `{tensor}` holds non-finite values")]
    NotFinite { version: u64, tensor: String },
    #[error("weights chunk {index}/{count} of version {version} is malformed")]
    MalformedChunk {
        index: u32,
        count: u32,
        version: u64,
    },
    #[error(
        "weights chunk of version {version} is older than version {assembling} being assembled"
    )]
    OlderChunk { version: u64, assembling: u64 },
    #[error("weights version {version}: reassembled {bytes} bytes with hash {hash:016x}, expected {want_bytes} bytes with hash {want_hash:016x}")]
    Reassembly {
        version: u64,
        bytes: usize,
        hash: u64,
        want_bytes: u64,
        want_hash: u64,
    },
}

/// Reassembles chunks of one version at a time; a newer version's first
/// chunk discards an incomplete older one.
#[derive(Debug, Default)]
pub struct Assembler {
    version: u64,
    count: u32,
    total: u64,
    hash: u64,
    chunks: Vec<Option<Vec<u8>>>,
}

impl Assembler {
    /// Adds a chunk; returns the whole file once every chunk of its version
    /// arrived and the size and hash check out. Errors name what is wrong
    /// (the chunk is dropped).
    pub fn push(&mut self, c: WeightsChunk) -> Result<Option<(u64, Vec<u8>)>, WeightsError> {
        if c.count == 0 || c.index >= c.count || c.count > 100_000 {
            return Err(WeightsError::MalformedChunk {
                index: c.index,
                count: c.count,
                version: c.version,
            });
        }
        if c.version != self.version || c.count != self.count || c.hash != self.hash {
            if c.version < self.version {
                return Err(WeightsError::OlderChunk {
                    version: c.version,
                    assembling: self.version,
                });
            }
            *self = Self {
                version: c.version,
                count: c.count,
                total: c.total_bytes,
                hash: c.hash,
                chunks: vec![None; c.count as usize],
            };
        }
        self.chunks[c.index as usize] = Some(c.data);
        if self.chunks.iter().any(Option::is_none) {
            return Ok(None);
        }
        let bytes: Vec<u8> = self
            .chunks
            .iter_mut()
            .flat_map(|c| c.take().unwrap_or_default())
            .collect();
        let version = self.version;
        self.chunks = vec![None; self.count as usize];
        if bytes.len() as u64 != self.total || fnv1a(&bytes) != self.hash {
            return Err(WeightsError::Reassembly {
                version,
                bytes: bytes.len(),
                hash: fnv1a(&bytes),
                want_bytes: self.total,
                want_hash: self.hash,
            });
        }
        Ok(Some((version, bytes)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny(seed: u64) -> Model {
        let config = ContinuousPqmConfig {
            hidden: vec![8],
            aimer_hidden: vec![8],
            ..Default::default()
        };
        Model::fresh(FetchModel::Reach, config, seed).unwrap()
    }

    #[test]
    fn weights_travel_in_chunks_and_swap_whole() {
        let source = tiny(1);
        let mut served = tiny(2);
        let bytes = weights_bytes(&source.agent).unwrap();
        let mut chunks = to_chunks(3, "metric", &bytes);
        chunks.reverse(); // arrival order does not matter
        let mut asm = Assembler::default();
        let mut done = None;
        for c in chunks {
            if let Some(x) = asm.push(c).unwrap() {
                done = Some(x);
            }
        }
        let (version, file) = done.expect("complete");
        served.apply(version, &file).unwrap();
        let s = [0.1f32; 10];
        assert_eq!(
            served.agent.act_toward(&s, &s).unwrap(),
            source.agent.act_toward(&s, &s).unwrap()
        );
        // The control loop's snapshot was swapped with them.
        assert_eq!(
            served.fast().act_toward(&s, &s),
            source.fast().act_toward(&s, &s)
        );
        assert_eq!(served.version, 3);
        // Older or equal versions are refused.
        let err = served.apply(2, &file).unwrap_err();
        assert!(
            matches!(
                err,
                WeightsError::NotNewer {
                    version: 2,
                    in_use: 3
                }
            ),
            "{err}"
        );
    }

    #[test]
    fn corrupt_and_mismatched_weights_are_refused_and_the_old_ones_kept() {
        let mut served = tiny(2);
        let s = [0.1f32; 10];
        let before = served.agent.act_toward(&s, &s).unwrap();
        let err = served
            .apply(5, b"not a safetensors file")
            .unwrap_err()
            .to_string();
        assert!(err.contains("corrupt"), "{err}");
        let big = Model::fresh(
            FetchModel::Reach,
            ContinuousPqmConfig {
                hidden: vec![16],
                aimer_hidden: vec![8],
                ..Default::default()
            },
            1,
        )
        .unwrap();
        let err = served
            .apply(6, &weights_bytes(&big.agent).unwrap())
            .unwrap_err()
            .to_string();
        assert!(err.contains("does not fit"), "{err}");
        assert_eq!(served.agent.act_toward(&s, &s).unwrap(), before);
        assert_eq!(
            served.fast(),
            &served.agent.inference(),
            "the snapshot is the agent's"
        );
        assert_eq!(served.version, 0);
        // A chunk with flipped bytes fails the hash.
        let bytes = weights_bytes(&tiny(1).agent).unwrap();
        let mut chunks = to_chunks(7, "metric", &bytes);
        chunks[0].data[10] ^= 0xff;
        let mut asm = Assembler::default();
        let results: Vec<_> = chunks.into_iter().map(|c| asm.push(c)).collect();
        let err = results.last().unwrap().as_ref().unwrap_err().to_string();
        assert!(err.contains("hash"), "{err}");
    }
}

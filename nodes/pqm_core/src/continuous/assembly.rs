//! The one place a continuous-control learner is put together: from a
//! run's configuration ([`ContinuousTrainConfig`]) and what the
//! environment tells of itself ([`EnvFacts`]). `pqm train`, evaluation,
//! the serving nodes and trainer_node all build theirs here, so a learner
//! built for serving or online training is the very one the offline
//! trainer saved (same networks, same order of draws from the seed).

use super::{ContinuousAgent, ContinuousPqm, ContinuousTrainConfig, Ddpg};
use crate::agent::{ContinuousAlgo, GoalTest};
use crate::replay::ReplayShape;
use crate::{CoreError, Result};
use candle_core::Device;
use pqm_envs::{ActionSpace, GoalEnv, StateDifference};
use rand_chacha::ChaCha8Rng;

/// What a learner needs to know of the environment whose episodes it
/// learns from.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvFacts {
    /// States, actions, the environment's own goals and the episode length.
    pub shape: ReplayShape,
    /// The state coordinates the environment's own task constrains.
    pub goal_indices: Vec<usize>,
    /// The state's difference blocks ([`GoalEnv::state_differences`]),
    /// which a PQM's targets must keep.
    pub differences: Vec<StateDifference>,
}

impl EnvFacts {
    /// The facts of `env` (`name` for the error when its actions are
    /// discrete: continuous learners only).
    pub fn of_env(env: &dyn GoalEnv, name: &str) -> Result<Self> {
        let ActionSpace::Continuous(action_dim) = env.action_space() else {
            return Err(CoreError::Config(format!(
                "`{name}` has discrete actions: use the bit-flip learners"
            )));
        };
        let goal_indices = env.task().indices.clone();
        Ok(Self {
            shape: ReplayShape {
                state_dim: env.state_dim(),
                action_dim,
                goal_dim: goal_indices.len(),
                episode_len: env.episode_len(),
            },
            goal_indices,
            differences: env.state_differences(),
        })
    }

    /// The episodes' shape for goals of `goal_dim` coordinates (one replay
    /// lane's).
    pub fn shape_for(&self, goal_dim: usize) -> ReplayShape {
        ReplayShape {
            goal_dim,
            ..self.shape
        }
    }
}

/// The learner `config` names (DDPG + HER, or a PQM as
/// [`assemble_pqm`] builds it), drawing its initial weights from `rng`.
pub fn assemble(
    config: &ContinuousTrainConfig,
    facts: &EnvFacts,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> Result<Box<dyn ContinuousAgent>> {
    Ok(match config.algo {
        ContinuousAlgo::Pqm => Box::new(assemble_pqm(config, facts, rng, device)?),
        ContinuousAlgo::Ddpg => Box::new(Ddpg::new(
            facts.shape.state_dim,
            facts.shape.action_dim,
            GoalTest {
                indices: facts.goal_indices.clone(),
                tolerance: config.goal_tolerance,
                euclidean: true,
            },
            facts.shape.episode_len,
            config.ddpg.clone(),
            rng,
            device,
        )?),
    })
}

/// The PQM of `config` (whatever its `algo`): one critic and actor, and
/// its aimers in order:
/// - a run on one arm serving several goal spaces (`config.tasks`): one
///   aimer per space, each on its own goal coordinates and normaliser,
///   named as the space;
/// - else the environment's own task (unnamed), then one aimer per
///   `config.extra_tasks` (tasks of other environments of the same state
///   layout and goal coordinates, sharing the first aimer's normaliser).
///
/// With `config.frozen_metric` only the aimers train. The caller names the
/// own task's aimer where the weights must say whose it is
/// ([`ContinuousPqm::name_task`]: trainer_node's, which aimer_nodes of
/// other tasks then refuse).
pub fn assemble_pqm(
    config: &ContinuousTrainConfig,
    facts: &EnvFacts,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> Result<ContinuousPqm> {
    let first_goals = config
        .tasks
        .first()
        .map_or_else(|| facts.goal_indices.clone(), |s| s.obs_indices());
    let mut pqm = ContinuousPqm::new(
        facts.shape.state_dim,
        facts.shape.action_dim,
        first_goals,
        config.pqm.clone(),
        rng,
        device,
    )?
    .with_state_differences(facts.differences.clone());
    if let Some((first, rest)) = config.tasks.split_first() {
        pqm.name_task(&first.name);
        for space in rest {
            pqm.add_aimer_on(&space.name, space.obs_indices(), rng)?;
        }
    }
    for extra in &config.extra_tasks {
        pqm.add_aimer(extra, rng)?;
    }
    if config.frozen_metric {
        ContinuousAgent::freeze_metric(&mut pqm)?;
    }
    Ok(pqm)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agent::Agent;
    use pqm_envs::GoalSpace;
    use rand::SeedableRng;

    fn facts() -> EnvFacts {
        EnvFacts {
            shape: ReplayShape {
                state_dim: 6,
                action_dim: 2,
                goal_dim: 3,
                episode_len: 5,
            },
            goal_indices: vec![3, 4, 5],
            differences: Vec::new(),
        }
    }

    fn small(algo: ContinuousAlgo) -> ContinuousTrainConfig {
        let mut config = ContinuousTrainConfig::fetch("fetch-push", algo, 3, 1);
        config.pqm.hidden = vec![8];
        config.pqm.aimer_hidden = vec![8];
        config.ddpg.hidden = vec![8];
        config
    }

    fn weights(agent: &dyn ContinuousAgent) -> Vec<(String, Vec<f64>)> {
        crate::checkpoint::tensor_values(agent.weights().unwrap()).unwrap()
    }

    #[test]
    fn the_same_seed_assembles_the_same_learner() {
        for algo in [ContinuousAlgo::Pqm, ContinuousAlgo::Ddpg] {
            let config = small(algo);
            let build = || {
                let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
                assemble(&config, &facts(), &mut rng, &Device::Cpu).unwrap()
            };
            assert_eq!(weights(build().as_ref()), weights(build().as_ref()));
        }
    }

    #[test]
    fn goal_spaces_give_one_named_aimer_each_on_their_coordinates() {
        let mut config = small(ContinuousAlgo::Pqm);
        config.tasks = ["reach", "push"]
            .iter()
            .map(|n| GoalSpace::builtin(n).unwrap())
            .collect();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let facts = EnvFacts {
            shape: ReplayShape {
                state_dim: 25,
                ..facts().shape
            },
            ..facts()
        };
        let pqm = assemble_pqm(&config, &facts, &mut rng, &Device::Cpu).unwrap();
        assert_eq!(pqm.aimer_tasks(), ["reach", "push"]);
        // The first aimer takes reach's three gripper coordinates.
        let targets = pqm.aim_task(0, &[0.0; 25], &[0.1, 0.2, 0.3]).unwrap();
        assert_eq!(targets.len(), 25);
        assert!(pqm.aim_task(0, &[0.0; 25], &[0.1, 0.2]).is_err());
    }

    /// The state normaliser's tensors after observing one episode.
    fn state_norm_after_an_episode(config: &ContinuousTrainConfig) -> Vec<(String, Vec<f64>)> {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut pqm = assemble_pqm(config, &facts(), &mut rng, &Device::Cpu).unwrap();
        let episode = crate::replay::Episode {
            states: (0..36).map(|i| i as f32 * 0.1).collect(),
            actions: vec![0.5; 10],
            goal: vec![0.3; 3],
        };
        pqm.observe(0, &episode).unwrap();
        let mut norm = weights(&pqm);
        norm.retain(|(k, _)| k.starts_with("state_norm"));
        norm
    }

    #[test]
    fn extra_tasks_follow_the_own_task_and_a_frozen_metric_stays() {
        let mut config = small(ContinuousAlgo::Pqm);
        config.extra_tasks = vec!["pick_and_place".into()];
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let pqm = assemble_pqm(&config, &facts(), &mut rng, &Device::Cpu).unwrap();
        assert_eq!(pqm.aimer_tasks(), ["pick_and_place"]);
        assert_eq!(pqm.task_index("pick_and_place"), Some(1));
        assert!(pqm.aim_task(1, &[0.0; 6], &[0.1, 0.2, 0.3]).is_ok());
        assert!(pqm.aim_task(2, &[0.0; 6], &[0.1, 0.2, 0.3]).is_err());
        let fresh = {
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            let mut norm =
                weights(&assemble_pqm(&config, &facts(), &mut rng, &Device::Cpu).unwrap());
            norm.retain(|(k, _)| k.starts_with("state_norm"));
            norm
        };
        assert_ne!(
            state_norm_after_an_episode(&config),
            fresh,
            "a trained metric's inputs follow the data"
        );
        config.frozen_metric = true;
        assert_eq!(
            state_norm_after_an_episode(&config),
            fresh,
            "a frozen metric's inputs stay"
        );
    }

    #[test]
    fn discrete_environments_are_refused_by_name() {
        let task = pqm_envs::Task::parse_bitflip("first", 4).unwrap();
        let env = pqm_envs::bitflip::BitFlip::new(4, task).unwrap();
        let err = EnvFacts::of_env(&env, "bitflip").unwrap_err();
        assert!(
            matches!(err, CoreError::Config(ref m) if m.contains("`bitflip` has discrete actions"))
        );
    }
}

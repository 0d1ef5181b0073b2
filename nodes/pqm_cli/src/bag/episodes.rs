//! The training episodes a bag holds: its `/pqm/transitions`
//! (`pqm_msgs/TransitionBatch`, one per finished episode, as fetch_sim
//! publishes them in training) in the order recorded, greedy test episodes
//! left out (trainers never train on them), for `pqm train --from-bag`.

use super::{types, Bag, BagError};
use pqm_core::replay::Episode;
use pqm_msgs::msg::TransitionBatch;
use std::path::Path;

/// The topic training episodes are read from.
pub const TOPIC: &str = "/pqm/transitions";

/// Why a bag's episodes cannot train a run.
#[derive(Debug, thiserror::Error)]
pub enum EpisodesError {
    #[error(transparent)]
    Bag(#[from] BagError),
    #[error("the bag's episode {index} (from {sim}) is of {env}, this run trains {trains}")]
    OtherEnv {
        index: usize,
        sim: String,
        env: String,
        trains: String,
    },
    #[error("the bag holds no training episode on {TOPIC} ({tests} greedy test episodes, never trained on)")]
    Empty { tests: usize },
}

/// The training episodes of environment `env` in bag `dir`.
pub fn read(dir: &Path, env: &str) -> Result<Vec<Episode>, EpisodesError> {
    let bag = Bag::open(dir)?;
    let topic = bag.topic(TOPIC)?;
    bag.check_schema(topic)?;
    let mut episodes = Vec::new();
    let mut tests = 0;
    for (index, m) in bag.messages.iter().filter(|m| m.topic == topic).enumerate() {
        let b: TransitionBatch = types::decode(&m.data)?;
        if b.env != env {
            return Err(EpisodesError::OtherEnv {
                index,
                sim: b.sim_id,
                env: b.env,
                trains: env.to_string(),
            });
        }
        if b.test {
            tests += 1;
            continue;
        }
        episodes.push(Episode {
            states: b.states,
            actions: b.actions,
            goal: b.goal,
        });
    }
    if episodes.is_empty() {
        return Err(EpisodesError::Empty { tests });
    }
    Ok(episodes)
}

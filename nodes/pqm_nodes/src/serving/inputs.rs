//! What a serving node takes in from other nodes before acting: new
//! weights from `pqm/weights` (swapped in whole or not at all) and states
//! checked against the model's size.

use crate::counters::Counter;
use crate::runtime::node::Health;
use crate::serving::model::{Assembler, Model};
use pqm_msgs::msg::{State, WeightsChunk};
use ros2_client::Subscription;

/// Drains weight chunks and swaps in complete, valid, newer files.
pub fn apply_weights(
    sub: &Subscription<WeightsChunk>,
    asm: &mut Assembler,
    model: &mut Model,
    health: &Health,
) {
    loop {
        let chunk = match sub.take() {
            Ok(Some((c, _))) => c,
            Ok(None) => return,
            Err(e) => {
                health.warn(
                    Counter::WeightsUndecodable,
                    format_args!("undecodable weights chunk: {e:?}"),
                );
                continue;
            }
        };
        match asm.push(chunk) {
            Ok(None) => {}
            Ok(Some((version, bytes))) => match model.apply(version, &bytes) {
                Ok(()) => {
                    health.count(Counter::WeightsSwapped, 1);
                    health.set(Counter::WeightsVersion, version);
                    tracing::info!(target: "pqm", version, "weights swapped");
                }
                Err(e) => {
                    health.warn(
                        Counter::WeightsRefused,
                        format_args!("{e}; keeping version {}", model.version),
                    );
                }
            },
            Err(e) => {
                health.warn(Counter::WeightsRefused, format_args!("{e}"));
            }
        }
    }
}

/// A state's observation, checked against the model's size.
pub fn check_state(s: &State, dim: usize) -> Result<(), BadState> {
    if s.observation.len() != dim {
        return Err(BadState::Size {
            episode: s.episode,
            step: s.step,
            len: s.observation.len(),
            dim,
        });
    }
    if s.observation.iter().any(|x| !x.is_finite()) {
        return Err(BadState::NotFinite {
            episode: s.episode,
            step: s.step,
        });
    }
    Ok(())
}

/// A state a policy cannot act on.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BadState {
    #[error(
        "state of episode {episode} step {step}: observation has {len} values, expected {dim}"
    )]
    Size {
        episode: u64,
        step: u32,
        len: usize,
        dim: usize,
    },
    #[error("state of episode {episode} step {step}: observation is not finite")]
    NotFinite { episode: u64, step: u32 },
}

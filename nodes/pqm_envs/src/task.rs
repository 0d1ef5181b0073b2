//! Tasks as goal spaces: a task is the list of state coordinates its goals
//! constrain; a goal is the target value of those coordinates.

use crate::EnvError;
use serde::{Deserialize, Serialize};

/// A named list of state coordinates.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Task {
    /// Name used in run folders and logs (`first`, `last`, or `custom`).
    pub name: String,
    /// The constrained state coordinates, in goal order.
    pub indices: Vec<usize>,
}

impl Task {
    /// Builds a task from explicit indices, checking they are in range and
    /// distinct.
    pub fn new(name: &str, indices: Vec<usize>, state_dim: usize) -> Result<Self, EnvError> {
        if indices.is_empty() {
            return Err(EnvError::EmptyTask { name: name.into() });
        }
        let mut seen = vec![false; state_dim];
        for &index in &indices {
            if index >= state_dim {
                return Err(EnvError::IndexOutOfRange {
                    index,
                    dim: state_dim,
                });
            }
            if seen[index] {
                return Err(EnvError::DuplicateIndex {
                    name: name.into(),
                    index,
                });
            }
            seen[index] = true;
        }
        Ok(Self {
            name: name.into(),
            indices,
        })
    }

    /// Parses a bit-flip task: `first` (bits 0..n/2), `last` (bits n/2..n),
    /// or an explicit comma-separated list such as `0,3,7`.
    pub fn parse_bitflip(spec: &str, n_bits: usize) -> Result<Self, EnvError> {
        let spec = spec.trim();
        match spec {
            "first" => Self::new("first", (0..n_bits / 2).collect(), n_bits),
            "last" => Self::new("last", (n_bits / 2..n_bits).collect(), n_bits),
            _ => {
                let parsed: Result<Vec<usize>, _> =
                    spec.split(',').map(|s| s.trim().parse::<usize>()).collect();
                match parsed {
                    Ok(indices) if !spec.is_empty() => Self::new("custom", indices, n_bits),
                    _ => Err(EnvError::UnknownTask {
                        name: spec.into(),
                        valid: "`first`, `last`".into(),
                    }),
                }
            }
        }
    }

    /// Number of goal coordinates.
    pub fn len(&self) -> usize {
        self.indices.len()
    }

    /// Always false: a task constrains at least one coordinate.
    pub fn is_empty(&self) -> bool {
        self.indices.is_empty()
    }

    /// The task's coordinates of `state`: the goal `state` achieves.
    pub fn project(&self, state: &[f32]) -> Vec<f32> {
        self.indices.iter().map(|&i| state[i]).collect()
    }

    /// Writes `goal` into the task's coordinates of `state`.
    pub fn embed(&self, goal: &[f32], state: &mut [f32]) {
        for (&i, &g) in self.indices.iter().zip(goal) {
            state[i] = g;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn named_tasks_split_the_bits_in_halves() {
        let first = Task::parse_bitflip("first", 30).unwrap();
        let last = Task::parse_bitflip("last", 30).unwrap();
        assert_eq!(first.indices, (0..15).collect::<Vec<_>>());
        assert_eq!(last.indices, (15..30).collect::<Vec<_>>());
        assert_eq!(first.name, "first");
    }

    #[test]
    fn explicit_lists_are_parsed_and_checked() {
        let t = Task::parse_bitflip("4, 0,2", 8).unwrap();
        assert_eq!(t.indices, vec![4, 0, 2]);
        assert_eq!(
            Task::parse_bitflip("1,8", 8),
            Err(EnvError::IndexOutOfRange { index: 8, dim: 8 })
        );
        assert!(matches!(
            Task::parse_bitflip("1,1", 8),
            Err(EnvError::DuplicateIndex { index: 1, .. })
        ));
        let err = Task::parse_bitflip("middle", 8).unwrap_err();
        assert!(err.to_string().contains("unknown task `middle`"), "{err}");
        assert!(err.to_string().contains("`first`, `last`"), "{err}");
    }

    #[test]
    fn project_and_embed_are_inverse_on_task_coordinates() {
        let t = Task::new("t", vec![3, 1], 5).unwrap();
        let mut s = vec![0.0, 1.0, 0.0, 1.0, 0.0];
        assert_eq!(t.project(&s), vec![1.0, 1.0]);
        t.embed(&[0.0, 0.5], &mut s);
        assert_eq!(s, vec![0.0, 0.5, 0.0, 0.0, 0.0]);
    }
}

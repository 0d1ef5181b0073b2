//! The bit-flip environment (HER paper, PQM paper section 3.1): `n` bits,
//! `n` actions each flipping one bit. A task is a list of bit indices; a goal
//! is their target values. An episode lasts as many steps as the goal has
//! bits, twice the median optimal number of flips.

use crate::{Action, ActionSpace, EnvError, GoalEnv, Step, Task};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// `n`-bit flipping environment for one task.
#[derive(Debug, Clone)]
pub struct BitFlip {
    n: usize,
    task: Task,
    state: Vec<f32>,
    goal: Vec<f32>,
}

impl BitFlip {
    /// Largest supported number of bits (the paper uses 30).
    pub const MAX_BITS: usize = 4096;

    /// A bit-flip environment with `n` bits and the given task.
    pub fn new(n: usize, task: Task) -> Result<Self, EnvError> {
        Self::check_bits(n)?;
        if let Some(&index) = task.indices.iter().find(|&&i| i >= n) {
            return Err(EnvError::IndexOutOfRange { index, dim: n });
        }
        let goal = vec![0.0; task.len()];
        Ok(Self {
            n,
            task,
            state: vec![0.0; n],
            goal,
        })
    }

    /// A bit-flip environment from a task spec (`first`, `last`, `0,3,7`).
    pub fn from_spec(n: usize, task: &str) -> Result<Self, EnvError> {
        Self::check_bits(n)?;
        Self::new(n, Task::parse_bitflip(task, n)?)
    }

    fn check_bits(n: usize) -> Result<(), EnvError> {
        if (2..=Self::MAX_BITS).contains(&n) {
            return Ok(());
        }
        Err(EnvError::InvalidParameter {
            name: "bits",
            value: n.to_string(),
            expected: format!("an integer in 2..={}", Self::MAX_BITS),
        })
    }

    /// Number of bits.
    pub fn bits(&self) -> usize {
        self.n
    }

    /// The current state.
    pub fn state(&self) -> &[f32] {
        &self.state
    }

    /// The current goal.
    pub fn goal(&self) -> &[f32] {
        &self.goal
    }

    /// Sets the state and goal (for evaluation from chosen pairs).
    pub fn set(&mut self, state: &[f32], goal: &[f32]) -> Result<(), EnvError> {
        if state.len() != self.n {
            return Err(EnvError::WrongLength {
                field: "state",
                got: state.len(),
                expected: self.n,
            });
        }
        if goal.len() != self.task.len() {
            return Err(EnvError::WrongLength {
                field: "goal",
                got: goal.len(),
                expected: self.task.len(),
            });
        }
        self.state.copy_from_slice(state);
        self.goal.copy_from_slice(goal);
        Ok(())
    }
}

fn random_bits(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    (0..n)
        .map(|_| f32::from(u8::from(rng.random::<bool>())))
        .collect()
}

impl GoalEnv for BitFlip {
    fn state_dim(&self) -> usize {
        self.n
    }

    fn action_space(&self) -> ActionSpace {
        ActionSpace::Discrete(self.n)
    }

    fn task(&self) -> &Task {
        &self.task
    }

    fn episode_len(&self) -> usize {
        self.task.len()
    }

    fn reset(&mut self, rng: &mut ChaCha8Rng) -> (Vec<f32>, Vec<f32>) {
        self.state = random_bits(rng, self.n);
        self.goal = random_bits(rng, self.task.len());
        (self.state.clone(), self.goal.clone())
    }

    fn step(&mut self, action: &Action) -> Result<Step, EnvError> {
        let a = match *action {
            Action::Discrete(a) if a < self.n => a,
            Action::Discrete(a) => {
                return Err(EnvError::InvalidAction {
                    action: a,
                    n: self.n,
                })
            }
            Action::Continuous(ref v) => {
                return Err(EnvError::WrongLength {
                    field: "action (bit-flip takes a discrete action index)",
                    got: v.len(),
                    expected: 0,
                })
            }
        };
        self.state[a] = 1.0 - self.state[a];
        Ok(Step {
            success: self.is_success(&self.state, &self.goal),
            state: self.state.clone(),
            unstable: None,
        })
    }

    fn is_success(&self, state: &[f32], goal: &[f32]) -> bool {
        self.task
            .indices
            .iter()
            .zip(goal)
            .all(|(&i, &g)| (state[i] - g).abs() < 0.5)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn episode_length_is_the_number_of_goal_bits() {
        let env = BitFlip::from_spec(30, "first").unwrap();
        assert_eq!(env.episode_len(), 15);
        assert_eq!(env.action_space(), ActionSpace::Discrete(30));
        let env = BitFlip::from_spec(10, "1,2,3").unwrap();
        assert_eq!(env.episode_len(), 3);
    }

    #[test]
    fn actions_flip_one_bit_and_success_checks_only_task_bits() {
        let mut env = BitFlip::from_spec(4, "last").unwrap();
        env.set(&[0.0, 0.0, 0.0, 1.0], &[1.0, 1.0]).unwrap();
        let s = env.step(&Action::Discrete(0)).unwrap();
        assert_eq!(s.state, vec![1.0, 0.0, 0.0, 1.0]);
        assert!(!s.success);
        let s = env.step(&Action::Discrete(2)).unwrap();
        assert_eq!(s.state, vec![1.0, 0.0, 1.0, 1.0]);
        assert!(s.success, "bits 2 and 3 match the goal; bits 0,1 are free");
        let s = env.step(&Action::Discrete(2)).unwrap();
        assert!(!s.success);
    }

    #[test]
    fn bad_actions_and_shapes_are_rejected() {
        let mut env = BitFlip::from_spec(4, "first").unwrap();
        assert_eq!(
            env.step(&Action::Discrete(4)),
            Err(EnvError::InvalidAction { action: 4, n: 4 })
        );
        let err = env.set(&[0.0; 3], &[0.0; 2]).unwrap_err();
        assert_eq!(err.to_string(), "`state` has length 3, expected 4");
        assert!(BitFlip::from_spec(1, "first").is_err());
        assert!(BitFlip::from_spec(8, "9").is_err());
    }

    #[test]
    fn resets_are_reproducible_from_the_seed() {
        let mut a = BitFlip::from_spec(30, "first").unwrap();
        let mut b = a.clone();
        let mut ra = ChaCha8Rng::seed_from_u64(7);
        let mut rb = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..5 {
            assert_eq!(a.reset(&mut ra), b.reset(&mut rb));
        }
        let (s, g) = a.reset(&mut ra);
        assert_eq!((s.len(), g.len()), (30, 15));
        assert!(s.iter().chain(&g).all(|&x| x == 0.0 || x == 1.0));
    }
}

//! Learners over discrete actions: the quasi-metric with its explicit argmin
//! actor and an aimer ([`pqm::DiscretePqm`]), and the DQN+HER baseline
//! ([`dqn::Dqn`]).

pub mod dqn;
pub mod pqm;

pub use dqn::{Dqn, DqnConfig};
pub use pqm::{DiscretePqm, PqmConfig};

use candle_core::{Device, Tensor};

/// Concatenates rows of `a` (`da` wide) and `b` (`db` wide) side by side.
pub fn cat_rows(a: &[f32], da: usize, b: &[f32], db: usize) -> Vec<f32> {
    let n = a.len() / da;
    debug_assert_eq!(b.len(), n * db);
    let mut out = Vec::with_capacity(n * (da + db));
    for (ra, rb) in a.chunks_exact(da).zip(b.chunks_exact(db)) {
        out.extend_from_slice(ra);
        out.extend_from_slice(rb);
    }
    out
}

/// A `(rows, cols)` f32 tensor from a flat slice.
pub fn matrix(data: &[f32], cols: usize, device: &Device) -> candle_core::Result<Tensor> {
    Tensor::from_slice(data, (data.len() / cols, cols), device)
}

/// Row-wise argmin (`lowest == true`) or argmax of a `(rows, cols)` tensor.
pub(crate) fn arg_best(values: &Tensor, lowest: bool) -> candle_core::Result<Vec<usize>> {
    let idx = if lowest {
        values.argmin(1)?
    } else {
        values.argmax(1)?
    };
    Ok(idx
        .to_vec1::<u32>()?
        .into_iter()
        .map(|i| i as usize)
        .collect())
}

/// Action indices as a `(rows, 1)` u32 tensor, for `gather`.
pub(crate) fn action_index(actions: &[f32], device: &Device) -> candle_core::Result<Tensor> {
    let idx: Vec<u32> = actions.iter().map(|&a| a as u32).collect();
    Tensor::from_vec(idx, (actions.len(), 1), device)
}

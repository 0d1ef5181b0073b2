//! Plain-`f32` copies of trained MLPs for the control loop's single-sample
//! inference.
//!
//! A candle forward pass of one row costs tens of microseconds per layer in
//! tensor allocation and dispatch, far more than its arithmetic (a 512 x 512
//! layer is 262k multiply-adds); the nodes answer every control step with
//! one row. [`DenseMlp`] holds a snapshot of an [`Mlp`]'s weights in `Vec`s
//! and computes `x W + b` row by row with no allocation beyond two scratch
//! vectors, AVX2 code chosen at run time where the CPU has it (the same sums in the
//! same order either way, so both give identical results). Training
//! keeps candle; a snapshot is taken again whenever the weights change.

use crate::mlp::Mlp;

/// One affine layer: `w` is `(fan_in, fan_out)` row-major, as in [`Mlp`].
#[derive(Debug, Clone, PartialEq)]
struct DenseLayer {
    fan_in: usize,
    fan_out: usize,
    w: Vec<f32>,
    b: Vec<f32>,
}

/// A ReLU MLP (linear output layer) as plain arrays.
#[derive(Debug, Clone, PartialEq)]
pub struct DenseMlp {
    layers: Vec<DenseLayer>,
}

impl DenseMlp {
    /// A snapshot of `mlp`'s current weights.
    pub fn from_mlp(mlp: &Mlp) -> Self {
        let sizes = mlp.sizes();
        let params = mlp.snapshot();
        let layers = sizes
            .windows(2)
            .zip(params.chunks_exact(2))
            .map(|(pair, wb)| DenseLayer {
                fan_in: pair[0],
                fan_out: pair[1],
                w: wb[0].clone(),
                b: wb[1].clone(),
            })
            .collect();
        Self { layers }
    }

    /// Input width.
    pub fn input_dim(&self) -> usize {
        self.layers[0].fan_in
    }

    /// Output width.
    pub fn output_dim(&self) -> usize {
        self.layers[self.layers.len() - 1].fan_out
    }

    /// The outputs for `rows` (flat, `n x input_dim`), flat `n x output_dim`.
    pub fn forward(&self, rows: &[f32]) -> Vec<f32> {
        let (din, dout) = (self.input_dim(), self.output_dim());
        assert_eq!(rows.len() % din, 0, "rows of {din} inputs");
        let mut out = Vec::with_capacity(rows.len() / din * dout);
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for row in rows.chunks_exact(din) {
            a.clear();
            a.extend_from_slice(row);
            let last = self.layers.len() - 1;
            for (i, layer) in self.layers.iter().enumerate() {
                affine(layer, &a, &mut b);
                if i < last {
                    b.iter_mut().for_each(|v| *v = v.max(0.0));
                }
                std::mem::swap(&mut a, &mut b);
            }
            out.extend_from_slice(&a);
        }
        out
    }
}

/// `out = a W + b` for one row.
fn affine(layer: &DenseLayer, a: &[f32], out: &mut Vec<f32>) {
    out.clear();
    out.extend_from_slice(&layer.b);
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has the feature the function is compiled for.
            return unsafe { affine_avx2(layer, a, out) };
        }
    }
    affine_body(layer, a, out);
}

/// Row `k` of `W` scaled by `a[k]`, summed into `out` (skipping the zeros
/// ReLU leaves): contiguous over the outputs, so it vectorises.
#[inline(always)]
fn affine_body(layer: &DenseLayer, a: &[f32], out: &mut [f32]) {
    for (row, &x) in layer.w.chunks_exact(layer.fan_out).zip(a) {
        if x != 0.0 {
            for (y, &w) in out.iter_mut().zip(row) {
                *y += x * w;
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn affine_avx2(layer: &DenseLayer, a: &[f32], out: &mut [f32]) {
    affine_body(layer, a, out);
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Tensor};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn dense_forward_matches_candle_on_several_rows() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mlp = Mlp::new(&[7, 33, 17, 3], &mut rng, &Device::Cpu).unwrap();
        let dense = DenseMlp::from_mlp(&mlp);
        assert_eq!((dense.input_dim(), dense.output_dim()), (7, 3));
        // Zeros in the input exercise the skipped rows.
        let rows: Vec<f32> = (0..5 * 7)
            .map(|i| {
                if i % 4 == 0 {
                    0.0
                } else {
                    (i as f32 * 0.37).sin() * 2.0
                }
            })
            .collect();
        let want: Vec<f32> = mlp
            .forward(&Tensor::from_slice(&rows, (5, 7), &Device::Cpu).unwrap())
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let got = dense.forward(&rows);
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-5 * (1.0 + w.abs()), "{g} vs {w}");
        }
    }

    #[test]
    fn a_snapshot_does_not_follow_later_weight_changes() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mlp = Mlp::new(&[2, 4, 1], &mut rng, &Device::Cpu).unwrap();
        let other = Mlp::new(&[2, 4, 1], &mut rng, &Device::Cpu).unwrap();
        let dense = DenseMlp::from_mlp(&mlp);
        let before = dense.forward(&[0.5, -1.0]);
        mlp.polyak_from(&other, 0.0).unwrap();
        assert_eq!(dense.forward(&[0.5, -1.0]), before);
        assert_ne!(DenseMlp::from_mlp(&mlp).forward(&[0.5, -1.0]), before);
    }
}

//! A fused affine layer `y = x W + b` (optionally followed by ReLU) as one
//! candle custom op, for the CPU hot loop.
//!
//! Why: candle's generic backward computes the gradient of every matmul
//! operand, tracked or not, and sums bias gradients with a slow strided
//! reduction. This op writes the bias into the output before the GEMM
//! (no separate add), and its backward computes only what is needed:
//! `dX` only when the input is tracked (not for a network's raw inputs),
//! `dW` and `db` only when the weights are tracked (not for frozen
//! networks, such as the metric inside the aimer loss), `db` as a GEMM.

use candle_core::{CpuStorage, CustomOp3, DType, Layout, Result, Shape, Tensor};

/// `relu?(x W + b)` with `x: (n, in)`, `W: (in, out)`, `b: (out)`.
pub struct FusedLinear {
    pub relu: bool,
}

fn contiguous<'a>(s: &'a CpuStorage, l: &Layout, what: &str) -> Result<&'a [f32]> {
    let Some((start, end)) = l.contiguous_offsets() else {
        candle_core::bail!("fused linear: {what} must be contiguous");
    };
    match s {
        CpuStorage::F32(v) => Ok(&v[start..end]),
        _ => candle_core::bail!("fused linear: {what} must be f32"),
    }
}

impl CustomOp3 for FusedLinear {
    fn name(&self) -> &'static str {
        "pqm-fused-linear"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (n, k) = l1.shape().dims2()?;
        let (k2, m) = l2.shape().dims2()?;
        if k != k2 || l3.shape().elem_count() != m {
            candle_core::bail!(
                "fused linear: shapes {:?} x {:?} + {:?} do not fit",
                l1.shape(),
                l2.shape(),
                l3.shape()
            );
        }
        let x = contiguous(s1, l1, "input")?;
        let w = contiguous(s2, l2, "weight")?;
        let b = contiguous(s3, l3, "bias")?;
        let mut out = Vec::with_capacity(n * m);
        for _ in 0..n {
            out.extend_from_slice(b);
        }
        let threads = candle_core::utils::get_num_threads();
        let parallelism = if threads > 1 {
            gemm::Parallelism::Rayon(threads)
        } else {
            gemm::Parallelism::None
        };
        // SAFETY: the slices hold n*k, k*m and n*m contiguous row-major f32s,
        // as checked above; strides are given in elements.
        unsafe {
            gemm::gemm(
                n,
                m,
                k,
                out.as_mut_ptr(),
                1,
                m as isize,
                true,
                x.as_ptr(),
                1,
                k as isize,
                w.as_ptr(),
                1,
                m as isize,
                1.0f32,
                1.0f32,
                false,
                false,
                false,
                parallelism,
            );
        }
        if self.relu {
            out.iter_mut().for_each(|v| *v = v.max(0.0));
        }
        Ok((CpuStorage::F32(out), Shape::from((n, m))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _b: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let dz = if self.relu {
            grad.mul(&res.gt(0f32)?.to_dtype(DType::F32)?)?
        } else {
            grad.clone()
        };
        let dx = if x.track_op() {
            Some(dz.matmul(&w.t()?)?)
        } else {
            None
        };
        let (dw, db) = if w.track_op() {
            let n = dz.dim(0)?;
            let ones = Tensor::ones((1, n), DType::F32, dz.device())?;
            (
                Some(x.t()?.matmul(&dz)?),
                Some(ones.matmul(&dz)?.flatten_all()?),
            )
        } else {
            (None, None)
        };
        Ok((dx, dw, db))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    /// The fused op gives the same values and gradients as plain candle ops.
    #[test]
    fn matches_unfused_ops_in_value_and_gradient() {
        let dev = Device::Cpu;
        let x = Var::new(&[[1.0f32, -2.0, 0.5], [0.3, 0.2, -1.0]], &dev).unwrap();
        let w = Var::new(&[[0.1f32, -0.4], [0.7, 0.2], [-0.3, 0.9]], &dev).unwrap();
        let b = Var::new(&[0.05f32, -0.1], &dev).unwrap();
        let target = Tensor::new(&[[1.0f32, 0.0], [0.0, 2.0]], &dev).unwrap();
        for relu in [false, true] {
            let fused = x
                .as_tensor()
                .apply_op3(w.as_tensor(), b.as_tensor(), FusedLinear { relu })
                .unwrap();
            let mut plain = x
                .as_tensor()
                .matmul(w.as_tensor())
                .unwrap()
                .broadcast_add(b.as_tensor())
                .unwrap();
            if relu {
                plain = plain.relu().unwrap();
            }
            let v = |t: &Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            assert_eq!(v(&fused), v(&plain));
            let loss = |y: Tensor| (y - &target).unwrap().sqr().unwrap().sum_all().unwrap();
            let gf = loss(fused).backward().unwrap();
            let gp = loss(plain).backward().unwrap();
            for var in [&x, &w, &b] {
                let (a, c) = (
                    v(gf.get(var.as_tensor()).unwrap()),
                    v(gp.get(var.as_tensor()).unwrap()),
                );
                for (p, q) in a.iter().zip(&c) {
                    assert!((p - q).abs() < 1e-6, "relu={relu}: {a:?} vs {c:?}");
                }
            }
        }
    }

    #[test]
    fn untracked_operands_get_no_gradient() {
        let dev = Device::Cpu;
        let x = Tensor::new(&[[1.0f32, 2.0]], &dev).unwrap(); // a constant input
        let w = Var::new(&[[1.0f32], [1.0]], &dev).unwrap();
        let b = Var::new(&[0.0f32], &dev).unwrap();
        let y = x
            .apply_op3(w.as_tensor(), b.as_tensor(), FusedLinear { relu: true })
            .unwrap();
        let g = y.sum_all().unwrap().backward().unwrap();
        assert!(g.get(&x).is_none());
        assert_eq!(
            g.get(w.as_tensor())
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap(),
            vec![1.0, 2.0]
        );
    }
}

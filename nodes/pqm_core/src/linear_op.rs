//! A fused affine layer `y = x W + b` (optionally followed by ReLU) as one
//! candle custom op, for the CPU hot loop.
//!
//! Why: candle's generic backward computes the gradient of every matmul
//! operand, tracked or not, and sums bias gradients with a slow strided
//! reduction. This op writes the bias into the output before the GEMM
//! (no separate add), and its backward computes only what is needed:
//! `dX` only when the input is tracked (not for a network's raw inputs),
//! `dW` and `db` only when the weights are tracked (not for frozen
//! networks, such as the metric inside the aimer loss), `db` as a column
//! sum.
//!
//! Threads: every GEMM here splits the rows of its output into one block
//! per compute thread, each a single-threaded gemm call, run on candle's
//! barrier pool (`candle_core::utils::barrier_pool`: the calling thread
//! plus `RAYON_NUM_THREADS - 1` workers that spin between operations).
//! Using the pool candle's element-wise kernels already keep busy, rather
//! than a second one, is what lets a step gain from a second core
//! (docs/BENCHMARKS.md).

use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Storage, Tensor};

/// A row-major or strided f32 matrix operand: pointer, row stride, column
/// stride (in elements).
#[derive(Clone, Copy)]
struct Operand {
    ptr: *const f32,
    rs: isize,
    cs: isize,
}

/// `dst (m x n) = [dst +] lhs (m x k) * rhs (k x n)`, dst row-major with
/// row stride `n`, its rows split into one block per compute thread.
///
/// # Safety
/// `dst` holds `m * n` f32s; `lhs` and `rhs` address `m x k` and `k x n`
/// valid f32s with their strides.
unsafe fn gemm_rows(
    m: usize,
    n: usize,
    k: usize,
    dst: &mut [f32],
    accumulate: bool,
    lhs: Operand,
    rhs: Operand,
) {
    debug_assert_eq!(dst.len(), m * n);
    struct Job {
        lhs: Operand,
        rhs: Operand,
    }
    // SAFETY: the operands are only read, by blocks of disjoint output rows.
    unsafe impl Sync for Job {}
    let job = Job { lhs, rhs };
    let pool = candle_core::utils::barrier_pool();
    // Below ~1 MFLOP a block is not worth a thread.
    let blocks = if m * n * k < 1 << 20 || n == 0 {
        1
    } else {
        (pool.n_workers() + 1).min(m.max(1))
    };
    let rows = m.div_ceil(blocks).max(1);
    let dst_ptr = dst.as_mut_ptr() as usize;
    let run = |i: usize| {
        let first = i * rows;
        if first >= m {
            return;
        }
        let r = rows.min(m - first);
        let job = &job;
        // SAFETY: block i writes only rows first .. first + r of dst, which
        // no other block touches; rows first .. first + r of lhs exist
        // (caller's contract).
        unsafe {
            gemm::gemm(
                r,
                n,
                k,
                (dst_ptr as *mut f32).add(first * n),
                1,
                n as isize,
                accumulate,
                job.lhs.ptr.offset(first as isize * job.lhs.rs),
                job.lhs.cs,
                job.lhs.rs,
                job.rhs.ptr,
                job.rhs.cs,
                job.rhs.rs,
                1.0f32,
                1.0f32,
                false,
                false,
                false,
                gemm::Parallelism::None,
            );
        }
    };
    if blocks <= 1 {
        run(0);
    } else {
        // candle's own pool, the one its element-wise kernels use: its
        // worker spins between operations, so the GEMMs of a step find it
        // awake instead of waking a second pool whose threads would fight
        // the spinning one for the cores.
        pool.execute(run);
    }
}

/// A contiguous f32 tensor's values (a read guard on its storage).
fn with_f32<T>(t: &Tensor, what: &str, f: impl FnOnce(&[f32]) -> Result<T>) -> Result<T> {
    let (storage, layout) = t.storage_and_layout();
    let Storage::Cpu(cpu) = &*storage else {
        candle_core::bail!("fused linear: {what} must be on the CPU");
    };
    f(contiguous(cpu, layout, what)?)
}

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
        // SAFETY: the slices hold n*k, k*m and n*m contiguous row-major f32s,
        // as checked above; strides are given in elements.
        unsafe {
            gemm_rows(
                n,
                m,
                k,
                &mut out,
                true,
                Operand {
                    ptr: x.as_ptr(),
                    rs: k as isize,
                    cs: 1,
                },
                Operand {
                    ptr: w.as_ptr(),
                    rs: m as isize,
                    cs: 1,
                },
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
        let (n, k) = x.dims2()?;
        let m = w.dim(1)?;
        let (grad, res) = (grad.contiguous()?, res.contiguous()?);
        // dz = grad, masked by the ReLU.
        let dz: Vec<f32> = with_f32(&grad, "gradient", |g| {
            if !self.relu {
                return Ok(g.to_vec());
            }
            with_f32(&res, "output", |r| {
                Ok(g.iter()
                    .zip(r)
                    .map(|(&g, &r)| if r > 0.0 { g } else { 0.0 })
                    .collect())
            })
        })?;
        let dx = if x.track_op() {
            Some(input_grad(&dz, w, (n, k, m))?)
        } else {
            None
        };
        let (dw, db) = if w.track_op() {
            let (dw, db) = weight_grads(&dz, x, (n, k, m))?;
            (Some(dw), Some(db))
        } else {
            (None, None)
        };
        Ok((dx, dw, db))
    }
}

/// `dx (n x k) = dz (n x m) * w^T (m x k)`.
fn input_grad(dz: &[f32], w: &Tensor, (n, k, m): (usize, usize, usize)) -> Result<Tensor> {
    let mut out = vec![0f32; n * k];
    with_f32(&w.contiguous()?, "weight", |w| {
        // SAFETY: dz is n x m row-major, w is k x m row-major (so
        // w^T has row stride 1, column stride m); out holds n*k.
        unsafe {
            gemm_rows(
                n,
                k,
                m,
                &mut out,
                false,
                Operand {
                    ptr: dz.as_ptr(),
                    rs: m as isize,
                    cs: 1,
                },
                Operand {
                    ptr: w.as_ptr(),
                    rs: 1,
                    cs: m as isize,
                },
            );
        }
        Ok(())
    })?;
    Tensor::from_vec(out, (n, k), w.device())
}

/// `dw (k x m) = x^T (k x n) * dz (n x m)`, and `db`, the column sums of `dz`.
fn weight_grads(
    dz: &[f32],
    x: &Tensor,
    (n, k, m): (usize, usize, usize),
) -> Result<(Tensor, Tensor)> {
    let mut out = vec![0f32; k * m];
    with_f32(&x.contiguous()?, "input", |x| {
        // SAFETY: x is n x k row-major (x^T: row stride 1, column
        // stride k); dz is n x m row-major; out holds k*m.
        unsafe {
            gemm_rows(
                k,
                m,
                n,
                &mut out,
                false,
                Operand {
                    ptr: x.as_ptr(),
                    rs: 1,
                    cs: k as isize,
                },
                Operand {
                    ptr: dz.as_ptr(),
                    rs: m as isize,
                    cs: 1,
                },
            );
        }
        Ok(())
    })?;
    let mut db = vec![0f32; m];
    for row in dz.chunks_exact(m.max(1)) {
        db.iter_mut().zip(row).for_each(|(s, v)| *s += v);
    }
    Ok((
        Tensor::from_vec(out, (k, m), x.device())?,
        Tensor::from_vec(db, m, x.device())?,
    ))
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
        compare(&x, &w, &b, &target, 1e-6);
    }

    /// Shapes large enough that the GEMMs split their rows over threads.
    #[test]
    fn matches_unfused_ops_when_split_over_threads() {
        let dev = Device::Cpu;
        let (n, k, m) = (301, 70, 129);
        let vals = |len: usize, seed: f32| -> Vec<f32> {
            (0..len)
                .map(|i| (i as f32 * 0.37 + seed).sin() * 0.5)
                .collect()
        };
        let x = Var::from_vec(vals(n * k, 0.1), (n, k), &dev).unwrap();
        let w = Var::from_vec(vals(k * m, 0.7), (k, m), &dev).unwrap();
        let b = Var::from_vec(vals(m, 1.3), m, &dev).unwrap();
        let target = Tensor::from_vec(vals(n * m, 2.1), (n, m), &dev).unwrap();
        assert!(n * m * k >= 1 << 20);
        compare(&x, &w, &b, &target, 1e-3);
    }

    fn compare(x: &Var, w: &Var, b: &Var, target: &Tensor, tol: f32) {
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
            for (p, q) in v(&fused).iter().zip(&v(&plain)) {
                assert!(
                    (p - q).abs() <= tol * q.abs().max(1.0),
                    "relu={relu}: {p} vs {q}"
                );
            }
            let loss = |y: Tensor| (y - target).unwrap().sqr().unwrap().sum_all().unwrap();
            let gf = loss(fused).backward().unwrap();
            let gp = loss(plain).backward().unwrap();
            for var in [x, w, b] {
                let (a, c) = (
                    v(gf.get(var.as_tensor()).unwrap()),
                    v(gp.get(var.as_tensor()).unwrap()),
                );
                assert_eq!(a.len(), c.len());
                for (p, q) in a.iter().zip(&c) {
                    assert!(
                        (p - q).abs() <= tol * q.abs().max(1.0),
                        "relu={relu}: {p} vs {q}"
                    );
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

//! Adam (PyTorch semantics, no weight decay) and polyak averaging, updated
//! in place: on the CPU each update is a custom in-place candle op over the
//! parameter's own storage, so the hot loop allocates no new parameter or
//! moment tensors. Other devices fall back to ordinary tensor ops.

use crate::checkpoint::LoadError;
use candle_core::backprop::GradStore;
use candle_core::{CpuStorage, DType, Device, InplaceOp2, InplaceOp3, Layout, Result, Tensor, Var};

/// Adam hyper-parameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AdamConfig {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
}

impl Default for AdamConfig {
    /// The HER baselines' (and PyTorch's) defaults with lr 1e-3.
    fn default() -> Self {
        Self {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }
}

/// Adam over a fixed list of parameters, with first and second moments
/// kept as tensors beside them (so they can be checkpointed).
#[derive(Debug)]
pub struct Adam {
    vars: Vec<Var>,
    m: Vec<Var>,
    v: Vec<Var>,
    step: u64,
    config: AdamConfig,
}

fn f32_slice<'a>(s: &'a CpuStorage, l: &Layout) -> Result<&'a [f32]> {
    let (start, end) = l
        .contiguous_offsets()
        .ok_or_else(|| candle_core::Error::Msg("in-place op on a non-contiguous tensor".into()))?;
    match s {
        CpuStorage::F32(v) => Ok(&v[start..end]),
        _ => candle_core::bail!("in-place op expects f32 storage"),
    }
}

fn f32_slice_mut<'a>(s: &'a mut CpuStorage, l: &Layout) -> Result<&'a mut [f32]> {
    let (start, end) = l
        .contiguous_offsets()
        .ok_or_else(|| candle_core::Error::Msg("in-place op on a non-contiguous tensor".into()))?;
    match s {
        CpuStorage::F32(v) => Ok(&mut v[start..end]),
        _ => candle_core::bail!("in-place op expects f32 storage"),
    }
}

/// `dst <- a * dst + b * src` (or `b * src^2` when `square`).
struct Ema {
    a: f32,
    b: f32,
    square: bool,
}

impl InplaceOp2 for Ema {
    fn name(&self) -> &'static str {
        "pqm-ema"
    }
    fn cpu_fwd(
        &self,
        dst: &mut CpuStorage,
        dst_l: &Layout,
        src: &CpuStorage,
        src_l: &Layout,
    ) -> Result<()> {
        let d = f32_slice_mut(dst, dst_l)?;
        let s = f32_slice(src, src_l)?;
        if self.square {
            d.iter_mut()
                .zip(s)
                .for_each(|(d, &g)| *d = self.a * *d + self.b * g * g);
        } else {
            d.iter_mut()
                .zip(s)
                .for_each(|(d, &g)| *d = self.a * *d + self.b * g);
        }
        Ok(())
    }
}

/// `p <- p - step_size * m / (sqrt(v) / bias2_sqrt + eps)`.
struct AdamApply {
    step_size: f32,
    bias2_sqrt: f32,
    eps: f32,
}

impl InplaceOp3 for AdamApply {
    fn name(&self) -> &'static str {
        "pqm-adam"
    }
    fn cpu_fwd(
        &self,
        dst: &mut CpuStorage,
        dst_l: &Layout,
        m: &CpuStorage,
        m_l: &Layout,
        v: &CpuStorage,
        v_l: &Layout,
    ) -> Result<()> {
        let p = f32_slice_mut(dst, dst_l)?;
        let m = f32_slice(m, m_l)?;
        let v = f32_slice(v, v_l)?;
        for ((p, &m), &v) in p.iter_mut().zip(m).zip(v) {
            *p -= self.step_size * m / (v.sqrt() / self.bias2_sqrt + self.eps);
        }
        Ok(())
    }
}

impl Adam {
    /// Adam over `vars` with zeroed moments.
    pub fn new(vars: Vec<Var>, config: AdamConfig) -> Result<Self> {
        let zeros = |v: &Var| Var::zeros(v.shape(), DType::F32, v.device());
        let m = vars.iter().map(zeros).collect::<Result<_>>()?;
        let v = vars.iter().map(zeros).collect::<Result<_>>()?;
        Ok(Self {
            vars,
            m,
            v,
            step: 0,
            config,
        })
    }

    /// Number of steps taken.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// The hyper-parameters.
    pub fn config(&self) -> AdamConfig {
        self.config
    }

    /// Back-propagates `loss` and applies one Adam step to every parameter
    /// that received a gradient.
    pub fn backward_step(&mut self, loss: &Tensor) -> Result<()> {
        let grads = loss.backward()?;
        self.step(&grads)
    }

    /// One Adam step from computed gradients.
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.step += 1;
        let c = self.config;
        let t = self.step as i32;
        let bias1 = 1.0 - c.beta1.powi(t);
        let bias2 = 1.0 - c.beta2.powi(t);
        let step_size = c.lr / bias1;
        for ((var, m), v) in self.vars.iter().zip(&self.m).zip(&self.v) {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            if matches!(var.device(), Device::Cpu) {
                let g = g.contiguous()?;
                m.inplace_op2(
                    &g,
                    &Ema {
                        a: c.beta1 as f32,
                        b: (1.0 - c.beta1) as f32,
                        square: false,
                    },
                )?;
                v.inplace_op2(
                    &g,
                    &Ema {
                        a: c.beta2 as f32,
                        b: (1.0 - c.beta2) as f32,
                        square: true,
                    },
                )?;
                var.inplace_op3(
                    m.as_tensor(),
                    v.as_tensor(),
                    &AdamApply {
                        step_size: step_size as f32,
                        bias2_sqrt: bias2.sqrt() as f32,
                        eps: c.eps as f32,
                    },
                )?;
            } else {
                m.set(&((m.as_tensor() * c.beta1)? + (g * (1.0 - c.beta1))?)?)?;
                v.set(&((v.as_tensor() * c.beta2)? + (g.sqr()? * (1.0 - c.beta2))?)?)?;
                let denom = ((v.as_tensor() / bias2)?.sqrt()? + c.eps)?;
                let update = ((m.as_tensor() / denom)? * step_size)?;
                var.set(&(var.as_tensor() - update)?)?;
            }
        }
        Ok(())
    }

    /// Moments and step count as named tensors (`{prefix}.m.{i}`, ...).
    pub fn named_tensors(&self, prefix: &str) -> Result<Vec<(String, Tensor)>> {
        let mut out = Vec::new();
        for (i, (m, v)) in self.m.iter().zip(&self.v).enumerate() {
            out.push((format!("{prefix}.m.{i}"), m.as_tensor().clone()));
            out.push((format!("{prefix}.v.{i}"), v.as_tensor().clone()));
        }
        let step = Tensor::new(&[self.step as f64], &Device::Cpu)?;
        out.push((format!("{prefix}.step"), step));
        Ok(out)
    }

    /// Restores what [`Adam::named_tensors`] saved.
    pub fn load_named(
        &mut self,
        tensors: &std::collections::HashMap<String, Tensor>,
        prefix: &str,
    ) -> std::result::Result<(), LoadError> {
        let get = |name: String, like: &Var| -> std::result::Result<Tensor, LoadError> {
            let t = tensors
                .get(&name)
                .ok_or_else(|| LoadError::Missing(name.clone()))?;
            if t.dims() != like.dims() {
                return Err(LoadError::Shape {
                    name,
                    found: t.dims().to_vec(),
                    expected: like.dims().to_vec(),
                });
            }
            Ok(t.clone())
        };
        let mut loaded = Vec::new();
        for (i, (m, v)) in self.m.iter().zip(&self.v).enumerate() {
            loaded.push((m, get(format!("{prefix}.m.{i}"), m)?));
            loaded.push((v, get(format!("{prefix}.v.{i}"), v)?));
        }
        let step = tensors
            .get(&format!("{prefix}.step"))
            .and_then(|t| t.flatten_all().ok()?.to_vec1::<f64>().ok())
            .and_then(|v| v.first().copied())
            .ok_or_else(|| LoadError::Missing(format!("{prefix}.step")))?;
        for (var, t) in loaded {
            var.set(&t.to_device(var.device())?)?;
        }
        self.step = step as u64;
        Ok(())
    }
}

/// `target <- decay * target + (1 - decay) * online`, in place.
pub fn polyak_in_place(target: &Var, online: &Var, decay: f64) -> Result<()> {
    if matches!(target.device(), Device::Cpu) {
        target.inplace_op2(
            online.as_tensor(),
            &Ema {
                a: decay as f32,
                b: (1.0 - decay) as f32,
                square: false,
            },
        )
    } else {
        target.set(&((target.as_tensor() * decay)? + (online.as_tensor() * (1.0 - decay))?)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adam_steps_match_the_pytorch_formula() {
        // minimise (x - 3)^2 from x = 0: step 1 moves by exactly lr (m_hat/sqrt(v_hat) = 1).
        let x = Var::new(&[0.0f32], &Device::Cpu).unwrap();
        let mut opt = Adam::new(
            vec![x.clone()],
            AdamConfig {
                lr: 0.1,
                ..Default::default()
            },
        )
        .unwrap();
        let loss = (x.as_tensor() - 3.0)
            .unwrap()
            .sqr()
            .unwrap()
            .sum_all()
            .unwrap();
        opt.backward_step(&loss).unwrap();
        let v: Vec<f32> = x.to_vec1().unwrap();
        assert!((v[0] - 0.1).abs() < 1e-6, "{v:?}");
        // step 2: g = 2 (0.1 - 3) = -5.8; m = 0.09*(-6)... computed by hand:
        let g1 = -6.0f64;
        let g2 = 2.0 * (0.1 - 3.0);
        let m = 0.9 * (0.1 * g1) + 0.1 * g2;
        let vv = 0.999 * (0.001 * g1 * g1) + 0.001 * g2 * g2;
        let expected =
            0.1 - 0.1 * (m / (1.0 - 0.81)) / ((vv / (1.0 - 0.999f64.powi(2))).sqrt() + 1e-8);
        let loss = (x.as_tensor() - 3.0)
            .unwrap()
            .sqr()
            .unwrap()
            .sum_all()
            .unwrap();
        opt.backward_step(&loss).unwrap();
        let v: Vec<f32> = x.to_vec1().unwrap();
        assert!(
            (f64::from(v[0]) - expected).abs() < 1e-6,
            "{} vs {expected}",
            v[0]
        );
        assert_eq!(opt.steps(), 2);
    }

    #[test]
    fn adam_state_round_trips() {
        let x = Var::new(&[1.0f32, 2.0], &Device::Cpu).unwrap();
        let mut opt = Adam::new(vec![x.clone()], AdamConfig::default()).unwrap();
        opt.backward_step(&x.as_tensor().sqr().unwrap().sum_all().unwrap())
            .unwrap();
        let saved: std::collections::HashMap<_, _> =
            opt.named_tensors("o").unwrap().into_iter().collect();
        let mut fresh = Adam::new(vec![x.clone()], AdamConfig::default()).unwrap();
        fresh.load_named(&saved, "o").unwrap();
        assert_eq!(fresh.steps(), 1);
        let m: Vec<f32> = fresh.m[0].to_vec1().unwrap();
        assert_eq!(m, vec![0.2, 0.4]);
    }
}

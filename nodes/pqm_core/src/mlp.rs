//! ReLU multi-layer perceptrons on candle `Var`s, with the operations the
//! agents need: frozen forward passes (no weight gradients), polyak
//! averaging into a target copy, and named tensors for checkpoints.

use crate::checkpoint::LoadError;
use crate::linear_op::FusedLinear;
use crate::optim::polyak_in_place;
use candle_core::{DType, Device, Result, Tensor, Var};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::collections::HashMap;

/// One affine layer, weight stored `(in, out)` so the forward pass is a
/// plain contiguous matmul.
#[derive(Debug, Clone)]
struct Layer {
    w: Var,
    b: Var,
}

/// A ReLU MLP: hidden layers use ReLU, the output layer is linear.
#[derive(Debug)]
pub struct Mlp {
    sizes: Vec<usize>,
    layers: Vec<Layer>,
}

impl Mlp {
    /// An MLP with layer sizes `sizes` (input, hidden..., output), weights
    /// and biases drawn like PyTorch's `nn.Linear`: `U(-1/sqrt(in), 1/sqrt(in))`.
    pub fn new(sizes: &[usize], rng: &mut ChaCha8Rng, device: &Device) -> Result<Self> {
        assert!(sizes.len() >= 2, "an MLP needs input and output sizes");
        let mut layers = Vec::with_capacity(sizes.len() - 1);
        for pair in sizes.windows(2) {
            let (fan_in, fan_out) = (pair[0], pair[1]);
            let bound = 1.0 / (fan_in as f32).sqrt();
            let mut draw = |n: usize| -> Vec<f32> {
                (0..n).map(|_| rng.random_range(-bound..bound)).collect()
            };
            let w = Tensor::from_vec(draw(fan_in * fan_out), (fan_in, fan_out), device)?;
            let b = Tensor::from_vec(draw(fan_out), fan_out, device)?;
            layers.push(Layer {
                w: Var::from_tensor(&w)?,
                b: Var::from_tensor(&b)?,
            });
        }
        Ok(Self {
            sizes: sizes.to_vec(),
            layers,
        })
    }

    /// Layer sizes (input, hidden..., output).
    pub fn sizes(&self) -> &[usize] {
        &self.sizes
    }

    /// Forward pass; gradients flow to the weights.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.run(x, false)
    }

    /// Forward pass through detached weights: gradients flow to the input
    /// only, and none are computed for this network's parameters.
    pub fn forward_frozen(&self, x: &Tensor) -> Result<Tensor> {
        self.run(x, true)
    }

    fn run(&self, x: &Tensor, frozen: bool) -> Result<Tensor> {
        let mut h = x.clone();
        let last = self.layers.len() - 1;
        for (i, layer) in self.layers.iter().enumerate() {
            let (w, b) = if frozen {
                (layer.w.as_tensor().detach(), layer.b.as_tensor().detach())
            } else {
                (layer.w.as_tensor().clone(), layer.b.as_tensor().clone())
            };
            let relu = i < last;
            if matches!(h.device(), Device::Cpu) {
                h = h.contiguous()?.apply_op3(&w, &b, FusedLinear { relu })?;
            } else {
                h = h.matmul(&w)?.broadcast_add(&b)?;
                if relu {
                    h = h.relu()?;
                }
            }
        }
        Ok(h)
    }

    /// The trainable parameters, in layer order (w0, b0, w1, b1, ...).
    pub fn vars(&self) -> Vec<Var> {
        self.layers
            .iter()
            .flat_map(|l| [l.w.clone(), l.b.clone()])
            .collect()
    }

    /// A copy of every parameter's values, in [`Mlp::vars`] order (tensors
    /// share storage with the live weights; this does not).
    pub fn snapshot(&self) -> Vec<Vec<f32>> {
        self.vars()
            .iter()
            .map(|v| {
                v.flatten_all()
                    .and_then(|t| t.to_vec1())
                    .expect("f32 parameters")
            })
            .collect()
    }

    /// A second handle on these weights, not a copy: what is written through
    /// one is read through the other. For reading a network on another
    /// thread while its owner is borrowed and nothing writes it.
    pub fn share(&self) -> Self {
        Self {
            sizes: self.sizes.clone(),
            layers: self.layers.clone(),
        }
    }

    /// A new MLP with a copy of these weights (for target networks).
    pub fn deep_copy(&self) -> Result<Self> {
        let layers = self
            .layers
            .iter()
            .map(|l| {
                Ok(Layer {
                    w: Var::from_tensor(&l.w.as_tensor().copy()?)?,
                    b: Var::from_tensor(&l.b.as_tensor().copy()?)?,
                })
            })
            .collect::<Result<_>>()?;
        Ok(Self {
            sizes: self.sizes.clone(),
            layers,
        })
    }

    /// `self <- decay * self + (1 - decay) * online`, in place.
    pub fn polyak_from(&self, online: &Mlp, decay: f64) -> Result<()> {
        for (t, o) in self.vars().iter().zip(online.vars()) {
            polyak_in_place(t, &o, decay)?;
        }
        Ok(())
    }

    /// Named tensors `prefix.{i}.weight` / `prefix.{i}.bias` (weights stored
    /// `(in, out)`).
    pub fn named_tensors(&self, prefix: &str) -> Vec<(String, Tensor)> {
        self.layers
            .iter()
            .enumerate()
            .flat_map(|(i, l)| {
                [
                    (format!("{prefix}.{i}.weight"), l.w.as_tensor().clone()),
                    (format!("{prefix}.{i}.bias"), l.b.as_tensor().clone()),
                ]
            })
            .collect()
    }

    /// Loads weights saved by [`Mlp::named_tensors`], checking names, dtypes
    /// and shapes before anything is overwritten.
    pub fn load_named(
        &self,
        tensors: &HashMap<String, Tensor>,
        prefix: &str,
    ) -> std::result::Result<(), LoadError> {
        let expected = self.named_tensors(prefix);
        for (name, mine) in &expected {
            let theirs = tensors
                .get(name)
                .ok_or_else(|| LoadError::Missing(name.clone()))?;
            if theirs.dims() != mine.dims() || theirs.dtype() != DType::F32 {
                return Err(LoadError::Network {
                    name: name.clone(),
                    found: theirs.dims().to_vec(),
                    dtype: theirs.dtype(),
                    expected: mine.dims().to_vec(),
                });
            }
        }
        let vars = self.vars();
        for ((name, _), var) in expected.iter().zip(vars) {
            var.set(&tensors[name].to_device(var.device())?)?;
        }
        Ok(())
    }
}

/// The named tensors of several networks (see [`Mlp::named_tensors`]).
pub fn named_all(nets: &[(&Mlp, &str)]) -> Vec<(String, Tensor)> {
    nets.iter()
        .flat_map(|(net, prefix)| net.named_tensors(prefix))
        .collect()
}

/// Loads several networks from one checkpoint: every one is checked before
/// any is changed.
pub fn load_all(
    tensors: &HashMap<String, Tensor>,
    nets: &[(&Mlp, &str)],
) -> std::result::Result<(), LoadError> {
    for (net, prefix) in nets {
        net.deep_copy()?.load_named(tensors, prefix)?;
    }
    for (net, prefix) in nets {
        net.load_named(tensors, prefix)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn set(var: &Var, data: &[f32]) {
        var.set(&Tensor::from_slice(data, var.dims(), var.device()).unwrap())
            .unwrap();
    }

    #[test]
    fn forward_matches_a_hand_computed_relu_network() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mlp = Mlp::new(&[2, 2, 1], &mut rng, &Device::Cpu).unwrap();
        let v = mlp.vars();
        set(&v[0], &[1.0, -1.0, 2.0, 1.0]); // w0 (in=2, out=2)
        set(&v[1], &[0.0, 0.5]);
        set(&v[2], &[1.0, 2.0]); // w1 (2, 1)
        set(&v[3], &[-1.0]);
        let x = Tensor::from_slice(&[1.0f32, 1.0, -1.0, 0.0], (2, 2), &Device::Cpu).unwrap();
        // row 1: h = relu([3, 0.5]) -> 3 + 1 - 1 = 3; row 2: h = relu([-1, 1.5]) -> 3 - 1 = 2
        let y: Vec<f32> = mlp
            .forward(&x)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        assert_eq!(y, vec![3.0, 2.0]);
    }

    #[test]
    fn frozen_forward_gives_no_weight_gradients() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mlp = Mlp::new(&[3, 4, 2], &mut rng, &Device::Cpu).unwrap();
        let x = Var::from_tensor(&Tensor::ones((5, 3), DType::F32, &Device::Cpu).unwrap()).unwrap();
        let loss = mlp
            .forward_frozen(x.as_tensor())
            .unwrap()
            .sum_all()
            .unwrap();
        let grads = loss.backward().unwrap();
        assert!(grads.get(x.as_tensor()).is_some());
        assert!(mlp
            .vars()
            .iter()
            .all(|v| grads.get(v.as_tensor()).is_none()));
        let loss = mlp.forward(x.as_tensor()).unwrap().sum_all().unwrap();
        let grads = loss.backward().unwrap();
        assert!(mlp
            .vars()
            .iter()
            .all(|v| grads.get(v.as_tensor()).is_some()));
    }

    #[test]
    fn polyak_moves_the_target_by_one_minus_decay() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let online = Mlp::new(&[1, 1], &mut rng, &Device::Cpu).unwrap();
        let target = online.deep_copy().unwrap();
        set(&online.vars()[0], &[1.0]);
        set(&target.vars()[0], &[0.0]);
        target.polyak_from(&online, 0.95).unwrap();
        let w: Vec<f32> = target.vars()[0].flatten_all().unwrap().to_vec1().unwrap();
        assert!((w[0] - 0.05).abs() < 1e-7);
    }

    #[test]
    fn loading_a_checkpoint_of_another_size_is_refused() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let small = Mlp::new(&[2, 3, 1], &mut rng, &Device::Cpu).unwrap();
        let big = Mlp::new(&[2, 4, 1], &mut rng, &Device::Cpu).unwrap();
        let map: HashMap<_, _> = big.named_tensors("m").into_iter().collect();
        let before: Vec<f32> = small.vars()[0].flatten_all().unwrap().to_vec1().unwrap();
        let err = small.load_named(&map, "m").unwrap_err();
        assert!(
            matches!(&err, crate::checkpoint::LoadError::Network { name, found, expected, .. }
                if name == "m.0.weight" && found == &[2, 4] && expected == &[2, 3]),
            "{err}"
        );
        assert!(err.to_string().contains("another size"), "{err}");
        let after: Vec<f32> = small.vars()[0].flatten_all().unwrap().to_vec1().unwrap();
        assert_eq!(before, after, "a refused load leaves the weights untouched");
    }
}

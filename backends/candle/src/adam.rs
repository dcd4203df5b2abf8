//! Adam on candle with its state in reach: the same updates as candle-nn's `AdamW`
//! with no weight decay (bit for bit), plus the moments and step count a checkpoint
//! saves and a resumed run restores.

use candle_core::backprop::GradStore;
use candle_core::{Tensor, Var};
use imost_learners::adam;
use imost_learners::weights::NamedTensor;

use crate::Result;

/// One parameter and its first and second moments.
#[derive(Debug)]
struct Slot {
    var: Var,
    m: Var,
    v: Var,
}

/// Adam (β₁ 0.9, β₂ 0.999, ε 1e-8 after √v̂) over a fixed list of variables.
#[derive(Debug)]
pub struct Adam {
    slots: Vec<Slot>,
    step: u64,
    learning_rate: f64,
}

impl Adam {
    pub fn new(vars: Vec<Var>, learning_rate: f64) -> Result<Self> {
        let slots = vars
            .into_iter()
            .map(|var| {
                let m = Var::zeros(var.shape(), var.dtype(), var.device())?;
                let v = Var::zeros(var.shape(), var.dtype(), var.device())?;
                Ok(Slot { var, m, v })
            })
            .collect::<Result<_>>()?;
        Ok(Self { slots, step: 0, learning_rate })
    }

    /// Back-propagates `loss` and applies one update.
    pub fn backward_step(&mut self, loss: &Tensor) -> Result<()> {
        let grads = loss.backward()?;
        self.apply(&grads)
    }

    fn apply(&mut self, grads: &GradStore) -> Result<()> {
        self.step += 1;
        let (beta1, beta2, lr) = (adam::BETA1, adam::BETA2, self.learning_rate);
        let scale_m = 1.0 / (1.0 - beta1.powi(self.step as i32));
        let scale_v = 1.0 / (1.0 - beta2.powi(self.step as i32));
        for slot in &self.slots {
            let Some(g) = grads.get(&slot.var) else { continue };
            let next_m = ((slot.m.as_tensor() * beta1)? + (g * (1.0 - beta1))?)?;
            let next_v = ((slot.v.as_tensor() * beta2)? + (g.sqr()? * (1.0 - beta2))?)?;
            let m_hat = (&next_m * scale_m)?;
            let v_hat = (&next_v * scale_v)?;
            // candle-nn multiplies θ by (1 − lr·λ) here; with λ = 0 that is ×1.0, exact.
            let adjusted = (m_hat / (v_hat.sqrt()? + adam::EPSILON)?)?;
            let next_theta = (slot.var.as_tensor() - (adjusted * lr)?)?;
            slot.m.set(&next_m)?;
            slot.v.set(&next_v)?;
            slot.var.set(&next_theta)?;
        }
        Ok(())
    }

    /// Updates so far.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// The moments as named tensors (`adam.m.{i}`, `adam.v.{i}`, in variable order).
    pub fn moments(&self) -> Result<Vec<NamedTensor>> {
        let mut out = Vec::new();
        for (i, slot) in self.slots.iter().enumerate() {
            for (kind, var) in [("m", &slot.m), ("v", &slot.v)] {
                out.push(NamedTensor {
                    name: adam::moment_name(kind, i),
                    shape: var.as_tensor().dims().to_vec(),
                    values: var.as_tensor().flatten_all()?.to_vec1()?,
                });
            }
        }
        Ok(out)
    }

    /// Restores what [`Self::moments`] and [`Self::steps`] returned (shapes were checked
    /// by the loader against [`Self::moments`]).
    pub fn restore(&mut self, moments: &[NamedTensor], steps: u64) -> Result<()> {
        for (i, slot) in self.slots.iter().enumerate() {
            for (kind, var) in [("m", &slot.m), ("v", &slot.v)] {
                let name = adam::moment_name(kind, i);
                let Some(t) = moments.iter().find(|t| t.name == name) else {
                    return Err(imost_core::Error::InvalidInput(format!("the checkpoint has no `{name}`")).into());
                };
                var.set(&Tensor::from_vec(t.values.clone(), t.shape.as_slice(), var.device())?)?;
            }
        }
        self.step = steps;
        Ok(())
    }
}

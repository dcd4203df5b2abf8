//! A stack of linear layers with ReLU between them (none after the last), with a
//! training forward pass that keeps what the backward pass needs, and the backward
//! pass itself: for y = x·Wᵀ + b, ∂W = ∂yᵀ·x, ∂b = Σ_rows ∂y, ∂x = ∂y·W.

use imost_core::init::LinearInit;
use imost_learners::weights::{NamedTensor, WeightStack};
use ndarray::linalg::general_mat_mul;
use ndarray::{Array1, Array2, ArrayView2, Axis, Zip};

/// One linear layer: weight out × in (the weights file's layout), bias out.
#[derive(Debug, Clone, PartialEq)]
pub struct Layer {
    pub weight: Array2<f32>,
    pub bias: Array1<f32>,
}

impl Layer {
    fn zeros_like(&self) -> Self {
        Self { weight: Array2::zeros(self.weight.raw_dim()), bias: Array1::zeros(self.bias.raw_dim()) }
    }

    /// x·Wᵀ + b for rows `x`.
    fn affine(&self, x: ArrayView2<f32>) -> Array2<f32> {
        let mut out = Array2::zeros((x.nrows(), self.bias.len()));
        out.assign(&self.bias);
        general_mat_mul(1.0, &x, &self.weight.t(), 1.0, &mut out);
        out
    }

    /// The layer's parameters as flat slices, weight first (the optimiser's order).
    pub fn parameters_mut(&mut self) -> [&mut [f32]; 2] {
        [standard_slice(&mut self.weight), standard_slice_1d(&mut self.bias)]
    }

    pub fn parameters(&self) -> [&[f32]; 2] {
        [
            self.weight.as_slice().expect("weights are built in standard layout"),
            self.bias.as_slice().expect("biases are built in standard layout"),
        ]
    }
}

// Every array here is made by `zeros`/`from_shape_vec` and never sliced in place, so
// its memory is contiguous in standard order.
fn standard_slice(a: &mut Array2<f32>) -> &mut [f32] {
    a.as_slice_mut().expect("weights are built in standard layout")
}

fn standard_slice_1d(a: &mut Array1<f32>) -> &mut [f32] {
    a.as_slice_mut().expect("biases are built in standard layout")
}

/// Named linear layers, as one network of a learner.
#[derive(Debug, Clone, PartialEq)]
pub struct Dense {
    /// Prefix of its tensors' names in a weights file.
    name: &'static str,
    pub layers: Vec<Layer>,
}

/// What a training forward pass keeps: the input of every layer but the first (after
/// its ReLU), and the output.
#[derive(Debug)]
pub struct Trace {
    hidden: Vec<Array2<f32>>,
    pub output: Array2<f32>,
}

impl Dense {
    /// The layers `init` describes (as `imost_core::init` draws them for every backend).
    pub fn new(name: &'static str, init: &[LinearInit]) -> imost_core::Result<Self> {
        if init.is_empty() {
            return Err(imost_core::Error::shape(format!("stack `{name}`"), "at least one layer", "none"));
        }
        let layers = init.iter().map(layer_of).collect::<imost_core::Result<_>>()?;
        Ok(Self { name, layers })
    }

    /// Zeroed gradients of the same shapes.
    pub fn zeros_like(&self) -> Vec<Layer> {
        self.layers.iter().map(Layer::zeros_like).collect()
    }

    /// Output rows for input rows `x`.
    pub fn forward(&self, x: ArrayView2<f32>) -> Array2<f32> {
        self.forward_train(x).output
    }

    /// The forward pass, keeping what [`Self::backward`] needs.
    pub fn forward_train(&self, x: ArrayView2<f32>) -> Trace {
        let mut hidden: Vec<Array2<f32>> = Vec::with_capacity(self.layers.len().saturating_sub(1));
        let last = self.layers.len() - 1;
        for (i, layer) in self.layers.iter().enumerate() {
            let input = hidden.last().map_or(x, |h| h.view());
            let mut out = layer.affine(input);
            if i == last {
                return Trace { hidden, output: out };
            }
            out.mapv_inplace(|v| v.max(0.0));
            hidden.push(out);
        }
        unreachable!("a stack has at least one layer")
    }

    /// Adds the parameters' gradients for output gradient `grad_output` into `grads`
    /// and returns the input's gradient. `x` and `trace` are the forward pass's.
    pub fn backward(
        &self,
        x: ArrayView2<f32>,
        trace: &Trace,
        grad_output: Array2<f32>,
        grads: &mut [Layer],
    ) -> Array2<f32> {
        let first = self.backward_to_first(x, trace, grad_output, grads);
        first.dot(&self.layers[0].weight)
    }

    /// [`Self::backward`] for a stack whose input needs no gradient: the first layer's
    /// input product is skipped.
    pub fn accumulate(&self, x: ArrayView2<f32>, trace: &Trace, grad_output: Array2<f32>, grads: &mut [Layer]) {
        self.backward_to_first(x, trace, grad_output, grads);
    }

    /// Accumulates every layer's gradients and returns the gradient at the first
    /// layer's output (before the input product).
    fn backward_to_first(
        &self,
        x: ArrayView2<f32>,
        trace: &Trace,
        grad_output: Array2<f32>,
        grads: &mut [Layer],
    ) -> Array2<f32> {
        let mut grad = grad_output;
        for (i, (layer, acc)) in self.layers.iter().zip(grads.iter_mut()).enumerate().rev() {
            let input = if i == 0 { x } else { trace.hidden[i - 1].view() };
            general_mat_mul(1.0, &grad.t(), &input, 1.0, &mut acc.weight);
            acc.bias += &grad.sum_axis(Axis(0));
            if i == 0 {
                break;
            }
            let mut grad_input = grad.dot(&layer.weight);
            // Through the ReLU: the gradient passes where its output is positive.
            Zip::from(&mut grad_input).and(&trace.hidden[i - 1]).for_each(|g, &h| {
                if h <= 0.0 {
                    *g = 0.0;
                }
            });
            grad = grad_input;
        }
        grad
    }
}

fn layer_of(init: &LinearInit) -> imost_core::Result<Layer> {
    let shape_error = |what: &str, e: ndarray::ShapeError| {
        imost_core::Error::shape(what, format!("{} × {}", init.outputs, init.inputs), e.to_string())
    };
    Ok(Layer {
        weight: Array2::from_shape_vec((init.outputs, init.inputs), init.weight.clone())
            .map_err(|e| shape_error("layer weight", e))?,
        bias: Array1::from_shape_vec(init.outputs, init.bias.clone()).map_err(|e| shape_error("layer bias", e))?,
    })
}

impl WeightStack for Dense {
    fn export(&self) -> imost_core::Result<Vec<NamedTensor>> {
        let layers: Vec<LinearInit> = self
            .layers
            .iter()
            .map(|l| LinearInit {
                inputs: l.weight.ncols(),
                outputs: l.weight.nrows(),
                weight: l.weight.iter().copied().collect(),
                bias: l.bias.to_vec(),
            })
            .collect();
        Ok(imost_learners::weights::stack_tensors(self.name, &layers))
    }

    fn import(&mut self, tensors: &[NamedTensor]) -> imost_core::Result<()> {
        let layers = imost_learners::weights::stack_layers(self.name, tensors);
        let layers = layers.iter().map(layer_of).collect::<imost_core::Result<Vec<_>>>()?;
        if layers.len() != self.layers.len() {
            return Err(imost_core::Error::shape(
                format!("stack `{}`", self.name),
                format!("{} layers", self.layers.len()),
                format!("{} layers", layers.len()),
            ));
        }
        self.layers = layers;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Central differences of a scalar loss, against the backward pass.
    #[test]
    fn backward_matches_finite_differences() {
        let init = imost_core::init::mlp(3, "test.dense", &[3, 5, 2]);
        let mut dense = Dense::new("t", &init).expect("layers");
        let x = Array2::from_shape_fn((4, 3), |(r, c)| ((r * 3 + c) as f32 * 0.37).sin());
        // loss = Σ out ⊙ target, so ∂loss/∂out = target.
        let target = Array2::from_shape_fn((4, 2), |(r, c)| (r as f32 - c as f32) * 0.5 + 0.1);
        let loss = |d: &Dense| (d.forward(x.view()) * &target).sum();
        let trace = dense.forward_train(x.view());
        let mut grads = dense.zeros_like();
        let grad_x = dense.backward(x.view(), &trace, target.clone(), &mut grads);
        // Small enough that no ReLU input of this seeded data changes sign.
        let h = 1e-3;
        for (layer, grad) in grads.iter().enumerate() {
            for p in 0..2 {
                let analytic = grad.parameters()[p].to_vec();
                for (k, &a) in analytic.iter().enumerate() {
                    let original = dense.layers[layer].parameters()[p][k];
                    dense.layers[layer].parameters_mut()[p][k] = original + h;
                    let up = loss(&dense);
                    dense.layers[layer].parameters_mut()[p][k] = original - h;
                    let down = loss(&dense);
                    dense.layers[layer].parameters_mut()[p][k] = original;
                    let numeric = (up - down) / (2.0 * h);
                    assert!((a - numeric).abs() < 2e-3, "layer {layer} param {p}[{k}]: {a} vs {numeric}");
                }
            }
        }
        for r in 0..4 {
            for c in 0..3 {
                let mut shifted = x.clone();
                shifted[[r, c]] += h;
                let up = (dense.forward(shifted.view()) * &target).sum();
                shifted[[r, c]] -= 2.0 * h;
                let down = (dense.forward(shifted.view()) * &target).sum();
                let numeric = (up - down) / (2.0 * h);
                assert!((grad_x[[r, c]] - numeric).abs() < 2e-3, "x[{r},{c}]: {} vs {numeric}", grad_x[[r, c]]);
            }
        }
    }

    #[test]
    fn weights_round_trip_through_the_file_layout() {
        let init = imost_core::init::mlp(1, "test.dense", &[4, 3, 1]);
        let dense = Dense::new("t", &init).expect("layers");
        let mut other = Dense::new("t", &imost_core::init::mlp(2, "test.dense", &[4, 3, 1])).expect("layers");
        assert_ne!(dense, other);
        other.import(&dense.export().expect("export")).expect("import");
        assert_eq!(dense, other);
    }
}

//! A stack of linear layers with ReLU between them (none after the last), with a
//! training forward pass that keeps what the backward pass needs, and the backward
//! pass itself: for y = x·Wᵀ + b, ∂W = ∂yᵀ·x, ∂b = Σ_rows ∂y, ∂x = ∂y·W. Every product
//! is `imost_kernels::gemm_thin` (no packing on these thin shapes), split over the
//! caller's rayon threads, bit for bit one thread's.

use imost_core::FeatureMap;
use imost_core::init::LinearInit;
use imost_kernels::{bias_rows, gemm_thin};
use imost_learners::batch::check_map;
use imost_learners::weights::{NamedTensor, WeightStack};
use ndarray::{Array1, Array2, ArrayView2, Axis, s};
use rayon::prelude::*;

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
        // Row by row: ndarray's broadcasting `assign` walks this one column-wise.
        let mut out = Array2::zeros((x.nrows(), self.bias.len()));
        for mut row in out.rows_mut() {
            row.assign(&self.bias);
        }
        gemm_thin(1.0, x, self.weight.t(), 1.0, out.view_mut());
        out
    }

    /// W·x + b for columns `x` (inputs × pixels). Each output is [`Self::affine`]'s bit
    /// for bit: the product sums the same terms in the same order over the inputs.
    fn affine_columns(&self, x: ArrayView2<f32>) -> Array2<f32> {
        self.affine_columns_first(x, self.bias.len())
    }

    /// The first `outputs` rows of [`Self::affine_columns`], the same bits: each output
    /// row is its own sum.
    fn affine_columns_first(&self, x: ArrayView2<f32>, outputs: usize) -> Array2<f32> {
        let bias = self.bias.as_slice().expect("biases are built in standard layout");
        let mut out = bias_rows(&bias[..outputs], x.ncols());
        gemm_thin(1.0, self.weight.slice(s![..outputs, ..]), x, 1.0, out.view_mut());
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

    /// Output columns for input columns `x` (channels × pixels, a feature map's own
    /// layout, so inference transposes nothing), equal to [`Self::forward`]'s rows bit
    /// for bit.
    pub fn forward_columns(&self, x: ArrayView2<f32>) -> Array2<f32> {
        let outputs = self.layers.last().map_or(0, |layer| layer.bias.len());
        self.forward_columns_first(x, outputs)
    }

    /// The first `outputs` rows of [`Self::forward_columns`] (the VAE's μ without its
    /// log-variance), the same bits, the last layer's other rows not computed.
    pub fn forward_columns_first(&self, x: ArrayView2<f32>, outputs: usize) -> Array2<f32> {
        let last = self.layers.len() - 1;
        let affine = |i: usize, input: ArrayView2<f32>| {
            let layer = &self.layers[i];
            if i == last { layer.affine_columns_first(input, outputs) } else { layer.affine_columns(input) }
        };
        let mut out = affine(0, x);
        for i in 1..self.layers.len() {
            out.mapv_inplace(relu);
            out = affine(i, out.view());
        }
        out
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
            out.mapv_inplace(relu);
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
        input_gradient(first.view(), &self.layers[0])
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
            gemm_thin(1.0, grad.t(), input, 1.0, acc.weight.view_mut());
            acc.bias += &grad.sum_axis(Axis(0));
            if i == 0 {
                break;
            }
            let mut grad_input = input_gradient(grad.view(), layer);
            // Through the ReLU: the gradient passes where its output is positive. A select,
            // not a branch: the sign of a ReLU's output is a coin toss the branch predictor
            // loses (this loop was half the step), and over slices it vectorises.
            let hidden = trace.hidden[i - 1].as_slice().expect("built in standard layout");
            let grads = grad_input.as_slice_mut().expect("built in standard layout");
            for (g, &h) in grads.iter_mut().zip(hidden) {
                *g = if h <= 0.0 { 0.0 } else { *g };
            }
            grad = grad_input;
        }
        grad
    }
}

/// ∂x = ∂y·W for a layer's output gradient `grad`.
fn input_gradient(grad: ArrayView2<f32>, layer: &Layer) -> Array2<f32> {
    let mut out = Array2::zeros((grad.nrows(), layer.weight.ncols()));
    gemm_thin(1.0, grad, layer.weight.view(), 0.0, out.view_mut());
    out
}

fn relu(v: f32) -> f32 {
    v.max(0.0)
}

/// Pixels per block of inference: the widest layer's block (256 channels × 1024 pixels
/// × 4 bytes) stays in one core's 1 MiB L2 between the product, the bias and the ReLU.
pub const INFERENCE_BLOCK: usize = 1024;

/// Runs `pass(columns)` over blocks of [`INFERENCE_BLOCK`] pixels of `features`, viewed
/// in place as channels × pixels, the blocks spread over the current rayon pool, and
/// concatenates its per-pixel traversability and
/// reconstruction error; refuses a map of another width or with a non-finite value first.
pub fn infer_columns(
    features: &FeatureMap,
    d: usize,
    pass: impl Fn(ArrayView2<f32>) -> (Vec<f32>, Vec<f32>) + Sync,
) -> imost_core::Result<(Vec<f32>, Vec<f32>)> {
    check_map(features, d)?;
    let n = features.pixel_count();
    let map = ArrayView2::from_shape((d, n), features.data())
        .map_err(|e| imost_core::Error::shape("feature map", format!("{d} × {n}"), e.to_string()))?;
    let blocks: Vec<(Vec<f32>, Vec<f32>)> = (0..n.div_ceil(INFERENCE_BLOCK))
        .into_par_iter()
        .map(|b| pass(map.slice(s![.., b * INFERENCE_BLOCK..((b + 1) * INFERENCE_BLOCK).min(n)])))
        .collect();
    let (mut trav, mut reco) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for (t, r) in blocks {
        trav.extend(t);
        reco.extend(r);
    }
    Ok((trav, reco))
}

/// Each column's mean square of `output − x` over its rows, with the rows summed in
/// order as the row-major path sums a row, so both give the same bits.
pub fn mean_square_columns(output: ArrayView2<f32>, x: ArrayView2<f32>) -> Vec<f32> {
    let mut sums = vec![0.0f32; x.ncols()];
    for (o, x) in output.rows().into_iter().zip(x.rows()) {
        for ((sum, &o), &x) in sums.iter_mut().zip(o).zip(x) {
            *sum += (o - x) * (o - x);
        }
    }
    let d = x.nrows() as f32;
    sums.iter_mut().for_each(|sum| *sum /= d);
    sums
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

    /// The column path over a map's own layout against the row path, exactly, across
    /// widths above the product's K block (d = 384) and a partial last block.
    #[test]
    fn columns_give_the_rows_bits() {
        for (seed, widths) in [(4, vec![3, 5, 2]), (5, vec![32, 256, 32, 33]), (6, vec![384, 64, 33])] {
            let dense = Dense::new("t", &imost_core::init::mlp(seed, "test.dense", &widths)).expect("layers");
            let pixels = INFERENCE_BLOCK + 333;
            let rows = Array2::from_shape_fn((pixels, widths[0]), |(r, c)| ((r * 7 + c * 13) as f32 * 0.01).sin());
            let columns = rows.t().as_standard_layout().into_owned();
            let by_rows = dense.forward(rows.view());
            let by_columns = dense.forward_columns(columns.view());
            assert_eq!(by_rows.t(), by_columns, "widths {widths:?}");
            let map = FeatureMap::new(widths[0], 1, pixels, columns.iter().copied().collect()).expect("d × 1 × n");
            let (first, squares) = infer_columns(&map, widths[0], |x| {
                (dense.forward_columns(x).row(0).to_vec(), mean_square_columns(x.mapv(f32::cos).view(), x))
            })
            .expect("a valid map");
            assert_eq!(first, by_rows.column(0).to_vec());
            let d = widths[0] as f32;
            let row_squares: Vec<f32> = rows
                .rows()
                .into_iter()
                .map(|r| r.iter().map(|&v| (v.cos() - v) * (v.cos() - v)).sum::<f32>() / d)
                .collect();
            assert_eq!(squares, row_squares);
        }
        let wrong = FeatureMap::new(2, 1, 4, vec![0.0; 8]).expect("2 × 1 × 4");
        assert!(infer_columns(&wrong, 3, |_| (vec![], vec![])).is_err());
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

//! Multi-layer perceptron with batched forward and backward passes over flat parameters.
//!
//! Layout. Parameters live in one `Vec<f32>`, layer after layer: the weight matrix `W` (out x in,
//! column-major, so column `j` holds the weights leaving input `j`), then the bias `b` (out).
//! Activations are `features x batch` column-major, so every sample is one contiguous column and
//! a batch of rows `input[i*in..(i+1)*in]` is used as-is. A layer computes `Z = W · X + b·1ᵀ`
//! and its backward `δ · Xᵀ` and `Wᵀ · δ` with the kernels of [`super::dense`]: per sample with the
//! bias and activation fused in for narrow layers, as GEMMs over the batch for large ones.

use super::Activation;
use super::dense;
use super::error::{NnError, first_non_finite};
use super::init::orthogonal;
use serde::{Deserialize, Serialize};

/// Shape of an MLP: input -> hidden... -> output (linear output layer).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MlpSpec {
    /// Input features per sample.
    pub input: usize,
    /// Widths of the hidden layers, first to last (may be empty: a linear model).
    pub hidden: Vec<usize>,
    /// Outputs per sample (no activation on the output layer).
    pub output: usize,
    /// Activation after every hidden layer.
    pub activation: Activation,
}

impl MlpSpec {
    /// Checks that every layer has a non-zero width.
    pub fn validate(&self) -> Result<(), NnError> {
        if self.input == 0 {
            return Err(NnError::ZeroWidth {
                layer: "input".into(),
            });
        }
        if let Some(i) = self.hidden.iter().position(|&h| h == 0) {
            return Err(NnError::ZeroWidth {
                layer: format!("hidden[{i}]"),
            });
        }
        if self.output == 0 {
            return Err(NnError::ZeroWidth {
                layer: "output".into(),
            });
        }
        Ok(())
    }

    /// Layer widths from input to output.
    fn widths(&self) -> Vec<usize> {
        let mut widths = Vec::with_capacity(self.hidden.len() + 2);
        widths.push(self.input);
        widths.extend_from_slice(&self.hidden);
        widths.push(self.output);
        widths
    }

    /// Length of the flat parameter vector of a network with this spec.
    pub fn num_params(&self) -> usize {
        // Layer by layer without building the width list: this runs on every set_params.
        let mut total = 0;
        let mut inputs = self.input;
        for &width in self.hidden.iter().chain(std::iter::once(&self.output)) {
            total += width * inputs + width;
            inputs = width;
        }
        total
    }
}

/// Where one layer's parameters sit in the flat vector.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Layer {
    inputs: usize,
    outputs: usize,
    /// Start of `W` (out x in, column-major).
    weight_offset: usize,
    /// Start of `b` (out).
    bias_offset: usize,
}

/// Parameters stored as ONE flat `Vec<f32>` (layer by layer: W column-major (out x in), then b).
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp {
    spec: MlpSpec,
    params: Vec<f32>,
    layers: Vec<Layer>,
}

fn layout(spec: &MlpSpec) -> Vec<Layer> {
    let mut offset = 0;
    spec.widths()
        .windows(2)
        .map(|w| {
            let layer = Layer {
                inputs: w[0],
                outputs: w[1],
                weight_offset: offset,
                bias_offset: offset + w[0] * w[1],
            };
            offset += w[0] * w[1] + w[1];
            layer
        })
        .collect()
}

impl Mlp {
    /// Orthogonal init of every weight matrix (hidden layers with `hidden_gain`, output layer with
    /// `output_gain`), zero biases.
    ///
    /// # Panics
    /// If the spec has a zero-width layer (check with [`MlpSpec::validate`] first when the spec
    /// comes from user input).
    pub fn new(
        spec: MlpSpec,
        hidden_gain: f32,
        output_gain: f32,
        rng: &mut impl rand::Rng,
    ) -> Self {
        if let Err(e) = spec.validate() {
            panic!("Mlp::new: {e}");
        }
        let layers = layout(&spec);
        let mut params = vec![0.0; spec.num_params()];
        let last = layers.len() - 1;
        for (l, layer) in layers.iter().enumerate() {
            let gain = if l == last { output_gain } else { hidden_gain };
            let weights = &mut params[layer.weight_offset..layer.bias_offset];
            orthogonal(weights, layer.outputs, layer.inputs, gain, rng);
        }
        Mlp {
            spec,
            params,
            layers,
        }
    }

    /// A network with the given flat parameters (length and finiteness checked).
    pub fn from_params(spec: MlpSpec, params: Vec<f32>) -> Result<Self, NnError> {
        spec.validate()?;
        check_params(&spec, &params)?;
        let layers = layout(&spec);
        Ok(Mlp {
            spec,
            params,
            layers,
        })
    }

    /// The network's shape.
    pub fn spec(&self) -> &MlpSpec {
        &self.spec
    }

    /// Input features per sample.
    pub fn input_dim(&self) -> usize {
        self.spec.input
    }

    /// Outputs per sample.
    pub fn output_dim(&self) -> usize {
        self.spec.output
    }

    /// Length of the flat parameter vector.
    pub fn num_params(&self) -> usize {
        self.params.len()
    }

    /// The flat parameter vector.
    pub fn params(&self) -> &[f32] {
        &self.params
    }

    /// The flat parameter vector, for in-place optimiser steps.
    pub fn params_mut(&mut self) -> &mut [f32] {
        &mut self.params
    }

    /// Replaces every parameter (e.g. with broadcast weights); length and finiteness checked, and
    /// nothing changes on error.
    pub fn set_params(&mut self, flat: &[f32]) -> Result<(), NnError> {
        check_params(&self.spec, flat)?;
        self.params.copy_from_slice(flat);
        Ok(())
    }

    /// [`Mlp::forward`] in passes of at most `chunk_rows` samples, appending every output to
    /// `out`: the same values (a sample's output does not depend on the others in its pass) with
    /// `ws` sized for `chunk_rows` samples instead of `batch`.
    ///
    /// # Panics
    /// If `input` does not hold `batch` samples or `chunk_rows` is 0.
    pub fn forward_chunked(
        &self,
        input: &[f32],
        batch: usize,
        chunk_rows: usize,
        ws: &mut MlpWorkspace,
        out: &mut Vec<f32>,
    ) {
        assert!(chunk_rows > 0, "mlp forward_chunked: chunk_rows = 0");
        assert_eq!(
            input.len(),
            batch * self.spec.input,
            "mlp forward_chunked: input length for batch = {batch}, input_dim = {}",
            self.spec.input
        );
        for chunk in input.chunks(chunk_rows * self.spec.input) {
            let rows = chunk.len() / self.spec.input;
            out.extend_from_slice(self.forward(chunk, rows, ws));
        }
    }

    /// Batched forward. `input` is batch*input_dim, sample-contiguous (row i = input[i*in..(i+1)*in]).
    /// Returns the output slice (batch*output_dim, sample-contiguous) held in `ws`. No allocation
    /// once ws has grown to `batch`.
    ///
    /// # Panics
    /// If `input.len() != batch * input_dim`.
    pub fn forward<'w>(&self, input: &[f32], batch: usize, ws: &'w mut MlpWorkspace) -> &'w [f32] {
        assert_eq!(
            input.len(),
            batch * self.spec.input,
            "mlp forward: input length for batch = {batch}, input_dim = {}",
            self.spec.input
        );
        ws.prepare(&self.layers, batch);
        ws.activations[..input.len()].copy_from_slice(input);
        let last = self.layers.len() - 1;
        for (l, layer) in self.layers.iter().enumerate() {
            let (before, after) = ws.activations.split_at_mut(ws.offsets[l + 1] * batch);
            let x = &before[ws.offsets[l] * batch..];
            let z = &mut after[..layer.outputs * batch];
            let weights = &self.params[layer.weight_offset..layer.bias_offset];
            let transposed = &mut ws.transposed[..layer.outputs * layer.inputs];
            if dense::needs_transpose(layer.outputs) {
                dense::transpose_into(weights, layer.outputs, layer.inputs, transposed);
            }
            let product = dense::Product {
                a: weights,
                a_t: transposed,
                rows: layer.outputs,
                cols: layer.inputs,
                bias: Some(&self.params[layer.bias_offset..layer.bias_offset + layer.outputs]),
                activation: (l != last).then_some(self.spec.activation),
            };
            dense::apply(&product, x, z);
        }
        ws.batch = Some(batch);
        let out_start = ws.offsets[self.layers.len()] * batch;
        &ws.activations[out_start..out_start + self.spec.output * batch]
    }

    /// Backward through the activations cached in `ws` by the last forward (same batch).
    /// `grad_output` is batch*output_dim. ADDS parameter gradients into `grads` (len num_params) —
    /// callers zero it — and writes d loss / d input into `grad_input` (batch*input_dim) if Some.
    ///
    /// # Panics
    /// If `ws` holds no forward pass of this network, or a slice has the wrong length.
    pub fn backward(
        &self,
        ws: &mut MlpWorkspace,
        grad_output: &[f32],
        grads: &mut [f32],
        mut grad_input: Option<&mut [f32]>,
    ) {
        let batch = ws
            .batch
            .expect("mlp backward: the workspace holds no forward pass");
        assert!(
            ws.offsets.len() == self.layers.len() + 2
                && ws.offsets[1] == self.spec.input
                && ws
                    .offsets
                    .windows(2)
                    .skip(1)
                    .zip(&self.layers)
                    .all(|(o, layer)| o[1] - o[0] == layer.outputs),
            "mlp backward: the workspace's last forward was of a different network"
        );
        assert_eq!(
            grad_output.len(),
            batch * self.spec.output,
            "mlp backward: grad_output length"
        );
        assert_eq!(grads.len(), self.params.len(), "mlp backward: grads length");
        if let Some(gi) = grad_input.as_deref() {
            assert_eq!(
                gi.len(),
                batch * self.spec.input,
                "mlp backward: grad_input length"
            );
        }
        let MlpWorkspace {
            activations,
            offsets,
            delta,
            delta_next,
            transposed,
            ..
        } = ws;
        delta[..grad_output.len()].copy_from_slice(grad_output);
        let last = self.layers.len() - 1;
        for (l, layer) in self.layers.iter().enumerate().rev() {
            let n_out = layer.outputs * batch;
            // delta holds d loss / d a_l; for hidden layers turn it into d loss / d z_l.
            if l != last {
                let a = &activations[offsets[l + 1] * batch..][..n_out];
                let d = &mut delta[..n_out];
                match self.spec.activation {
                    Activation::Tanh => d.iter_mut().zip(a).for_each(|(d, a)| *d *= 1.0 - a * a),
                    Activation::Relu => d.iter_mut().zip(a).for_each(|(d, a)| {
                        if *a <= 0.0 {
                            *d = 0.0;
                        }
                    }),
                }
            }
            let d = &delta[..n_out];
            let x = &activations[offsets[l] * batch..][..layer.inputs * batch];
            let (grad_w, grad_b) = grads[layer.weight_offset..layer.bias_offset + layer.outputs]
                .split_at_mut(layer.bias_offset - layer.weight_offset);
            // dW += δ · Xᵀ
            dense::accumulate_outer(d, x, layer.outputs, layer.inputs, grad_w, transposed);
            // db += Σ_samples δ
            for column in d.chunks_exact(layer.outputs) {
                grad_b.iter_mut().zip(column).for_each(|(g, v)| *g += v);
            }
            // d loss / d x = Wᵀ · δ, into the next buffer or the caller's grad_input.
            let target: &mut [f32] = if l > 0 {
                &mut delta_next[..layer.inputs * batch]
            } else if let Some(gi) = grad_input.as_deref_mut() {
                gi
            } else {
                break;
            };
            let weights = &self.params[layer.weight_offset..layer.bias_offset];
            let transposed = &mut transposed[..layer.outputs * layer.inputs];
            dense::transpose_into(weights, layer.outputs, layer.inputs, transposed);
            let product = dense::Product {
                a: transposed,
                a_t: weights,
                rows: layer.inputs,
                cols: layer.outputs,
                bias: None,
                activation: None,
            };
            dense::apply(&product, d, target);
            std::mem::swap(delta, delta_next);
        }
    }
}

fn check_params(spec: &MlpSpec, params: &[f32]) -> Result<(), NnError> {
    let expected = spec.num_params();
    if params.len() != expected {
        return Err(NnError::ParamLength {
            expected,
            got: params.len(),
        });
    }
    if let Some(index) = first_non_finite(params) {
        return Err(NnError::NonFinite { index });
    }
    Ok(())
}

/// Reusable per-layer buffers of [`Mlp::forward`] and [`Mlp::backward`].
///
/// One workspace serves any network and batch size; it grows to the largest seen and then stops
/// allocating. Backward reads the activations of the most recent forward.
#[derive(Debug, Default)]
pub struct MlpWorkspace {
    /// The input copy, then every layer's output, each `width x batch` column-major.
    activations: Vec<f32>,
    /// Start of layer `l`'s activations in units of `batch` (index 0: the input).
    offsets: Vec<usize>,
    /// Backward scratch: gradient w.r.t. the current layer's output, and the one below.
    delta: Vec<f32>,
    delta_next: Vec<f32>,
    /// A transposed weight matrix (narrow layers read weights row by row).
    transposed: Vec<f32>,
    /// Batch size of the last forward (`None` before the first).
    batch: Option<usize>,
}

impl MlpWorkspace {
    /// An empty workspace (buffers grow on first use).
    pub fn new() -> Self {
        Self::default()
    }

    fn prepare(&mut self, layers: &[Layer], batch: usize) {
        self.offsets.clear();
        self.offsets.push(0);
        let mut total = layers[0].inputs;
        let mut widest = layers[0].inputs;
        let mut largest = 0;
        for layer in layers {
            largest = largest.max(layer.inputs * layer.outputs);
            self.offsets.push(total);
            total += layer.outputs;
            widest = widest.max(layer.outputs);
        }
        self.offsets.push(total);
        // resize only reallocates when growing past the capacity.
        self.activations.resize(total * batch, 0.0);
        self.delta.resize(widest * batch, 0.0);
        self.delta_next.resize(widest * batch, 0.0);
        self.transposed.resize(largest, 0.0);
        self.batch = None;
    }
}

#[cfg(test)]
mod chunk_tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn chunked_forward_passes_give_the_outputs_of_one_pass() {
        let spec = MlpSpec {
            input: 9,
            hidden: vec![64, 64],
            output: 1,
            activation: Activation::Tanh,
        };
        let net = Mlp::new(
            spec,
            2f32.sqrt(),
            1.0,
            &mut rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(3),
        );
        let batch = 1000;
        let input: Vec<f32> = (0..batch * 9)
            .map(|i| ((i * 37) % 101) as f32 / 50.0 - 1.0)
            .collect();
        let mut ws = MlpWorkspace::new();
        let whole: Vec<u32> = net
            .forward(&input, batch, &mut ws)
            .iter()
            .map(|v| v.to_bits())
            .collect();
        for chunk in [1, 7, 256, 999, 1000, 4096] {
            let mut out = Vec::new();
            net.forward_chunked(&input, batch, chunk, &mut MlpWorkspace::new(), &mut out);
            let bits: Vec<u32> = out.iter().map(|v| v.to_bits()).collect();
            assert!(bits == whole, "chunks of {chunk} rows");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;

    fn spec(activation: Activation) -> MlpSpec {
        MlpSpec {
            input: 3,
            hidden: vec![5, 4],
            output: 2,
            activation,
        }
    }

    /// Independent f64 forward of the same parameter layout, sample by sample, with std tanh.
    fn reference_forward(spec: &MlpSpec, params: &[f64], x: &[f64]) -> Vec<f64> {
        let widths = spec.widths();
        let mut offset = 0;
        let mut a = x.to_vec();
        for (l, w) in widths.windows(2).enumerate() {
            let (n_in, n_out) = (w[0], w[1]);
            let weights = &params[offset..offset + n_in * n_out];
            let bias = &params[offset + n_in * n_out..offset + n_in * n_out + n_out];
            offset += n_in * n_out + n_out;
            let mut z: Vec<f64> = (0..n_out)
                .map(|r| {
                    bias[r]
                        + (0..n_in)
                            .map(|c| weights[c * n_out + r] * a[c])
                            .sum::<f64>()
                })
                .collect();
            if l + 2 < widths.len() {
                for v in &mut z {
                    *v = match spec.activation {
                        Activation::Tanh => v.tanh(),
                        Activation::Relu => v.max(0.0),
                    };
                }
            }
            a = z;
        }
        a
    }

    /// Loss = Σ_i Σ_o c[i, o] · out[i, o] over the batch, in f64.
    fn reference_loss(spec: &MlpSpec, params: &[f64], inputs: &[f64], c: &[f64]) -> f64 {
        inputs
            .chunks(spec.input)
            .zip(c.chunks(spec.output))
            .map(|(x, c)| {
                reference_forward(spec, params, x)
                    .iter()
                    .zip(c)
                    .map(|(o, c)| o * c)
                    .sum::<f64>()
            })
            .sum()
    }

    fn relative_error(a: f64, b: f64) -> f64 {
        (a - b).abs() / a.abs().max(b.abs()).max(1e-3)
    }

    /// Analytic f32 gradients (parameters and inputs) against central differences of the f64
    /// reference network (h = 1e-5, truncation error ~1e-10).
    fn gradient_check(spec: MlpSpec, seed: u64) {
        let activation = spec.activation;
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let mut net = Mlp::new(spec.clone(), 1.4, 1.0, &mut rng);
        // Non-zero biases so they are exercised too.
        for p in net.params_mut() {
            *p += rng.random_range(-0.3..0.3);
        }
        let batch = 6;
        let inputs: Vec<f32> = (0..batch * spec.input)
            .map(|_| rng.random_range(-1.5..1.5))
            .collect();
        let c: Vec<f32> = (0..batch * spec.output)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();

        let mut ws = MlpWorkspace::new();
        net.forward(&inputs, batch, &mut ws);
        let mut grads = vec![0.0; net.num_params()];
        let mut grad_input = vec![0.0; inputs.len()];
        net.backward(&mut ws, &c, &mut grads, Some(&mut grad_input));

        let p64: Vec<f64> = net.params().iter().map(|&v| f64::from(v)).collect();
        let x64: Vec<f64> = inputs.iter().map(|&v| f64::from(v)).collect();
        let c64: Vec<f64> = c.iter().map(|&v| f64::from(v)).collect();
        let h = 1e-5;
        for j in 0..p64.len() {
            let (mut plus, mut minus) = (p64.clone(), p64.clone());
            plus[j] += h;
            minus[j] -= h;
            let fd = (reference_loss(&spec, &plus, &x64, &c64)
                - reference_loss(&spec, &minus, &x64, &c64))
                / (2.0 * h);
            let err = relative_error(f64::from(grads[j]), fd);
            assert!(
                err < 1e-3,
                "{activation:?} param {j}: analytic {} fd {fd}",
                grads[j]
            );
        }
        for j in 0..x64.len() {
            let (mut plus, mut minus) = (x64.clone(), x64.clone());
            plus[j] += h;
            minus[j] -= h;
            let fd = (reference_loss(&spec, &p64, &plus, &c64)
                - reference_loss(&spec, &p64, &minus, &c64))
                / (2.0 * h);
            let err = relative_error(f64::from(grad_input[j]), fd);
            assert!(
                err < 1e-3,
                "{activation:?} input {j}: analytic {} fd {fd}",
                grad_input[j]
            );
        }
    }

    #[test]
    fn tanh_gradients_match_finite_differences() {
        gradient_check(spec(Activation::Tanh), 11);
    }

    #[test]
    fn relu_gradients_match_finite_differences() {
        gradient_check(spec(Activation::Relu), 12);
    }

    /// The 9 -> 16 layer takes the wide (column) kernel, the 16 -> 16 one the GEMM path, the single
    /// output the narrow (dot product) kernel, forward and backward.
    fn wide_spec(activation: Activation) -> MlpSpec {
        MlpSpec {
            input: 9,
            hidden: vec![16, 16],
            output: 1,
            activation,
        }
    }

    #[test]
    fn wide_layer_gradients_match_finite_differences() {
        gradient_check(wide_spec(Activation::Tanh), 13);
        gradient_check(wide_spec(Activation::Relu), 14);
    }

    #[test]
    fn forward_matches_the_f64_reference_for_every_sample() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(5);
        for activation in [Activation::Tanh, Activation::Relu] {
            for spec in [spec(activation), wide_spec(activation)] {
                let (n_in, n_out) = (spec.input, spec.output);
                let net = Mlp::new(spec.clone(), 1.0, 1.0, &mut rng);
                let batch = 37;
                let inputs: Vec<f32> = (0..batch * n_in)
                    .map(|_| rng.random_range(-2.0..2.0))
                    .collect();
                let mut ws = MlpWorkspace::new();
                let out = net.forward(&inputs, batch, &mut ws).to_vec();
                assert_eq!(out.len(), batch * n_out);
                let p64: Vec<f64> = net.params().iter().map(|&v| f64::from(v)).collect();
                for i in 0..batch {
                    let x: Vec<f64> = inputs[i * n_in..(i + 1) * n_in]
                        .iter()
                        .map(|&v| f64::from(v))
                        .collect();
                    let expect = reference_forward(&spec, &p64, &x);
                    for o in 0..n_out {
                        let got = f64::from(out[i * n_out + o]);
                        assert!(
                            (got - expect[o]).abs() < 1e-5,
                            "{spec:?} sample {i}: {got} vs {}",
                            expect[o]
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn backward_adds_into_grads_and_workspace_reuse_is_consistent() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(9);
        let net = Mlp::new(spec(Activation::Tanh), 1.0, 1.0, &mut rng);
        let inputs: Vec<f32> = (0..4 * 3).map(|i| i as f32 * 0.1 - 0.5).collect();
        let g_out = vec![1.0; 4 * 2];
        let mut ws = MlpWorkspace::new();
        // A larger batch first, so the workspace is reused at a smaller size.
        net.forward(&vec![0.2; 50 * 3], 50, &mut ws);
        let single = net.forward(&inputs, 4, &mut ws).to_vec();
        let mut once = vec![0.0; net.num_params()];
        net.backward(&mut ws, &g_out, &mut once, None);
        let mut twice = vec![0.0; net.num_params()];
        net.backward(&mut ws, &g_out, &mut twice, None);
        net.backward(&mut ws, &g_out, &mut twice, None);
        for (a, b) in once.iter().zip(&twice) {
            assert!((2.0 * a - b).abs() <= 1e-6 * a.abs().max(1.0));
        }
        // Each sample's output does not depend on the rest of the batch.
        for i in 0..4 {
            let alone = net
                .forward(&inputs[i * 3..(i + 1) * 3], 1, &mut MlpWorkspace::new())
                .to_vec();
            assert!(
                (alone[0] - single[i * 2]).abs() < 1e-6
                    && (alone[1] - single[i * 2 + 1]).abs() < 1e-6
            );
        }
        assert!(net.forward(&[], 0, &mut ws).is_empty());
    }

    #[test]
    fn workspace_stops_allocating_once_grown() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(8);
        let net = Mlp::new(wide_spec(Activation::Tanh), 1.0, 1.0, &mut rng);
        let mut ws = MlpWorkspace::new();
        let input = vec![0.1; 64 * 9];
        let mut grads = vec![0.0; net.num_params()];
        net.forward(&input, 64, &mut ws);
        net.backward(&mut ws, &[1.0; 64], &mut grads, None);
        let buffers = |ws: &MlpWorkspace| {
            [
                ws.activations.as_ptr(),
                ws.delta.as_ptr(),
                ws.delta_next.as_ptr(),
                ws.transposed.as_ptr(),
            ]
        };
        // delta and delta_next swap roles in backward; compare as a set.
        let mut before = buffers(&ws);
        for batch in [64, 17, 64, 1] {
            net.forward(&input[..batch * 9], batch, &mut ws);
            net.backward(&mut ws, &vec![1.0; batch], &mut grads, None);
        }
        let mut after = buffers(&ws);
        before.sort();
        after.sort();
        assert_eq!(before, after, "a buffer was reallocated");
    }

    #[test]
    #[should_panic(expected = "different network")]
    fn backward_refuses_a_workspace_of_another_network() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(8);
        let a = Mlp::new(spec(Activation::Tanh), 1.0, 1.0, &mut rng);
        let b = Mlp::new(
            MlpSpec {
                hidden: vec![6, 4],
                ..spec(Activation::Tanh)
            },
            1.0,
            1.0,
            &mut rng,
        );
        let mut ws = MlpWorkspace::new();
        a.forward(&[0.0; 3], 1, &mut ws);
        let mut grads = vec![0.0; b.num_params()];
        b.backward(&mut ws, &[0.0; 2], &mut grads, None);
    }

    #[test]
    fn flat_params_round_trip_and_validation() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
        let s = spec(Activation::Tanh);
        // 3*5+5 + 5*4+4 + 4*2+2
        assert_eq!(s.num_params(), 54);
        let net = Mlp::new(s.clone(), 1.0, 0.01, &mut rng);
        let copy = Mlp::from_params(s.clone(), net.params().to_vec()).unwrap();
        assert_eq!(copy, net);
        let mut other = Mlp::new(s.clone(), 1.0, 1.0, &mut rng);
        assert_ne!(other.params(), net.params());
        other.set_params(net.params()).unwrap();
        assert_eq!(other.params(), net.params());
        let x = [0.1, -0.2, 0.3];
        assert_eq!(
            other.forward(&x, 1, &mut MlpWorkspace::new()),
            net.forward(&x, 1, &mut MlpWorkspace::new())
        );

        assert_eq!(
            Mlp::from_params(s.clone(), vec![0.0; 53]),
            Err(NnError::ParamLength {
                expected: 54,
                got: 53
            })
        );
        let mut bad = vec![0.0; 54];
        bad[17] = f32::INFINITY;
        assert_eq!(
            Mlp::from_params(s.clone(), bad.clone()),
            Err(NnError::NonFinite { index: 17 })
        );
        assert_eq!(
            other.set_params(&bad),
            Err(NnError::NonFinite { index: 17 })
        );
        assert_eq!(
            other.params(),
            net.params(),
            "failed set_params must not change anything"
        );
        let zero = MlpSpec {
            hidden: vec![4, 0],
            ..s
        };
        assert_eq!(
            Mlp::from_params(zero, vec![]),
            Err(NnError::ZeroWidth {
                layer: "hidden[1]".into()
            })
        );
    }

    #[test]
    fn init_is_orthogonal_per_layer_with_zero_biases() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);
        let s = MlpSpec {
            input: 8,
            hidden: vec![64],
            output: 5,
            activation: Activation::Tanh,
        };
        let gain = 2f32.sqrt();
        let net = Mlp::new(s, gain, 0.01, &mut rng);
        let p = net.params();
        // Layer 0: W is 64 x 8, so WᵀW = gain² I (8 x 8).
        for a in 0..8 {
            for b in 0..8 {
                let dot: f32 = (0..64).map(|r| p[a * 64 + r] * p[b * 64 + r]).sum();
                let expect = if a == b { gain * gain } else { 0.0 };
                assert!((dot - expect).abs() < 1e-5, "W0ᵀW0[{a},{b}] = {dot}");
            }
        }
        assert!(p[512..576].iter().all(|&b| b == 0.0));
        // Layer 1: W is 5 x 64 (wide), so WWᵀ = 0.01² I (5 x 5).
        let w1 = &p[576..576 + 320];
        for a in 0..5 {
            for b in 0..5 {
                let dot: f32 = (0..64).map(|c| w1[c * 5 + a] * w1[c * 5 + b]).sum();
                let expect = if a == b { 1e-4 } else { 0.0 };
                assert!((dot - expect).abs() < 1e-8, "W1W1ᵀ[{a},{b}] = {dot}");
            }
        }
        assert!(p[896..].iter().all(|&b| b == 0.0));
        assert_eq!(p.len(), 901);
    }
}

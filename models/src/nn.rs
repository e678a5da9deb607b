//! Layers with the arithmetic of candle_nn's `Linear` and `GRU`, and their variable names, whose
//! gradients stay fast on candle's CPU backend.
//!
//! Why not candle_nn's own: they add biases with `broadcast_add`, and the gradient of a broadcast is a
//! sum over the broadcast dimensions, which candle 0.11 runs as a strided fold over a non-last
//! dimension, about 50x slower than the same sum as a matrix product (measured in candle 0.11). With K = 10 slots
//! every layer of a step sees B * K rows, and those folds took a fifth of a training iteration's time
//! (`perf` on a tracking run). Here a vector is tiled over rows as `ones [n, 1] @ v [1, w]`
//! ([`tile_rows`]): the forward values are the same numbers (1 * v is exact), and the gradient is
//! `ones^T @ grad`, a matrix product. Benchmark: `cargo bench -p obm-models --bench layers`.

use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

/// `v` `[w]` repeated as the `n` rows of an `[n, w]` tensor, by a matrix product so that the gradient
/// back to `v` is one too.
pub fn tile_rows(v: &Tensor, n: usize) -> Result<Tensor> {
    let ones = Tensor::ones((n, 1), v.dtype(), v.device())?;
    ones.matmul(&v.reshape((1, ()))?)
}

/// `e` [B, H] repeated `k` times along a new middle dimension: [B, k, H] (each session's encoding
/// beside each of its slots), by a batched matrix product for the same reason as [`tile_rows`].
pub fn repeat_middle(e: &Tensor, k: usize) -> Result<Tensor> {
    let b = e.dim(0)?;
    let ones = Tensor::ones((b, k, 1), e.dtype(), e.device())?;
    ones.matmul(&e.unsqueeze(1)?)
}

/// `x W^T + b` for `x` [n, in], `weight` [out, in], `bias` [out], the bias tiled by [`tile_rows`]:
/// the arithmetic of [`Dense`] and of each GRU gate.
fn affine(x: &Tensor, weight: &Tensor, bias: &Tensor) -> Result<Tensor> {
    x.matmul(&weight.t()?)? + tile_rows(bias, x.dim(0)?)?
}

/// A dense layer `y = x W^T + b` with candle_nn's `linear` names (`weight` `[out, in]`, `bias` `[out]`)
/// and initialisation hints, so checkpoints written with either load into the other.
#[derive(Debug, Clone)]
pub struct Dense {
    weight: Tensor,
    bias: Tensor,
}

impl Dense {
    pub fn new(input: usize, output: usize, vb: VarBuilder) -> Result<Self> {
        let weight = vb.get_with_hints((output, input), "weight", candle_nn::init::DEFAULT_KAIMING_NORMAL)?;
        let bound = 1.0 / (input as f64).sqrt();
        let bias = vb.get_with_hints(output, "bias", candle_nn::Init::Uniform { lo: -bound, up: bound })?;
        Ok(Dense { weight, bias })
    }

    pub fn weight(&self) -> &Tensor {
        &self.weight
    }

    pub fn bias(&self) -> &Tensor {
        &self.bias
    }

    /// `x` [n, in], 2-D and contiguous (a broadcast input would make the product broadcast the
    /// weight: measured in candle 0.11). Returns [n, out].
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        affine(x, &self.weight, &self.bias)
    }
}

/// A one-layer GRU cell with candle_nn's `gru` names (`weight_ih_l0`, `weight_hh_l0`, `bias_ih_l0`,
/// `bias_hh_l0`) and the same gate arithmetic (PyTorch's), its biases added as [`Dense`] adds them.
#[derive(Debug, Clone)]
pub struct Gru {
    w_ih: Tensor,
    w_hh: Tensor,
    b_ih: Tensor,
    b_hh: Tensor,
}

impl Gru {
    pub fn new(input: usize, hidden: usize, vb: VarBuilder) -> Result<Self> {
        let uniform = candle_nn::init::DEFAULT_KAIMING_UNIFORM;
        let zero = candle_nn::Init::Const(0.0);
        Ok(Gru {
            w_ih: vb.get_with_hints((3 * hidden, input), "weight_ih_l0", uniform)?,
            w_hh: vb.get_with_hints((3 * hidden, hidden), "weight_hh_l0", uniform)?,
            b_ih: vb.get_with_hints(3 * hidden, "bias_ih_l0", zero)?,
            b_hh: vb.get_with_hints(3 * hidden, "bias_hh_l0", zero)?,
        })
    }

    /// One step: `input` [n, in] and the state `h` [n, hidden], both 2-D and contiguous. Returns the
    /// next state [n, hidden].
    ///
    /// Each gate is its own product with its block of rows of the weights (a contiguous slice), not a
    /// column chunk of one product: the gates' element-wise arithmetic then runs on contiguous
    /// tensors, forward and backward.
    pub fn step(&self, input: &Tensor, h: &Tensor) -> Result<Tensor> {
        let width = h.dim(1)?;
        let gate = |x: &Tensor, w: &Tensor, b: &Tensor, i: usize| {
            affine(x, &w.narrow(0, i * width, width)?, &b.narrow(0, i * width, width)?)
        };
        let from_input = |i| gate(input, &self.w_ih, &self.b_ih, i);
        let from_state = |i| gate(h, &self.w_hh, &self.b_hh, i);
        let reset = candle_nn::ops::sigmoid(&(from_input(0)? + from_state(0)?)?)?;
        let update = candle_nn::ops::sigmoid(&(from_input(1)? + from_state(1)?)?)?;
        let candidate = (from_input(2)? + (reset * from_state(2)?)?)?.tanh()?;
        (&update * h)? - ((&update - 1.0)? * candidate)?
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device, Var};
    use candle_nn::rnn::{GRUConfig, GRUState, RNN};
    use candle_nn::{Module, VarMap};

    fn random(shape: (usize, usize), seed: u64) -> Tensor {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let values: Vec<f32> = (0..shape.0 * shape.1).map(|_| rng.random_range(-1.0..1.0)).collect();
        Tensor::from_vec(values, shape, &Device::Cpu).unwrap()
    }

    fn max_difference(a: &Tensor, b: &Tensor) -> f32 {
        (a - b).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar().unwrap()
    }

    /// Backpropagates `sum(a * weights)` and `sum(b * weights)` and checks that every variable of
    /// `varmap` and `input` gets the same gradient from both.
    fn assert_same_gradients(a: Tensor, b: Tensor, weights: &Tensor, varmap: &VarMap, input: &Tensor) {
        let grads_a = (a * weights).unwrap().sum_all().unwrap().backward().unwrap();
        let grads_b = (b * weights).unwrap().sum_all().unwrap().backward().unwrap();
        for var in varmap.all_vars().iter().map(|v| v.as_tensor()).chain([input]) {
            let d = max_difference(grads_a.get(var).unwrap(), grads_b.get(var).unwrap());
            assert!(d < 1e-5, "gradients differ by {d}");
        }
    }

    /// Both layers built on one VarMap: the same variables, so outputs and gradients must agree.
    #[test]
    fn dense_matches_candle_linear_in_values_and_gradients() {
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let ours = Dense::new(7, 5, vb.pp("layer")).unwrap();
        let theirs = candle_nn::linear(7, 5, vb.pp("layer")).unwrap();
        assert_eq!(varmap.all_vars().len(), 2, "the same two variables, not four");
        let x = Var::from_tensor(&random((13, 7), 1)).unwrap();
        let (a, b) = (ours.forward(&x).unwrap(), theirs.forward(&x).unwrap());
        assert_eq!(max_difference(&a, &b), 0.0, "the forward values are the same numbers");
        assert_same_gradients(a, b, &random((13, 5), 2), &varmap, x.as_tensor());
    }

    #[test]
    fn gru_matches_candle_gru_in_values_and_gradients() {
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let ours = Gru::new(6, 4, vb.pp("transition")).unwrap();
        let theirs = candle_nn::rnn::gru(6, 4, GRUConfig::default(), vb.pp("transition")).unwrap();
        assert_eq!(varmap.all_vars().len(), 4);
        // Non-zero biases, so that their path is exercised.
        for var in varmap.all_vars() {
            let shape = var.as_tensor().dims().to_vec();
            let n = shape.iter().product::<usize>();
            var.set(&random((1, n), n as u64).reshape(shape).unwrap()).unwrap();
        }
        let (x, h) = (random((9, 6), 3), Var::from_tensor(&random((9, 4), 4)).unwrap());
        let a = ours.step(&x, &h).unwrap();
        let b = theirs.step(&x, &GRUState { h: h.as_tensor().clone() }).unwrap().h;
        assert!(max_difference(&a, &b) < 1e-6);
        assert_same_gradients(a, b, &random((9, 4), 5), &varmap, h.as_tensor());
    }

    #[test]
    fn repeat_middle_repeats_each_row_and_sums_its_gradient() {
        let e = Var::from_tensor(&random((3, 5), 6)).unwrap();
        let repeated = repeat_middle(&e, 4).unwrap();
        let expected = e.as_tensor().unsqueeze(1).unwrap().broadcast_as((3, 4, 5)).unwrap();
        assert_eq!(max_difference(&repeated, &expected.contiguous().unwrap()), 0.0);
        let grads = repeated.sum_all().unwrap().backward().unwrap();
        let g: Vec<Vec<f32>> = grads.get(e.as_tensor()).unwrap().to_vec2().unwrap();
        assert!(g.iter().flatten().all(|&v| (v - 4.0).abs() < 1e-6), "each entry was used 4 times: {g:?}");
    }
}

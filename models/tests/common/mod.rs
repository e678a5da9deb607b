//! What the model test binaries share: fixed loss weights and the mean loss of an unrolled batch.

use candle_core::Tensor;
use obm_models::learned::loss::sequence_loss;
use obm_models::learned::loss::{LossWeights, ObjectMatching};
use obm_models::learned::{BatchTensors, SlotFilter};

/// One fixed set of loss weights (training's schedule changes them with the iteration; a test wants
/// the same set every time).
pub fn weights() -> LossWeights {
    LossWeights {
        eps: 0.1,
        sparsity: 0.1,
        table_weight: 0.1,
        class_weight: 0.05,
        share_cap: true,
        matching: ObjectMatching::Nearest,
        one_to_one_share: 1.0,
    }
}

/// The paper's loss of `net` on `b`, without exploration noise, averaged over the steps.
pub fn mean_loss<M: SlotFilter>(net: &M, b: &BatchTensors) -> Tensor {
    let outputs = net.unroll(b, |_| None).unwrap();
    let sum = sequence_loss(&outputs, b, &weights()).unwrap();
    (sum.total / outputs.len() as f64).unwrap()
}

//! The per-pixel weighted softmax cross-entropy of the paper.

use burn::tensor::activation::log_softmax;
use burn::tensor::{Int, Tensor, TensorData};
use serde::{Deserialize, Serialize};

/// Class weights.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LossWeights {
    /// Weight of liquid pixels (1.0 in the paper).
    pub positive: f32,
    /// Weight of the other pixels (0.1 in the paper).
    pub negative: f32,
}

impl Default for LossWeights {
    fn default() -> Self {
        LossWeights {
            positive: 1.0,
            negative: 0.1,
        }
    }
}

/// Mean weighted cross-entropy, normalised by the sum of the weights (PyTorch's
/// `F.cross_entropy(logits, target, weight=[negative, positive])`).
///
/// # Shapes
/// logits `[N, 2, H, W]`, target `[N, H, W]` (0 or 1) -> `[1]`
pub fn weighted_loss(logits: Tensor<4>, target: Tensor<3, Int>, w: LossWeights) -> Tensor<1> {
    let device = logits.device();
    let onehot: Tensor<4> = target.one_hot_fill::<4>(2, 1.0, 0.0, 1).float();
    let cw = Tensor::<1>::from_data(TensorData::new(vec![w.negative, w.positive], [2]), &device)
        .reshape([1, 2, 1, 1]);
    let wt = onehot * cw;
    let num = (wt.clone() * log_softmax(logits, 1)).sum().neg();
    num / wt.sum()
}

//! Small neural networks on flat f32 parameter vectors: batched MLP forward/backward, orthogonal
//! init, Adam, gradient clipping, the categorical policy head and BCE with logits.
//!
//! Every network keeps its parameters in one flat `Vec<f32>` so optimisers, clipping, weight
//! broadcast and checkpoints all work on plain slices.
//!
//! A leaf crate: it knows nothing of environments, configs files or transport, so the
//! discriminator service, the learner and the actors all build on it.
#![deny(missing_docs)]

mod adam;
pub mod categorical;
mod clip;
mod dense;
mod error;
pub mod fastmath;
mod gemm;
mod init;
mod loss;
mod mlp;

pub use adam::{Adam, AdamConfig, AdamSettings};
pub use clip::clip_grad_norm;
pub use error::NnError;
pub use init::orthogonal;
pub use loss::{bce_with_logits, sigmoid};
pub use mlp::{Mlp, MlpSpec, MlpWorkspace};

use serde::{Deserialize, Serialize};

/// Hidden-layer activation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    /// Hyperbolic tangent (the paper's choice).
    #[default]
    Tanh,
    /// Rectified linear unit.
    Relu,
}

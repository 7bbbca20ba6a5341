//! Errors of the network code: bad shapes and bad parameter vectors.

/// What went wrong building or loading a network or optimiser.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NnError {
    /// A flat parameter (or optimiser moment) vector has the wrong length for its network.
    #[error("wrong parameter vector length: expected = {expected}, got = {got}")]
    ParamLength {
        /// Length the network's spec implies.
        expected: usize,
        /// Length that was given.
        got: usize,
    },
    /// A parameter (or optimiser moment) is NaN or infinite.
    #[error("non-finite value at index = {index}")]
    NonFinite {
        /// Position of the first offending value in the flat vector.
        index: usize,
    },
    /// An Adam second moment is negative, which no sequence of gradients can produce.
    #[error("negative adam second moment at index = {index}")]
    NegativeSecondMoment {
        /// Position of the first offending value.
        index: usize,
    },
    /// An MLP spec with a zero-width layer.
    #[error("invalid mlp spec: {layer} has width 0")]
    ZeroWidth {
        /// Which layer: `input`, `output` or `hidden[i]`.
        layer: String,
    },
}

/// Index of the first non-finite value, if any.
pub(crate) fn first_non_finite(values: &[f32]) -> Option<usize> {
    values.iter().position(|v| !v.is_finite())
}

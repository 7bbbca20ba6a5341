//! Wire format of one trajectory chunk: a `#[repr(C)]` header plus an `f32` payload with fixed
//! sections, and the validation the learner applies to every chunk it receives.
//!
//! The payload is one flat `[f32]`; its sections follow each other in the order of
//! [`Section::ALL`] without padding. Every per-step section is row-major with the step index
//! outermost: element `(t, e, ...)` of a section with inner size `k` starts at
//! `(t * num_envs + e) * k`. docs/TRANSPORT.md is the reference for readers in other languages.
//!
//! Validation never panics: [`ChunkView::parse`] returns a typed [`ChunkRejected`] for anything
//! that does not fit what the learner expects.
//!
//! One concern a file: [`header`] (the `#[repr(C)]` header and its wire bytes), [`layout`]
//! (sections, offsets, views) and [`validate`] (what the learner accepts).

mod header;
mod layout;
#[cfg(test)]
mod tests;
mod validate;

pub use header::*;
pub use layout::*;
pub use validate::*;

//! PegMARL's pictures, for the CLI: nothing here runs in the actors, the learner or the
//! discriminator service, so none of them links an image or font library.
//!
//! - [`render`]: ASCII frames, PNG frames, animated GIFs, visitation heatmaps and titled figure
//!   panels (discriminator maps);
//! - [`plot`]: learning-curve PNGs (mean ± std across seeds);
//! - [`demo_heatmap`]: the visitation heatmap of a demonstration set.
#![deny(missing_docs)]

pub mod demo_heatmap;
pub mod plot;
pub mod render;

//! Rendering of environment states: ASCII frames for the terminal, PNG frames, animated GIFs
//! of episodes and state-visitation heatmaps (the paper's Figures 2, 9 and 10 are such
//! heatmaps).
//!
//! Gridworlds are drawn with row `i = 0` at the bottom, so the action "up" (`i + 1`) moves an
//! agent up on screen; coopnav and SMAX battles are drawn with `y` up. Only [`figure`] draws text
//! (titles, colour bar labels), with the embedded font of [`crate::plot`].
//!
//! - [`canvas`]: indexed-colour canvas, shared palette, primitives;
//! - [`scene`]: a scenario state (map, agents, goals, door) drawn on a canvas;
//! - [`ascii`]: the same as text;
//! - [`battle`], [`battle_ascii`]: an SMAX battle (units, health bars, attack lines) drawn on a
//!   canvas and as text;
//! - [`battle_episode`]: recording an SMAX battle (random or heuristic allies);
//! - [`png`], [`gif`]: encoders;
//! - [`heatmap`]: visitation counts and their images, and the gridworld heat panel;
//! - [`figure`]: titled panels with a colour bar (discriminator maps);
//! - [`episode`]: recording an episode with a scripted policy (BFS experts, random, oracle).

pub mod ascii;
pub mod battle;
pub mod battle_ascii;
pub mod battle_episode;
pub mod canvas;
pub mod episode;
pub mod figure;
pub mod gif;
pub mod heatmap;
pub mod png;
pub mod record;
pub mod scene;

use std::path::PathBuf;

/// Why a frame, an animation or a heatmap could not be produced.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// The environment refused (unknown scenario, no expert, ...).
    #[error(transparent)]
    Env(#[from] pegmarl_core::env::EnvError),
    /// Writing the file failed.
    #[error("cannot write {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The PNG encoder failed.
    #[error("cannot encode png {}: {message}", path.display())]
    Png {
        /// The file.
        path: PathBuf,
        /// The encoder's message.
        message: String,
    },
    /// The GIF encoder failed.
    #[error("cannot encode gif {}: {message}", path.display())]
    Gif {
        /// The file.
        path: PathBuf,
        /// The encoder's message.
        message: String,
    },
    /// Frames of an animation differ in size, or there are none.
    #[error("invalid frames: {reason}")]
    Frames {
        /// What is wrong.
        reason: String,
    },
    /// The policy cannot act in this scenario.
    #[error("policy `{policy}` is not available for scenario `{scenario}`: {reason}")]
    Policy {
        /// The policy.
        policy: String,
        /// The scenario.
        scenario: String,
        /// Why.
        reason: String,
    },
}

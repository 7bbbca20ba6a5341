//! Rendering of environment states: ASCII frames for the terminal, PNG frames, animated GIFs
//! of episodes and state-visitation heatmaps.

//! Recording an episode of any scenario with a scripted policy: SMAX battles through
//! [`record_battle`], gridworlds and coopnav through [`record_grid_or_coopnav`].

use super::RenderError;
use super::battle_episode::record_battle;
use super::episode::{Episode, ScriptedPolicy, record_grid_or_coopnav};
use pegmarl_core::env::{ScenarioKind, scenario_spec};

/// Plays one episode of `name` with `policy`, seeded with `seed` (env move order, expert
/// tie-breaking and random actions all derive from it).
pub fn record_episode(
    name: &str,
    policy: ScriptedPolicy,
    seed: u64,
) -> Result<Episode, RenderError> {
    if matches!(scenario_spec(name)?.kind, ScenarioKind::Combat) {
        record_battle(name, policy, seed)
    } else {
        record_grid_or_coopnav(name, policy, seed)
    }
}

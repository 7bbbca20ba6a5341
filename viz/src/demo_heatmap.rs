//! The visitation heatmap of a demonstration set (`pegmarl demos inspect`): one panel per agent,
//! log colour scale, gridworld cells or a binning of the coopnav plane, from every state of the set.

use crate::render::RenderError;
use crate::render::canvas::Canvas;
use crate::render::heatmap::{GridVisits, PlaneVisits, coopnav_heatmap, grid_heatmap};
use pegmarl_core::demo::{AgentDemos, DemoSet, DemoView};
use pegmarl_core::env::registry::{Scenario, resolve};
use pegmarl_core::env::{ScenarioKind, ScenarioSpec, scenario_spec};

/// Where agent `demos.agent`'s own position lies in one of its states: gridworld `(i, j)`
/// normalised, coopnav `(x, y)`.
fn position_range(spec: &ScenarioSpec, demos: &AgentDemos) -> std::ops::Range<usize> {
    let agent = demos.agent as usize;
    match (spec.kind, demos.view) {
        (ScenarioKind::Grid { .. }, DemoView::Personal) => 0..2,
        (ScenarioKind::Grid { .. }, DemoView::Observation) => 2 * agent..2 * agent + 2,
        // Own velocity, then own position: the same in the personal view and the observation.
        (ScenarioKind::Continuous, _) => 2..4,
        // SMAX: the own features (health, x/32, y/32, ...) end the observation.
        (ScenarioKind::Combat, DemoView::Personal) => 1..3,
        (ScenarioKind::Combat, DemoView::Observation) => {
            let own = spec.obs_dim - spec.personal_dim;
            own + 1..own + 3
        }
    }
}

/// The states a heatmap counts: every row's state and each episode's last next state.
fn visited_states(demos: &AgentDemos) -> impl Iterator<Item = &[f32]> {
    let p = demos.personal_dim;
    let last_next = (0..demos.episodes()).map(move |e| {
        let end = demos.episode_rows(e).end;
        &demos.next_states[(end - 1) * p..end * p]
    });
    demos.states.chunks_exact(p).chain(last_next)
}

/// One heatmap panel per agent (log colour scale; gridworld cells or a binning of the coopnav
/// plane), from every state of the set.
pub fn visitation_heatmap(set: &DemoSet) -> Result<Canvas, RenderError> {
    let spec = scenario_spec(&set.scenario)?;
    match resolve(&set.scenario)? {
        Scenario::Grid { layout, .. } => {
            let mut visits = GridVisits::new(&layout, set.agents.len());
            for d in &set.agents {
                let range = position_range(&spec, d);
                for s in visited_states(d) {
                    let cell = layout.from_personal(&s[range.clone()])?;
                    visits.add(d.agent as usize, cell);
                }
            }
            let slots: Vec<usize> = (0..set.agents.len()).collect();
            Ok(grid_heatmap(&layout, &visits, &slots))
        }
        Scenario::CoopNav { .. } => {
            let mut visits = PlaneVisits::new(set.agents.len());
            for d in &set.agents {
                let range = position_range(&spec, d);
                for s in visited_states(d) {
                    visits.add(d.agent as usize, [s[range.start], s[range.start + 1]]);
                }
            }
            Ok(coopnav_heatmap(&visits))
        }
        Scenario::Smax { .. } => Err(pegmarl_core::env::EnvError::NotGrid {
            scenario: set.scenario.clone(),
            what: "a visitation heatmap (drawn for gridworlds and coopnav only)",
        }
        .into()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pegmarl_core::demo::bfs_demo_set;
    use pegmarl_core::demo::inspect::check_dims;

    #[test]
    fn heatmap_has_one_panel_per_agent() {
        let set = bfs_demo_set("lava-3", 2, 1).unwrap();
        let img = visitation_heatmap(&set).unwrap();
        let one = crate::render::scene::CELL_PX * 10;
        assert_eq!(img.width, 3 * one + 2 * crate::render::heatmap::PANEL_GAP);
        check_dims(&set).unwrap();
    }
}

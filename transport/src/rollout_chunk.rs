//! Conversion between a [`Rollout`] and the trajectory chunk the transport ships
//! (`docs/TRANSPORT.md`): the actor writes its rollout into a chunk payload, the learner reads a
//! validated chunk back into a rollout.

use crate::{ChunkDims, ChunkLayout, ChunkView, Done, EpisodeSummary, LayoutError};
use pegmarl_core::config::RunConfig;
use pegmarl_core::env::ScenarioSpec;
use pegmarl_core::rollout::{EpisodeStats, Rollout};

/// The header's episode summary of a rollout's ended episodes (counts saturate at `u32`).
impl From<&EpisodeStats> for EpisodeSummary {
    fn from(e: &EpisodeStats) -> Self {
        let count = |v: u64| u32::try_from(v).unwrap_or(u32::MAX);
        EpisodeSummary {
            episodes: count(e.count),
            successes: count(e.successes),
            collision_steps: count(e.collision_steps),
            return_sum: e.return_sum,
            length_sum: e.length_sum,
        }
    }
}

/// A received chunk's episode summary as episode statistics.
impl From<EpisodeSummary> for EpisodeStats {
    fn from(s: EpisodeSummary) -> Self {
        EpisodeStats {
            count: u64::from(s.episodes),
            return_sum: s.return_sum,
            successes: u64::from(s.successes),
            collision_steps: u64::from(s.collision_steps),
            length_sum: s.length_sum,
        }
    }
}

/// The chunk dims of a rollout.
pub fn dims_of(rollout: &Rollout) -> ChunkDims {
    ChunkDims {
        num_envs: rollout.num_envs as u32,
        steps_per_env: rollout.steps as u32,
        num_agents: rollout.num_agents as u32,
        global_state_dim: rollout.global_dim as u32,
        obs_dim: rollout.obs_dim as u32,
        personal_dim: rollout.personal_dim as u32,
        num_actions: rollout.num_actions as u32,
    }
}

/// The dims of one chunk of a run of `config` on the scenario `spec` describes:
/// `actors.envs_per_actor` envs × the run's chunk steps per env (what an actor of the run
/// publishes, one or more per iteration, and the largest chunk the learner takes).
pub fn chunk_dims(spec: &ScenarioSpec, config: &RunConfig) -> ChunkDims {
    ChunkDims {
        num_envs: config.actors.envs_per_actor,
        steps_per_env: config.chunk_steps_per_env() as u32,
        num_agents: spec.num_agents as u32,
        global_state_dim: spec.global_state_dim as u32,
        obs_dim: spec.obs_dim as u32,
        personal_dim: spec.personal_dim as u32,
        num_actions: spec.num_actions as u32,
    }
}

/// Writes `rollout` into `payload` (resized to the layout's length) in wire order.
pub fn write_payload(
    rollout: &Rollout,
    payload: &mut Vec<f32>,
) -> Result<ChunkLayout, LayoutError> {
    let layout = ChunkLayout::new(dims_of(rollout))?;
    payload.resize(layout.total_len(), 0.0);
    let s = layout
        .sections_mut(payload)
        .expect("payload sized by its layout");
    s.global_state.copy_from_slice(&rollout.global_state);
    s.obs.copy_from_slice(&rollout.obs);
    for (dst, &a) in s.avail_actions.iter_mut().zip(&rollout.avail_actions) {
        *dst = f32::from(a);
    }
    for (dst, &a) in s.actions.iter_mut().zip(&rollout.actions) {
        *dst = f32::from(a);
    }
    s.log_probs.copy_from_slice(&rollout.log_probs);
    s.rewards.copy_from_slice(&rollout.rewards);
    for (i, dst) in s.dones.iter_mut().enumerate() {
        let done = if rollout.terminated[i] {
            Done::Terminated
        } else if rollout.truncated[i] {
            Done::Truncated
        } else {
            Done::Running
        };
        *dst = done.as_f32();
    }
    s.personal.copy_from_slice(&rollout.personal);
    s.next_personal.copy_from_slice(&rollout.next_personal);
    s.bootstrap_global_state
        .copy_from_slice(&rollout.bootstrap_global_state);
    s.next_obs.copy_from_slice(&rollout.next_obs);
    Ok(layout)
}

/// Reads a validated chunk into `rollout` (reshaped to the chunk's dims). Episode
/// statistics are not part of a chunk and are left empty. Where an episode was truncated the
/// chunk carries no final state, so its critic bootstrap uses the state before the last
/// step (its `global_state` row).
pub fn read_view(view: &ChunkView<'_>, rollout: &mut Rollout) {
    let d = view.dims();
    let s = view.sections();
    let (t, e, n) = (
        d.steps_per_env as usize,
        d.num_envs as usize,
        d.num_agents as usize,
    );
    let (g, o, p, a) = (
        d.global_state_dim as usize,
        d.obs_dim as usize,
        d.personal_dim as usize,
        d.num_actions as usize,
    );
    let rows = t * e;
    rollout.steps = t;
    rollout.num_envs = e;
    rollout.num_agents = n;
    rollout.global_dim = g;
    rollout.obs_dim = o;
    rollout.personal_dim = p;
    rollout.num_actions = a;
    let copy = |dst: &mut Vec<f32>, src: &[f32]| {
        dst.clear();
        dst.extend_from_slice(src);
    };
    copy(&mut rollout.global_state, s.global_state);
    copy(&mut rollout.obs, s.obs);
    rollout.avail_actions.clear();
    // Validated: every value is 0 or 1.
    rollout
        .avail_actions
        .extend(s.avail_actions.iter().map(|&v| u8::from(v == 1.0)));
    rollout.actions.clear();
    // Validated: every value is an integer in [0, num_actions) with num_actions <= 255
    // for the scenarios of this system.
    rollout.actions.extend(s.actions.iter().map(|&a| a as u8));
    copy(&mut rollout.log_probs, s.log_probs);
    copy(&mut rollout.rewards, s.rewards);
    rollout.terminated.clear();
    rollout.truncated.clear();
    for &v in s.dones {
        let done = Done::from_f32(v).unwrap_or(Done::Running);
        rollout.terminated.push(done == Done::Terminated);
        rollout.truncated.push(done == Done::Truncated);
    }
    copy(&mut rollout.personal, s.personal);
    copy(&mut rollout.next_personal, s.next_personal);
    copy(&mut rollout.next_obs, s.next_obs);
    copy(&mut rollout.terminal_global_state, s.global_state);
    debug_assert_eq!(rollout.terminal_global_state.len(), rows * g);
    copy(
        &mut rollout.bootstrap_global_state,
        s.bootstrap_global_state,
    );
    rollout.episodes = EpisodeStats::default();
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ChunkFlags, ChunkHeader, ExpectedChunks, run_id_hash};
    use pegmarl_core::config::PpoConfig;
    use pegmarl_core::policy::{ActionSelection, PolicySet};
    use pegmarl_core::rollout::RolloutWorker;

    /// A rollout with ended episodes (150 steps, 100-step limit) comes back from its chunk with
    /// every section the learner uses, the observations before and after each step included;
    /// only the critic's terminal global states, which the chunk does not carry, differ.
    #[test]
    fn rollout_round_trips_through_a_chunk_with_its_observations() {
        let mut worker = RolloutWorker::new("lava-2", 3, 4).unwrap();
        let spec = worker.spec().clone();
        let mlp = PpoConfig::default().policy_spec(spec.obs_dim, spec.num_actions);
        let weights = vec![0.0; spec.num_agents * mlp.num_params()];
        let mut policies = PolicySet::from_weights(&mlp, spec.num_agents, &weights).unwrap();
        let mut sent = Rollout::new(&spec, 3, 150);
        worker
            .collect(&mut policies, ActionSelection::Sample, &mut sent)
            .unwrap();
        assert!((0..sent.rows()).any(|i| sent.done(i)), "episodes ended");

        let mut payload = Vec::new();
        let layout = write_payload(&sent, &mut payload).unwrap();
        let header = ChunkHeader::for_chunk(
            run_id_hash("run"),
            0,
            0,
            1,
            ChunkFlags::END_OF_SHARE,
            &layout,
            EpisodeSummary::from(&sent.episodes),
        );
        let expected = ExpectedChunks {
            run_id_hash: run_id_hash("run"),
            dims: layout.dims(),
            policy_versions: 1..=1,
            values: spec.value_bounds,
        };
        let view = ChunkView::parse(&header, &payload, &expected).unwrap();
        let mut received = Rollout::default();
        read_view(&view, &mut received);

        assert_eq!(received.obs, sent.obs);
        assert_eq!(received.next_obs, sent.next_obs);
        assert_eq!(received.personal, sent.personal);
        assert_eq!(received.next_personal, sent.next_personal);
        assert_eq!(received.actions, sent.actions);
        assert_eq!(received.avail_actions, sent.avail_actions);
        assert_eq!(received.log_probs, sent.log_probs);
        assert_eq!(received.rewards, sent.rewards);
        assert_eq!(received.terminated, sent.terminated);
        assert_eq!(received.truncated, sent.truncated);
        assert_eq!(received.global_state, sent.global_state);
        assert_eq!(received.bootstrap_global_state, sent.bootstrap_global_state);
        assert_eq!(
            (received.steps, received.num_envs, received.obs_dim),
            (sent.steps, sent.num_envs, sent.obs_dim)
        );
    }
}

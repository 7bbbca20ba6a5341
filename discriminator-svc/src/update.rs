//! The training half of `Update` and `UpdateAndShape`: every agent of a request trains its two
//! discriminators on its rows, the agents side by side on up to `service.threads` threads, and,
//! for `UpdateAndShape`, shapes the same rows with the weights it has just trained.
//!
//! Agents share nothing while they train: each has its own trainer, its own demonstrations and
//! a random stream that depends only on (seed, iteration, agent), so the outcome is the same for
//! any number of threads (`update_is_the_same_on_one_thread_and_on_several`).

use crate::model::{AgentTrainer, Rows, UpdateStats};
use crate::reward::{RewardParams, ShapedRows, shape_batch};
use crate::settings::ServiceSettings;
use crate::state::Training;
use crate::validate::CheckedBatch;
use pegmarl_core::demo::AgentDemos;
use pegmarl_core::parallel::{for_each_mut, threads_for};
use pegmarl_proto::discriminator::v1 as pb;
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use std::sync::Arc;

/// Salts that separate the random streams derived from the run seed.
pub(crate) const INIT_STREAM: u64 = 0xd15c_0000_0000_0001;
const UPDATE_STREAM: u64 = 0xd15c_0000_0000_0002;

/// A seeded generator for stream `stream`, step `k` and agent `agent`: every update draws its
/// demonstration rows from a generator that depends only on (seed, iteration, agent), so a
/// service restored from a checkpoint trains exactly as the one that wrote it would have.
pub(crate) fn derived_rng(seed: u64, stream: u64, k: u64, agent: u64) -> Xoshiro256PlusPlus {
    // SplitMix64 finaliser over the combined words.
    let mut z = seed
        ^ stream.rotate_left(17)
        ^ k.wrapping_mul(0x9e37_79b9_7f4a_7c15)
        ^ agent.rotate_left(41);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    Xoshiro256PlusPlus::seed_from_u64(z ^ (z >> 31))
}

/// How `UpdateAndShape` shapes each agent's rows after its update.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Shaping<'a> {
    /// Mode, η of the iteration after the update, clamp.
    pub params: RewardParams,
    /// The team reward, one per row (empty in magail mode).
    pub env_rewards: &'a [f32],
}

/// What one agent's update produced.
#[derive(Debug)]
pub(crate) struct AgentOutcome {
    /// The agent.
    pub agent: usize,
    /// Its policy rows in the request.
    pub rows: usize,
    /// Losses and accuracies.
    pub stats: UpdateStats,
    /// Its shaped rows, when asked for.
    pub shaped: Option<ShapedRows>,
}

/// One agent's share of the request while it trains.
struct Job<'a> {
    trainer: &'a mut AgentTrainer,
    demos: Arc<AgentDemos>,
    batch: &'a pb::TransitionBatch,
    checked: CheckedBatch,
    outcome: Option<AgentOutcome>,
}

/// Trains every agent of a validated request (`checked[i]` describes `batches[i]`) at the
/// service's current iteration and, with `shaping`, shapes its rows with the updated weights.
/// Leaves the version and iteration counters to the caller. Outcomes are in request order.
pub(crate) fn train_agents(
    training: &mut Training,
    settings: &ServiceSettings,
    checked: &[CheckedBatch],
    batches: &[pb::TransitionBatch],
    shaping: Option<Shaping<'_>>,
) -> Vec<AgentOutcome> {
    let k = training.iteration;
    let mut trainers: Vec<Option<&mut AgentTrainer>> =
        training.agents.iter_mut().map(Some).collect();
    let mut jobs: Vec<Job<'_>> = checked
        .iter()
        .zip(batches)
        .map(|(c, batch)| Job {
            trainer: trainers[c.agent]
                .take()
                .expect("validated requests name each agent once"),
            demos: training.demos[c.agent].clone(),
            batch,
            checked: *c,
            outcome: None,
        })
        .collect();
    let threads = threads_for(settings.service.threads, jobs.len());
    for_each_mut(&mut jobs, threads, |_, job| {
        job.outcome = Some(train_one(job, settings, k, shaping));
    });
    jobs.into_iter()
        .map(|j| j.outcome.expect("every job ran"))
        .collect()
}

/// One agent: its update, then (with `shaping`) the shaped rewards of its rows.
fn train_one(
    job: &mut Job<'_>,
    settings: &ServiceSettings,
    k: u64,
    shaping: Option<Shaping<'_>>,
) -> AgentOutcome {
    let agent = job.checked.agent;
    let policy = Rows {
        states: &job.batch.states,
        actions: &job.batch.actions,
        next_states: &job.batch.next_states,
    };
    let mut rng = derived_rng(settings.seed, UPDATE_STREAM, k, agent as u64);
    let stats = job.trainer.update(
        &settings.discriminator,
        &policy,
        &Rows::of_demos(&job.demos),
        &mut rng,
    );
    let shaped = shaping.map(|s| {
        let logits = job.trainer.policy_logits();
        let mut out = ShapedRows::default();
        shape_batch(
            &s.params,
            s.env_rewards,
            &logits.behavior,
            &logits.transition,
            &mut out,
        );
        out
    });
    AgentOutcome {
        agent,
        rows: job.checked.rows,
        stats,
        shaped,
    }
}

//! What the learner accepts and why it rejects: [`ChunkView::parse`] checks a header and payload
//! against [`ExpectedChunks`] and returns a typed [`ChunkRejected`], never panicking.

use super::header::{CHUNK_LAYOUT_VERSION, CHUNK_MAGIC, ChunkFlags, ChunkHeader, EpisodeSummary};
use super::layout::{ChunkDims, ChunkLayout, ChunkSections, Done, Section};
use pegmarl_core::env::ValueBounds;
use std::ops::RangeInclusive;

/// What the learner accepts: its run, its dims (with `steps_per_env` as the largest chunk) and
/// the window of policy versions that are still on-policy enough.
#[derive(Debug, Clone, PartialEq)]
pub struct ExpectedChunks {
    /// [`run_id_hash`] of the learner's run id.
    pub run_id_hash: u64,
    /// Expected dims; a chunk may carry fewer steps than `dims.steps_per_env`, never more.
    pub dims: ChunkDims,
    /// Policy versions accepted; older ones are stale, newer ones cannot exist yet.
    pub policy_versions: RangeInclusive<u64>,
    /// The scenario's value ranges (`ScenarioSpec::value_bounds`): a reward or state outside
    /// them, or an episode summary the rows contradict, is rejected.
    pub values: ValueBounds,
}

/// The kind of a [`ChunkRejected`], for counting.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RejectKind {
    /// [`ChunkRejected::WrongMagic`].
    WrongMagic,
    /// [`ChunkRejected::WrongLayoutVersion`].
    WrongLayoutVersion,
    /// [`ChunkRejected::WrongRun`].
    WrongRun,
    /// [`ChunkRejected::UnknownFlags`].
    UnknownFlags,
    /// [`ChunkRejected::DimsMismatch`] and [`ChunkRejected::TooManySteps`].
    DimsMismatch,
    /// [`ChunkRejected::PayloadLength`].
    PayloadLength,
    /// [`ChunkRejected::StalePolicy`].
    StalePolicy,
    /// [`ChunkRejected::FuturePolicy`].
    FuturePolicy,
    /// [`ChunkRejected::NonFinite`].
    NonFinite,
    /// [`ChunkRejected::ActionOutOfRange`].
    ActionOutOfRange,
    /// [`ChunkRejected::InvalidDone`].
    InvalidDone,
    /// [`ChunkRejected::InvalidAvailActions`] and [`ChunkRejected::NoAvailableAction`].
    InvalidAvailActions,
    /// [`ChunkRejected::UnavailableAction`].
    UnavailableAction,
    /// [`ChunkRejected::OutOfBounds`].
    OutOfBounds,
    /// [`ChunkRejected::InvalidSummary`].
    InvalidSummary,
}

impl RejectKind {
    /// Every kind, in counter order.
    pub const ALL: [RejectKind; 15] = [
        RejectKind::WrongMagic,
        RejectKind::WrongLayoutVersion,
        RejectKind::WrongRun,
        RejectKind::UnknownFlags,
        RejectKind::DimsMismatch,
        RejectKind::PayloadLength,
        RejectKind::StalePolicy,
        RejectKind::FuturePolicy,
        RejectKind::NonFinite,
        RejectKind::ActionOutOfRange,
        RejectKind::InvalidDone,
        RejectKind::InvalidAvailActions,
        RejectKind::UnavailableAction,
        RejectKind::OutOfBounds,
        RejectKind::InvalidSummary,
    ];

    /// Position in [`Self::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// Name in logs and metrics.
    pub fn name(self) -> &'static str {
        match self {
            RejectKind::WrongMagic => "wrong_magic",
            RejectKind::WrongLayoutVersion => "wrong_layout_version",
            RejectKind::WrongRun => "wrong_run",
            RejectKind::UnknownFlags => "unknown_flags",
            RejectKind::DimsMismatch => "dims_mismatch",
            RejectKind::PayloadLength => "payload_length",
            RejectKind::StalePolicy => "stale_policy",
            RejectKind::FuturePolicy => "future_policy",
            RejectKind::NonFinite => "non_finite",
            RejectKind::ActionOutOfRange => "action_out_of_range",
            RejectKind::InvalidDone => "invalid_done",
            RejectKind::InvalidAvailActions => "invalid_avail_actions",
            RejectKind::UnavailableAction => "unavailable_action",
            RejectKind::OutOfBounds => "out_of_bounds",
            RejectKind::InvalidSummary => "invalid_summary",
        }
    }
}

/// Why the learner rejected a chunk. Every variant names what it found and what it expected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ChunkRejected {
    /// The header does not start with [`CHUNK_MAGIC`].
    #[error("wrong chunk magic: expected = {expected:#010x}, got = {got:#010x}")]
    WrongMagic {
        /// [`CHUNK_MAGIC`].
        expected: u32,
        /// The header's value.
        got: u32,
    },
    /// The layout version differs from [`CHUNK_LAYOUT_VERSION`].
    #[error("wrong chunk layout version: expected = {expected}, got = {got}")]
    WrongLayoutVersion {
        /// [`CHUNK_LAYOUT_VERSION`].
        expected: u32,
        /// The header's value.
        got: u32,
    },
    /// The chunk belongs to another run.
    #[error("chunk from another run: expected_run_hash = {expected:#018x}, got = {got:#018x}")]
    WrongRun {
        /// The learner's run hash.
        expected: u64,
        /// The header's value.
        got: u64,
    },
    /// A flag bit unknown to this layout version is set.
    #[error("unknown chunk flags: flags = {flags:#x}, known = {known:#x}")]
    UnknownFlags {
        /// The header's flags.
        flags: u32,
        /// [`ChunkFlags::KNOWN`].
        known: u32,
    },
    /// A dim differs from the learner's.
    #[error("chunk dims mismatch: field = {field}, expected = {expected}, got = {got}")]
    DimsMismatch {
        /// The header field, e.g. `obs_dim`.
        field: &'static str,
        /// The learner's value.
        expected: u32,
        /// The header's value.
        got: u32,
    },
    /// The chunk has zero steps or more steps per env than the learner's largest chunk.
    #[error("chunk steps out of range: field = steps_per_env, max = {max}, got = {got}")]
    TooManySteps {
        /// The largest accepted step count.
        max: u32,
        /// The header's value (0 counts as out of range too).
        got: u32,
    },
    /// Header length, slice length and layout disagree.
    #[error(
        "chunk payload length mismatch: layout = {layout}, header = {header}, payload = {payload}"
    )]
    PayloadLength {
        /// Length the layout of the header's dims requires.
        layout: usize,
        /// [`ChunkHeader::payload_len`].
        header: u64,
        /// Length of the received slice.
        payload: usize,
    },
    /// The chunk was collected with a policy older than the learner still accepts.
    #[error("stale policy version: got = {got}, min_accepted = {min}")]
    StalePolicy {
        /// The header's policy version.
        got: u64,
        /// The oldest accepted version.
        min: u64,
    },
    /// The chunk claims a policy version the learner has not published.
    #[error("policy version from the future: got = {got}, max_accepted = {max}")]
    FuturePolicy {
        /// The header's policy version.
        got: u64,
        /// The newest accepted version.
        max: u64,
    },
    /// A NaN or infinity in a section.
    #[error("non-finite value in chunk: section = {section}, index = {index}, value = {value}")]
    NonFinite {
        /// The section.
        section: Section,
        /// Element index within the section.
        index: usize,
        /// The value.
        value: f32,
    },
    /// An action is not an integer in `[0, num_actions)`.
    #[error("action out of range: index = {index}, value = {value}, num_actions = {num_actions}")]
    ActionOutOfRange {
        /// Element index within the actions section.
        index: usize,
        /// The value.
        value: f32,
        /// The action count.
        num_actions: u32,
    },
    /// A dones value is not 0, 1 or 2.
    #[error("invalid done value: index = {index}, value = {value}, allowed = 0|1|2")]
    InvalidDone {
        /// Element index within the dones section.
        index: usize,
        /// The value.
        value: f32,
    },
    /// An available-actions value is not 0 or 1.
    #[error("invalid available-action value: index = {index}, value = {value}, allowed = 0|1")]
    InvalidAvailActions {
        /// Element index within the avail_actions section.
        index: usize,
        /// The value.
        value: f32,
    },
    /// An agent had no available action at some step.
    #[error("no available action: step = {step}, env = {env}, agent = {agent}")]
    NoAvailableAction {
        /// The step.
        step: usize,
        /// The env.
        env: usize,
        /// The agent.
        agent: usize,
    },
    /// An action was taken that its mask marks unavailable.
    #[error(
        "action taken is not available: step = {step}, env = {env}, agent = {agent}, action = {action}"
    )]
    UnavailableAction {
        /// The step.
        step: usize,
        /// The env.
        env: usize,
        /// The agent.
        agent: usize,
        /// The action.
        action: usize,
    },
    /// A reward or state value outside the scenario's declared range.
    #[error(
        "value outside the scenario's range: section = {section}, index = {index}, value = {value}, allowed = [{min}, {max}]"
    )]
    OutOfBounds {
        /// The section.
        section: Section,
        /// Element index within the section.
        index: usize,
        /// The value found.
        value: f32,
        /// Smallest allowed value.
        min: f32,
        /// Largest allowed value.
        max: f32,
    },
    /// The header's episode summary contradicts the chunk's rows.
    #[error("episode summary contradicts the chunk: {reason}")]
    InvalidSummary {
        /// What does not add up.
        reason: String,
    },
}

impl ChunkRejected {
    /// The counter this rejection goes to.
    pub fn kind(&self) -> RejectKind {
        match self {
            ChunkRejected::WrongMagic { .. } => RejectKind::WrongMagic,
            ChunkRejected::WrongLayoutVersion { .. } => RejectKind::WrongLayoutVersion,
            ChunkRejected::WrongRun { .. } => RejectKind::WrongRun,
            ChunkRejected::UnknownFlags { .. } => RejectKind::UnknownFlags,
            ChunkRejected::DimsMismatch { .. } | ChunkRejected::TooManySteps { .. } => {
                RejectKind::DimsMismatch
            }
            ChunkRejected::PayloadLength { .. } => RejectKind::PayloadLength,
            ChunkRejected::StalePolicy { .. } => RejectKind::StalePolicy,
            ChunkRejected::FuturePolicy { .. } => RejectKind::FuturePolicy,
            ChunkRejected::NonFinite { .. } => RejectKind::NonFinite,
            ChunkRejected::ActionOutOfRange { .. } => RejectKind::ActionOutOfRange,
            ChunkRejected::InvalidDone { .. } => RejectKind::InvalidDone,
            ChunkRejected::InvalidAvailActions { .. } | ChunkRejected::NoAvailableAction { .. } => {
                RejectKind::InvalidAvailActions
            }
            ChunkRejected::UnavailableAction { .. } => RejectKind::UnavailableAction,
            ChunkRejected::OutOfBounds { .. } => RejectKind::OutOfBounds,
            ChunkRejected::InvalidSummary { .. } => RejectKind::InvalidSummary,
        }
    }
}

/// Whether a header identifies its actor reliably enough to count it per actor: magic,
/// layout version and run match.
pub(crate) fn header_is_ours(header: &ChunkHeader, run_id_hash: u64) -> bool {
    header.magic == CHUNK_MAGIC
        && header.layout_version == CHUNK_LAYOUT_VERSION
        && header.run_id_hash == run_id_hash
}

/// A validated chunk: its header, layout and sections.
#[derive(Debug, Clone, Copy)]
pub struct ChunkView<'a> {
    header: ChunkHeader,
    layout: ChunkLayout,
    sections: ChunkSections<'a>,
}

impl<'a> ChunkView<'a> {
    /// Checks a received `(header, payload)` against what the learner expects, cheapest checks
    /// first: identity, flags, dims, lengths, policy version, then every value of the payload.
    pub fn parse(
        header: &ChunkHeader,
        payload: &'a [f32],
        expected: &ExpectedChunks,
    ) -> Result<ChunkView<'a>, ChunkRejected> {
        if header.magic != CHUNK_MAGIC {
            return Err(ChunkRejected::WrongMagic {
                expected: CHUNK_MAGIC,
                got: header.magic,
            });
        }
        if header.layout_version != CHUNK_LAYOUT_VERSION {
            return Err(ChunkRejected::WrongLayoutVersion {
                expected: CHUNK_LAYOUT_VERSION,
                got: header.layout_version,
            });
        }
        if header.run_id_hash != expected.run_id_hash {
            return Err(ChunkRejected::WrongRun {
                expected: expected.run_id_hash,
                got: header.run_id_hash,
            });
        }
        if ChunkFlags::from_bits(header.flags).is_none() {
            return Err(ChunkRejected::UnknownFlags {
                flags: header.flags,
                known: ChunkFlags::KNOWN,
            });
        }
        let got = header.dims();
        for ((field, want), (_, have)) in expected.dims.fields().into_iter().zip(got.fields()) {
            if field == "steps_per_env" {
                if have == 0 || have > want {
                    return Err(ChunkRejected::TooManySteps {
                        max: want,
                        got: have,
                    });
                }
            } else if want != have {
                return Err(ChunkRejected::DimsMismatch {
                    field,
                    expected: want,
                    got: have,
                });
            }
        }
        // The expected dims built a layout, and these differ only by fewer steps, so this
        // cannot fail; map it to a length error rather than trusting that.
        let length_error = |layout| ChunkRejected::PayloadLength {
            layout,
            header: header.payload_len,
            payload: payload.len(),
        };
        let layout = ChunkLayout::new(got).map_err(|_| length_error(0))?;
        if header.payload_len != layout.total_len() as u64 || payload.len() != layout.total_len() {
            return Err(length_error(layout.total_len()));
        }
        let versions = &expected.policy_versions;
        if header.policy_version < *versions.start() {
            return Err(ChunkRejected::StalePolicy {
                got: header.policy_version,
                min: *versions.start(),
            });
        }
        if header.policy_version > *versions.end() {
            return Err(ChunkRejected::FuturePolicy {
                got: header.policy_version,
                max: *versions.end(),
            });
        }
        let sections = layout
            .sections(payload)
            .ok_or_else(|| length_error(layout.total_len()))?;
        check_values(&sections, got.num_actions)?;
        check_masks(&sections, got)?;
        check_bounds(&sections, &expected.values)?;
        check_summary(&header.episode_summary(), &sections, &expected.values)?;
        Ok(ChunkView {
            header: *header,
            layout,
            sections,
        })
    }

    /// A view of a chunk that [`Self::parse`] accepted before (its payload length is fixed
    /// by shared memory and was checked against `layout` then).
    pub(crate) fn from_validated(
        header: &ChunkHeader,
        layout: ChunkLayout,
        payload: &'a [f32],
    ) -> ChunkView<'a> {
        let sections = layout
            .sections(payload)
            .expect("payload length was validated on receipt");
        ChunkView {
            header: *header,
            layout,
            sections,
        }
    }

    /// The header.
    pub fn header(&self) -> &ChunkHeader {
        &self.header
    }

    /// The layout of this chunk's dims.
    pub fn layout(&self) -> &ChunkLayout {
        &self.layout
    }

    /// The dims (with this chunk's step count).
    pub fn dims(&self) -> ChunkDims {
        self.layout.dims()
    }

    /// The flags (validated: only known bits).
    pub fn flags(&self) -> ChunkFlags {
        ChunkFlags(self.header.flags)
    }

    /// Every payload section.
    pub fn sections(&self) -> &ChunkSections<'a> {
        &self.sections
    }

    /// Action of agent `agent` in env `env` at step `step` (bounds checked by slice indexing;
    /// the value was validated to be an integer in range).
    pub fn action(&self, step: usize, env: usize, agent: usize) -> usize {
        let d = self.dims();
        let index = (step * d.num_envs as usize + env) * d.num_agents as usize + agent;
        self.sections.actions[index] as usize
    }

    /// [`Done`] of env `env` after step `step`.
    pub fn done(&self, step: usize, env: usize) -> Done {
        let index = step * self.dims().num_envs as usize + env;
        // Validated in `parse`; `Running` is unreachable as a fallback.
        Done::from_f32(self.sections.dones[index]).unwrap_or(Done::Running)
    }
}

/// Rejects NaN/Inf anywhere, actions that are not integers in `[0, num_actions)`, and dones
/// that are not 0, 1 or 2.
///
/// Each check is one pass that the compiler vectorises (no early exit, no libm call); the
/// offending index is searched only once a pass failed. This runs on every element of every
/// chunk the learner receives.
fn check_values(sections: &ChunkSections<'_>, num_actions: u32) -> Result<(), ChunkRejected> {
    for section in Section::ALL {
        let values = sections.get(section);
        if !all_finite(values) {
            let index = values.iter().position(|v| !v.is_finite()).unwrap_or(0);
            return Err(ChunkRejected::NonFinite {
                section,
                index,
                value: values[index],
            });
        }
    }
    let limit = num_actions as f32;
    // In range first, so the cast below is exact for every value that passes.
    let action_ok = |v: f32| v >= 0.0 && v < limit && (v as u32) as f32 == v;
    if !sections
        .actions
        .iter()
        .fold(true, |ok, &v| ok & action_ok(v))
    {
        let index = sections
            .actions
            .iter()
            .position(|&v| !action_ok(v))
            .unwrap_or(0);
        return Err(ChunkRejected::ActionOutOfRange {
            index,
            value: sections.actions[index],
            num_actions,
        });
    }
    let done_ok = |v: f32| v == 0.0 || v == 1.0 || v == 2.0;
    if !sections.dones.iter().fold(true, |ok, &v| ok & done_ok(v)) {
        let index = sections
            .dones
            .iter()
            .position(|&v| !done_ok(v))
            .unwrap_or(0);
        return Err(ChunkRejected::InvalidDone {
            index,
            value: sections.dones[index],
        });
    }
    Ok(())
}

/// Rejects available-action values that are not 0 or 1, a step where an agent had no available
/// action, and an action taken that its mask marks unavailable (run after [`check_values`], so
/// every action is an integer in range). Gridworld and coopnav chunks are all ones.
fn check_masks(sections: &ChunkSections<'_>, dims: ChunkDims) -> Result<(), ChunkRejected> {
    let avail = sections.avail_actions;
    let binary = |v: f32| v == 0.0 || v == 1.0;
    if !avail.iter().fold(true, |ok, &v| ok & binary(v)) {
        let index = avail.iter().position(|&v| !binary(v)).unwrap_or(0);
        return Err(ChunkRejected::InvalidAvailActions {
            index,
            value: avail[index],
        });
    }
    let k = dims.num_actions as usize;
    let (e_count, n) = (dims.num_envs as usize, dims.num_agents as usize);
    let at = |i: usize| (i / (e_count * n), (i / n) % e_count, i % n);
    for (i, (row, &action)) in avail.chunks_exact(k).zip(sections.actions).enumerate() {
        let (step, env, agent) = at(i);
        if !row.contains(&1.0) {
            return Err(ChunkRejected::NoAvailableAction { step, env, agent });
        }
        let action = action as usize;
        if row[action] != 1.0 {
            return Err(ChunkRejected::UnavailableAction {
                step,
                env,
                agent,
                action,
            });
        }
    }
    Ok(())
}

/// Rejects a reward outside the scenario's step range and a state value beyond its magnitude
/// bound (run after [`check_values`]: every value is finite). One vectorised pass per section;
/// the offending index is searched only once a pass failed.
fn check_bounds(sections: &ChunkSections<'_>, b: &ValueBounds) -> Result<(), ChunkRejected> {
    let rewards = sections.rewards;
    let in_range = |v: f32| v >= b.reward_min && v <= b.reward_max;
    if !rewards.iter().fold(true, |ok, &v| ok & in_range(v)) {
        let index = rewards.iter().position(|&v| !in_range(v)).unwrap_or(0);
        return Err(ChunkRejected::OutOfBounds {
            section: Section::Rewards,
            index,
            value: rewards[index],
            min: b.reward_min,
            max: b.reward_max,
        });
    }
    for (section, bound) in [
        (Section::Obs, b.obs_abs),
        (Section::NextObs, b.obs_abs),
        (Section::Personal, b.obs_abs),
        (Section::NextPersonal, b.obs_abs),
        (Section::GlobalState, b.state_abs),
        (Section::BootstrapGlobalState, b.state_abs),
    ] {
        let values = sections.get(section);
        if !values.iter().fold(true, |ok, &v| ok & (v.abs() <= bound)) {
            let index = values.iter().position(|v| v.abs() > bound).unwrap_or(0);
            return Err(ChunkRejected::OutOfBounds {
                section,
                index,
                value: values[index],
                min: -bound,
                max: bound,
            });
        }
    }
    Ok(())
}

/// Rejects an episode summary the chunk's own rows contradict: one episode per done row,
/// successes and collision steps no more than the episodes' steps, lengths between 1 and the
/// scenario's longest episode, and a return sum no larger than those steps' largest rewards.
fn check_summary(
    s: &EpisodeSummary,
    sections: &ChunkSections<'_>,
    b: &ValueBounds,
) -> Result<(), ChunkRejected> {
    let ended = sections.dones.iter().filter(|&&d| d != 0.0).count() as u64;
    let episodes = u64::from(s.episodes);
    let invalid = |reason: String| Err(ChunkRejected::InvalidSummary { reason });
    if episodes != ended {
        return invalid(format!(
            "episodes = {episodes}, but {ended} rows of the chunk end an episode"
        ));
    }
    if s.successes > s.episodes {
        return invalid(format!(
            "successes = {} > episodes = {}",
            s.successes, s.episodes
        ));
    }
    let longest = episodes.saturating_mul(u64::from(b.max_episode_length));
    if s.length_sum < episodes || s.length_sum > longest {
        return invalid(format!(
            "length_sum = {} outside [{episodes}, {longest}] for {episodes} episodes of at most {} steps",
            s.length_sum, b.max_episode_length
        ));
    }
    if u64::from(s.collision_steps) > s.length_sum {
        return invalid(format!(
            "collision_steps = {} > length_sum = {}",
            s.collision_steps, s.length_sum
        ));
    }
    // f32 rewards summed in f32 per episode: allow their rounding.
    let largest = s.length_sum as f64 * f64::from(b.reward_abs());
    if !s.return_sum.is_finite() || s.return_sum.abs() > largest * (1.0 + 1e-4) + 1e-3 {
        return invalid(format!(
            "return_sum = {} beyond ±{largest} ({} steps of rewards within [{}, {}])",
            s.return_sum, s.length_sum, b.reward_min, b.reward_max
        ));
    }
    Ok(())
}

/// Whether no value is NaN or infinite: an exponent field of all ones marks both.
pub(super) fn all_finite(values: &[f32]) -> bool {
    const EXPONENT: u32 = 0x7f80_0000;
    values
        .iter()
        .fold(true, |ok, v| ok & (v.to_bits() & EXPONENT != EXPONENT))
}

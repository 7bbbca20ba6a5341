//! The payload's sections: the dims a chunk is laid out by, each section's offset and length, and
//! read-only / mutable views of them.

use std::fmt;
use std::ops::Range;

/// Largest payload a chunk may have, in `f32` elements (4 GiB). Bounds the memory a header
/// can make a process allocate or map.
pub const MAX_CHUNK_ELEMENTS: usize = 1 << 30;

/// Largest action count; actions travel as `f32`, which represents every integer up to 2^24
/// exactly.
pub const MAX_NUM_ACTIONS: u32 = 1 << 24;

/// How an environment's episode stands after a step, stored as an `f32` in the dones section.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Done {
    /// The episode goes on (`0.0`).
    Running,
    /// The episode ended in a terminal state (`1.0`): no bootstrap.
    Terminated,
    /// The episode was cut by the time limit (`2.0`).
    Truncated,
}

impl Done {
    /// The value written into the dones section.
    pub fn as_f32(self) -> f32 {
        match self {
            Done::Running => 0.0,
            Done::Terminated => 1.0,
            Done::Truncated => 2.0,
        }
    }

    /// The variant a dones value encodes; `None` for anything but `0.0`, `1.0`, `2.0`.
    pub fn from_f32(value: f32) -> Option<Done> {
        if value == 0.0 {
            Some(Done::Running)
        } else if value == 1.0 {
            Some(Done::Terminated)
        } else if value == 2.0 {
            Some(Done::Truncated)
        } else {
            None
        }
    }

    /// Whether the episode ended (terminated or truncated).
    pub fn is_done(self) -> bool {
        self != Done::Running
    }
}

/// The dimensions a chunk is laid out by.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChunkDims {
    /// Environments stepped in parallel (`E`).
    pub num_envs: u32,
    /// Steps per environment (`T`).
    pub steps_per_env: u32,
    /// Agents per environment (`N`).
    pub num_agents: u32,
    /// Global state length (`G`).
    pub global_state_dim: u32,
    /// Policy observation length per agent (`O`).
    pub obs_dim: u32,
    /// Personal state length per agent (`P`).
    pub personal_dim: u32,
    /// Discrete actions per agent (`A`).
    pub num_actions: u32,
}

impl ChunkDims {
    /// The same dims with another step count.
    pub fn with_steps(self, steps_per_env: u32) -> ChunkDims {
        ChunkDims {
            steps_per_env,
            ..self
        }
    }

    /// `(field name, value)` for every dim, in header order.
    pub(super) fn fields(&self) -> [(&'static str, u32); 7] {
        [
            ("num_envs", self.num_envs),
            ("steps_per_env", self.steps_per_env),
            ("num_agents", self.num_agents),
            ("global_state_dim", self.global_state_dim),
            ("obs_dim", self.obs_dim),
            ("personal_dim", self.personal_dim),
            ("num_actions", self.num_actions),
        ]
    }
}

/// The payload sections, in wire order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Section {
    /// Global state before each step, `[T][E][G]`.
    GlobalState,
    /// Each agent's policy observation before each step, `[T][E][N][O]`.
    Obs,
    /// Actions available to each agent before each step, `1.0` or `0.0`, `[T][E][N][A]`: the
    /// mask the actions were sampled under.
    AvailActions,
    /// Action ids as exactly represented integers in `[0, A)`, `[T][E][N]`.
    Actions,
    /// Log-probability of each action under the behaviour policy, `[T][E][N]`.
    LogProbs,
    /// Team reward of each step, `[T][E]`.
    Rewards,
    /// [`Done`] after each step, `[T][E]`.
    Dones,
    /// Personal state `s_i` before each step, `[T][E][N][P]`.
    Personal,
    /// Personal state `s_i'` after each step (before any reset), `[T][E][N][P]`.
    NextPersonal,
    /// Global state after the last step, for the GAE bootstrap, `[E][G]`.
    BootstrapGlobalState,
    /// Each agent's observation `o_i'` after each step (before any reset: where an episode
    /// ended, the observation it reached), `[T][E][N][O]`.
    NextObs,
}

impl Section {
    /// Every section in wire order.
    pub const ALL: [Section; 11] = [
        Section::GlobalState,
        Section::Obs,
        Section::AvailActions,
        Section::Actions,
        Section::LogProbs,
        Section::Rewards,
        Section::Dones,
        Section::Personal,
        Section::NextPersonal,
        Section::BootstrapGlobalState,
        Section::NextObs,
    ];

    /// The section's name in docs, logs and errors.
    pub fn name(self) -> &'static str {
        match self {
            Section::GlobalState => "global_state",
            Section::Obs => "obs",
            Section::AvailActions => "avail_actions",
            Section::Actions => "actions",
            Section::LogProbs => "log_probs",
            Section::Rewards => "rewards",
            Section::Dones => "dones",
            Section::Personal => "personal",
            Section::NextPersonal => "next_personal",
            Section::BootstrapGlobalState => "bootstrap_global_state",
            Section::NextObs => "next_obs",
        }
    }

    fn index(self) -> usize {
        self as usize
    }
}

impl fmt::Display for Section {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Why a [`ChunkLayout`] cannot be built from some dims.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LayoutError {
    /// A dim is zero.
    #[error("chunk dim `{field}` must be >= 1")]
    ZeroDim {
        /// The dim's name.
        field: &'static str,
    },
    /// The action count cannot be represented exactly as `f32`.
    #[error("chunk dim `num_actions` must be <= {max}, got {got}")]
    TooManyActions {
        /// [`MAX_NUM_ACTIONS`].
        max: u32,
        /// The requested count.
        got: u32,
    },
    /// The payload would exceed [`MAX_CHUNK_ELEMENTS`].
    #[error("chunk payload exceeds {max} f32 elements (dims {dims:?})")]
    TooLarge {
        /// [`MAX_CHUNK_ELEMENTS`].
        max: usize,
        /// The requested dims.
        dims: ChunkDims,
    },
}

/// Offsets and lengths of every section for one set of dims.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChunkLayout {
    dims: ChunkDims,
    /// Start offset of each section (in [`Section::ALL`] order), then the total length.
    offsets: [usize; 12],
}

impl ChunkLayout {
    /// Computes the layout; fails on a zero dim or an oversized payload (never overflows).
    pub fn new(dims: ChunkDims) -> Result<ChunkLayout, LayoutError> {
        for (field, value) in dims.fields() {
            if value == 0 {
                return Err(LayoutError::ZeroDim { field });
            }
        }
        if dims.num_actions > MAX_NUM_ACTIONS {
            return Err(LayoutError::TooManyActions {
                max: MAX_NUM_ACTIONS,
                got: dims.num_actions,
            });
        }
        let too_large = LayoutError::TooLarge {
            max: MAX_CHUNK_ELEMENTS,
            dims,
        };
        let lengths = Self::section_lengths(&dims).ok_or_else(|| too_large.clone())?;
        let mut offsets = [0usize; 12];
        for (i, len) in lengths.iter().enumerate() {
            offsets[i + 1] = offsets[i]
                .checked_add(*len)
                .ok_or_else(|| too_large.clone())?;
        }
        if offsets[11] > MAX_CHUNK_ELEMENTS {
            return Err(too_large);
        }
        Ok(ChunkLayout { dims, offsets })
    }

    fn section_lengths(d: &ChunkDims) -> Option<[usize; 11]> {
        let [e, t, n, g, o, p, a] = [
            d.num_envs,
            d.steps_per_env,
            d.num_agents,
            d.global_state_dim,
            d.obs_dim,
            d.personal_dim,
            d.num_actions,
        ]
        .map(|v| v as usize);
        let te = t.checked_mul(e)?;
        let ten = te.checked_mul(n)?;
        Some([
            te.checked_mul(g)?,
            ten.checked_mul(o)?,
            ten.checked_mul(a)?,
            ten,
            ten,
            te,
            te,
            ten.checked_mul(p)?,
            ten.checked_mul(p)?,
            e.checked_mul(g)?,
            ten.checked_mul(o)?,
        ])
    }

    /// The dims this layout was computed from.
    pub fn dims(&self) -> ChunkDims {
        self.dims
    }

    /// Total payload length in `f32` elements.
    pub fn total_len(&self) -> usize {
        self.offsets[11]
    }

    /// Element range of a section within the payload.
    pub fn range(&self, section: Section) -> Range<usize> {
        let i = section.index();
        self.offsets[i]..self.offsets[i + 1]
    }

    /// Splits a payload of exactly [`Self::total_len`] elements into its sections.
    /// Returns `None` if the length differs.
    pub fn sections<'a>(&self, payload: &'a [f32]) -> Option<ChunkSections<'a>> {
        if payload.len() != self.total_len() {
            return None;
        }
        let s = |section| &payload[self.range(section)];
        Some(ChunkSections {
            global_state: s(Section::GlobalState),
            obs: s(Section::Obs),
            avail_actions: s(Section::AvailActions),
            actions: s(Section::Actions),
            log_probs: s(Section::LogProbs),
            rewards: s(Section::Rewards),
            dones: s(Section::Dones),
            personal: s(Section::Personal),
            next_personal: s(Section::NextPersonal),
            bootstrap_global_state: s(Section::BootstrapGlobalState),
            next_obs: s(Section::NextObs),
        })
    }

    /// Splits a mutable payload of exactly [`Self::total_len`] elements into its sections.
    /// Returns `None` if the length differs.
    pub fn sections_mut<'a>(&self, payload: &'a mut [f32]) -> Option<ChunkSectionsMut<'a>> {
        if payload.len() != self.total_len() {
            return None;
        }
        let mut rest = payload;
        let mut parts: [&'a mut [f32]; 11] = Default::default();
        for (slot, section) in parts.iter_mut().zip(Section::ALL) {
            let (head, tail) = std::mem::take(&mut rest).split_at_mut(self.range(section).len());
            *slot = head;
            rest = tail;
        }
        let [
            global_state,
            obs,
            avail_actions,
            actions,
            log_probs,
            rewards,
            dones,
            personal,
            next_personal,
            bootstrap_global_state,
            next_obs,
        ] = parts;
        Some(ChunkSectionsMut {
            global_state,
            obs,
            avail_actions,
            actions,
            log_probs,
            rewards,
            dones,
            personal,
            next_personal,
            bootstrap_global_state,
            next_obs,
        })
    }
}

/// Read-only views of every payload section (see [`Section`] for shapes).
#[derive(Debug, Clone, Copy)]
pub struct ChunkSections<'a> {
    /// `[T][E][G]`.
    pub global_state: &'a [f32],
    /// `[T][E][N][O]`.
    pub obs: &'a [f32],
    /// `[T][E][N][A]`, `1.0` available, `0.0` not.
    pub avail_actions: &'a [f32],
    /// `[T][E][N]`, integers in `[0, A)`.
    pub actions: &'a [f32],
    /// `[T][E][N]`.
    pub log_probs: &'a [f32],
    /// `[T][E]`.
    pub rewards: &'a [f32],
    /// `[T][E]`, [`Done`] values.
    pub dones: &'a [f32],
    /// `[T][E][N][P]`.
    pub personal: &'a [f32],
    /// `[T][E][N][P]`.
    pub next_personal: &'a [f32],
    /// `[E][G]`.
    pub bootstrap_global_state: &'a [f32],
    /// `[T][E][N][O]`.
    pub next_obs: &'a [f32],
}

impl<'a> ChunkSections<'a> {
    /// The section's slice.
    pub fn get(&self, section: Section) -> &'a [f32] {
        match section {
            Section::GlobalState => self.global_state,
            Section::Obs => self.obs,
            Section::AvailActions => self.avail_actions,
            Section::Actions => self.actions,
            Section::LogProbs => self.log_probs,
            Section::Rewards => self.rewards,
            Section::Dones => self.dones,
            Section::Personal => self.personal,
            Section::NextPersonal => self.next_personal,
            Section::BootstrapGlobalState => self.bootstrap_global_state,
            Section::NextObs => self.next_obs,
        }
    }
}

/// Mutable views of every payload section, for the actor filling a chunk.
#[derive(Debug)]
pub struct ChunkSectionsMut<'a> {
    /// `[T][E][G]`.
    pub global_state: &'a mut [f32],
    /// `[T][E][N][O]`.
    pub obs: &'a mut [f32],
    /// `[T][E][N][A]`, `1.0` available, `0.0` not.
    pub avail_actions: &'a mut [f32],
    /// `[T][E][N]`, integers in `[0, A)`.
    pub actions: &'a mut [f32],
    /// `[T][E][N]`.
    pub log_probs: &'a mut [f32],
    /// `[T][E]`.
    pub rewards: &'a mut [f32],
    /// `[T][E]`, [`Done::as_f32`] values.
    pub dones: &'a mut [f32],
    /// `[T][E][N][P]`.
    pub personal: &'a mut [f32],
    /// `[T][E][N][P]`.
    pub next_personal: &'a mut [f32],
    /// `[E][G]`.
    pub bootstrap_global_state: &'a mut [f32],
    /// `[T][E][N][O]`.
    pub next_obs: &'a mut [f32],
}

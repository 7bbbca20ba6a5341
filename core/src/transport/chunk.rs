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

use iceoryx2::prelude::ZeroCopySend;
use std::fmt;
use std::ops::{Range, RangeInclusive};

/// First field of every [`ChunkHeader`]: the bytes `PMTC` read as a little-endian `u32`.
pub const CHUNK_MAGIC: u32 = u32::from_le_bytes(*b"PMTC");

/// Version of the header and section layout; bumped on any change to either.
pub const CHUNK_LAYOUT_VERSION: u32 = 1;

/// Largest payload a chunk may have, in `f32` elements (4 GiB). Bounds the memory a header
/// can make a process allocate or map.
pub const MAX_CHUNK_ELEMENTS: usize = 1 << 30;

/// Largest action count; actions travel as `f32`, which represents every integer up to 2^24
/// exactly.
pub const MAX_NUM_ACTIONS: u32 = 1 << 24;

/// The header iceoryx2 carries next to the payload of every trajectory chunk.
///
/// 104 bytes, no padding, little-endian on every supported host. Offsets are pinned by a test
/// and listed in docs/TRANSPORT.md.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("pegmarl.ChunkHeader.v1")]
#[repr(C)]
pub struct ChunkHeader {
    /// Always [`CHUNK_MAGIC`].
    pub magic: u32,
    /// Always [`CHUNK_LAYOUT_VERSION`] for this layout.
    pub layout_version: u32,
    /// [`run_id_hash`] of the run id the actor was started with.
    pub run_id_hash: u64,
    /// Index of the publishing actor.
    pub actor_id: u32,
    /// Bit set of [`ChunkFlags`].
    pub flags: u32,
    /// Version of the policy that chose the actions in this chunk.
    pub policy_version: u64,
    /// Per-actor chunk counter, starting at 0 and increasing by one per delivered chunk.
    pub sequence: u64,
    /// Environments stepped in parallel (`E`).
    pub num_envs: u32,
    /// Steps per environment in this chunk (`T`).
    pub steps_per_env: u32,
    /// Agents per environment (`N`).
    pub num_agents: u32,
    /// Length of the global state the critics see (`G`).
    pub global_state_dim: u32,
    /// Length of one agent's policy observation (`O`).
    pub obs_dim: u32,
    /// Length of one agent's personal state `s_i` (`P`).
    pub personal_dim: u32,
    /// Number of discrete actions per agent (`A`).
    pub num_actions: u32,
    /// Episodes that ended inside this chunk ([`EpisodeSummary::episodes`]).
    pub episodes: u32,
    /// Payload length in `f32` elements; must equal the layout's total and the slice length.
    pub payload_len: u64,
    /// Of the episodes that ended, how many succeeded.
    pub successes: u32,
    /// Steps with a collision, summed over the episodes that ended.
    pub collision_steps: u32,
    /// Team returns of the episodes that ended, summed.
    pub return_sum: f64,
    /// Lengths of the episodes that ended, summed.
    pub length_sum: u64,
}

/// Appends the payload's wire bytes (little-endian `f32`, as in shared memory) to `out`.
pub fn payload_to_le_bytes(payload: &[f32], out: &mut Vec<u8>) {
    #[cfg(target_endian = "little")]
    out.extend_from_slice(bytemuck::cast_slice(payload));
    #[cfg(not(target_endian = "little"))]
    out.extend(payload.iter().flat_map(|v| v.to_le_bytes()));
}

/// Reads a payload from its wire bytes into `out` (resized); `false`, leaving `out` empty,
/// when the byte count is not a multiple of 4.
pub fn payload_from_le_bytes(bytes: &[u8], out: &mut Vec<f32>) -> bool {
    out.clear();
    if bytes.len() % 4 != 0 {
        return false;
    }
    out.resize(bytes.len() / 4, 0.0);
    #[cfg(target_endian = "little")]
    bytemuck::cast_slice_mut::<f32, u8>(out).copy_from_slice(bytes);
    #[cfg(not(target_endian = "little"))]
    for (v, b) in out.iter_mut().zip(bytes.chunks_exact(4)) {
        *v = f32::from_le_bytes(b.try_into().expect("4 bytes"));
    }
    true
}

/// Outcomes of the episodes that ended inside a chunk, carried in its header so the learner
/// reports returns and success rates without re-tracking episodes across chunks.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EpisodeSummary {
    /// Episodes that ended.
    pub episodes: u32,
    /// Of those, successes.
    pub successes: u32,
    /// Collision steps summed over those episodes.
    pub collision_steps: u32,
    /// Team returns summed over those episodes.
    pub return_sum: f64,
    /// Lengths summed over those episodes.
    pub length_sum: u64,
}

/// Size of a [`ChunkHeader`] on the wire (shared memory and the gRPC stream alike).
pub const CHUNK_HEADER_BYTES: usize = 104;

impl ChunkHeader {
    /// The header of a chunk laid out by `layout`, as every publisher writes it.
    pub fn for_chunk(
        run_id_hash: u64,
        actor_id: u32,
        sequence: u64,
        policy_version: u64,
        flags: ChunkFlags,
        layout: &ChunkLayout,
        summary: EpisodeSummary,
    ) -> ChunkHeader {
        let dims = layout.dims();
        ChunkHeader {
            magic: CHUNK_MAGIC,
            layout_version: CHUNK_LAYOUT_VERSION,
            run_id_hash,
            actor_id,
            flags: flags.bits(),
            policy_version,
            sequence,
            num_envs: dims.num_envs,
            steps_per_env: dims.steps_per_env,
            num_agents: dims.num_agents,
            global_state_dim: dims.global_state_dim,
            obs_dim: dims.obs_dim,
            personal_dim: dims.personal_dim,
            num_actions: dims.num_actions,
            episodes: summary.episodes,
            payload_len: layout.total_len() as u64,
            successes: summary.successes,
            collision_steps: summary.collision_steps,
            return_sum: summary.return_sum,
            length_sum: summary.length_sum,
        }
    }

    /// The header's 104 bytes, little-endian, in the field order and at the offsets of
    /// docs/TRANSPORT.md: exactly what the `#[repr(C)]` struct holds in shared memory.
    pub fn to_le_bytes(&self) -> [u8; CHUNK_HEADER_BYTES] {
        let mut out = [0u8; CHUNK_HEADER_BYTES];
        let mut at = 0;
        let mut put = |bytes: &[u8]| {
            out[at..at + bytes.len()].copy_from_slice(bytes);
            at += bytes.len();
        };
        put(&self.magic.to_le_bytes());
        put(&self.layout_version.to_le_bytes());
        put(&self.run_id_hash.to_le_bytes());
        put(&self.actor_id.to_le_bytes());
        put(&self.flags.to_le_bytes());
        put(&self.policy_version.to_le_bytes());
        put(&self.sequence.to_le_bytes());
        put(&self.num_envs.to_le_bytes());
        put(&self.steps_per_env.to_le_bytes());
        put(&self.num_agents.to_le_bytes());
        put(&self.global_state_dim.to_le_bytes());
        put(&self.obs_dim.to_le_bytes());
        put(&self.personal_dim.to_le_bytes());
        put(&self.num_actions.to_le_bytes());
        put(&self.episodes.to_le_bytes());
        put(&self.payload_len.to_le_bytes());
        put(&self.successes.to_le_bytes());
        put(&self.collision_steps.to_le_bytes());
        put(&self.return_sum.to_le_bytes());
        put(&self.length_sum.to_le_bytes());
        out
    }

    /// Reads a header from its wire bytes ([`Self::to_le_bytes`]); `None` unless `bytes` is
    /// exactly [`CHUNK_HEADER_BYTES`] long. Any values are accepted here: validation is
    /// [`ChunkView::parse`]'s job, as for a header found in shared memory.
    pub fn from_le_bytes(bytes: &[u8]) -> Option<ChunkHeader> {
        let bytes: &[u8; CHUNK_HEADER_BYTES] = bytes.try_into().ok()?;
        // Offsets as pinned by `header_layout_is_pinned`.
        let le32 = |o: usize| u32::from_le_bytes(bytes[o..o + 4].try_into().expect("4 bytes"));
        let le64 = |o: usize| u64::from_le_bytes(bytes[o..o + 8].try_into().expect("8 bytes"));
        Some(ChunkHeader {
            magic: le32(0),
            layout_version: le32(4),
            run_id_hash: le64(8),
            actor_id: le32(16),
            flags: le32(20),
            policy_version: le64(24),
            sequence: le64(32),
            num_envs: le32(40),
            steps_per_env: le32(44),
            num_agents: le32(48),
            global_state_dim: le32(52),
            obs_dim: le32(56),
            personal_dim: le32(60),
            num_actions: le32(64),
            episodes: le32(68),
            payload_len: le64(72),
            successes: le32(80),
            collision_steps: le32(84),
            return_sum: f64::from_bits(le64(88)),
            length_sum: le64(96),
        })
    }

    /// The episode outcomes the header carries.
    pub fn episode_summary(&self) -> EpisodeSummary {
        EpisodeSummary {
            episodes: self.episodes,
            successes: self.successes,
            collision_steps: self.collision_steps,
            return_sum: self.return_sum,
            length_sum: self.length_sum,
        }
    }
}

/// Flags in [`ChunkHeader::flags`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ChunkFlags(u32);

impl ChunkFlags {
    /// No flag set.
    pub const NONE: ChunkFlags = ChunkFlags(0);
    /// The actor has published its whole share of the iteration for this policy version.
    pub const END_OF_SHARE: ChunkFlags = ChunkFlags(1);
    /// Every bit this layout version defines; any other bit gets the chunk rejected.
    pub const KNOWN: u32 = 1;

    /// The raw bits.
    pub fn bits(self) -> u32 {
        self.0
    }

    /// Flags from raw bits; `None` if a bit is unknown to this layout version.
    pub fn from_bits(bits: u32) -> Option<ChunkFlags> {
        (bits & !Self::KNOWN == 0).then_some(ChunkFlags(bits))
    }

    /// Whether every flag of `other` is set.
    pub fn contains(self, other: ChunkFlags) -> bool {
        self.0 & other.0 == other.0
    }
}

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
    /// The dims a header declares.
    pub fn of_header(header: &ChunkHeader) -> ChunkDims {
        ChunkDims {
            num_envs: header.num_envs,
            steps_per_env: header.steps_per_env,
            num_agents: header.num_agents,
            global_state_dim: header.global_state_dim,
            obs_dim: header.obs_dim,
            personal_dim: header.personal_dim,
            num_actions: header.num_actions,
        }
    }

    /// The same dims with another step count.
    pub fn with_steps(self, steps_per_env: u32) -> ChunkDims {
        ChunkDims {
            steps_per_env,
            ..self
        }
    }

    /// `(field name, value)` for every dim, in header order.
    fn fields(&self) -> [(&'static str, u32); 7] {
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
    /// Observations after the last step, `[E][N][O]`.
    BootstrapObs,
}

impl Section {
    /// Every section in wire order.
    pub const ALL: [Section; 10] = [
        Section::GlobalState,
        Section::Obs,
        Section::Actions,
        Section::LogProbs,
        Section::Rewards,
        Section::Dones,
        Section::Personal,
        Section::NextPersonal,
        Section::BootstrapGlobalState,
        Section::BootstrapObs,
    ];

    /// The section's name in docs, logs and errors.
    pub fn name(self) -> &'static str {
        match self {
            Section::GlobalState => "global_state",
            Section::Obs => "obs",
            Section::Actions => "actions",
            Section::LogProbs => "log_probs",
            Section::Rewards => "rewards",
            Section::Dones => "dones",
            Section::Personal => "personal",
            Section::NextPersonal => "next_personal",
            Section::BootstrapGlobalState => "bootstrap_global_state",
            Section::BootstrapObs => "bootstrap_obs",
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
    offsets: [usize; 11],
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
        let mut offsets = [0usize; 11];
        for (i, len) in lengths.iter().enumerate() {
            offsets[i + 1] = offsets[i]
                .checked_add(*len)
                .ok_or_else(|| too_large.clone())?;
        }
        if offsets[10] > MAX_CHUNK_ELEMENTS {
            return Err(too_large);
        }
        Ok(ChunkLayout { dims, offsets })
    }

    fn section_lengths(d: &ChunkDims) -> Option<[usize; 10]> {
        let [e, t, n, g, o, p] = [
            d.num_envs,
            d.steps_per_env,
            d.num_agents,
            d.global_state_dim,
            d.obs_dim,
            d.personal_dim,
        ]
        .map(|v| v as usize);
        let te = t.checked_mul(e)?;
        let ten = te.checked_mul(n)?;
        Some([
            te.checked_mul(g)?,
            ten.checked_mul(o)?,
            ten,
            ten,
            te,
            te,
            ten.checked_mul(p)?,
            ten.checked_mul(p)?,
            e.checked_mul(g)?,
            e.checked_mul(n)?.checked_mul(o)?,
        ])
    }

    /// The dims this layout was computed from.
    pub fn dims(&self) -> ChunkDims {
        self.dims
    }

    /// Total payload length in `f32` elements.
    pub fn total_len(&self) -> usize {
        self.offsets[10]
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
            actions: s(Section::Actions),
            log_probs: s(Section::LogProbs),
            rewards: s(Section::Rewards),
            dones: s(Section::Dones),
            personal: s(Section::Personal),
            next_personal: s(Section::NextPersonal),
            bootstrap_global_state: s(Section::BootstrapGlobalState),
            bootstrap_obs: s(Section::BootstrapObs),
        })
    }

    /// Splits a mutable payload of exactly [`Self::total_len`] elements into its sections.
    /// Returns `None` if the length differs.
    pub fn sections_mut<'a>(&self, payload: &'a mut [f32]) -> Option<ChunkSectionsMut<'a>> {
        if payload.len() != self.total_len() {
            return None;
        }
        let mut rest = payload;
        let mut parts: [&'a mut [f32]; 10] = Default::default();
        for (slot, section) in parts.iter_mut().zip(Section::ALL) {
            let (head, tail) = std::mem::take(&mut rest).split_at_mut(self.range(section).len());
            *slot = head;
            rest = tail;
        }
        let [
            global_state,
            obs,
            actions,
            log_probs,
            rewards,
            dones,
            personal,
            next_personal,
            bootstrap_global_state,
            bootstrap_obs,
        ] = parts;
        Some(ChunkSectionsMut {
            global_state,
            obs,
            actions,
            log_probs,
            rewards,
            dones,
            personal,
            next_personal,
            bootstrap_global_state,
            bootstrap_obs,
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
    /// `[E][N][O]`.
    pub bootstrap_obs: &'a [f32],
}

impl<'a> ChunkSections<'a> {
    /// The section's slice.
    pub fn get(&self, section: Section) -> &'a [f32] {
        match section {
            Section::GlobalState => self.global_state,
            Section::Obs => self.obs,
            Section::Actions => self.actions,
            Section::LogProbs => self.log_probs,
            Section::Rewards => self.rewards,
            Section::Dones => self.dones,
            Section::Personal => self.personal,
            Section::NextPersonal => self.next_personal,
            Section::BootstrapGlobalState => self.bootstrap_global_state,
            Section::BootstrapObs => self.bootstrap_obs,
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
    /// `[E][N][O]`.
    pub bootstrap_obs: &'a mut [f32],
}

/// What the learner accepts: its run, its dims (with `steps_per_env` as the largest chunk) and
/// the window of policy versions that are still on-policy enough.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExpectedChunks {
    /// [`run_id_hash`] of the learner's run id.
    pub run_id_hash: u64,
    /// Expected dims; a chunk may carry fewer steps than `dims.steps_per_env`, never more.
    pub dims: ChunkDims,
    /// Policy versions accepted; older ones are stale, newer ones cannot exist yet.
    pub policy_versions: RangeInclusive<u64>,
}

/// FNV-1a (64 bit) of the run id's UTF-8 bytes: a stable hash any language can compute.
pub fn run_id_hash(run_id: &str) -> u64 {
    const OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
    const PRIME: u64 = 0x0000_0100_0000_01b3;
    run_id
        .bytes()
        .fold(OFFSET, |h, b| (h ^ u64::from(b)).wrapping_mul(PRIME))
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
}

impl RejectKind {
    /// Every kind, in counter order.
    pub const ALL: [RejectKind; 11] = [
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
        let got = ChunkDims::of_header(header);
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

/// Whether no value is NaN or infinite: an exponent field of all ones marks both.
fn all_finite(values: &[f32]) -> bool {
    const EXPONENT: u32 = 0x7f80_0000;
    values
        .iter()
        .fold(true, |ok, v| ok & (v.to_bits() & EXPONENT != EXPONENT))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{offset_of, size_of};

    /// lava-4: 4 agents, global state = all positions (8), policy obs = global state,
    /// personal state = own (i, j), 5 actions.
    fn lava4(num_envs: u32, steps: u32) -> ChunkDims {
        ChunkDims {
            num_envs,
            steps_per_env: steps,
            num_agents: 4,
            global_state_dim: 8,
            obs_dim: 8,
            personal_dim: 2,
            num_actions: 5,
        }
    }

    fn expected(dims: ChunkDims) -> ExpectedChunks {
        ExpectedChunks {
            run_id_hash: run_id_hash("run-a"),
            dims,
            policy_versions: 3..=3,
        }
    }

    fn header_for(dims: ChunkDims, layout: &ChunkLayout) -> ChunkHeader {
        ChunkHeader {
            magic: CHUNK_MAGIC,
            layout_version: CHUNK_LAYOUT_VERSION,
            run_id_hash: run_id_hash("run-a"),
            actor_id: 1,
            flags: ChunkFlags::END_OF_SHARE.bits(),
            policy_version: 3,
            sequence: 7,
            num_envs: dims.num_envs,
            steps_per_env: dims.steps_per_env,
            num_agents: dims.num_agents,
            global_state_dim: dims.global_state_dim,
            obs_dim: dims.obs_dim,
            personal_dim: dims.personal_dim,
            num_actions: dims.num_actions,
            episodes: 0,
            payload_len: layout.total_len() as u64,
            successes: 0,
            collision_steps: 0,
            return_sum: 0.0,
            length_sum: 0,
        }
    }

    /// A payload whose every value is valid and tells where it came from.
    fn filled(layout: &ChunkLayout) -> Vec<f32> {
        let mut payload = vec![0.0; layout.total_len()];
        let s = layout.sections_mut(&mut payload).unwrap();
        for (i, v) in s.global_state.iter_mut().enumerate() {
            *v = i as f32 * 0.5;
        }
        for (i, v) in s.actions.iter_mut().enumerate() {
            *v = (i % 5) as f32;
        }
        for (i, v) in s.log_probs.iter_mut().enumerate() {
            *v = -(i as f32) * 0.01;
        }
        for (i, v) in s.dones.iter_mut().enumerate() {
            *v = [Done::Running, Done::Terminated, Done::Truncated][i % 3].as_f32();
        }
        s.bootstrap_obs.fill(9.0);
        payload
    }

    #[test]
    fn header_layout_is_pinned() {
        assert_eq!(size_of::<ChunkHeader>(), 104);
        assert_eq!(offset_of!(ChunkHeader, magic), 0);
        assert_eq!(offset_of!(ChunkHeader, layout_version), 4);
        assert_eq!(offset_of!(ChunkHeader, run_id_hash), 8);
        assert_eq!(offset_of!(ChunkHeader, actor_id), 16);
        assert_eq!(offset_of!(ChunkHeader, flags), 20);
        assert_eq!(offset_of!(ChunkHeader, policy_version), 24);
        assert_eq!(offset_of!(ChunkHeader, sequence), 32);
        assert_eq!(offset_of!(ChunkHeader, num_envs), 40);
        assert_eq!(offset_of!(ChunkHeader, steps_per_env), 44);
        assert_eq!(offset_of!(ChunkHeader, num_agents), 48);
        assert_eq!(offset_of!(ChunkHeader, global_state_dim), 52);
        assert_eq!(offset_of!(ChunkHeader, obs_dim), 56);
        assert_eq!(offset_of!(ChunkHeader, personal_dim), 60);
        assert_eq!(offset_of!(ChunkHeader, num_actions), 64);
        assert_eq!(offset_of!(ChunkHeader, episodes), 68);
        assert_eq!(offset_of!(ChunkHeader, payload_len), 72);
        assert_eq!(offset_of!(ChunkHeader, successes), 80);
        assert_eq!(offset_of!(ChunkHeader, collision_steps), 84);
        assert_eq!(offset_of!(ChunkHeader, return_sum), 88);
        assert_eq!(offset_of!(ChunkHeader, length_sum), 96);
        assert_eq!(CHUNK_MAGIC.to_le_bytes(), *b"PMTC");
    }

    #[test]
    fn header_bytes_match_the_struct_in_memory() {
        let layout = ChunkLayout::new(lava4(3, 4)).unwrap();
        let mut header = header_for(lava4(3, 4), &layout);
        header.return_sum = -2.75;
        header.length_sum = 0x0102_0304_0506_0708;
        header.successes = 9;
        let bytes = header.to_le_bytes();
        assert_eq!(&bytes[0..4], b"PMTC");
        assert_eq!(&bytes[32..40], &7u64.to_le_bytes(), "sequence at offset 32");
        assert_eq!(
            &bytes[88..96],
            &(-2.75f64).to_le_bytes(),
            "return_sum at 88"
        );
        #[cfg(target_endian = "little")]
        {
            // SAFETY: ChunkHeader is repr(C) without padding (pinned above), so all of its
            // 104 bytes are initialised.
            let in_memory: &[u8] = unsafe {
                std::slice::from_raw_parts(
                    (&header as *const ChunkHeader).cast::<u8>(),
                    CHUNK_HEADER_BYTES,
                )
            };
            assert_eq!(in_memory, &bytes[..]);
        }
        assert_eq!(ChunkHeader::from_le_bytes(&bytes), Some(header));
        assert_eq!(ChunkHeader::from_le_bytes(&bytes[..103]), None);
        assert_eq!(ChunkHeader::from_le_bytes(&[0u8; 105]), None);
    }

    #[test]
    fn payload_bytes_round_trip() {
        let payload = [1.5f32, -0.0, f32::MAX, 3.0];
        let mut bytes = vec![7u8];
        payload_to_le_bytes(&payload, &mut bytes);
        assert_eq!(bytes.len(), 17);
        assert_eq!(&bytes[1..5], &1.5f32.to_le_bytes());
        let mut back = vec![9.0];
        assert!(payload_from_le_bytes(&bytes[1..], &mut back));
        assert_eq!(
            back.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            payload.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
        assert!(!payload_from_le_bytes(&bytes, &mut back));
        assert!(back.is_empty());
    }

    #[test]
    fn for_chunk_fills_identity_dims_and_summary() {
        let dims = lava4(3, 4);
        let layout = ChunkLayout::new(dims).unwrap();
        let summary = EpisodeSummary {
            episodes: 2,
            successes: 1,
            collision_steps: 3,
            return_sum: 4.5,
            length_sum: 60,
        };
        let h = ChunkHeader::for_chunk(
            run_id_hash("run-a"),
            1,
            7,
            3,
            ChunkFlags::END_OF_SHARE,
            &layout,
            summary,
        );
        let mut want = header_for(dims, &layout);
        want.episodes = 2;
        want.successes = 1;
        want.collision_steps = 3;
        want.return_sum = 4.5;
        want.length_sum = 60;
        assert_eq!(h, want);
        assert_eq!(h.episode_summary(), summary);
    }

    #[test]
    fn section_offsets_golden() {
        // E = 2, T = 3, N = 2, G = 4, O = 3, P = 2 (hand-computed):
        // global 3*2*4 = 24, obs 3*2*2*3 = 36, actions 12, log_probs 12, rewards 6, dones 6,
        // personal 24, next_personal 24, bootstrap_global 2*4 = 8, bootstrap_obs 2*2*3 = 12.
        let layout = ChunkLayout::new(ChunkDims {
            num_envs: 2,
            steps_per_env: 3,
            num_agents: 2,
            global_state_dim: 4,
            obs_dim: 3,
            personal_dim: 2,
            num_actions: 5,
        })
        .unwrap();
        let ranges: Vec<_> = Section::ALL.iter().map(|&s| layout.range(s)).collect();
        assert_eq!(
            ranges,
            vec![
                0..24,
                24..60,
                60..72,
                72..84,
                84..90,
                90..96,
                96..120,
                120..144,
                144..152,
                152..164
            ]
        );
        assert_eq!(layout.total_len(), 164);
    }

    #[test]
    fn lava4_benchmark_chunk_size() {
        // 16 envs x 256 steps: per (t, e) 8 + 32 + 4 + 4 + 1 + 1 + 8 + 8 = 66 values, plus the
        // bootstrap 16 * (8 + 32) = 640.
        let layout = ChunkLayout::new(lava4(16, 256)).unwrap();
        assert_eq!(layout.total_len(), 66 * 16 * 256 + 640);
    }

    #[test]
    fn layout_rejects_zero_and_oversized_dims() {
        let mut d = lava4(16, 256);
        d.obs_dim = 0;
        assert_eq!(
            ChunkLayout::new(d),
            Err(LayoutError::ZeroDim { field: "obs_dim" })
        );
        let huge = ChunkDims {
            num_envs: u32::MAX,
            steps_per_env: u32::MAX,
            ..lava4(1, 1)
        };
        assert!(matches!(
            ChunkLayout::new(huge),
            Err(LayoutError::TooLarge { .. })
        ));
        let many_actions = ChunkDims {
            num_actions: MAX_NUM_ACTIONS + 1,
            ..lava4(1, 1)
        };
        assert!(matches!(
            ChunkLayout::new(many_actions),
            Err(LayoutError::TooManyActions { .. })
        ));
    }

    #[test]
    fn round_trip_through_sections() {
        let dims = lava4(3, 4);
        let layout = ChunkLayout::new(dims).unwrap();
        let payload = filled(&layout);
        let header = header_for(dims, &layout);
        let view = ChunkView::parse(&header, &payload, &expected(dims)).unwrap();
        assert_eq!(view.header(), &header);
        assert!(view.flags().contains(ChunkFlags::END_OF_SHARE));
        let s = view.sections();
        assert_eq!(s.global_state.len(), 4 * 3 * 8);
        assert_eq!(s.global_state[5], 2.5);
        assert_eq!(s.bootstrap_obs, &[9.0; 3 * 4 * 8][..]);
        // Element (t = 1, e = 2, agent = 3) of the actions is index (1 * 3 + 2) * 4 + 3 = 23.
        assert_eq!(view.action(1, 2, 3), 23 % 5);
        assert_eq!(view.done(0, 1), Done::Terminated);
        assert_eq!(view.done(0, 2), Done::Truncated);
    }

    #[test]
    fn shorter_chunk_is_accepted() {
        let max = lava4(3, 8);
        let dims = max.with_steps(5);
        let layout = ChunkLayout::new(dims).unwrap();
        let payload = filled(&layout);
        let view = ChunkView::parse(&header_for(dims, &layout), &payload, &expected(max)).unwrap();
        assert_eq!(view.dims().steps_per_env, 5);
    }

    fn rejection(
        edit_header: impl FnOnce(&mut ChunkHeader),
        edit_payload: impl FnOnce(&ChunkLayout, &mut Vec<f32>),
    ) -> ChunkRejected {
        let dims = lava4(2, 3);
        let layout = ChunkLayout::new(dims).unwrap();
        let mut payload = filled(&layout);
        let mut header = header_for(dims, &layout);
        edit_header(&mut header);
        edit_payload(&layout, &mut payload);
        ChunkView::parse(&header, &payload, &expected(dims)).unwrap_err()
    }

    fn no_payload_edit(_: &ChunkLayout, _: &mut Vec<f32>) {}

    #[test]
    fn rejects_wrong_magic() {
        let r = rejection(|h| h.magic = 0xdead_beef, no_payload_edit);
        assert_eq!(r.kind(), RejectKind::WrongMagic);
        assert!(r.to_string().contains("0xdeadbeef"), "{r}");
    }

    #[test]
    fn rejects_wrong_layout_version() {
        let r = rejection(|h| h.layout_version = 2, no_payload_edit);
        assert_eq!(
            r,
            ChunkRejected::WrongLayoutVersion {
                expected: 1,
                got: 2
            }
        );
    }

    #[test]
    fn rejects_other_run() {
        let r = rejection(|h| h.run_id_hash = run_id_hash("run-b"), no_payload_edit);
        assert_eq!(r.kind(), RejectKind::WrongRun);
    }

    #[test]
    fn rejects_unknown_flags() {
        let r = rejection(|h| h.flags = 0b110, no_payload_edit);
        assert_eq!(r.kind(), RejectKind::UnknownFlags);
    }

    #[test]
    fn rejects_dims_mismatch_naming_the_field() {
        let r = rejection(|h| h.obs_dim = 9, no_payload_edit);
        assert_eq!(
            r,
            ChunkRejected::DimsMismatch {
                field: "obs_dim",
                expected: 8,
                got: 9
            }
        );
        assert!(r.to_string().contains("field = obs_dim"), "{r}");
        let r = rejection(|h| h.num_agents = 3, no_payload_edit);
        assert!(matches!(
            r,
            ChunkRejected::DimsMismatch {
                field: "num_agents",
                ..
            }
        ));
        let r = rejection(|h| h.steps_per_env = 4, no_payload_edit);
        assert_eq!(r, ChunkRejected::TooManySteps { max: 3, got: 4 });
        assert_eq!(r.kind(), RejectKind::DimsMismatch);
        let r = rejection(|h| h.steps_per_env = 0, no_payload_edit);
        assert_eq!(r, ChunkRejected::TooManySteps { max: 3, got: 0 });
    }

    #[test]
    fn rejects_payload_length_mismatch() {
        let r = rejection(|_| {}, |_, p| p.push(0.0));
        assert_eq!(r.kind(), RejectKind::PayloadLength);
        let r = rejection(|h| h.payload_len += 1, no_payload_edit);
        assert_eq!(r.kind(), RejectKind::PayloadLength);
        // Fewer steps in the header than the payload holds.
        let r = rejection(|h| h.steps_per_env = 2, no_payload_edit);
        assert_eq!(r.kind(), RejectKind::PayloadLength);
    }

    #[test]
    fn rejects_stale_and_future_policy() {
        let r = rejection(|h| h.policy_version = 2, no_payload_edit);
        assert_eq!(r, ChunkRejected::StalePolicy { got: 2, min: 3 });
        let r = rejection(|h| h.policy_version = 4, no_payload_edit);
        assert_eq!(r, ChunkRejected::FuturePolicy { got: 4, max: 3 });
    }

    #[test]
    fn rejects_non_finite_naming_section_and_index() {
        for (section, bad) in [
            (Section::Rewards, f32::NAN),
            (Section::NextPersonal, f32::INFINITY),
            (Section::BootstrapObs, f32::NEG_INFINITY),
        ] {
            let r = rejection(|_| {}, |layout, p| p[layout.range(section).start + 1] = bad);
            match r {
                ChunkRejected::NonFinite {
                    section: s, index, ..
                } => {
                    assert_eq!((s, index), (section, 1));
                }
                other => panic!("expected NonFinite, got {other:?}"),
            }
        }
    }

    #[test]
    fn rejects_actions_out_of_range_or_fractional() {
        for bad in [5.0, -1.0, 2.5] {
            let r = rejection(
                |_| {},
                |layout, p| p[layout.range(Section::Actions).start + 2] = bad,
            );
            assert_eq!(
                r,
                ChunkRejected::ActionOutOfRange {
                    index: 2,
                    value: bad,
                    num_actions: 5
                }
            );
        }
    }

    #[test]
    fn rejects_invalid_done() {
        let r = rejection(
            |_| {},
            |layout, p| p[layout.range(Section::Dones).start] = 0.5,
        );
        assert_eq!(
            r,
            ChunkRejected::InvalidDone {
                index: 0,
                value: 0.5
            }
        );
    }

    #[test]
    fn run_id_hash_is_fnv1a() {
        // Reference values of 64-bit FNV-1a.
        assert_eq!(run_id_hash(""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(run_id_hash("a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(run_id_hash("foobar"), 0x8594_4171_f739_67e8);
    }

    #[test]
    fn flags_reject_unknown_bits() {
        assert_eq!(ChunkFlags::from_bits(1), Some(ChunkFlags::END_OF_SHARE));
        assert_eq!(ChunkFlags::from_bits(2), None);
        assert!(!ChunkFlags::NONE.contains(ChunkFlags::END_OF_SHARE));
    }

    #[test]
    fn all_finite_spots_every_special_value() {
        assert!(all_finite(&[
            0.0,
            -0.0,
            f32::MAX,
            f32::MIN,
            f32::MIN_POSITIVE,
            1e-45
        ]));
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -f32::NAN] {
            assert!(!all_finite(&[1.0, bad, 2.0]), "{bad}");
        }
    }

    #[test]
    fn done_codes_round_trip() {
        for d in [Done::Running, Done::Terminated, Done::Truncated] {
            assert_eq!(Done::from_f32(d.as_f32()), Some(d));
        }
        assert_eq!(Done::from_f32(3.0), None);
        assert!(Done::Truncated.is_done() && !Done::Running.is_done());
    }
}

//! The `#[repr(C)]` header iceoryx2 carries next to every chunk payload, its flags, the
//! episode summary it holds, the payload's wire bytes and the run-id hash.

use super::layout::{ChunkDims, ChunkLayout};
use iceoryx2::prelude::ZeroCopySend;

/// First field of every [`ChunkHeader`]: the bytes `PMTC` read as a little-endian `u32`.
pub const CHUNK_MAGIC: u32 = u32::from_le_bytes(*b"PMTC");

/// Version of the header and section layout; bumped on any change to either.
pub const CHUNK_LAYOUT_VERSION: u32 = 3;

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
    if !bytes.len().is_multiple_of(4) {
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
    /// The dims this header declares.
    pub fn dims(&self) -> ChunkDims {
        ChunkDims {
            num_envs: self.num_envs,
            steps_per_env: self.steps_per_env,
            num_agents: self.num_agents,
            global_state_dim: self.global_state_dim,
            obs_dim: self.obs_dim,
            personal_dim: self.personal_dim,
            num_actions: self.num_actions,
        }
    }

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
pub struct ChunkFlags(pub(super) u32);

impl ChunkFlags {
    /// No flag set.
    pub const NONE: ChunkFlags = ChunkFlags(0);
    /// The chunk is whole: one of the iteration's `actors.chunks_per_iteration` chunks (every
    /// chunk an actor publishes carries it; the learner does not depend on it).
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

/// FNV-1a (64 bit) of the run id's UTF-8 bytes: a stable hash any language can compute.
pub fn run_id_hash(run_id: &str) -> u64 {
    const OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
    const PRIME: u64 = 0x0000_0100_0000_01b3;
    run_id
        .bytes()
        .fold(OFFSET, |h, b| (h ^ u64::from(b)).wrapping_mul(PRIME))
}

/// One chunk as an actor sends it, on either route (iceoryx2 or gRPC): the payload laid out for
/// `steps_per_env` steps, the policy version it was collected with, its flags and the episode
/// summary its header carries.
#[derive(Debug, Clone, Copy)]
pub struct OutgoingChunk<'a> {
    /// Steps per env the payload is laid out for.
    pub steps_per_env: u32,
    /// The payload, in wire order.
    pub payload: &'a [f32],
    /// Version of the weights the chunk was collected with.
    pub policy_version: u64,
    /// Header flags.
    pub flags: ChunkFlags,
    /// Outcomes of the episodes that ended inside the chunk.
    pub summary: EpisodeSummary,
}

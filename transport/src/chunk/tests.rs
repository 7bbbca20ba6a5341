//! Golden offsets, round trips and every rejection of the chunk format.

use super::validate::all_finite;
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
        values: pegmarl_core::env::ValueBounds::ANY,
    }
}

/// The header of a [`filled`] payload: its summary counts one episode of one step per done row
/// (the dones cycle running, terminated, truncated).
fn header_for(dims: ChunkDims, layout: &ChunkLayout) -> ChunkHeader {
    let rows = dims.num_envs * dims.steps_per_env;
    let ended = (0..rows).filter(|i| i % 3 != 0).count() as u32;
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
        episodes: ended,
        payload_len: layout.total_len() as u64,
        successes: 0,
        collision_steps: 0,
        return_sum: 0.0,
        length_sum: u64::from(ended),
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
    // Every action available but the one after the action taken.
    for (i, row) in s.avail_actions.chunks_exact_mut(5).enumerate() {
        row.fill(1.0);
        row[(i % 5 + 1) % 5] = 0.0;
    }
    for (i, v) in s.log_probs.iter_mut().enumerate() {
        *v = -(i as f32) * 0.01;
    }
    for (i, v) in s.dones.iter_mut().enumerate() {
        *v = [Done::Running, Done::Terminated, Done::Truncated][i % 3].as_f32();
    }
    for (i, v) in s.next_obs.iter_mut().enumerate() {
        *v = 9.0 + i as f32 * 1e-3;
    }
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
    // E = 2, T = 3, N = 2, G = 4, O = 3, P = 2, A = 5 (hand-computed):
    // global 3*2*4 = 24, obs 3*2*2*3 = 36, avail_actions 3*2*2*5 = 60, actions 12,
    // log_probs 12, rewards 6, dones 6, personal 24, next_personal 24,
    // bootstrap_global 2*4 = 8, next_obs 36.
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
            60..120,
            120..132,
            132..144,
            144..150,
            150..156,
            156..180,
            180..204,
            204..212,
            212..248
        ]
    );
    assert_eq!(layout.total_len(), 248);
}

#[test]
fn lava4_benchmark_chunk_size() {
    // 16 envs x 256 steps: per (t, e) 8 + 32 + 20 + 4 + 4 + 1 + 1 + 8 + 8 + 32 = 118 values,
    // plus the bootstrap global state 16 * 8 = 128.
    let layout = ChunkLayout::new(lava4(16, 256)).unwrap();
    assert_eq!(layout.total_len(), 118 * 16 * 256 + 128);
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
    // next_obs is [T][E][N][O] = 4 * 3 * 4 * 8, the same shape as obs.
    assert_eq!(s.next_obs.len(), s.obs.len());
    assert_eq!(s.next_obs.len(), 4 * 3 * 4 * 8);
    assert_eq!(s.next_obs[100], 9.0 + 100.0 * 1e-3);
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
    // An actor of the previous layout (version 2, before `next_obs`).
    let r = rejection(|h| h.layout_version = 2, no_payload_edit);
    assert_eq!(
        r,
        ChunkRejected::WrongLayoutVersion {
            expected: 3,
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
        (Section::NextObs, f32::NEG_INFINITY),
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
fn rejects_avail_actions_that_are_not_zero_or_one() {
    let r = rejection(
        |_| {},
        |layout, p| p[layout.range(Section::AvailActions).start + 7] = 0.5,
    );
    assert_eq!(
        r,
        ChunkRejected::InvalidAvailActions {
            index: 7,
            value: 0.5
        }
    );
    assert_eq!(r.kind(), RejectKind::InvalidAvailActions);
}

#[test]
fn rejects_a_step_with_no_available_action() {
    // Row (t = 1, e = 0, agent = 2) of lava4(2, 3) is mask row (1 * 2 + 0) * 4 + 2 = 10.
    let r = rejection(
        |_| {},
        |layout, p| {
            let start = layout.range(Section::AvailActions).start + 10 * 5;
            p[start..start + 5].fill(0.0);
        },
    );
    assert_eq!(
        r,
        ChunkRejected::NoAvailableAction {
            step: 1,
            env: 0,
            agent: 2
        }
    );
    assert_eq!(r.kind(), RejectKind::InvalidAvailActions);
}

#[test]
fn rejects_an_action_its_mask_marks_unavailable() {
    // Row 13 = (t = 1, e = 1, agent = 1) took action 13 % 5 = 3; mark it unavailable.
    let r = rejection(
        |_| {},
        |layout, p| p[layout.range(Section::AvailActions).start + 13 * 5 + 3] = 0.0,
    );
    assert_eq!(
        r,
        ChunkRejected::UnavailableAction {
            step: 1,
            env: 1,
            agent: 1,
            action: 3
        }
    );
    assert_eq!(r.kind(), RejectKind::UnavailableAction);
    assert!(r.to_string().contains("action = 3"), "{r}");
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

/// lava-4's own value bounds, as the learner's intake uses them.
fn lava4_bounds() -> pegmarl_core::env::ValueBounds {
    pegmarl_core::env::scenario_spec("lava-4")
        .unwrap()
        .value_bounds
}

/// A [`filled`] payload brought inside lava-4's ranges (states in [0, 1], rewards 0), parsed
/// with lava-4's bounds after `edit_header` and `edit_payload`.
fn bounded_parse(
    edit_header: impl FnOnce(&mut ChunkHeader),
    edit_payload: impl FnOnce(&ChunkLayout, &mut Vec<f32>),
) -> Result<(), ChunkRejected> {
    let dims = lava4(2, 3);
    let layout = ChunkLayout::new(dims).unwrap();
    let mut payload = filled(&layout);
    {
        let s = layout.sections_mut(&mut payload).unwrap();
        for section in [
            &mut *s.global_state,
            &mut *s.obs,
            &mut *s.personal,
            &mut *s.next_personal,
            &mut *s.bootstrap_global_state,
            &mut *s.next_obs,
        ] {
            for v in section.iter_mut() {
                *v = v.fract().abs();
            }
        }
        s.rewards.fill(0.0);
    }
    let mut header = header_for(dims, &layout);
    edit_header(&mut header);
    edit_payload(&layout, &mut payload);
    let expected = ExpectedChunks {
        values: lava4_bounds(),
        ..expected(dims)
    };
    ChunkView::parse(&header, &payload, &expected).map(|_| ())
}

fn set(layout: &ChunkLayout, payload: &mut [f32], section: Section, index: usize, value: f32) {
    payload[layout.range(section).start + index] = value;
}

#[test]
fn a_chunk_inside_the_scenarios_ranges_is_accepted() {
    bounded_parse(|_| {}, no_payload_edit).unwrap();
}

/// The probe's poisoned chunk: a finite reward of 3.0e38 passes `non_finite`, and is rejected
/// by the scenario's reward range; so is a state value beyond its magnitude bound.
#[test]
fn rewards_and_states_outside_the_scenarios_ranges_are_rejected() {
    let r = bounded_parse(|_| {}, |l, p| set(l, p, Section::Rewards, 4, 3.0e38)).unwrap_err();
    assert_eq!(r.kind(), RejectKind::OutOfBounds);
    assert_eq!(
        r,
        ChunkRejected::OutOfBounds {
            section: Section::Rewards,
            index: 4,
            value: 3.0e38,
            min: -1.0,
            max: 10.0
        }
    );
    assert!(r.to_string().contains("allowed = [-1, 10]"), "{r}");
    for section in [
        Section::GlobalState,
        Section::Obs,
        Section::Personal,
        Section::NextPersonal,
        Section::BootstrapGlobalState,
        Section::NextObs,
    ] {
        let r = bounded_parse(|_| {}, |l, p| set(l, p, section, 1, -1.5)).unwrap_err();
        assert!(
            matches!(r, ChunkRejected::OutOfBounds { section: s, index: 1, .. } if s == section),
            "{section}: {r}"
        );
    }
}

/// Forged summaries: more successes than episodes (the probe's success rate of 1000), episode
/// counts the dones contradict, lengths and returns no episode of the scenario can have.
#[test]
fn episode_summaries_the_rows_contradict_are_rejected() {
    // The payload ends 4 episodes (6 rows, dones cycling running/terminated/truncated).
    type Edit = fn(&mut ChunkHeader);
    let cases: [(&str, Edit); 6] = [
        ("successes = 1000 > episodes = 4", |h| h.successes = 1000),
        ("episodes = 0, but 4 rows", |h| {
            h.episodes = 0;
            h.length_sum = 0
        }),
        ("episodes = 5, but 4 rows", |h| h.episodes = 5),
        ("length_sum = 401 outside [4, 400]", |h| h.length_sum = 401),
        ("collision_steps = 5 > length_sum = 4", |h| {
            h.collision_steps = 5
        }),
        ("return_sum = 1000 beyond", |h| h.return_sum = 1000.0),
    ];
    for (want, edit) in cases {
        let r = bounded_parse(edit, no_payload_edit).unwrap_err();
        assert_eq!(r.kind(), RejectKind::InvalidSummary, "{want}: {r}");
        assert!(r.to_string().contains(want), "{want}: {r}");
    }
    // Within the ranges (4 successful episodes of 100 steps, a return below 400 steps of the
    // largest reward): accepted.
    bounded_parse(
        |h| {
            h.successes = 4;
            h.length_sum = 400;
            h.return_sum = 39.0;
        },
        no_payload_edit,
    )
    .unwrap();
}

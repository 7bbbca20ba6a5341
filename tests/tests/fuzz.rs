//! Property-based fuzzing of every parser that takes outside bytes: the trajectory chunk
//! (`ChunkView::parse`), the discriminator service's request validation (from raw protobuf
//! bytes and from structured requests), the plain demonstration importer, the demonstration
//! directory reader, run config files and the checkpoint reader.
//!
//! Every target checks: no panic (proptest catches and reports one, with a shrunk input), a
//! typed error for every rejected input, and that what is accepted is valid. Inputs are mostly
//! valid ones with a few mutations, so the checks past the first field are reached.
//!
//! Budget: `PEGMARL_FUZZ_CASES` cases per target (default 64, what `cargo test` runs); with
//! `PEGMARL_FUZZ_SECONDS=N` each target runs rounds of that many cases, each round with a new
//! seed, until N seconds have passed (`scripts/fuzz.sh`). Each target prints
//! `fuzz <target>: <cases> cases` to stderr.

use pegmarl_core::checkpoint::Checkpoint;
use pegmarl_core::config::RunConfig;
use pegmarl_core::demo::plain::PlainImport;
use pegmarl_core::demo::{import_plain, read_agent, write_demo_set};
use pegmarl_discriminator::model::{AgentLayout, InputEncoding};
use pegmarl_discriminator::validate::{
    Limits, check_batch, check_shaped_request, check_update_request,
};
use pegmarl_proto::discriminator::v1 as pb;
use pegmarl_proto::prost::Message;
use pegmarl_transport::{
    CHUNK_MAGIC, ChunkDims, ChunkFlags, ChunkHeader, ChunkLayout, ChunkView, Done, EpisodeSummary,
    ExpectedChunks, run_id_hash,
};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed, TestCaseError, TestRunner};
use std::path::Path;
use std::time::{Duration, Instant};

/// Runs `test` on inputs of `strategy` for the configured budget; panics naming the target and
/// the (shrunk) failing input.
fn fuzz<S: Strategy>(
    target: &str,
    strategy: S,
    test: impl Fn(S::Value) -> Result<(), TestCaseError>,
) where
    S::Value: std::fmt::Debug,
{
    let env = |key: &str| std::env::var(key).ok().and_then(|v| v.parse::<u64>().ok());
    let cases = env("PEGMARL_FUZZ_CASES").unwrap_or(64).max(1) as u32;
    let deadline = env("PEGMARL_FUZZ_SECONDS").map(|s| Instant::now() + Duration::from_secs(s));
    let (mut total, mut round) = (0u64, 0u64);
    loop {
        let mut runner = TestRunner::new(Config {
            cases,
            rng_seed: RngSeed::Fixed(round),
            failure_persistence: None,
            ..Config::default()
        });
        if let Err(e) = runner.run(&strategy, &test) {
            panic!("fuzz {target} (round {round}): {e}");
        }
        total += u64::from(cases);
        round += 1;
        if deadline.is_none_or(|d| Instant::now() >= d) {
            break;
        }
    }
    eprintln!("fuzz {target}: {total} cases");
}

// ---------------------------------------------------------------------------------------------
// Trajectory chunks.

fn dims() -> impl Strategy<Value = ChunkDims> {
    (
        1u32..4,
        1u32..5,
        1u32..4,
        1u32..6,
        1u32..6,
        1u32..4,
        1u32..7,
    )
        .prop_map(
            |(
                num_envs,
                steps_per_env,
                num_agents,
                global_state_dim,
                obs_dim,
                personal_dim,
                num_actions,
            )| {
                ChunkDims {
                    num_envs,
                    steps_per_env,
                    num_agents,
                    global_state_dim,
                    obs_dim,
                    personal_dim,
                    num_actions,
                }
            },
        )
}

/// A valid chunk of `dims`: actions cycle through the actions, each available under its mask.
fn valid_chunk(dims: ChunkDims) -> (ChunkHeader, Vec<f32>) {
    let layout = ChunkLayout::new(dims).unwrap();
    let mut payload = vec![0.25f32; layout.total_len()];
    let a = dims.num_actions as usize;
    {
        let s = layout.sections_mut(&mut payload).unwrap();
        for (i, v) in s.actions.iter_mut().enumerate() {
            *v = (i % a) as f32;
        }
        s.avail_actions.fill(1.0);
        for (i, v) in s.dones.iter_mut().enumerate() {
            *v = [Done::Running, Done::Terminated, Done::Truncated][i % 3].as_f32();
        }
    }
    let header = ChunkHeader::for_chunk(
        run_id_hash("fuzz"),
        0,
        0,
        3,
        ChunkFlags::END_OF_SHARE,
        &layout,
        EpisodeSummary::default(),
    );
    (header, payload)
}

/// One change to a chunk: a header field set to a value, or a payload element set to any bits.
#[derive(Debug, Clone)]
enum ChunkEdit {
    Header(usize, u64),
    Payload(usize, u32),
    Resize(usize),
}

fn chunk_edit() -> impl Strategy<Value = ChunkEdit> {
    prop_oneof![
        (0usize..14, prop_oneof![0u64..8, any::<u64>()]).prop_map(|(f, v)| ChunkEdit::Header(f, v)),
        (
            any::<usize>(),
            prop_oneof![
                any::<u32>(),
                Just(f32::NAN.to_bits()),
                Just(2.0f32.to_bits()),
                Just(0.5f32.to_bits()),
                Just(0.0f32.to_bits()),
                Just(1.0f32.to_bits()),
            ]
        )
            .prop_map(|(i, bits)| ChunkEdit::Payload(i, bits)),
        (0usize..600).prop_map(ChunkEdit::Resize),
    ]
}

fn apply(edit: &ChunkEdit, header: &mut ChunkHeader, payload: &mut Vec<f32>) {
    match *edit {
        ChunkEdit::Header(field, v) => {
            let v32 = v as u32;
            match field {
                0 => header.magic = v32,
                1 => header.layout_version = v32,
                2 => header.run_id_hash = v,
                3 => header.flags = v32,
                4 => header.policy_version = v,
                5 => header.num_envs = v32,
                6 => header.steps_per_env = v32,
                7 => header.num_agents = v32,
                8 => header.global_state_dim = v32,
                9 => header.obs_dim = v32,
                10 => header.personal_dim = v32,
                11 => header.num_actions = v32,
                12 => header.payload_len = v,
                _ => header.episodes = v32,
            }
        }
        ChunkEdit::Payload(i, bits) if !payload.is_empty() => {
            let n = payload.len();
            payload[i % n] = f32::from_bits(bits);
        }
        ChunkEdit::Payload(..) => {}
        ChunkEdit::Resize(len) => payload.resize(len, 0.0),
    }
}

/// An accepted chunk holds only what the format allows.
fn check_accepted(view: &ChunkView<'_>) -> Result<(), TestCaseError> {
    let d = view.dims();
    let s = view.sections();
    let a = d.num_actions as usize;
    prop_assert!(view.header().magic == CHUNK_MAGIC);
    for section in pegmarl_transport::Section::ALL {
        prop_assert!(s.get(section).iter().all(|v| v.is_finite()), "{section}");
    }
    for (i, &action) in s.actions.iter().enumerate() {
        prop_assert!(action >= 0.0 && action.fract() == 0.0 && (action as usize) < a);
        prop_assert_eq!(s.avail_actions[i * a + action as usize], 1.0);
    }
    prop_assert!(s.dones.iter().all(|&v| Done::from_f32(v).is_some()));
    Ok(())
}

#[test]
fn fuzz_chunk_parse() {
    let strategy =
        dims().prop_flat_map(|d| (Just(d), proptest::collection::vec(chunk_edit(), 0..4)));
    fuzz("chunk_parse", strategy, |(dims, edits)| {
        let (mut header, mut payload) = valid_chunk(dims);
        for e in &edits {
            apply(e, &mut header, &mut payload);
        }
        let expected = ExpectedChunks {
            run_id_hash: run_id_hash("fuzz"),
            dims,
            policy_versions: 3..=3,
            values: pegmarl_core::env::ValueBounds::ANY,
        };
        match ChunkView::parse(&header, &payload, &expected) {
            Ok(view) => check_accepted(&view)?,
            Err(rejected) => prop_assert!(!rejected.to_string().is_empty()),
        }
        Ok(())
    });
}

// ---------------------------------------------------------------------------------------------
// The discriminator service's requests.

const LAYOUTS: [AgentLayout; 2] = [
    AgentLayout {
        personal_dim: 2,
        num_actions: 5,
        encoding: InputEncoding::PLAIN,
    },
    AgentLayout {
        personal_dim: 2,
        num_actions: 5,
        encoding: InputEncoding::PLAIN,
    },
];
const LIMITS: Limits = Limits { max_rows: 8 };

fn float() -> impl Strategy<Value = f32> {
    prop_oneof![
        8 => -3.0f32..3.0,
        1 => any::<u32>().prop_map(f32::from_bits),
    ]
}

fn transition_batch() -> impl Strategy<Value = pb::TransitionBatch> {
    (
        prop_oneof![0u32..3, any::<u32>()],
        proptest::collection::vec(float(), 0..20),
        proptest::collection::vec(prop_oneof![0u32..6, any::<u32>()], 0..10),
        proptest::collection::vec(float(), 0..20),
    )
        .prop_map(
            |(agent, states, actions, next_states)| pb::TransitionBatch {
                agent,
                states,
                actions,
                next_states,
            },
        )
}

/// An accepted batch has a known agent, whole rows within the limit and actions in range.
fn check_accepted_batch(batch: &pb::TransitionBatch, rows: usize) -> Result<(), TestCaseError> {
    let layout = &LAYOUTS[batch.agent as usize];
    prop_assert!((1..=LIMITS.max_rows).contains(&rows));
    prop_assert_eq!(batch.states.len(), rows * layout.personal_dim);
    prop_assert!(
        batch
            .actions
            .iter()
            .all(|&a| (a as usize) < layout.num_actions)
    );
    prop_assert!(batch.states.iter().all(|v| v.is_finite()));
    Ok(())
}

#[test]
fn fuzz_request_validation() {
    let strategy = (
        transition_batch(),
        proptest::collection::vec(float(), 0..10),
        proptest::option::of(prop_oneof![0.0f64..1.0, any::<f64>()]),
        proptest::collection::vec(transition_batch(), 0..3),
    );
    fuzz(
        "request_validation",
        strategy,
        |(batch, env_rewards, eta, batches)| {
            if let Ok(c) = check_batch(&batch, "batch", &LAYOUTS, LIMITS, false) {
                check_accepted_batch(&batch, c.rows)?;
            }
            let shaped = pb::ShapedRewardRequest {
                batch: Some(batch),
                env_rewards,
                eta,
            };
            if let Ok(c) = check_shaped_request(&shaped, &LAYOUTS, LIMITS, true, true) {
                prop_assert_eq!(shaped.env_rewards.len(), c.batch.rows);
                prop_assert!(c.eta.is_none_or(|e| e.is_finite() && e >= 0.0));
            }
            let update = pb::UpdateRequest { batches };
            if let Ok(checked) = check_update_request(&update, &LAYOUTS, LIMITS) {
                prop_assert_eq!(checked.len(), update.batches.len());
                for (b, c) in update.batches.iter().zip(&checked) {
                    check_accepted_batch(b, c.rows)?;
                    prop_assert_eq!(b.next_states.len(), b.states.len());
                }
            }
            Ok(())
        },
    );
}

#[test]
fn fuzz_request_bytes() {
    let valid = pb::ShapedRewardRequest {
        batch: Some(pb::TransitionBatch {
            agent: 1,
            states: vec![0.0, 1.0, 2.0, 3.0],
            actions: vec![1, 4],
            next_states: vec![1.0, 1.0, 2.0, 2.0],
        }),
        env_rewards: vec![0.5, -0.5],
        eta: Some(0.1),
    }
    .encode_to_vec();
    let strategy = prop_oneof![
        proptest::collection::vec(any::<u8>(), 0..64),
        proptest::collection::vec((0usize..64, any::<u8>()), 1..4).prop_map(move |edits| {
            let mut bytes = valid.clone();
            for (i, b) in edits {
                let n = bytes.len();
                bytes[i % n] = b;
            }
            bytes
        }),
    ];
    fuzz("request_bytes", strategy, |bytes| {
        if let Ok(req) = pb::ShapedRewardRequest::decode(bytes.as_slice()) {
            let _ = check_shaped_request(&req, &LAYOUTS, LIMITS, true, true);
        }
        if let Ok(req) = pb::UpdateRequest::decode(bytes.as_slice()) {
            let _ = check_update_request(&req, &LAYOUTS, LIMITS);
        }
        Ok(())
    });
}

// ---------------------------------------------------------------------------------------------
// Demonstration files.

/// Lines of plausible and implausible tokens for the plain importer's files.
fn plain_lines() -> impl Strategy<Value = String> {
    let token = prop_oneof![
        (0u8..8).prop_map(|v| v.to_string()),
        Just(",".to_owned()),
        Just(" ".to_owned()),
        Just("-1".to_owned()),
        Just("nan".to_owned()),
        Just("1e40".to_owned()),
        Just("0.5".to_owned()),
        Just("#".to_owned()),
        any::<char>().prop_map(String::from),
    ];
    proptest::collection::vec(proptest::collection::vec(token, 0..6), 0..12).prop_map(|lines| {
        lines
            .iter()
            .map(|l| l.concat())
            .collect::<Vec<_>>()
            .join("\n")
    })
}

#[test]
fn fuzz_plain_import() {
    let dir = tempfile::tempdir().unwrap();
    let states = dir.path().join("states.txt");
    let actions = dir.path().join("actions.txt");
    let strategy = (plain_lines(), plain_lines());
    fuzz("plain_import", strategy, |(s, a)| {
        std::fs::write(&states, s).unwrap();
        std::fs::write(&actions, a).unwrap();
        match import_plain("lava-2", 0, &states, &actions, &PlainImport::default()) {
            Ok(imported) => {
                let d = &imported.demos;
                prop_assert_eq!(d.states.len(), d.rows() * d.personal_dim);
                prop_assert_eq!(d.next_states.len(), d.states.len());
                prop_assert!(d.actions.iter().all(|&a| a < d.num_actions));
            }
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
        Ok(())
    });
}

/// The files of a small valid set, to mutate.
fn valid_set_files() -> Vec<(String, Vec<u8>)> {
    let dir = tempfile::tempdir().unwrap();
    let set = pegmarl_core::demo::bfs_demo_set("lava-2", 2, 1).unwrap();
    write_demo_set(dir.path(), &set).unwrap();
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect();
    files.sort();
    files
}

#[test]
fn fuzz_demo_reader() {
    let files = valid_set_files();
    let n = files.len();
    let dir = tempfile::tempdir().unwrap();
    let edits = proptest::collection::vec(
        (
            0..n,
            any::<usize>(),
            prop_oneof![any::<u8>(), Just(b','), Just(b'\n'), Just(b'9')],
        ),
        0..4,
    );
    let strategy = (edits, proptest::option::of((0..n, any::<usize>())));
    fuzz("demo_reader", strategy, |(edits, truncate)| {
        let mut mutated = files.clone();
        for (f, i, b) in edits {
            let bytes = &mut mutated[f].1;
            if !bytes.is_empty() {
                let len = bytes.len();
                bytes[i % len] = b;
            }
        }
        if let Some((f, at)) = truncate {
            let bytes = &mut mutated[f].1;
            let keep = at % (bytes.len() + 1);
            bytes.truncate(keep);
        }
        for (name, bytes) in &mutated {
            std::fs::write(dir.path().join(name), bytes).unwrap();
        }
        for agent in 0..3 {
            match read_agent(dir.path(), agent) {
                Ok(d) => {
                    prop_assert_eq!(d.states.len(), d.rows() * d.personal_dim);
                    prop_assert_eq!(d.next_states.len(), d.states.len());
                    prop_assert_eq!(d.actions.len(), d.rows());
                }
                Err(e) => prop_assert!(!e.to_string().is_empty()),
            }
        }
        Ok(())
    });
}

// ---------------------------------------------------------------------------------------------
// Config files and checkpoints.

#[test]
fn fuzz_config_files() {
    let valid = RunConfig::default().to_toml_string();
    let lines: Vec<String> = valid.lines().map(str::to_owned).collect();
    let n = lines.len();
    let value = prop_oneof![
        Just("-1".to_owned()),
        Just("0".to_owned()),
        Just("1e308".to_owned()),
        Just("nan".to_owned()),
        Just("\"x\"".to_owned()),
        Just("[]".to_owned()),
        Just("{".to_owned()),
        (0u64..100_000).prop_map(|v| v.to_string()),
        "[a-z_]{0,8}".prop_map(|s| s),
    ];
    let strategy = prop_oneof![
        proptest::collection::vec((0..n, value), 1..3).prop_map(move |edits| {
            let mut l = lines.clone();
            for (i, v) in edits {
                l[i] = match l[i].split_once(" = ") {
                    Some((key, _)) => format!("{key} = {v}"),
                    None => v,
                };
            }
            l.join("\n")
        }),
        ".{0,80}",
    ];
    fuzz("config_files", strategy, |text| {
        match RunConfig::from_toml_str(&text, Some(Path::new("fuzz.toml"))) {
            Ok(c) => prop_assert!(c.validate().is_ok()),
            Err(e) => prop_assert!(e.to_string().contains("fuzz.toml"), "{e}"),
        }
        Ok(())
    });
}

#[test]
fn fuzz_checkpoint_reader() {
    let mut ckpt = Checkpoint::new("learner", 3, r#"{"scenario":"lava-2"}"#);
    ckpt.insert("w", vec![2, 3], "", vec![0.5; 6]).unwrap();
    let valid = ckpt.to_bytes().unwrap();
    let n = valid.len();
    let strategy = prop_oneof![
        proptest::collection::vec(any::<u8>(), 0..128),
        (proptest::collection::vec((0..n, any::<u8>()), 1..4), 0..=n).prop_map(
            move |(edits, keep)| {
                let mut bytes = valid.clone();
                for (i, b) in edits {
                    bytes[i] = b;
                }
                bytes.truncate(keep);
                bytes
            }
        ),
    ];
    fuzz("checkpoint_reader", strategy, |bytes| {
        match Checkpoint::from_bytes(&bytes, Path::new("fuzz.ckpt")) {
            Ok(c) => prop_assert_eq!(c.version, 3),
            Err(e) => prop_assert!(e.to_string().contains("fuzz.ckpt"), "{e}"),
        }
        Ok(())
    });
}

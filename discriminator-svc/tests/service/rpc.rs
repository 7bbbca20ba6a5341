//! Every RPC of the service against an in-process server on loopback, and the rejection of bad
//! input with INVALID_ARGUMENT naming field and row while the service keeps answering.

use crate::support::{Harness, bits, demos, settings, shaped_request, update_request};
use pegmarl_discriminator::ServiceSettings;
use pegmarl_proto::discriminator::v1 as pb;
use tokio_stream::StreamExt;
use tonic::Code;

#[tokio::test]
async fn every_rpc_answers() {
    let ckpt = tempfile::tempdir().unwrap();
    let root = tempfile::tempdir().unwrap();
    let mut s = settings();
    s.service.checkpoint_dir = Some(ckpt.path().to_path_buf());
    s.service.demos_root = Some(root.path().to_path_buf());
    let set = demos();
    let h = Harness::start(s.clone(), set.clone()).await;
    let mut c = h.client.clone();

    let info = c.info(pb::InfoRequest {}).await.unwrap().into_inner();
    assert_eq!(info.mode(), pb::Mode::Pegmarl);
    assert_eq!(info.reward_form(), pb::RewardForm::NegLogOneMinusD);
    assert_eq!(
        (info.model_version, info.iteration, info.scenario.as_str()),
        (0, 0, "lava-2")
    );
    assert_eq!(info.eta, 0.05);
    assert_eq!(info.agents.len(), 2);
    assert_eq!(
        (
            info.agents[1].personal_dim,
            info.agents[1].num_actions,
            info.agents[1].demo_rows,
            info.agents[1].demo_episodes
        ),
        (2, 5, set.agents[1].rows() as u64, 5)
    );

    // Shaped rewards follow the pegmarl formula from the returned D values.
    let req = shaped_request(1, 300, 0);
    let r = c.shaped_reward(req.clone()).await.unwrap().into_inner();
    assert_eq!(
        (r.agent, r.model_version, r.eta, r.iteration),
        (1, 0, 0.05, 0)
    );
    assert_eq!(
        (
            r.shaped_rewards.len(),
            r.d_behavior.len(),
            r.d_transition.len()
        ),
        (300, 300, 300)
    );
    for i in 0..300 {
        let want = req.env_rewards[i] - 0.05 * r.d_transition[i] * (1.0 - r.d_behavior[i]).ln();
        assert!(
            (r.shaped_rewards[i] - want).abs() < 1e-5,
            "row {i}: {} vs {want}",
            r.shaped_rewards[i]
        );
    }
    // The η override is used and reported.
    let mut with_eta = req.clone();
    with_eta.eta = Some(0.5);
    let r2 = c.shaped_reward(with_eta).await.unwrap().into_inner();
    assert_eq!(r2.eta, 0.5);
    assert!(
        (r2.shaped_rewards[0]
            - (req.env_rewards[0] - 0.5 * r.d_transition[0] * (1.0 - r.d_behavior[0]).ln()))
        .abs()
            < 1e-5
    );

    let u = c.update(update_request(512, 3)).await.unwrap().into_inner();
    assert_eq!((u.model_version, u.iteration, u.agents.len()), (1, 1, 2));
    for a in &u.agents {
        assert_eq!((a.policy_rows, a.gradient_steps), (512, 2));
        assert!(a.behavior_loss.is_finite() && a.transition_loss > 0.0);
        assert!((0.0..=1.0).contains(&a.behavior_accuracy_expert));
    }
    let after = c.shaped_reward(req.clone()).await.unwrap().into_inner();
    assert_eq!(after.model_version, 1);
    assert_ne!(
        bits(&after),
        bits(&r),
        "an update changes the discriminators"
    );

    // Streaming: one response per message, in order, same values as the unary call.
    let messages: Vec<_> = (0..3)
        .map(|k| shaped_request(k % 2, 100 + k as usize, k))
        .collect();
    let unary: Vec<_> = {
        let mut out = Vec::new();
        for m in &messages {
            out.push(c.shaped_reward(m.clone()).await.unwrap().into_inner());
        }
        out
    };
    let mut stream = c
        .shaped_reward_stream(tokio_stream::iter(messages.clone()))
        .await
        .unwrap()
        .into_inner();
    let mut k = 0;
    while let Some(resp) = stream.next().await {
        let resp = resp.unwrap();
        assert_eq!(resp.shaped_rewards.len(), 100 + k);
        assert_eq!(bits(&resp), bits(&unary[k]));
        k += 1;
    }
    assert_eq!(k, 3);

    // LoadDemonstrations from inline rows and from a directory.
    let inline = crate::support::batch(0, 40, 9);
    let l = c
        .load_demonstrations(pb::LoadDemonstrationsRequest {
            agent: 0,
            source: Some(pb::load_demonstrations_request::Source::Rows(inline)),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!((l.agent, l.demo_rows, l.model_version), (0, 40, 1));
    let info = c.info(pb::InfoRequest {}).await.unwrap().into_inner();
    assert_eq!(
        (info.agents[0].demo_rows, info.agents[0].demo_episodes),
        (40, 0)
    );
    pegmarl_core::demo::write_demo_set(&root.path().join("sets/a"), &set).unwrap();
    let l = c
        .load_demonstrations(path_load("sets/a"))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(l.demo_rows, set.agents[0].rows() as u64);

    let ck = c
        .checkpoint(pb::CheckpointRequest {})
        .await
        .unwrap()
        .into_inner();
    assert_eq!(ck.model_version, 1);
    assert!(std::path::Path::new(&ck.path).is_file(), "{}", ck.path);

    // Health and reflection (v1 and v1alpha) on the same port.
    let mut health = tonic_health::pb::health_client::HealthClient::new(h.channel.clone());
    let status = health
        .check(tonic_health::pb::HealthCheckRequest {
            service: "pegmarl.discriminator.v1.DiscriminatorService".into(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        status.status(),
        tonic_health::pb::health_check_response::ServingStatus::Serving
    );
    // Exactly what the port serves: not the learner's ingest of the same descriptor set, and
    // both reflection versions from either one.
    let served = [
        "grpc.health.v1.Health",
        "grpc.reflection.v1.ServerReflection",
        "grpc.reflection.v1alpha.ServerReflection",
        "pegmarl.discriminator.v1.DiscriminatorService",
    ];
    for mut listed in [
        list_services_v1(h.channel.clone()).await,
        list_services_v1alpha(h.channel.clone()).await,
    ] {
        listed.sort();
        assert_eq!(listed, served);
    }
    // Every listed service resolves, so a reflection client can call it.
    for name in served {
        assert!(
            file_containing_symbol_v1(h.channel.clone(), name).await,
            "{name}"
        );
    }
    h.stop().await;
}

/// Whether reflection v1 resolves `symbol` to the file that defines it.
async fn file_containing_symbol_v1(channel: tonic::transport::Channel, symbol: &str) -> bool {
    use tonic_reflection::pb::v1::{
        ServerReflectionRequest, server_reflection_client::ServerReflectionClient,
        server_reflection_request::MessageRequest, server_reflection_response::MessageResponse,
    };
    let mut client = ServerReflectionClient::new(channel);
    let req = ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::FileContainingSymbol(symbol.into())),
    };
    let mut stream = client
        .server_reflection_info(tokio_stream::iter([req]))
        .await
        .unwrap()
        .into_inner();
    let response = stream.next().await.unwrap().unwrap();
    matches!(
        response.message_response,
        Some(MessageResponse::FileDescriptorResponse(_))
    )
}

async fn list_services_v1(channel: tonic::transport::Channel) -> Vec<String> {
    use tonic_reflection::pb::v1::{
        ServerReflectionRequest, server_reflection_client::ServerReflectionClient,
        server_reflection_request::MessageRequest, server_reflection_response::MessageResponse,
    };
    let mut client = ServerReflectionClient::new(channel);
    let req = ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::ListServices(String::new())),
    };
    let mut stream = client
        .server_reflection_info(tokio_stream::iter([req]))
        .await
        .unwrap()
        .into_inner();
    let resp = stream.next().await.unwrap().unwrap();
    match resp.message_response.unwrap() {
        MessageResponse::ListServicesResponse(l) => l.service.into_iter().map(|s| s.name).collect(),
        other => panic!("unexpected reflection answer {other:?}"),
    }
}

async fn list_services_v1alpha(channel: tonic::transport::Channel) -> Vec<String> {
    use tonic_reflection::pb::v1alpha::{
        ServerReflectionRequest, server_reflection_client::ServerReflectionClient,
        server_reflection_request::MessageRequest, server_reflection_response::MessageResponse,
    };
    let mut client = ServerReflectionClient::new(channel);
    let req = ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::ListServices(String::new())),
    };
    let mut stream = client
        .server_reflection_info(tokio_stream::iter([req]))
        .await
        .unwrap()
        .into_inner();
    let resp = stream.next().await.unwrap().unwrap();
    match resp.message_response.unwrap() {
        MessageResponse::ListServicesResponse(l) => l.service.into_iter().map(|s| s.name).collect(),
        other => panic!("unexpected reflection answer {other:?}"),
    }
}

fn limited() -> ServiceSettings {
    let mut s = settings();
    s.service.max_rows_per_request = 64;
    s
}

/// Asserts INVALID_ARGUMENT whose message starts with `prefix` (field and row).
fn expect_invalid<T: std::fmt::Debug>(r: Result<tonic::Response<T>, tonic::Status>, prefix: &str) {
    let status = r.unwrap_err();
    assert_eq!(status.code(), Code::InvalidArgument, "{status:?}");
    assert!(
        status.message().starts_with(prefix),
        "expected `{prefix}…`, got `{}`",
        status.message()
    );
}

#[tokio::test]
async fn bad_input_is_rejected_naming_field_and_row_and_the_service_keeps_answering() {
    let h = Harness::start(limited(), demos()).await;
    let mut c = h.client.clone();
    let good = shaped_request(0, 32, 1);
    let baseline = c.shaped_reward(good.clone()).await.unwrap().into_inner();

    let mut cases: Vec<(pb::ShapedRewardRequest, &str)> = Vec::new();
    let mut r = good.clone();
    r.batch.as_mut().unwrap().states.pop();
    cases.push((
        r,
        "batch.states: 63 values, expected rows × personal_dim = 32 × 2 = 64",
    ));
    let mut r = good.clone();
    r.batch.as_mut().unwrap().next_states.truncate(10);
    cases.push((r, "batch.next_states: 10 values"));
    let mut r = good.clone();
    r.batch.as_mut().unwrap().agent = 2;
    cases.push((r, "batch.agent: unknown agent 2"));
    let mut r = good.clone();
    r.batch.as_mut().unwrap().actions[3] = 5;
    cases.push((r, "batch.actions row 3: action 5 out of range"));
    let mut r = good.clone();
    r.batch.as_mut().unwrap().states[5] = f32::NAN;
    cases.push((r, "batch.states row 2: value NaN (column 1)"));
    let mut r = good.clone();
    r.batch.as_mut().unwrap().next_states[8] = f32::INFINITY;
    cases.push((r, "batch.next_states row 4: value inf (column 0)"));
    let mut r = good.clone();
    r.env_rewards[7] = f32::NEG_INFINITY;
    cases.push((r, "env_rewards row 7: value -inf"));
    let mut r = good.clone();
    r.env_rewards.pop();
    cases.push((r, "env_rewards: 31 values, expected one per row (32 rows)"));
    cases.push((shaped_request(0, 0, 1), "batch.actions: empty batch"));
    cases.push((
        shaped_request(0, 65, 1),
        "batch.actions: 65 rows exceed the limit of 64",
    ));
    let mut r = good.clone();
    r.eta = Some(-1.0);
    cases.push((r, "eta: -1 must be finite and in [0, 1e6]"));
    let mut r = good.clone();
    r.batch = None;
    cases.push((r, "batch: missing"));

    for (req, prefix) in cases {
        expect_invalid(c.shaped_reward(req).await, prefix);
        // The service still answers, with the same model and the same values.
        let again = c.shaped_reward(good.clone()).await.unwrap().into_inner();
        assert_eq!(bits(&again), bits(&baseline));
    }

    let mut u = update_request(16, 0);
    u.batches[1].actions[9] = 7;
    expect_invalid(
        c.update(u).await,
        "batches[1].actions row 9: action 7 out of range",
    );
    let mut u = update_request(16, 0);
    u.batches[0].next_states.clear();
    expect_invalid(c.update(u).await, "batches[0].next_states: 0 values");
    let mut u = update_request(16, 0);
    u.batches[1].agent = 0;
    expect_invalid(
        c.update(u).await,
        "batches[1].agent: agent 0 appears more than once",
    );
    expect_invalid(
        c.update(pb::UpdateRequest { batches: vec![] }).await,
        "batches: empty request",
    );
    expect_invalid(
        c.update(update_request(65, 0)).await,
        "batches[0].actions: 65 rows exceed",
    );
    expect_invalid(
        c.load_demonstrations(pb::LoadDemonstrationsRequest {
            agent: 5,
            source: None,
        })
        .await,
        "agent: unknown agent 5",
    );
    let mut rows = crate::support::batch(1, 4, 0);
    rows.states[0] = f32::NAN;
    expect_invalid(
        c.load_demonstrations(pb::LoadDemonstrationsRequest {
            agent: 1,
            source: Some(pb::load_demonstrations_request::Source::Rows(rows)),
        })
        .await,
        "rows.states row 0: value NaN",
    );
    // Nothing above changed the model.
    let info = c.info(pb::InfoRequest {}).await.unwrap().into_inner();
    assert_eq!(info.model_version, 0);

    // A stream ends at its first invalid message, naming it; earlier ones were answered.
    let mut bad = good.clone();
    bad.batch.as_mut().unwrap().actions[0] = 9;
    let mut stream = c
        .shaped_reward_stream(tokio_stream::iter(vec![good.clone(), bad, good.clone()]))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        bits(&stream.next().await.unwrap().unwrap()),
        bits(&baseline)
    );
    let status = stream.next().await.unwrap().unwrap_err();
    assert_eq!(status.code(), Code::InvalidArgument);
    assert!(
        status
            .message()
            .starts_with("message 1: batch.actions row 0: action 9"),
        "{}",
        status.message()
    );
    assert!(stream.next().await.is_none());

    let again = c.shaped_reward(good).await.unwrap().into_inner();
    assert_eq!(bits(&again), bits(&baseline));
    h.stop().await;
}

/// Unset, the limit is sized from the scenario (twice the largest valid request), far below
/// the 64 MiB an invalid message could once make the service buffer; Info reports it.
fn path_load(path: &str) -> pb::LoadDemonstrationsRequest {
    pb::LoadDemonstrationsRequest {
        agent: 0,
        source: Some(pb::load_demonstrations_request::Source::Path(path.into())),
    }
}

/// Path loads read only inside `service.demos_root` (none configured: refused), and their
/// answers never show the host's absolute paths.
#[tokio::test]
async fn path_loads_stay_inside_the_demonstrations_root() {
    let h = Harness::start(settings(), demos()).await;
    let status = h
        .client
        .clone()
        .load_demonstrations(path_load("sets/a"))
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::FailedPrecondition, "{status:?}");
    assert!(
        status.message().contains("service.demos_root"),
        "{status:?}"
    );
    h.stop().await;

    let root = tempfile::tempdir().unwrap();
    let mut s = settings();
    s.service.demos_root = Some(root.path().to_path_buf());
    let h = Harness::start(s, demos()).await;
    let mut c = h.client.clone();
    let root_text = root.path().display().to_string();
    for (path, code) in [
        ("/etc", Code::PermissionDenied),
        ("../../etc", Code::PermissionDenied),
        ("missing", Code::NotFound),
    ] {
        let status = c.load_demonstrations(path_load(path)).await.unwrap_err();
        assert_eq!(status.code(), code, "{path}: {status:?}");
        assert!(
            status.message().starts_with(&format!("path `{path}`")),
            "{status:?}"
        );
        assert!(!status.message().contains(&root_text), "{status:?}");
    }
    std::fs::create_dir_all(root.path().join("empty")).unwrap();
    let status = c.load_demonstrations(path_load("empty")).await.unwrap_err();
    assert!(!status.message().contains(&root_text), "{status:?}");
    // The model still answers with its demonstrations.
    c.shaped_reward(shaped_request(0, 16, 0)).await.unwrap();
    h.stop().await;
}

#[tokio::test]
async fn the_default_message_limit_is_sized_from_the_scenario() {
    let s = settings();
    assert_eq!(s.service.max_message_bytes, None);
    let rows = s.service.max_rows_per_request;
    let h = Harness::start(s, demos()).await;
    let info = h
        .client
        .clone()
        .info(pb::InfoRequest {})
        .await
        .unwrap()
        .into_inner();
    let p = info.agents.iter().map(|a| a.personal_dim).max().unwrap() as usize;
    let expected = pegmarl_core::config::sized_message_limit(rows, info.agents.len(), p);
    assert_eq!(info.max_message_bytes, expected as u64);
    assert!(
        info.max_message_bytes < 16 << 20,
        "{}",
        info.max_message_bytes
    );
    h.stop().await;
}

#[tokio::test]
async fn messages_over_the_size_limit_are_refused() {
    let mut s = settings();
    s.service.max_message_bytes = Some(4096);
    let h = Harness::start(s, demos()).await;
    let mut c = h.client.clone();
    let status = c
        .shaped_reward(shaped_request(0, 2000, 0))
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::OutOfRange, "{status:?}");
    c.shaped_reward(shaped_request(0, 16, 0)).await.unwrap();
    h.stop().await;
}

/// A client that compresses its requests with gzip (and accepts gzip answers) is served, and
/// its answers are the uncompressed client's; the size limit holds for the decompressed
/// message, so a small compressed request of a huge message is still refused.
#[tokio::test]
async fn gzip_requests_are_served_and_the_limit_applies_decompressed() {
    use tonic::codec::CompressionEncoding::Gzip;
    let mut s = settings();
    s.service.max_message_bytes = Some(64 << 10);
    let h = Harness::start(s, demos()).await;
    let plain = h
        .client
        .clone()
        .shaped_reward(shaped_request(0, 16, 0))
        .await
        .unwrap()
        .into_inner();
    let mut gz = h
        .client
        .clone()
        .send_compressed(Gzip)
        .accept_compressed(Gzip);
    let zipped = gz.shaped_reward(shaped_request(0, 16, 0)).await.unwrap();
    assert_eq!(
        zipped
            .metadata()
            .get("grpc-encoding")
            .map(|v| v.to_str().unwrap()),
        Some("gzip")
    );
    assert_eq!(bits(&zipped.into_inner()), bits(&plain));
    // Zeros compress to almost nothing, but the decoded message is over 64 KiB: tonic stops
    // decompressing at the limit (RESOURCE_EXHAUSTED; OUT_OF_RANGE for an uncompressed one).
    let status = gz
        .shaped_reward(shaped_request(0, 8000, 0))
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::ResourceExhausted, "{status:?}");
    assert!(status.message().contains("size limit"), "{status:?}");
    h.stop().await;
}

/// A request body that is not a protobuf message is the client's fault: INVALID_ARGUMENT
/// (prost's codec says INTERNAL, which retry policies read as the server's failure), and the
/// service goes on answering.
#[tokio::test]
async fn undecodable_requests_are_invalid_argument() {
    let h = Harness::start(settings(), demos()).await;
    let mut grpc = tonic::client::Grpc::new(h.channel.clone());
    grpc.ready().await.unwrap();
    // Field 1 with wire type 7, which does not exist.
    let status = grpc
        .unary(
            tonic::Request::new(vec![0x0f, 0xff, 0xff]),
            tonic::codegen::http::uri::PathAndQuery::from_static(
                "/pegmarl.discriminator.v1.DiscriminatorService/ShapedReward",
            ),
            pegmarl_proto::codec::RawBytesCodec,
        )
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::InvalidArgument, "{status:?}");
    assert!(
        status.message().contains("not a valid protobuf encoding"),
        "{status:?}"
    );
    let mut c = h.client.clone();
    c.shaped_reward(shaped_request(0, 16, 0)).await.unwrap();
    h.stop().await;
}

#[tokio::test]
async fn with_a_token_only_authorised_calls_pass_and_health_stays_open() {
    let mut s = settings();
    s.service.token = Some("s3cret".into());
    let h = Harness::start(s, demos()).await;
    let mut c = h.client.clone();
    let status = c.info(pb::InfoRequest {}).await.unwrap_err();
    assert_eq!(status.code(), Code::Unauthenticated);
    let mut req = tonic::Request::new(pb::InfoRequest {});
    req.metadata_mut()
        .insert("authorization", "Bearer s3cret".parse().unwrap());
    c.info(req).await.unwrap();
    let mut health = tonic_health::pb::health_client::HealthClient::new(h.channel.clone());
    health
        .check(tonic_health::pb::HealthCheckRequest {
            service: String::new(),
        })
        .await
        .unwrap();
    h.stop().await;
}

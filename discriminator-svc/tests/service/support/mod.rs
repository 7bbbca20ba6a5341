//! In-process service harness for the integration tests: the real server on `127.0.0.1:0`, a
//! real tonic client over loopback, and a shutdown handle.

use pb::discriminator_service_client::DiscriminatorServiceClient;
use pegmarl_core::config::RunConfig;
use pegmarl_core::demo::{DemoSet, bfs_demo_set};
use pegmarl_discriminator::ServiceSettings;
use pegmarl_discriminator::test_util::LocalService;
use pegmarl_proto::discriminator::v1 as pb;
use tonic::transport::Channel;

pub type Client = DiscriminatorServiceClient<Channel>;

pub struct Harness {
    pub client: Client,
    pub channel: Channel,
    service: LocalService,
}

impl Harness {
    pub async fn start(settings: ServiceSettings, demos: DemoSet) -> Harness {
        let service = LocalService::start(settings, demos).await;
        let channel = tonic::transport::Endpoint::from_shared(service.endpoint())
            .unwrap()
            .connect()
            .await
            .unwrap();
        let client = DiscriminatorServiceClient::new(channel.clone())
            .max_decoding_message_size(64 << 20)
            .max_encoding_message_size(64 << 20);
        Harness {
            client,
            channel,
            service,
        }
    }

    /// Stops the server gracefully and waits for it (including its shutdown checkpoint).
    pub async fn stop(self) {
        self.service.stop().await;
    }
}

pub fn settings() -> ServiceSettings {
    let mut c = RunConfig::default();
    c.service.max_rows_per_request = 8192;
    c.discriminator.lr = 1e-3;
    c.discriminator.batch_size = 256;
    ServiceSettings::from_run_config(&c)
}

pub fn demos() -> DemoSet {
    bfs_demo_set("lava-2", 5, 1).unwrap()
}

/// A deterministic batch of `rows` lava-2 personal transitions for `agent`.
pub fn batch(agent: u32, rows: usize, salt: u32) -> pb::TransitionBatch {
    let cell = |k: usize| ((k as u32 * 7 + salt) % 10) as f32 / 9.0;
    pb::TransitionBatch {
        agent,
        states: (0..rows * 2).map(cell).collect(),
        actions: (0..rows).map(|r| (r as u32 + salt) % 5).collect(),
        next_states: (0..rows * 2).map(|k| cell(k + 1)).collect(),
    }
}

pub fn shaped_request(agent: u32, rows: usize, salt: u32) -> pb::ShapedRewardRequest {
    pb::ShapedRewardRequest {
        batch: Some(batch(agent, rows, salt)),
        env_rewards: (0..rows).map(|r| (r % 3) as f32 - 1.0).collect(),
        eta: None,
    }
}

pub fn update_request(rows: usize, salt: u32) -> pb::UpdateRequest {
    pb::UpdateRequest {
        batches: vec![batch(0, rows, salt), batch(1, rows, salt + 1)],
    }
}

/// Bit patterns of every float of a response, for exact comparisons.
pub fn bits(r: &pb::ShapedRewardResponse) -> Vec<u32> {
    r.shaped_rewards
        .iter()
        .chain(&r.d_behavior)
        .chain(&r.d_transition)
        .map(|v| v.to_bits())
        .collect()
}

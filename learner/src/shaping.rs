//! The discriminator phase of an iteration: the rewards PPO trains on.
//!
//! - mode `mappo`: the team reward, no service;
//! - `discriminator.shaping_lag = 0` (Algorithm 1): one `UpdateAndShape` round trip trains D on
//!   the iteration's rows and shapes the same rows with the updated D, before PPO;
//! - `shaping_lag = 1`: the rows are shaped with D as it is (after the previous iteration's
//!   update), and this iteration's `Update` is sent on a task of its own that runs while PPO
//!   trains; the next iteration waits for it before it shapes. Its losses are reported with
//!   the iteration that waited for it.

use crate::discriminator_client::{DiscriminatorClient, DiscriminatorStats, ShapingError};
use crate::mappo::TrainRewards;
use pegmarl_core::mode::Mode;
use pegmarl_core::rollout::Rollout;
use tokio::task::JoinHandle;

/// An `Update` in flight, and the client it runs on (handed back when it ends).
type PendingUpdate = JoinHandle<(
    DiscriminatorClient,
    Result<DiscriminatorStats, ShapingError>,
)>;

/// The discriminator service as an iteration uses it (or the team reward without one).
#[derive(Debug)]
pub struct Shaper {
    client: Option<DiscriminatorClient>,
    mode: Mode,
    lag: u32,
    pending: Option<PendingUpdate>,
}

impl Shaper {
    /// Rewards of `mode` with `client` (required unless the mode is `mappo`) and the shaping lag.
    pub fn new(client: Option<DiscriminatorClient>, mode: Mode, lag: u32) -> Self {
        Shaper {
            client,
            mode,
            lag,
            pending: None,
        }
    }

    /// Discriminator calls repeated because the service was unreachable.
    pub fn retries(&self) -> u64 {
        self.client.as_ref().map_or(0, DiscriminatorClient::retries)
    }

    /// The rewards PPO trains on for `rollouts`, and the discriminator figures of the
    /// iteration (`None` in mode `mappo`).
    pub async fn rewards(
        &mut self,
        rollouts: &[&Rollout],
    ) -> Result<(TrainRewards, Option<DiscriminatorStats>), ShapingError> {
        if self.client.is_none() || !self.mode.uses_discriminator() {
            return Ok((TrainRewards::team(rollouts), None));
        }
        if self.lag == 0 {
            let client = self.client.as_mut().expect("checked above");
            let (rewards, stats) = client.update_and_shape(rollouts).await?;
            return Ok((rewards, Some(stats)));
        }
        let previous = self.settle().await?;
        let client = self.client.as_mut().expect("checked above");
        let (rewards, mut stats) = client.shape(rollouts).await?;
        if let Some(update) = previous {
            stats.take_update_figures(&update);
        }
        let rows = client.rows_of(rollouts);
        let mut updater = client.clone();
        self.pending = Some(tokio::spawn(async move {
            let result = updater.update(&rows).await;
            (updater, result)
        }));
        Ok((rewards, Some(stats)))
    }

    /// Waits for an `Update` still in flight (shaping lag 1) and returns its figures, so that
    /// the service has trained on every iteration handed to it (before a checkpoint, and
    /// before the next shaping).
    pub async fn settle(&mut self) -> Result<Option<DiscriminatorStats>, ShapingError> {
        let Some(task) = self.pending.take() else {
            return Ok(None);
        };
        let (client, result) = match task.await {
            Ok(done) => done,
            Err(e) => std::panic::resume_unwind(e.into_panic()),
        };
        // The task's client has its retry count and anything a reconnect re-read.
        self.client = Some(client);
        result.map(Some)
    }

    /// The client, once no `Update` is in flight.
    pub async fn settled_client(
        &mut self,
    ) -> Result<Option<&mut DiscriminatorClient>, ShapingError> {
        self.settle().await?;
        Ok(self.client.as_mut())
    }
}

//! The learner's side of the discriminator service: one `UpdateAndShape` with every agent's
//! policy rows turns an iteration's rollouts into the rewards PPO trains on. No RPC per step: an
//! iteration makes one call (`Update` requests and `ShapedReward` per agent only when a batch
//! exceeds the service's row limit; `ShapedReward` and a separate `Update` with
//! `discriminator.shaping_lag = 1`, see [`crate::shaping`]).

use crate::mappo::TrainRewards;
use pegmarl_core::config::{MAX_MESSAGE_LIMIT, ServiceConfig, StateViewSetting};
use pegmarl_core::demo::DemoView;
use pegmarl_core::env::ScenarioSpec;
use pegmarl_core::mode::Mode;
use pegmarl_core::rollout::Rollout;
use pegmarl_proto::discriminator::v1 as pb;
use pegmarl_proto::discriminator::v1::discriminator_service_client::DiscriminatorServiceClient;
use pegmarl_proto::tonic;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use tonic::metadata::{Ascii, MetadataValue};
use tonic::transport::Channel;

/// Why the learner could not use the discriminator service.
#[derive(Debug, thiserror::Error)]
pub enum ShapingError {
    /// The endpoint could not be reached.
    #[error("cannot connect to the discriminator service at {endpoint}: {message}")]
    Connect {
        /// The endpoint.
        endpoint: String,
        /// What went wrong.
        message: String,
    },
    /// An RPC failed.
    #[error("discriminator service {rpc} failed: {status}")]
    Rpc {
        /// Which RPC.
        rpc: &'static str,
        /// The gRPC status.
        status: Box<tonic::Status>,
    },
    /// The service was started for other dimensions or another mode than this learner.
    #[error("the discriminator service does not match this run: {0}")]
    Mismatch(String),
    /// The learner was asked to stop while it waited for an unreachable service; nothing of
    /// the iteration was applied.
    #[error("stopped while waiting for the discriminator service")]
    Stopped,
    /// A response did not have the rows asked for.
    #[error("discriminator service {rpc} answered {got} rows for {expected}")]
    ShortResponse {
        /// Which RPC.
        rpc: &'static str,
        /// Rows asked for.
        expected: usize,
        /// Rows answered.
        got: usize,
    },
}

/// Discriminator health numbers of one iteration, averaged over agents (except where per agent).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DiscriminatorStats {
    /// Behavior BCE loss.
    pub behavior_loss: f64,
    /// Transition BCE loss.
    pub transition_loss: f64,
    /// Behavior accuracy on policy rows.
    pub behavior_acc_policy: f64,
    /// Behavior accuracy on demonstration rows.
    pub behavior_acc_expert: f64,
    /// Transition accuracy on policy rows.
    pub transition_acc_policy: f64,
    /// Transition accuracy on demonstration rows.
    pub transition_acc_expert: f64,
    /// Mean `D_φ` on the iteration's rows (from ShapedReward).
    pub d_behavior_mean: f64,
    /// Mean `D_φ̄` on the iteration's rows (`NaN` outside pegmarl).
    pub d_transition_mean: f64,
    /// Per agent, the fraction of the iteration's rows with `D_φ̄ < 0.5` (empty outside
    /// pegmarl).
    pub d_transition_below_half: Vec<f64>,
    /// Model version the rewards came from.
    pub model_version: u64,
}

impl DiscriminatorStats {
    /// Takes the losses and accuracies of `update` (an `Update` reported apart from the
    /// shaping, with `discriminator.shaping_lag = 1`).
    pub fn take_update_figures(&mut self, update: &DiscriminatorStats) {
        self.behavior_loss = update.behavior_loss;
        self.transition_loss = update.transition_loss;
        self.behavior_acc_policy = update.behavior_acc_policy;
        self.behavior_acc_expert = update.behavior_acc_expert;
        self.transition_acc_policy = update.transition_acc_policy;
        self.transition_acc_expert = update.transition_acc_expert;
    }
}

/// A connected client that has checked the service against the run.
#[derive(Debug, Clone)]
pub struct DiscriminatorClient {
    client: DiscriminatorServiceClient<Channel>,
    /// `authorization` value of `service.token`, if one is set.
    bearer: Option<MetadataValue<Ascii>>,
    max_rows: usize,
    info: pb::InfoResponse,
    /// The run's agents and mode, checked against `Info` at connect and after every reconnect.
    spec: ScenarioSpec,
    mode: Mode,
    /// `discriminator.view`: the state view the run insists on, or `auto`.
    view_setting: StateViewSetting,
    /// Each agent's state view, as the service's `Info` declares it (from its demonstrations):
    /// which of a rollout's states the requests carry.
    views: Vec<DemoView>,
    reconnect: Reconnect,
}

/// How long an unreachable service is retried, and the flag that ends the retries early.
#[derive(Debug, Clone, Default)]
struct Reconnect {
    timeout: Duration,
    stop: Option<Arc<AtomicBool>>,
    retries: u64,
}

/// First pause before asking an unreachable service again; doubles up to [`RETRY_PAUSE_MAX`].
const RETRY_PAUSE_MIN: Duration = Duration::from_millis(20);
/// Longest pause between two attempts.
const RETRY_PAUSE_MAX: Duration = Duration::from_millis(500);

/// Whether a failed call may succeed against the same address later: the service is not
/// listening (restarting) or the connection broke mid-call (it was killed). Everything else
/// (bad input, mismatches, auth) is final.
fn is_transient(status: &tonic::Status) -> bool {
    matches!(
        status.code(),
        tonic::Code::Unavailable | tonic::Code::Cancelled | tonic::Code::Unknown
    )
}

impl DiscriminatorClient {
    /// Connects, asks `Info` and checks that the service serves `mode` for the agents of `spec`
    /// (agent count, state views and their dims, action counts), so a mismatch fails at start.
    /// The state view of each agent is the one its demonstrations declare; `view` (the run's
    /// `discriminator.view`) may insist on one, and a service with another is refused.
    pub async fn connect(
        endpoint: &str,
        service: &ServiceConfig,
        spec: &ScenarioSpec,
        mode: Mode,
        view: StateViewSetting,
    ) -> Result<Self, ShapingError> {
        let connect_error = |message: String| ShapingError::Connect {
            endpoint: endpoint.to_owned(),
            message,
        };
        let bearer = service
            .token
            .as_deref()
            .map(|t| {
                pegmarl_proto::auth::bearer_value(t).ok_or_else(|| {
                    connect_error(format!(
                        "service.token: {}",
                        pegmarl_proto::auth::InvalidToken
                    ))
                })
            })
            .transpose()?;
        // The service's own limit for these agents (the same rule, unless set); `verify` then
        // takes the one the service reports.
        let max_message_bytes =
            service.message_limit(spec.num_agents, spec.personal_dim.max(spec.obs_dim));
        let channel = pegmarl_proto::tls::client_endpoint(
            endpoint,
            "service.tls",
            service.tls.client_ca(),
            service.tls.server_name.as_deref(),
        )
        .map_err(|e| connect_error(e.to_string()))?
        .tcp_nodelay(true)
        .connect()
        .await
        .map_err(|e| connect_error(pegmarl_proto::tls::error_chain(&e)))?;
        let client = DiscriminatorServiceClient::new(channel)
            .max_decoding_message_size(max_message_bytes)
            .max_encoding_message_size(max_message_bytes);
        let mut this = DiscriminatorClient {
            client,
            bearer,
            max_rows: 1,
            info: pb::InfoResponse::default(),
            spec: spec.clone(),
            mode,
            view_setting: view,
            views: Vec::new(),
            reconnect: Reconnect::default(),
        };
        this.verify().await?;
        let views: Vec<&str> = this.views.iter().map(|v| v.as_str()).collect();
        tracing::info!(endpoint, views = ?views, "discriminator state views, from the demonstration set");
        Ok(this)
    }

    /// Asks `Info` and checks that the service serves the run's mode for its agents (agent
    /// count, personal dims, action counts); takes its row limit.
    async fn verify(&mut self) -> Result<(), ShapingError> {
        let info = self.call_info().await?;
        self.views = check_info(&info, &self.spec, self.mode, self.view_setting)?;
        self.max_rows = info.max_rows_per_request.max(1) as usize;
        let limit = usize::try_from(info.max_message_bytes)
            .unwrap_or(MAX_MESSAGE_LIMIT)
            .clamp(1024, MAX_MESSAGE_LIMIT);
        self.client = self
            .client
            .clone()
            .max_decoding_message_size(limit)
            .max_encoding_message_size(limit);
        self.info = info;
        Ok(())
    }

    /// Keeps retrying an unreachable service for up to `timeout` per iteration (a service
    /// restarting from its checkpoint on the same address), unless `stop` is set meanwhile.
    pub fn with_reconnect(mut self, timeout: Duration, stop: Arc<AtomicBool>) -> Self {
        self.reconnect = Reconnect {
            timeout,
            stop: Some(stop),
            retries: 0,
        };
        self
    }

    /// Attempts that failed transiently and were repeated.
    pub fn retries(&self) -> u64 {
        self.reconnect.retries
    }

    /// What the service reported at connect time.
    pub fn info(&self) -> &pb::InfoResponse {
        &self.info
    }

    fn request<T>(&self, message: T) -> tonic::Request<T> {
        let mut request = tonic::Request::new(message);
        if let Some(value) = &self.bearer {
            request
                .metadata_mut()
                .insert(pegmarl_proto::auth::AUTHORIZATION, value.clone());
        }
        request
    }

    async fn call_info(&mut self) -> Result<pb::InfoResponse, ShapingError> {
        let request = self.request(pb::InfoRequest {});
        self.client
            .info(request)
            .await
            .map(tonic::Response::into_inner)
            .map_err(|status| ShapingError::Rpc {
                rpc: "Info",
                status: Box::new(status),
            })
    }

    /// Trains the discriminators on the rollouts' policy rows, then returns the shaped reward of
    /// every row for every agent (in [`TrainRewards`] layout) and the iteration's statistics:
    /// Algorithm 1's discriminator steps, in one `UpdateAndShape` round trip (or, when the rows
    /// exceed the service's row limit, `Update` requests then `ShapedReward` per agent).
    ///
    /// An unreachable service is asked again, with pauses from 20 ms growing to 0.5 s, for up
    /// to the reconnect timeout ([`Self::with_reconnect`]); the whole exchange is repeated, so
    /// a service restarted from its checkpoint trains on the iteration's rows. (One that died
    /// after applying the `Update` and checkpointed it on the way down trains on them twice.)
    /// Before a repeat the service that answers is checked again like at connect, so a
    /// different service that came up on the address ends the run with
    /// [`ShapingError::Mismatch`] instead of being trained.
    pub async fn update_and_shape(
        &mut self,
        rollouts: &[&Rollout],
    ) -> Result<(TrainRewards, DiscriminatorStats), ShapingError> {
        let rows = self.rows_of(rollouts);
        match self.retrying(Exchange::UpdateAndShape, &rows).await? {
            Answer::Shaped(shaped) => Ok(shaped.into_rewards(rollouts)),
            Answer::Updated(_) => unreachable!("UpdateAndShape answers shaped rows"),
        }
    }

    /// The shaped rewards of the rollouts' rows with the discriminators as they are (no update):
    /// `discriminator.shaping_lag = 1`, whose update runs meanwhile ([`Self::update`]).
    /// Retried like [`Self::update_and_shape`].
    pub async fn shape(
        &mut self,
        rollouts: &[&Rollout],
    ) -> Result<(TrainRewards, DiscriminatorStats), ShapingError> {
        let rows = self.rows_of(rollouts);
        match self.retrying(Exchange::Shape, &rows).await? {
            Answer::Shaped(shaped) => Ok(shaped.into_rewards(rollouts)),
            Answer::Updated(_) => unreachable!("ShapedReward answers shaped rows"),
        }
    }

    /// Trains the discriminators on `rows` (from [`Self::rows_of`]) and returns the losses and
    /// accuracies. Retried like [`Self::update_and_shape`].
    pub async fn update(
        &mut self,
        rows: &IterationRows,
    ) -> Result<DiscriminatorStats, ShapingError> {
        match self.retrying(Exchange::Update, rows).await? {
            Answer::Updated(stats) => Ok(stats),
            Answer::Shaped(_) => unreachable!("Update answers figures only"),
        }
    }

    /// Every agent's batch of the rollouts' rows (in the agent's state view) and the team
    /// reward: what the calls of one iteration send.
    pub fn rows_of(&self, rollouts: &[&Rollout]) -> IterationRows {
        let n = rollouts.first().map_or(0, |r| r.num_agents);
        IterationRows {
            batches: (0..n)
                .map(|a| agent_batch(rollouts, a, self.views[a]))
                .collect(),
            // The team reward is every agent's environment reward.
            team: rollouts
                .iter()
                .flat_map(|r| r.rewards.iter().copied())
                .collect(),
        }
    }

    /// Runs `exchange` on `rows` until it succeeds or fails for good: a transient failure (the
    /// service unreachable or killed mid-call) is repeated after a pause, and the service is
    /// checked again before each repeat, for up to the reconnect timeout.
    async fn retrying(
        &mut self,
        exchange: Exchange,
        rows: &IterationRows,
    ) -> Result<Answer, ShapingError> {
        let deadline = Instant::now() + self.reconnect.timeout;
        let mut pause = RETRY_PAUSE_MIN;
        loop {
            let error = match self.exchange_once(exchange, rows).await {
                Err(ShapingError::Rpc { rpc, status }) if is_transient(&status) => {
                    ShapingError::Rpc { rpc, status }
                }
                result => return result,
            };
            if Instant::now() + pause > deadline {
                return Err(error);
            }
            if pause == RETRY_PAUSE_MIN {
                tracing::warn!(error = %error, timeout_ms = self.reconnect.timeout.as_millis() as u64, "discriminator service unreachable, retrying");
            }
            self.reconnect.retries += 1;
            // A stop request is honoured between attempts; checked at least every pause.
            tokio::time::sleep(pause).await;
            if self
                .reconnect
                .stop
                .as_ref()
                .is_some_and(|s| s.load(Ordering::Relaxed))
            {
                return Err(ShapingError::Stopped);
            }
            pause = (pause * 2).min(RETRY_PAUSE_MAX);
            match self.verify().await {
                Err(ShapingError::Rpc { status, .. }) if is_transient(&status) => {}
                Err(final_error) => return Err(final_error),
                Ok(()) => {}
            }
        }
    }

    /// Asks the service to write its checkpoint (so that a service killed later restarts
    /// from the state of the learner's latest checkpoint); returns the model version written.
    /// A service without a checkpoint directory answers `FAILED_PRECONDITION`.
    pub async fn checkpoint(&mut self) -> Result<u64, ShapingError> {
        let request = self.request(pb::CheckpointRequest {});
        self.client
            .checkpoint(request)
            .await
            .map(|r| r.into_inner().model_version)
            .map_err(|status| ShapingError::Rpc {
                rpc: "Checkpoint",
                status: Box::new(status),
            })
    }

    /// One attempt at `exchange`.
    async fn exchange_once(
        &mut self,
        exchange: Exchange,
        rows: &IterationRows,
    ) -> Result<Answer, ShapingError> {
        match exchange {
            Exchange::UpdateAndShape => self.try_update_and_shape(rows).await.map(Answer::Shaped),
            Exchange::Shape => {
                let mut shaped = Shaped::default();
                self.call_shape(rows, &mut shaped).await?;
                Ok(Answer::Shaped(shaped))
            }
            Exchange::Update => {
                let mut stats = DiscriminatorStats::default();
                self.call_update(&rows.batches, &mut stats).await?;
                Ok(Answer::Updated(stats))
            }
        }
    }

    /// Algorithm 1's discriminator steps for one iteration: Update both discriminators of
    /// every agent with this iteration's rows, then score the same rows with the updated ones.
    async fn try_update_and_shape(&mut self, rows: &IterationRows) -> Result<Shaped, ShapingError> {
        let total_rows = rows.team.len();
        let mut shaped = Shaped::default();
        if total_rows > self.max_rows {
            self.call_update(&rows.batches, &mut shaped.stats).await?;
            self.call_shape(rows, &mut shaped).await?;
            return Ok(shaped);
        }
        let request = pb::UpdateAndShapeRequest {
            batches: rows.batches.clone(),
            env_rewards: rows.team.clone(),
        };
        let response = self
            .client
            .update_and_shape(self.request(request))
            .await
            .map_err(|status| ShapingError::Rpc {
                rpc: "UpdateAndShape",
                status: Box::new(status),
            })?
            .into_inner();
        let update = response.update.unwrap_or_default();
        UpdateSums::default().add(&update).write(&mut shaped.stats);
        if response.shaped.len() != rows.batches.len() {
            return Err(ShapingError::ShortResponse {
                rpc: "UpdateAndShape",
                expected: rows.batches.len(),
                got: response.shaped.len(),
            });
        }
        shaped.start(rows.batches.len(), total_rows);
        for (agent, r) in response.shaped.iter().enumerate() {
            shaped.add(agent, r, total_rows, "UpdateAndShape")?;
        }
        shaped.finish(total_rows);
        Ok(shaped)
    }

    /// Update, in as many requests as the row limit needs (each one a training step); the
    /// losses and accuracies in `stats` are the means over requests and agents.
    async fn call_update(
        &mut self,
        batches: &[pb::TransitionBatch],
        stats: &mut DiscriminatorStats,
    ) -> Result<(), ShapingError> {
        let total_rows = batches.first().map_or(0, |b| b.actions.len());
        let mut sums = UpdateSums::default();
        for start in (0..total_rows).step_by(self.max_rows) {
            let end = (start + self.max_rows).min(total_rows);
            let request = pb::UpdateRequest {
                batches: batches.iter().map(|b| slice_batch(b, start, end)).collect(),
            };
            let response = self
                .client
                .update(self.request(request))
                .await
                .map_err(|status| ShapingError::Rpc {
                    rpc: "Update",
                    status: Box::new(status),
                })?
                .into_inner();
            sums.add(&response);
        }
        sums.write(stats);
        Ok(())
    }

    /// ShapedReward of every agent's rows (in requests of at most the row limit) with the team
    /// reward as the environment reward, into `shaped`.
    async fn call_shape(
        &mut self,
        rows: &IterationRows,
        shaped: &mut Shaped,
    ) -> Result<(), ShapingError> {
        let total_rows = rows.team.len();
        shaped.start(rows.batches.len(), total_rows);
        for (agent, batch) in rows.batches.iter().enumerate() {
            for start in (0..total_rows).step_by(self.max_rows) {
                let end = (start + self.max_rows).min(total_rows);
                let request = pb::ShapedRewardRequest {
                    batch: Some(slice_batch(batch, start, end)),
                    env_rewards: rows.team[start..end].to_vec(),
                    eta: None,
                };
                let response = self
                    .client
                    .shaped_reward(self.request(request))
                    .await
                    .map_err(|status| ShapingError::Rpc {
                        rpc: "ShapedReward",
                        status: Box::new(status),
                    })?
                    .into_inner();
                shaped.add(agent, &response, end - start, "ShapedReward")?;
            }
        }
        shaped.finish(total_rows);
        Ok(())
    }
}

/// What a call of one iteration does with its rows.
#[derive(Debug, Clone, Copy)]
enum Exchange {
    /// Update, then shape with the updated discriminators.
    UpdateAndShape,
    /// Shape with the discriminators as they are.
    Shape,
    /// Update only.
    Update,
}

/// What an [`Exchange`] answered.
#[derive(Debug)]
enum Answer {
    Shaped(Shaped),
    Updated(DiscriminatorStats),
}

/// One iteration's rows as the service takes them.
#[derive(Debug, Clone, Default)]
pub struct IterationRows {
    /// Per agent, its `(s, a, s')` rows of every rollout, in rollout order.
    pub batches: Vec<pb::TransitionBatch>,
    /// The team reward of every row.
    pub team: Vec<f32>,
}

/// Sums of the losses and accuracies of `Update` responses.
#[derive(Debug, Default)]
struct UpdateSums {
    sums: [f64; 6],
    updates: usize,
}

impl UpdateSums {
    fn add(&mut self, response: &pb::UpdateResponse) -> &mut Self {
        for a in &response.agents {
            for (sum, v) in self.sums.iter_mut().zip([
                a.behavior_loss,
                a.transition_loss,
                a.behavior_accuracy_policy,
                a.behavior_accuracy_expert,
                a.transition_accuracy_policy,
                a.transition_accuracy_expert,
            ]) {
                *sum += f64::from(v);
            }
            self.updates += 1;
        }
        self
    }

    /// The means over requests and agents, into `stats`.
    fn write(&self, stats: &mut DiscriminatorStats) {
        let per = self.updates.max(1) as f64;
        [
            stats.behavior_loss,
            stats.transition_loss,
            stats.behavior_acc_policy,
            stats.behavior_acc_expert,
            stats.transition_acc_policy,
            stats.transition_acc_expert,
        ] = self.sums.map(|s| s / per);
    }
}

/// The shaped rewards of one iteration, per agent over all rollouts' rows, and its statistics.
#[derive(Debug, Default)]
struct Shaped {
    per_agent: Vec<Vec<f32>>,
    outputs: Option<DiscriminatorOutputs>,
    stats: DiscriminatorStats,
}

impl Shaped {
    fn start(&mut self, agents: usize, rows: usize) {
        self.per_agent = (0..agents).map(|_| Vec::with_capacity(rows)).collect();
        self.outputs = Some(DiscriminatorOutputs::new(agents));
    }

    /// Appends one response of `expected` rows for `agent`.
    fn add(
        &mut self,
        agent: usize,
        response: &pb::ShapedRewardResponse,
        expected: usize,
        rpc: &'static str,
    ) -> Result<(), ShapingError> {
        if response.shaped_rewards.len() != expected {
            return Err(ShapingError::ShortResponse {
                rpc,
                expected,
                got: response.shaped_rewards.len(),
            });
        }
        self.per_agent[agent].extend_from_slice(&response.shaped_rewards);
        if let Some(outputs) = &mut self.outputs {
            outputs.add(agent, response);
        }
        self.stats.model_version = response.model_version;
        Ok(())
    }

    /// Records the mean discriminator outputs over `rows` rows per agent.
    fn finish(&mut self, rows: usize) {
        if let Some(outputs) = &self.outputs {
            outputs.write(rows, &mut self.stats);
        }
    }

    fn into_rewards(self, rollouts: &[&Rollout]) -> (TrainRewards, DiscriminatorStats) {
        (per_rollout(&self.per_agent, rollouts), self.stats)
    }
}

/// Sums of the discriminator outputs of one iteration's ShapedReward responses.
#[derive(Debug)]
struct DiscriminatorOutputs {
    d_sum: f64,
    dbar_sum: f64,
    dbar_count: usize,
    below_half: Vec<usize>,
}

impl DiscriminatorOutputs {
    fn new(agents: usize) -> Self {
        DiscriminatorOutputs {
            d_sum: 0.0,
            dbar_sum: 0.0,
            dbar_count: 0,
            below_half: vec![0; agents],
        }
    }

    fn add(&mut self, agent: usize, response: &pb::ShapedRewardResponse) {
        let sum = |v: &[f32]| v.iter().map(|&d| f64::from(d)).sum::<f64>();
        self.d_sum += sum(&response.d_behavior);
        self.dbar_sum += sum(&response.d_transition);
        self.dbar_count += response.d_transition.len();
        self.below_half[agent] += response.d_transition.iter().filter(|&&d| d < 0.5).count();
    }

    /// Means over `rows` rows per agent: mean D_φ, mean D_φ̄ (NaN without a transition
    /// discriminator) and each agent's share of rows with D_φ̄ < 0.5.
    fn write(&self, rows: usize, stats: &mut DiscriminatorStats) {
        let agents = self.below_half.len();
        if self.dbar_count > 0 {
            stats.d_transition_below_half = self
                .below_half
                .iter()
                .map(|&k| k as f64 / rows.max(1) as f64)
                .collect();
        }
        stats.d_behavior_mean = self.d_sum / (agents * rows).max(1) as f64;
        stats.d_transition_mean = if self.dbar_count == 0 {
            f64::NAN
        } else {
            self.dbar_sum / self.dbar_count as f64
        };
    }
}

/// Shaped rewards per agent (over all rollouts' rows) back to [`TrainRewards`]: per rollout,
/// agent-major.
fn per_rollout(shaped: &[Vec<f32>], rollouts: &[&Rollout]) -> TrainRewards {
    let n = shaped.len();
    let mut rewards = TrainRewards::default();
    let mut offset = 0;
    for r in rollouts {
        let rows = r.rows();
        let mut v = Vec::with_capacity(n * rows);
        for agent_rewards in shaped {
            v.extend_from_slice(&agent_rewards[offset..offset + rows]);
        }
        rewards.per_rollout.push(v);
        offset += rows;
    }
    rewards
}

/// Checks the service's `Info` against the learner's scenario, mode and view setting; returns
/// each agent's state view.
fn check_info(
    info: &pb::InfoResponse,
    spec: &ScenarioSpec,
    mode: Mode,
    view_setting: StateViewSetting,
) -> Result<Vec<DemoView>, ShapingError> {
    let service_mode = pb::Mode::try_from(info.mode).unwrap_or(pb::Mode::Unspecified);
    let expected_mode = match mode {
        Mode::Mappo => pb::Mode::Mappo,
        Mode::Magail => pb::Mode::Magail,
        Mode::Dm2 => pb::Mode::Dm2,
        Mode::Pegmarl => pb::Mode::Pegmarl,
    };
    if service_mode != expected_mode {
        return Err(ShapingError::Mismatch(format!(
            "service mode is {}, the learner runs {mode}",
            service_mode.as_str_name()
        )));
    }
    if info.agents.len() != spec.num_agents {
        return Err(ShapingError::Mismatch(format!(
            "service has demonstrations for {} agents, scenario `{}` has {}",
            info.agents.len(),
            spec.name,
            spec.num_agents
        )));
    }
    info.agents
        .iter()
        .map(|a| check_agent_info(a, spec, view_setting))
        .collect()
}

/// One agent of `Info`: its view (what `view_setting` accepts), the state length that view has
/// in `spec`, and the action count.
fn check_agent_info(
    a: &pb::AgentInfo,
    spec: &ScenarioSpec,
    view_setting: StateViewSetting,
) -> Result<DemoView, ShapingError> {
    let view = match pb::StateView::try_from(a.view) {
        Ok(pb::StateView::Observation) => DemoView::Observation,
        Ok(pb::StateView::Personal | pb::StateView::Unspecified) => DemoView::Personal,
        Err(_) => {
            return Err(ShapingError::Mismatch(format!(
                "agent {}: the service declares an unknown state view {}",
                a.agent, a.view
            )));
        }
    };
    if let Some(wanted) = DemoView::required_by(view_setting).filter(|&w| w != view) {
        return Err(ShapingError::Mismatch(format!(
            "agent {}: the service's demonstrations are in the `{}` view ({} states), the learner takes `{}` states (discriminator.view = \"{}\"); set discriminator.view = \"auto\" or \"{}\", or load a {} demonstration set",
            a.agent,
            view.as_str(),
            view.set_kind(),
            wanted.as_str(),
            view_setting.as_str(),
            view.as_str(),
            wanted.set_kind(),
        )));
    }
    let dim = view.state_dim(spec);
    if a.personal_dim as usize != dim {
        return Err(ShapingError::Mismatch(format!(
            "agent {}: demonstrations have {}-view states of {} dims, scenario `{}` has {dim}",
            a.agent,
            view.as_str(),
            a.personal_dim,
            spec.name
        )));
    }
    if a.num_actions as usize != spec.num_actions {
        return Err(ShapingError::Mismatch(format!(
            "agent {}: demonstrations have {} actions, scenario `{}` has {}",
            a.agent, a.num_actions, spec.name, spec.num_actions
        )));
    }
    Ok(view)
}

/// Agent `agent`'s `(s_i, a_i, s_i')` rows of every rollout in `view` (personal states, or
/// full observations for joint demonstrations), in rollout order: what the learner sends the
/// service for that agent.
pub fn agent_batch(rollouts: &[&Rollout], agent: usize, view: DemoView) -> pb::TransitionBatch {
    let rows: usize = rollouts.iter().map(|r| r.rows()).sum();
    let p = rollouts.first().map_or(0, |r| match view {
        DemoView::Personal => r.personal_dim,
        DemoView::Observation => r.obs_dim,
    });
    let mut batch = pb::TransitionBatch {
        agent: agent as u32,
        states: Vec::with_capacity(rows * p),
        actions: Vec::with_capacity(rows),
        next_states: Vec::with_capacity(rows * p),
    };
    for r in rollouts {
        let n = r.num_agents;
        let (states, next) = match view {
            DemoView::Personal => (&r.personal, &r.next_personal),
            DemoView::Observation => (&r.obs, &r.next_obs),
        };
        for i in 0..r.rows() {
            let k = i * n + agent;
            batch.states.extend_from_slice(&states[k * p..(k + 1) * p]);
            batch
                .next_states
                .extend_from_slice(&next[k * p..(k + 1) * p]);
            batch.actions.push(u32::from(r.actions[k]));
        }
    }
    batch
}

/// Rows `start..end` of a packed batch.
fn slice_batch(batch: &pb::TransitionBatch, start: usize, end: usize) -> pb::TransitionBatch {
    let rows = batch.actions.len().max(1);
    let p = batch.states.len() / rows;
    pb::TransitionBatch {
        agent: batch.agent,
        states: batch.states[start * p..end * p].to_vec(),
        actions: batch.actions[start..end].to_vec(),
        next_states: batch.next_states[start * p..end * p].to_vec(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pegmarl_core::config::{RunConfig, TlsConfig};
    use pegmarl_discriminator::test_util::LocalService;

    #[tokio::test]
    async fn after_a_reconnect_a_different_service_on_the_address_is_a_mismatch() {
        let config = RunConfig::default();
        let first = LocalService::bfs(&config, 2, "127.0.0.1:0").await;
        let endpoint = first.endpoint();
        let addr = endpoint.trim_start_matches("http://").to_owned();
        let spec = pegmarl_core::env::scenario_spec(&config.scenario).unwrap();
        let mut client = DiscriminatorClient::connect(
            &endpoint,
            &config.service,
            &spec,
            config.mode,
            Default::default(),
        )
        .await
        .unwrap();
        first.stop().await;

        // The same run's service restarted on the address: accepted again.
        let same = LocalService::bfs(&config, 2, &addr).await;
        client.verify().await.unwrap();
        same.stop().await;

        // Another scenario's service on the address: refused, naming what differs.
        let other_config = RunConfig {
            scenario: "lava-3".into(),
            ..RunConfig::default()
        };
        let other = LocalService::bfs(&other_config, 2, &addr).await;
        match client.verify().await {
            Err(ShapingError::Mismatch(what)) => assert!(what.contains("agent"), "{what}"),
            other => panic!("expected a mismatch, got {other:?}"),
        }
        other.stop().await;
    }

    #[tokio::test]
    async fn the_client_sends_the_configured_token_and_a_wrong_one_is_refused_at_connect() {
        let mut config = RunConfig::default();
        config.service.token = Some("s3cret".into());
        let service = LocalService::bfs(&config, 2, "127.0.0.1:0").await;
        let endpoint = service.endpoint();
        let spec = pegmarl_core::env::scenario_spec(&config.scenario).unwrap();
        let connect = async |token: Option<&str>| {
            let service = ServiceConfig {
                token: token.map(str::to_owned),
                ..ServiceConfig::default()
            };
            DiscriminatorClient::connect(
                &endpoint,
                &service,
                &spec,
                config.mode,
                Default::default(),
            )
            .await
        };
        for token in [None, Some("wrong")] {
            match connect(token).await {
                Err(ShapingError::Rpc { rpc, status }) => {
                    assert_eq!(rpc, "Info");
                    assert_eq!(status.code(), tonic::Code::Unauthenticated, "{token:?}");
                }
                other => panic!("{token:?}: expected UNAUTHENTICATED, got {other:?}"),
            }
        }
        let client = connect(Some("s3cret")).await.unwrap();
        assert_eq!(client.info().scenario, config.scenario);
        // A token that cannot be a header fails before any call, naming the field.
        match connect(Some("two words")).await {
            Err(ShapingError::Connect { message, .. }) => {
                assert!(message.contains("service.token"), "{message}");
            }
            other => panic!("expected a connect error, got {other:?}"),
        }
        service.stop().await;
    }

    #[tokio::test]
    async fn over_tls_the_client_verifies_the_service_and_anything_else_fails_at_connect() {
        let dir = tempfile::tempdir().unwrap();
        let write = |name: &str, text: &str| {
            let path = dir.path().join(name);
            std::fs::write(&path, text).unwrap();
            path
        };
        let pair = pegmarl_proto::tls::self_signed(&["127.0.0.1".to_owned()]).unwrap();
        let mut config = RunConfig::default();
        config.service.tls.cert = Some(write("service.pem", &pair.cert_pem));
        config.service.tls.key = Some(write("service.key", &pair.key_pem));
        let service = LocalService::bfs(&config, 2, "127.0.0.1:0").await;
        // The launcher's `http://` URL: the TLS settings decide how it is dialled.
        let endpoint = service.endpoint();
        let spec = pegmarl_core::env::scenario_spec(&config.scenario).unwrap();
        let connect = async |service: &ServiceConfig| {
            DiscriminatorClient::connect(&endpoint, service, &spec, config.mode, Default::default())
                .await
        };

        // The run's own config: the self-signed certificate is what the learner trusts.
        let client = connect(&config.service).await.unwrap();
        assert_eq!(client.info().scenario, config.scenario);

        // Plain text to the TLS service: no answer.
        assert!(connect(&ServiceConfig::default()).await.is_err());

        // Another certificate as the CA, or the right one for another name: the handshake
        // fails at connect and says why.
        let stranger = pegmarl_proto::tls::self_signed(&["127.0.0.1".to_owned()]).unwrap();
        let wrong_ca = ServiceConfig {
            tls: TlsConfig {
                ca: Some(write("stranger.pem", &stranger.cert_pem)),
                ..TlsConfig::default()
            },
            ..ServiceConfig::default()
        };
        let wrong_name = ServiceConfig {
            tls: TlsConfig {
                server_name: Some("discriminator.example".to_owned()),
                ..config.service.tls.clone()
            },
            ..ServiceConfig::default()
        };
        for bad in [wrong_ca, wrong_name] {
            match connect(&bad).await {
                Err(ShapingError::Connect { message, .. }) => {
                    assert!(message.contains("certificate"), "{message}");
                }
                other => panic!("expected a connect error, got {other:?}"),
            }
        }

        // A missing CA file fails before any connection, naming the field.
        let missing = ServiceConfig {
            tls: TlsConfig {
                ca: Some(dir.path().join("missing.pem")),
                ..TlsConfig::default()
            },
            ..ServiceConfig::default()
        };
        match connect(&missing).await {
            Err(ShapingError::Connect { message, .. }) => {
                assert!(message.contains("service.tls.ca"), "{message}");
            }
            other => panic!("expected a connect error, got {other:?}"),
        }
        service.stop().await;
    }
}

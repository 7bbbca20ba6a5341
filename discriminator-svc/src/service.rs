//! The `pegmarl.discriminator.v1.DiscriminatorService` implementation.
//!
//! [`Discriminator`] is cheap to clone (an `Arc`); the tonic server, the shutdown checkpoint and
//! tests share it. CPU-heavy work never runs long on the async workers: `Update` trains on a
//! blocking thread, and `ShapedReward` batches above `service.inline_rows` are scored on one.

use crate::demos_root;
use crate::error::ServiceError;
use crate::metrics::{Metrics, Rpc};
use crate::model::{
    AgentLayout, AgentTrainer, DiscriminatorPair, InputEncoding, Rows, Scorer, UpdateStats,
};
use crate::persist;
use crate::reward::{RewardParams, ShapedRows, eta_at, shape_batch};
use crate::settings::ServiceSettings;
use crate::state::{Snapshot, SnapshotCell, Training};
use crate::update::{AgentOutcome, INIT_STREAM, Shaping, derived_rng, train_agents};
use crate::validate::{self, CheckedBatch, CheckedShaped, Limits};
use pegmarl_core::config::StateViewSetting;
use pegmarl_core::demo::{AgentDemos, DemoSet, DemoView, with_goal_holds};
use pegmarl_core::mode::{Mode, RewardForm};
use pegmarl_proto::discriminator::v1 as pb;
use std::path::PathBuf;
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use tokio_stream::{Stream, StreamExt};
use tonic::{Request, Response, Status, Streaming};
use tracing::{Instrument, field};

struct Inner {
    settings: ServiceSettings,
    layouts: Vec<AgentLayout>,
    /// Each agent's state view, from its demonstration set (kept by every later load).
    views: Vec<DemoView>,
    limits: Limits,
    snapshot: SnapshotCell,
    training: Arc<tokio::sync::Mutex<Training>>,
    scorers: Mutex<Vec<Scorer>>,
    /// Large batches scored at once on blocking threads: one per core, so that a burst of big
    /// requests queues here instead of oversubscribing the cores (and the scorer pool stays as
    /// small as the parallelism).
    scoring_slots: tokio::sync::Semaphore,
    metrics: Metrics,
}

impl std::fmt::Debug for Inner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Discriminator")
            .field("scenario", &self.settings.scenario)
            .field("mode", &self.settings.mode)
            .field("layouts", &self.layouts)
            .finish_non_exhaustive()
    }
}

/// The discriminator service: per-agent demonstrations and discriminators.
#[derive(Debug, Clone)]
pub struct Discriminator {
    inner: Arc<Inner>,
}

fn check_demos(settings: &ServiceSettings, demos: &DemoSet) -> Result<(), ServiceError> {
    if demos.scenario != settings.scenario {
        return Err(ServiceError::Mismatch(format!(
            "demonstrations are of scenario `{}` but the config's scenario is `{}`",
            demos.scenario, settings.scenario
        )));
    }
    if demos.agents.is_empty() {
        return Err(ServiceError::Mismatch(
            "demonstrations hold no agent".into(),
        ));
    }
    for d in &demos.agents {
        if d.rows() == 0 {
            return Err(ServiceError::Mismatch(format!(
                "agent {} has no demonstration rows",
                d.agent
            )));
        }
        check_view(
            settings.discriminator.view,
            d.view,
            &format!("agent {}", d.agent),
        )?;
    }
    pegmarl_core::demo::inspect::check_dims(demos)
        .map_err(|e| ServiceError::Mismatch(e.to_string()))
}

/// Refuses demonstrations of a view other than the one `discriminator.view` insists on.
fn check_view(setting: StateViewSetting, view: DemoView, whose: &str) -> Result<(), ServiceError> {
    let Some(wanted) = DemoView::required_by(setting).filter(|&w| w != view) else {
        return Ok(());
    };
    Err(ServiceError::Mismatch(format!(
        "{whose}'s demonstrations are in the `{}` view (a {} set), discriminator.view = \"{}\": set it to \"auto\" or \"{}\", or load a {} set",
        view.as_str(),
        view.set_kind(),
        setting.as_str(),
        view.as_str(),
        wanted.set_kind()
    )))
}

/// `demos` with `discriminator.goal_hold_steps` "stay on the goal" rows after each episode that
/// reached its goal (unchanged for 0). A scenario without a stay action is refused.
fn hold_goals(settings: &ServiceSettings, demos: AgentDemos) -> Result<AgentDemos, ServiceError> {
    let steps = settings.discriminator.goal_hold_steps;
    if steps == 0 {
        return Ok(demos);
    }
    let spec = pegmarl_core::env::scenario_spec(&settings.scenario)
        .map_err(|e| ServiceError::Mismatch(e.to_string()))?;
    let stay = spec.stay_action().ok_or_else(|| {
        ServiceError::Mismatch(format!(
            "discriminator.goal_hold_steps = {steps} needs a scenario with a stay action; `{}` has none (set it to 0)",
            settings.scenario
        ))
    })?;
    Ok(with_goal_holds(&demos, steps, stay))
}

impl Discriminator {
    /// Builds the service from validated settings and demonstrations. If
    /// `service.checkpoint_dir` holds a checkpoint, the weights, optimiser state, model version
    /// and iteration are restored from it (it must match the demonstrations' agents and the
    /// config's networks); otherwise the networks are freshly initialised from the seed.
    pub fn new(settings: ServiceSettings, demos: DemoSet) -> Result<Self, ServiceError> {
        check_demos(&settings, &demos)?;
        let layouts: Vec<AgentLayout> = demos
            .agents
            .iter()
            .map(|d| AgentLayout {
                personal_dim: d.personal_dim,
                num_actions: d.num_actions as usize,
                encoding: InputEncoding::of(&settings.discriminator),
            })
            .collect();
        let views: Vec<DemoView> = demos.agents.iter().map(|d| d.view).collect();
        let restored = match &settings.service.checkpoint_dir {
            Some(dir) => persist::read_if_present(dir, &settings, &layouts)?,
            None => None,
        };
        let demos: Vec<Arc<AgentDemos>> = demos
            .agents
            .into_iter()
            .map(|d| hold_goals(&settings, d).map(Arc::new))
            .collect::<Result<_, _>>()?;
        let training = match restored {
            Some(r) => {
                tracing::info!(
                    model_version = r.version,
                    iteration = r.iteration,
                    "restored discriminators from checkpoint"
                );
                Training {
                    agents: r.agents,
                    demos,
                    version: r.version,
                    iteration: r.iteration,
                }
            }
            None => {
                let mut rng = derived_rng(settings.seed, INIT_STREAM, 0, 0);
                let agents = layouts
                    .iter()
                    .map(|l| {
                        let pair = DiscriminatorPair::new(l, &settings.discriminator, &mut rng);
                        AgentTrainer::new(*l, pair, &settings.discriminator)
                    })
                    .collect();
                Training {
                    agents,
                    demos,
                    version: 0,
                    iteration: 0,
                }
            }
        };
        let snapshot = SnapshotCell::new(training.snapshot(None));
        Ok(Discriminator {
            inner: Arc::new(Inner {
                limits: Limits {
                    max_rows: settings.service.max_rows_per_request as usize,
                },
                layouts,
                views,
                snapshot,
                training: Arc::new(tokio::sync::Mutex::new(training)),
                scorers: Mutex::new(Vec::new()),
                scoring_slots: tokio::sync::Semaphore::new(
                    std::thread::available_parallelism().map_or(1, |n| n.get()),
                ),
                metrics: Metrics::default(),
                settings,
            }),
        })
    }

    /// The settings the service runs with.
    pub fn settings(&self) -> &ServiceSettings {
        &self.inner.settings
    }

    /// The agents' layouts.
    pub fn layouts(&self) -> &[AgentLayout] {
        &self.inner.layouts
    }

    /// The current model version.
    pub fn model_version(&self) -> u64 {
        self.inner.snapshot.load().version
    }

    /// Request counters.
    pub fn metrics(&self) -> &Metrics {
        &self.inner.metrics
    }

    /// The largest message accepted or sent: `service.max_message_bytes`, or sized from the
    /// agents' layouts ([`pegmarl_core::config::sized_message_limit`]).
    pub fn message_limit(&self) -> usize {
        let layouts = &self.inner.layouts;
        let personal_dim = layouts.iter().map(|l| l.personal_dim).max().unwrap_or(1);
        self.inner
            .settings
            .service
            .message_limit(layouts.len(), personal_dim)
    }

    /// The tonic service with the configured message size limits.
    pub fn into_server(self) -> pb::discriminator_service_server::DiscriminatorServiceServer<Self> {
        let max = self.message_limit();
        // gzip both ways when the client asks for it (`grpc-encoding: gzip`,
        // `grpc-accept-encoding: gzip`); the size limit applies to the decompressed message.
        pb::discriminator_service_server::DiscriminatorServiceServer::new(self)
            .max_decoding_message_size(max)
            .max_encoding_message_size(max)
            .accept_compressed(tonic::codec::CompressionEncoding::Gzip)
            .send_compressed(tonic::codec::CompressionEncoding::Gzip)
    }

    /// Writes a checkpoint of every agent's weights and optimiser state into
    /// `service.checkpoint_dir`, atomically. Waits for a running `Update` to finish.
    pub async fn checkpoint(&self) -> Result<(PathBuf, u64), ServiceError> {
        let dir = self
            .inner
            .settings
            .service
            .checkpoint_dir
            .clone()
            .ok_or(ServiceError::NoCheckpointDir)?;
        let training = self.inner.training.clone().lock_owned().await;
        let settings = self.inner.settings.clone();
        let version = training.version;
        let path = tokio::task::spawn_blocking(move || persist::write(&dir, &settings, &training))
            .await
            .map_err(|e| ServiceError::Internal(format!("checkpoint task: {e}")))??;
        tracing::info!(path = %path.display(), model_version = version, "checkpoint written");
        Ok((path, version))
    }

    fn eta(&self, snapshot: &Snapshot, override_eta: Option<f64>) -> f64 {
        eta_at(
            &self.inner.settings.discriminator,
            snapshot.iteration,
            override_eta,
        )
    }

    fn info(&self) -> pb::InfoResponse {
        let snap = self.inner.snapshot.load();
        let s = &self.inner.settings;
        pb::InfoResponse {
            mode: proto_mode(s.mode) as i32,
            reward_form: proto_form(s.discriminator.reward_form) as i32,
            eta: self.eta(&snap, None),
            model_version: snap.version,
            agents: self
                .inner
                .layouts
                .iter()
                .zip(&snap.demo_counts)
                .enumerate()
                .map(|(i, (l, c))| pb::AgentInfo {
                    agent: i as u32,
                    personal_dim: l.personal_dim as u32,
                    num_actions: l.num_actions as u32,
                    demo_rows: c.rows,
                    demo_episodes: c.episodes,
                    view: proto_view(self.inner.views[i]) as i32,
                })
                .collect(),
            scenario: s.scenario.clone(),
            iteration: snap.iteration,
            max_rows_per_request: s.service.max_rows_per_request,
            max_message_bytes: self.message_limit() as u64,
        }
    }

    /// Scores a validated request with `snapshot`. Pure CPU work; allocates only the response.
    fn score(
        &self,
        snapshot: &Snapshot,
        req: &pb::ShapedRewardRequest,
        checked: CheckedShaped,
    ) -> pb::ShapedRewardResponse {
        let batch = req.batch.as_ref().expect("validated request has a batch");
        let agent = checked.batch.agent;
        let mut scorer = self
            .inner
            .scorers
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .pop()
            .unwrap_or_default();
        let rows = Rows {
            states: &batch.states,
            actions: &batch.actions,
            next_states: &batch.next_states,
        };
        scorer.score(&snapshot.models[agent], &self.inner.layouts[agent], &rows);
        let eta = self.eta(snapshot, checked.eta);
        let settings = &self.inner.settings;
        let params = RewardParams::new(settings.mode, &settings.discriminator, eta);
        let n = checked.batch.rows;
        let mut out = ShapedRows {
            shaped: Vec::with_capacity(n),
            d_behavior: Vec::with_capacity(n),
            d_transition: Vec::with_capacity(if checked.batch.has_next { n } else { 0 }),
        };
        shape_batch(
            &params,
            &req.env_rewards,
            &scorer.behavior_logits,
            &scorer.transition_logits,
            &mut out,
        );
        self.inner
            .scorers
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .push(scorer);
        pb::ShapedRewardResponse {
            agent: agent as u32,
            shaped_rewards: out.shaped,
            d_behavior: out.d_behavior,
            d_transition: out.d_transition,
            model_version: snapshot.version,
            eta,
            iteration: snapshot.iteration,
        }
    }

    /// `ShapedReward` without the gRPC wrapping: validation, then scoring inline or on a
    /// blocking thread depending on the batch size.
    async fn shaped_reward_inner(
        &self,
        req: pb::ShapedRewardRequest,
    ) -> Result<pb::ShapedRewardResponse, ServiceError> {
        let mode = self.inner.settings.mode;
        let checked = validate::check_shaped_request(
            &req,
            &self.inner.layouts,
            self.inner.limits,
            mode.uses_transition_discriminator(),
            mode != Mode::Magail,
        )?;
        let span = tracing::Span::current();
        span.record("agent", checked.batch.agent);
        span.record("rows", checked.batch.rows);
        let snapshot = self.inner.snapshot.load();
        span.record("model_version", snapshot.version);
        if checked.batch.rows <= self.inner.settings.service.inline_rows as usize {
            return Ok(self.score(&snapshot, &req, checked));
        }
        let _slot = self
            .inner
            .scoring_slots
            .acquire()
            .await
            .map_err(|e| ServiceError::Internal(format!("scoring slots: {e}")))?;
        let this = self.clone();
        tokio::task::spawn_blocking(move || this.score(&snapshot, &req, checked))
            .await
            .map_err(|e| ServiceError::Internal(format!("scoring task: {e}")))
    }

    async fn update_inner(
        &self,
        req: pb::UpdateRequest,
    ) -> Result<pb::UpdateResponse, ServiceError> {
        let checked = validate::check_update_request(&req, &self.inner.layouts, self.inner.limits)?;
        let (update, _) = self.train(checked, req.batches, None).await?;
        Ok(update)
    }

    /// `UpdateAndShape`: the `Update`, then every batch's shaped rewards from the logits the
    /// update computed with its new weights (the rows are not scored a second time).
    async fn update_and_shape_inner(
        &self,
        req: pb::UpdateAndShapeRequest,
    ) -> Result<pb::UpdateAndShapeResponse, ServiceError> {
        let mode = self.inner.settings.mode;
        let checked = validate::check_update_and_shape_request(
            &req,
            &self.inner.layouts,
            self.inner.limits,
            mode != Mode::Magail,
        )?;
        let (update, outcomes) = self
            .train(checked, req.batches, Some(req.env_rewards))
            .await?;
        let eta = eta_at(&self.inner.settings.discriminator, update.iteration, None);
        let shaped = outcomes
            .into_iter()
            .map(|o| {
                let out = o.shaped.expect("shaping was asked for");
                pb::ShapedRewardResponse {
                    agent: o.agent as u32,
                    shaped_rewards: out.shaped,
                    d_behavior: out.d_behavior,
                    d_transition: out.d_transition,
                    model_version: update.model_version,
                    eta,
                    iteration: update.iteration,
                }
            })
            .collect();
        Ok(pb::UpdateAndShapeResponse {
            update: Some(update),
            shaped,
        })
    }

    /// Trains on validated batches under the training lock (on a blocking thread), publishes
    /// the new snapshot and logs each agent's figures. With `env_rewards` every agent's rows
    /// are also shaped, with η of the iteration after the update.
    async fn train(
        &self,
        checked: Vec<CheckedBatch>,
        batches: Vec<pb::TransitionBatch>,
        env_rewards: Option<Vec<f32>>,
    ) -> Result<(pb::UpdateResponse, Vec<AgentOutcome>), ServiceError> {
        let rows: usize = checked.iter().map(|c| c.rows).sum();
        tracing::Span::current().record("rows", rows);
        let mut training = self.inner.training.clone().lock_owned().await;
        let this = self.clone();
        let (version, iteration, outcomes) = tokio::task::spawn_blocking(move || {
            let settings = &this.inner.settings;
            let eta = eta_at(&settings.discriminator, training.iteration + 1, None);
            let shaping = env_rewards.as_deref().map(|env_rewards| Shaping {
                params: RewardParams::new(settings.mode, &settings.discriminator, eta),
                env_rewards,
            });
            let outcomes = train_agents(&mut training, settings, &checked, &batches, shaping);
            let mut changed = vec![false; training.agents.len()];
            outcomes.iter().for_each(|o| changed[o.agent] = true);
            training.version += 1;
            training.iteration += 1;
            let previous = this.inner.snapshot.load();
            // Published while the training lock is held, so versions only grow.
            this.inner
                .snapshot
                .publish(training.snapshot(Some((&previous, &changed))));
            (training.version, training.iteration, outcomes)
        })
        .await
        .map_err(|e| ServiceError::Internal(format!("update task: {e}")))?;
        tracing::Span::current().record("model_version", version);
        for o in &outcomes {
            let s = &o.stats;
            tracing::info!(
                agent = o.agent,
                rows = o.rows,
                model_version = version,
                behavior_loss = s.behavior.loss,
                transition_loss = s.transition.loss,
                behavior_accuracy_policy = s.behavior.accuracy_policy,
                behavior_accuracy_expert = s.behavior.accuracy_expert,
                transition_accuracy_policy = s.transition.accuracy_policy,
                transition_accuracy_expert = s.transition.accuracy_expert,
                "discriminators updated"
            );
        }
        let update = pb::UpdateResponse {
            agents: outcomes
                .iter()
                .map(|o| proto_stats(o.agent, o.rows, &o.stats))
                .collect(),
            model_version: version,
            iteration,
        };
        Ok((update, outcomes))
    }

    async fn load_demonstrations_inner(
        &self,
        req: pb::LoadDemonstrationsRequest,
    ) -> Result<(pb::LoadDemonstrationsResponse, usize), ServiceError> {
        let agent = req.agent as usize;
        let Some(layout) = self.inner.layouts.get(agent).copied() else {
            return Err(ServiceError::invalid(
                "agent",
                None,
                format!(
                    "unknown agent {agent}, the service has {}",
                    pegmarl_core::env::spec::agent_ids_text(self.inner.layouts.len())
                ),
            ));
        };
        tracing::Span::current().record("agent", agent);
        let demos = match req.source {
            None => {
                return Err(ServiceError::invalid(
                    "source",
                    None,
                    "missing: give `path` or `rows`",
                ));
            }
            Some(pb::load_demonstrations_request::Source::Path(path)) => {
                self.demos_from_path(agent, layout, path).await?
            }
            Some(pb::load_demonstrations_request::Source::Rows(batch)) => {
                self.demos_from_rows(agent, layout, batch)?
            }
        };
        let rows = demos.rows();
        if rows == 0 {
            return Err(ServiceError::invalid(
                "source",
                None,
                "the demonstrations hold no row",
            ));
        }
        tracing::Span::current().record("rows", rows);
        let mut training = self.inner.training.lock().await;
        training.demos[agent] = Arc::new(demos);
        let previous = self.inner.snapshot.load();
        let unchanged = vec![false; training.agents.len()];
        self.inner
            .snapshot
            .publish(training.snapshot(Some((&previous, &unchanged))));
        tracing::info!(agent, rows, "demonstrations replaced");
        Ok((
            pb::LoadDemonstrationsResponse {
                agent: agent as u32,
                demo_rows: rows as u64,
                model_version: training.version,
            },
            rows,
        ))
    }

    /// Agent `agent`'s demonstrations read from the set at `path` under `service.demos_root`
    /// ([`demos_root`]), checked against the service's layout, with the configured goal holds.
    async fn demos_from_path(
        &self,
        agent: usize,
        layout: AgentLayout,
        path: String,
    ) -> Result<AgentDemos, ServiceError> {
        let root = self.inner.settings.service.demos_root.as_deref();
        let resolved = demos_root::resolve(root, &path)?;
        let demos = tokio::task::spawn_blocking(move || demos_root::read(&resolved, agent as u32))
            .await
            .map_err(|e| ServiceError::Internal(format!("demonstration reader: {e}")))??;
        let view = self.inner.views[agent];
        if demos.view != view {
            return Err(ServiceError::invalid(
                "path",
                None,
                format!(
                    "agent {agent} of {path} is in the `{}` view; the service's agent {agent} takes `{}` states",
                    demos.view.as_str(),
                    view.as_str()
                ),
            ));
        }
        if demos.personal_dim != layout.personal_dim
            || demos.num_actions as usize != layout.num_actions
        {
            return Err(ServiceError::invalid(
                "path",
                None,
                format!(
                    "agent {agent} of {path} has personal_dim = {}, num_actions = {}; the service's agent {agent} has {}, {}",
                    demos.personal_dim, demos.num_actions, layout.personal_dim, layout.num_actions
                ),
            ));
        }
        hold_goals(&self.inner.settings, demos)
    }

    /// Agent `agent`'s demonstrations from inline rows (no rewards or episode ends), validated
    /// like any batch.
    fn demos_from_rows(
        &self,
        agent: usize,
        layout: AgentLayout,
        batch: pb::TransitionBatch,
    ) -> Result<AgentDemos, ServiceError> {
        if batch.agent as usize != agent {
            return Err(ServiceError::invalid(
                "rows.agent",
                None,
                format!("{} differs from the request's agent {agent}", batch.agent),
            ));
        }
        let c =
            validate::check_batch(&batch, "rows", &self.inner.layouts, self.inner.limits, true)?;
        let mut d = AgentDemos::new(
            &self.inner.settings.scenario,
            agent as u32,
            layout.personal_dim,
            layout.num_actions as u32,
            "inline",
        );
        d.view = self.inner.views[agent];
        d.states = batch.states;
        d.actions = batch.actions;
        d.next_states = batch.next_states;
        d.rewards = vec![0.0; c.rows];
        d.dones = vec![false; c.rows];
        Ok(d)
    }
}

fn proto_stats(agent: usize, rows: usize, s: &UpdateStats) -> pb::AgentUpdateStats {
    pb::AgentUpdateStats {
        agent: agent as u32,
        behavior_loss: s.behavior.loss,
        transition_loss: s.transition.loss,
        behavior_accuracy_policy: s.behavior.accuracy_policy,
        behavior_accuracy_expert: s.behavior.accuracy_expert,
        transition_accuracy_policy: s.transition.accuracy_policy,
        transition_accuracy_expert: s.transition.accuracy_expert,
        behavior_d_policy_mean: s.behavior.d_policy_mean,
        transition_d_policy_mean: s.transition.d_policy_mean,
        policy_rows: rows as u64,
        gradient_steps: s.gradient_steps,
        behavior_gradient_penalty: s.behavior.gradient_penalty,
        transition_gradient_penalty: s.transition.gradient_penalty,
    }
}

/// The wire form of a state view.
pub fn proto_view(v: DemoView) -> pb::StateView {
    match v {
        DemoView::Personal => pb::StateView::Personal,
        DemoView::Observation => pb::StateView::Observation,
    }
}

/// The proto enum of a mode.
pub fn proto_mode(m: Mode) -> pb::Mode {
    match m {
        Mode::Mappo => pb::Mode::Mappo,
        Mode::Magail => pb::Mode::Magail,
        Mode::Dm2 => pb::Mode::Dm2,
        Mode::Pegmarl => pb::Mode::Pegmarl,
    }
}

/// The proto enum of a reward form.
pub fn proto_form(f: RewardForm) -> pb::RewardForm {
    match f {
        RewardForm::NegLogOneMinusD => pb::RewardForm::NegLogOneMinusD,
        RewardForm::Logit => pb::RewardForm::Logit,
    }
}

/// Counts and logs the outcome of one request and maps the error to a status.
fn finish<T>(
    timer: crate::metrics::RequestTimer<'_>,
    rows: usize,
    result: Result<T, ServiceError>,
) -> Result<Response<T>, Status> {
    match result {
        Ok(v) => {
            timer.finish(rows, true);
            Ok(Response::new(v))
        }
        Err(e) => {
            timer.finish(0, false);
            tracing::warn!(error = %e, "request rejected");
            Err(e.into())
        }
    }
}

type ShapedStream =
    Pin<Box<dyn Stream<Item = Result<pb::ShapedRewardResponse, Status>> + Send + 'static>>;

#[tonic::async_trait]
impl pb::discriminator_service_server::DiscriminatorService for Discriminator {
    async fn info(
        &self,
        _req: Request<pb::InfoRequest>,
    ) -> Result<Response<pb::InfoResponse>, Status> {
        let timer = self.inner.metrics.start(Rpc::Info);
        let span = tracing::debug_span!("rpc", rpc = "Info");
        let _g = span.enter();
        finish(timer, 0, Ok(self.info()))
    }

    async fn update(
        &self,
        req: Request<pb::UpdateRequest>,
    ) -> Result<Response<pb::UpdateResponse>, Status> {
        let timer = self.inner.metrics.start(Rpc::Update);
        let span = tracing::info_span!(
            "rpc",
            rpc = "Update",
            rows = field::Empty,
            model_version = field::Empty
        );
        let result = self.update_inner(req.into_inner()).instrument(span).await;
        let rows = result
            .as_ref()
            .map_or(0, |r| r.agents.iter().map(|a| a.policy_rows as usize).sum());
        finish(timer, rows, result)
    }

    async fn update_and_shape(
        &self,
        req: Request<pb::UpdateAndShapeRequest>,
    ) -> Result<Response<pb::UpdateAndShapeResponse>, Status> {
        let timer = self.inner.metrics.start(Rpc::UpdateAndShape);
        let span = tracing::info_span!(
            "rpc",
            rpc = "UpdateAndShape",
            rows = field::Empty,
            model_version = field::Empty
        );
        let result = self
            .update_and_shape_inner(req.into_inner())
            .instrument(span)
            .await;
        let rows = result.as_ref().map_or(0, |r| {
            r.update
                .as_ref()
                .map_or(0, |u| u.agents.iter().map(|a| a.policy_rows as usize).sum())
        });
        finish(timer, rows, result)
    }

    async fn shaped_reward(
        &self,
        req: Request<pb::ShapedRewardRequest>,
    ) -> Result<Response<pb::ShapedRewardResponse>, Status> {
        let timer = self.inner.metrics.start(Rpc::ShapedReward);
        let span = tracing::debug_span!(
            "rpc",
            rpc = "ShapedReward",
            agent = field::Empty,
            rows = field::Empty,
            model_version = field::Empty
        );
        let result = self
            .shaped_reward_inner(req.into_inner())
            .instrument(span)
            .await;
        let rows = result.as_ref().map_or(0, |r| r.shaped_rewards.len());
        finish(timer, rows, result)
    }

    type ShapedRewardStreamStream = ShapedStream;

    async fn shaped_reward_stream(
        &self,
        req: Request<Streaming<pb::ShapedRewardRequest>>,
    ) -> Result<Response<Self::ShapedRewardStreamStream>, Status> {
        let mut inbound = req.into_inner();
        let this = self.clone();
        let outbound = async_stream_of(move |tx| async move {
            let mut index = 0usize;
            while let Some(message) = inbound.next().await {
                let message = match message {
                    Ok(m) => m,
                    Err(status) => {
                        let _ = tx.send(Err(status)).await;
                        return;
                    }
                };
                let timer = this.inner.metrics.start(Rpc::ShapedRewardStream);
                let span = tracing::debug_span!(
                    "rpc",
                    rpc = "ShapedRewardStream",
                    message = index,
                    agent = field::Empty,
                    rows = field::Empty,
                    model_version = field::Empty
                );
                let result = this.shaped_reward_inner(message).instrument(span).await;
                let rows = result.as_ref().map_or(0, |r| r.shaped_rewards.len());
                let failed = result.is_err();
                let item = finish(timer, rows, result)
                    .map(Response::into_inner)
                    .map_err(|s| {
                        Status::new(s.code(), format!("message {index}: {}", s.message()))
                    });
                if tx.send(item).await.is_err() || failed {
                    // The client went away, or the stream ends at the first invalid message.
                    return;
                }
                index += 1;
            }
        });
        Ok(Response::new(outbound))
    }

    async fn load_demonstrations(
        &self,
        req: Request<pb::LoadDemonstrationsRequest>,
    ) -> Result<Response<pb::LoadDemonstrationsResponse>, Status> {
        let timer = self.inner.metrics.start(Rpc::LoadDemonstrations);
        let span = tracing::info_span!(
            "rpc",
            rpc = "LoadDemonstrations",
            agent = field::Empty,
            rows = field::Empty
        );
        let result = self
            .load_demonstrations_inner(req.into_inner())
            .instrument(span)
            .await;
        match result {
            Ok((resp, rows)) => finish(timer, rows, Ok(resp)),
            Err(e) => finish::<pb::LoadDemonstrationsResponse>(timer, 0, Err(e)),
        }
    }

    async fn checkpoint(
        &self,
        _req: Request<pb::CheckpointRequest>,
    ) -> Result<Response<pb::CheckpointResponse>, Status> {
        let timer = self.inner.metrics.start(Rpc::Checkpoint);
        let span = tracing::info_span!("rpc", rpc = "Checkpoint");
        let result =
            Discriminator::checkpoint(self)
                .instrument(span)
                .await
                .map(|(path, model_version)| pb::CheckpointResponse {
                    path: path.display().to_string(),
                    model_version,
                });
        finish(timer, 0, result)
    }
}

/// A response stream fed by a task through a bounded channel (backpressure: the task waits
/// while the client is slow to read).
fn async_stream_of<F, Fut>(body: F) -> ShapedStream
where
    F: FnOnce(tokio::sync::mpsc::Sender<Result<pb::ShapedRewardResponse, Status>>) -> Fut,
    Fut: Future<Output = ()> + Send + 'static,
{
    let (tx, rx) = tokio::sync::mpsc::channel(4);
    tokio::spawn(body(tx));
    Box::pin(tokio_stream::wrappers::ReceiverStream::new(rx))
}

//! Request validation: every check names the request field and, where one row is at fault, the
//! row, so that a client can find its bug. Nothing here allocates per row.

use crate::error::ServiceError;
use crate::model::AgentLayout;
use pegmarl_core::config::MAX_ETA;
use pegmarl_proto::discriminator::v1::{
    ShapedRewardRequest, TransitionBatch, UpdateAndShapeRequest, UpdateRequest,
};

/// Per-request limits from the service config.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// Largest number of rows in one batch (`service.max_rows_per_request`).
    pub max_rows: usize,
}

/// A batch that passed [`check_batch`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CheckedBatch {
    /// Agent index (known to the service).
    pub agent: usize,
    /// Number of rows.
    pub rows: usize,
    /// Whether next states are present.
    pub has_next: bool,
}

fn first_non_finite(values: &[f32]) -> Option<usize> {
    values.iter().position(|v| !v.is_finite())
}

/// Largest |environment reward| a `ShapedReward` request may carry: with η ≤
/// [`MAX_ETA`] and the clamped discriminator term, every shaped reward stays a finite `f32`.
pub const MAX_ABS_ENV_REWARD: f32 = 1e12;

/// Checks one packed batch against the agents' layouts. `field` is the batch's path in the
/// request (`batch`, `batches[2]`, `rows`); `next_required` makes `next_states` mandatory.
pub fn check_batch(
    batch: &TransitionBatch,
    field: &str,
    layouts: &[AgentLayout],
    limits: Limits,
    next_required: bool,
) -> Result<CheckedBatch, ServiceError> {
    let agent = batch.agent as usize;
    let layout = agent_layout(layouts, agent, field)?;
    let rows = check_row_count(batch.actions.len(), field, limits)?;
    let has_next = !batch.next_states.is_empty();
    let expected = rows * layout.personal_dim;
    for (name, values, present) in [
        ("states", &batch.states, true),
        ("next_states", &batch.next_states, has_next || next_required),
    ] {
        if present && values.len() != expected {
            return Err(ServiceError::invalid(
                format!("{field}.{name}"),
                None,
                format!(
                    "{} values, expected rows × personal_dim = {rows} × {} = {expected} (agent {agent})",
                    values.len(),
                    layout.personal_dim
                ),
            ));
        }
    }
    check_actions(&batch.actions, field, agent, layout.num_actions)?;
    for (name, values) in [
        ("states", &batch.states),
        ("next_states", &batch.next_states),
    ] {
        check_finite(values, &format!("{field}.{name}"), layout.personal_dim)?;
    }
    Ok(CheckedBatch {
        agent,
        rows,
        has_next,
    })
}

/// The layout of `agent`, or an error naming `field.agent`.
fn agent_layout<'a>(
    layouts: &'a [AgentLayout],
    agent: usize,
    field: &str,
) -> Result<&'a AgentLayout, ServiceError> {
    layouts.get(agent).ok_or_else(|| {
        ServiceError::invalid(
            format!("{field}.agent"),
            None,
            format!(
                "unknown agent {agent}, the service has {}",
                pegmarl_core::env::spec::agent_ids_text(layouts.len())
            ),
        )
    })
}

/// A batch has at least one row and at most `limits.max_rows`.
fn check_row_count(rows: usize, field: &str, limits: Limits) -> Result<usize, ServiceError> {
    if rows == 0 {
        return Err(ServiceError::invalid(
            format!("{field}.actions"),
            None,
            "empty batch: 0 rows",
        ));
    }
    if rows > limits.max_rows {
        return Err(ServiceError::invalid(
            format!("{field}.actions"),
            None,
            format!(
                "{rows} rows exceed the limit of {} rows per request (service.max_rows_per_request)",
                limits.max_rows
            ),
        ));
    }
    Ok(rows)
}

/// Every action is below `num_actions`; the error names the first row that is not.
fn check_actions(
    actions: &[u32],
    field: &str,
    agent: usize,
    num_actions: usize,
) -> Result<(), ServiceError> {
    match actions.iter().position(|&a| a as usize >= num_actions) {
        Some(row) => Err(ServiceError::invalid(
            format!("{field}.actions"),
            Some(row),
            format!(
                "action {} out of range, agent {agent} has {num_actions} actions",
                actions[row]
            ),
        )),
        None => Ok(()),
    }
}

/// Every value of a row-major `[rows][dim]` array is finite; the error names row and column.
fn check_finite(values: &[f32], field: &str, dim: usize) -> Result<(), ServiceError> {
    match first_non_finite(values) {
        Some(i) => Err(ServiceError::invalid(
            field.to_owned(),
            Some(i / dim),
            format!("value {} (column {}) is not finite", values[i], i % dim),
        )),
        None => Ok(()),
    }
}

/// A `ShapedReward` request that passed [`check_shaped_request`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CheckedShaped {
    /// The batch.
    pub batch: CheckedBatch,
    /// Whether environment rewards were given (they may be omitted in `magail` mode only).
    pub has_env_rewards: bool,
    /// η override of the request.
    pub eta: Option<f64>,
}

/// Checks a `ShapedReward` request. `needs_next` and `needs_env_reward` follow the mode
/// (`pegmarl` needs next states; every mode but `magail` needs the environment reward).
pub fn check_shaped_request(
    req: &ShapedRewardRequest,
    layouts: &[AgentLayout],
    limits: Limits,
    needs_next: bool,
    needs_env_reward: bool,
) -> Result<CheckedShaped, ServiceError> {
    let Some(batch) = &req.batch else {
        return Err(ServiceError::invalid("batch", None, "missing"));
    };
    let checked = check_batch(batch, "batch", layouts, limits, needs_next)?;
    let has_env_rewards = !req.env_rewards.is_empty();
    check_env_rewards(&req.env_rewards, checked.rows, needs_env_reward)?;
    if let Some(eta) = req.eta
        && !(eta.is_finite() && (0.0..=MAX_ETA).contains(&eta))
    {
        return Err(ServiceError::invalid(
            "eta",
            None,
            format!("{eta} must be finite and in [0, {MAX_ETA:e}]"),
        ));
    }
    Ok(CheckedShaped {
        batch: checked,
        has_env_rewards,
        eta: req.eta,
    })
}

/// Checks a request's `env_rewards`: one per row (may be empty unless `needed`), each finite
/// and within [`MAX_ABS_ENV_REWARD`].
fn check_env_rewards(env_rewards: &[f32], rows: usize, needed: bool) -> Result<(), ServiceError> {
    if (!env_rewards.is_empty() || needed) && env_rewards.len() != rows {
        return Err(ServiceError::invalid(
            "env_rewards",
            None,
            format!(
                "{} values, expected one per row ({} rows)",
                env_rewards.len(),
                rows
            ),
        ));
    }
    if let Some(row) = first_non_finite(env_rewards) {
        return Err(ServiceError::invalid(
            "env_rewards",
            Some(row),
            format!("value {} is not finite", env_rewards[row]),
        ));
    }
    if let Some(row) = env_rewards
        .iter()
        .position(|r| r.abs() > MAX_ABS_ENV_REWARD)
    {
        return Err(ServiceError::invalid(
            "env_rewards",
            Some(row),
            format!(
                "value {} is outside [-{MAX_ABS_ENV_REWARD:e}, {MAX_ABS_ENV_REWARD:e}]",
                env_rewards[row]
            ),
        ));
    }
    Ok(())
}

/// Checks an `Update` request: at least one batch, each valid with next states, each agent at
/// most once.
pub fn check_update_request(
    req: &UpdateRequest,
    layouts: &[AgentLayout],
    limits: Limits,
) -> Result<Vec<CheckedBatch>, ServiceError> {
    check_update_batches(&req.batches, layouts, limits)
}

/// The batches of an `Update` or `UpdateAndShape`: at least one, each valid with next states,
/// each agent at most once.
fn check_update_batches(
    batches: &[TransitionBatch],
    layouts: &[AgentLayout],
    limits: Limits,
) -> Result<Vec<CheckedBatch>, ServiceError> {
    if batches.is_empty() {
        return Err(ServiceError::invalid(
            "batches",
            None,
            "empty request: no agent batch",
        ));
    }
    let mut seen = vec![false; layouts.len()];
    let mut checked = Vec::with_capacity(batches.len());
    for (i, batch) in batches.iter().enumerate() {
        let c = check_batch(batch, &format!("batches[{i}]"), layouts, limits, true)?;
        if std::mem::replace(&mut seen[c.agent], true) {
            return Err(ServiceError::invalid(
                format!("batches[{i}].agent"),
                None,
                format!("agent {} appears more than once", c.agent),
            ));
        }
        checked.push(c);
    }
    Ok(checked)
}

/// Checks an `UpdateAndShape` request: its batches as an `Update`'s, every batch with the rows
/// of the first, and one team reward per row (required unless `needs_env_reward` is false).
pub fn check_update_and_shape_request(
    req: &UpdateAndShapeRequest,
    layouts: &[AgentLayout],
    limits: Limits,
    needs_env_reward: bool,
) -> Result<Vec<CheckedBatch>, ServiceError> {
    let checked = check_update_batches(&req.batches, layouts, limits)?;
    let rows = checked[0].rows;
    if let Some((i, c)) = checked.iter().enumerate().find(|(_, c)| c.rows != rows) {
        return Err(ServiceError::invalid(
            format!("batches[{i}].actions"),
            None,
            format!(
                "{} rows, expected the {rows} rows of batches[0]: the team reward is shared",
                c.rows
            ),
        ));
    }
    check_env_rewards(&req.env_rewards, rows, needs_env_reward)?;
    Ok(checked)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::InputEncoding;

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
    const LIMITS: Limits = Limits { max_rows: 4 };

    fn batch(agent: u32, rows: usize) -> TransitionBatch {
        TransitionBatch {
            agent,
            states: vec![0.5; rows * 2],
            actions: vec![1; rows],
            next_states: vec![0.5; rows * 2],
        }
    }

    fn message(r: Result<CheckedBatch, ServiceError>) -> String {
        r.unwrap_err().to_string()
    }

    #[test]
    fn a_good_batch_passes() {
        let c = check_batch(&batch(1, 3), "batch", &LAYOUTS, LIMITS, true).unwrap();
        assert_eq!((c.agent, c.rows, c.has_next), (1, 3, true));
    }

    #[test]
    fn every_bad_field_is_named_with_its_row() {
        let check = |b: &TransitionBatch| message(check_batch(b, "batch", &LAYOUTS, LIMITS, true));
        assert!(
            check(&batch(2, 1)).starts_with(
                "batch.agent: unknown agent 2, the service has agents 0 to 1 (2 agents)"
            )
        );
        assert!(check(&batch(0, 0)).starts_with("batch.actions: empty batch"));
        assert!(check(&batch(0, 5)).starts_with("batch.actions: 5 rows exceed"));
        let mut b = batch(0, 2);
        b.states.pop();
        assert!(
            check(&b).starts_with("batch.states: 3 values, expected"),
            "{}",
            check(&b)
        );
        let mut b = batch(0, 2);
        b.next_states.clear();
        assert!(check(&b).starts_with("batch.next_states: 0 values"));
        let mut b = batch(0, 3);
        b.actions[2] = 5;
        assert!(check(&b).starts_with("batch.actions row 2: action 5 out of range"));
        let mut b = batch(0, 3);
        b.states[3] = f32::NAN;
        assert!(
            check(&b).starts_with("batch.states row 1: value NaN (column 1)"),
            "{}",
            check(&b)
        );
        let mut b = batch(0, 3);
        b.next_states[4] = f32::INFINITY;
        assert!(check(&b).starts_with("batch.next_states row 2: value inf"));
    }

    #[test]
    fn next_states_are_optional_when_not_required() {
        let mut b = batch(0, 2);
        b.next_states.clear();
        let c = check_batch(&b, "batch", &LAYOUTS, LIMITS, false).unwrap();
        assert!(!c.has_next);
    }

    #[test]
    fn shaped_request_checks_rewards_and_eta() {
        let mut req = ShapedRewardRequest {
            batch: Some(batch(0, 2)),
            env_rewards: vec![0.0, 1.0],
            eta: None,
        };
        check_shaped_request(&req, &LAYOUTS, LIMITS, true, true).unwrap();
        req.env_rewards[1] = f32::NEG_INFINITY;
        let e = check_shaped_request(&req, &LAYOUTS, LIMITS, true, true).unwrap_err();
        assert!(e.to_string().starts_with("env_rewards row 1:"), "{e}");
        req.env_rewards.clear();
        let e = check_shaped_request(&req, &LAYOUTS, LIMITS, true, true).unwrap_err();
        assert!(e.to_string().starts_with("env_rewards: 0 values"), "{e}");
        // magail ignores the environment reward, so it may be left out.
        check_shaped_request(&req, &LAYOUTS, LIMITS, false, false).unwrap();
        req.eta = Some(f64::NAN);
        let e = check_shaped_request(&req, &LAYOUTS, LIMITS, false, false).unwrap_err();
        assert!(e.to_string().starts_with("eta:"), "{e}");
        // Finite but unbounded values would make r̂ infinite: the outside client's η = 1e39.
        req.eta = Some(1e39);
        let e = check_shaped_request(&req, &LAYOUTS, LIMITS, false, false).unwrap_err();
        assert!(e.to_string().contains("in [0, 1e6]"), "{e}");
        req.eta = Some(MAX_ETA);
        check_shaped_request(&req, &LAYOUTS, LIMITS, false, false).unwrap();
        req.env_rewards = vec![0.0, 3.0e38];
        let e = check_shaped_request(&req, &LAYOUTS, LIMITS, true, true).unwrap_err();
        assert!(e.to_string().starts_with("env_rewards row 1:"), "{e}");
        req.env_rewards = vec![-MAX_ABS_ENV_REWARD, MAX_ABS_ENV_REWARD];
        check_shaped_request(&req, &LAYOUTS, LIMITS, true, true).unwrap();
    }

    #[test]
    fn update_rejects_duplicates_and_empty_requests() {
        let req = UpdateRequest { batches: vec![] };
        assert!(check_update_request(&req, &LAYOUTS, LIMITS).is_err());
        let req = UpdateRequest {
            batches: vec![batch(1, 1), batch(1, 2)],
        };
        let e = check_update_request(&req, &LAYOUTS, LIMITS).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("batches[1].agent: agent 1 appears more than once"),
            "{e}"
        );
        let mut bad = batch(0, 2);
        bad.actions[1] = 9;
        let req = UpdateRequest {
            batches: vec![batch(1, 1), bad],
        };
        let e = check_update_request(&req, &LAYOUTS, LIMITS).unwrap_err();
        assert!(
            e.to_string().starts_with("batches[1].actions row 1:"),
            "{e}"
        );
    }
}

//! Shaped-reward math (DESIGN §3), as pure functions of the discriminator logits.
//!
//! | mode | shaped reward |
//! |---|---|
//! | `mappo` | `r` |
//! | `magail` | `T(D_φ)` |
//! | `dm2` | `r + η·T(D_φ)` |
//! | `pegmarl` | `r + η·D_φ̄·T(D_φ)` |
//!
//! with `T(D) = −log(1 − D)` (`neg_log_one_minus_d`) or `T(D) = log D − log(1 − D)` (`logit`).
//!
//! The discriminators output logits `l` with `D = σ(l)`. Both forms are computed from the logit,
//! never from `D`, so nothing loses precision near 0 or 1: `−log(1 − σ(l)) = softplus(l)` and
//! `log σ(l) − log(1 − σ(l)) = l`. Clamping `D` to `[c, 1 − c]` before the log is the same as
//! clamping the logit to `[−L, L]` with `L = log((1 − c)/c)`, which keeps every reward finite.

use pegmarl_core::config::DiscriminatorConfig;
use pegmarl_core::mode::{Mode, RewardForm};

/// Everything the shaped reward of one request depends on besides the per-row values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RewardParams {
    /// Algorithm mode.
    pub mode: Mode,
    /// Reward form of the discriminator term.
    pub form: RewardForm,
    /// η of this request (from the schedule or the request's override).
    pub eta: f32,
    /// Logit bound `L` equivalent to clamping `D` to `[c, 1 − c]`; see [`logit_bound`].
    pub logit_bound: f32,
}

impl RewardParams {
    /// The parameters of `mode` under `cfg` (reward form, `d_clamp`) with η = `eta`.
    pub fn new(mode: Mode, cfg: &DiscriminatorConfig, eta: f64) -> Self {
        RewardParams {
            mode,
            form: cfg.reward_form,
            eta: eta as f32,
            logit_bound: logit_bound(cfg.d_clamp),
        }
    }
}

/// η after `iteration` updates: `eta_override` (a request's own η) if given, else
/// `cfg.eta` on `cfg.eta_schedule`.
pub fn eta_at(cfg: &DiscriminatorConfig, iteration: u64, eta_override: Option<f64>) -> f64 {
    eta_override.unwrap_or_else(|| cfg.eta_schedule.eta_at(cfg.eta, iteration))
}

/// `L = log((1 − c)/c)`: clamping the logit to `[−L, L]` clamps `σ(l)` to `[c, 1 − c]`.
pub fn logit_bound(d_clamp: f64) -> f32 {
    ((1.0 - d_clamp) / d_clamp).ln() as f32
}

/// Numerically stable `σ(l) = 1 / (1 + e^(−l))`.
pub fn sigmoid(logit: f32) -> f32 {
    if logit >= 0.0 {
        1.0 / (1.0 + (-logit).exp())
    } else {
        let e = logit.exp();
        e / (1.0 + e)
    }
}

/// Numerically stable `softplus(l) = log(1 + e^l) = −log(1 − σ(l))`.
pub fn softplus(logit: f32) -> f32 {
    logit.max(0.0) + (-logit.abs()).exp().ln_1p()
}

/// The discriminator term `T(D)` for `D = σ(logit)` clamped to `[c, 1 − c]`.
pub fn discriminator_term(form: RewardForm, logit: f32, logit_bound: f32) -> f32 {
    let l = logit.clamp(-logit_bound, logit_bound);
    match form {
        RewardForm::NegLogOneMinusD => softplus(l),
        RewardForm::Logit => l,
    }
}

/// Shaped reward of one row from the environment reward and the two logits.
///
/// `transition_logit` is only read in `pegmarl` mode.
pub fn shaped_reward(
    params: &RewardParams,
    env_reward: f32,
    behavior_logit: f32,
    transition_logit: f32,
) -> f32 {
    let term = || discriminator_term(params.form, behavior_logit, params.logit_bound);
    match params.mode {
        Mode::Mappo => env_reward,
        Mode::Magail => term(),
        Mode::Dm2 => env_reward + params.eta * term(),
        Mode::Pegmarl => env_reward + params.eta * sigmoid(transition_logit) * term(),
    }
}

/// Shaped rewards and `D` values of a batch, written into `out`.
///
/// `env_rewards` may be empty in `magail` mode (the environment reward is not used) and
/// `transition_logits` may be empty outside `pegmarl` mode (then `out.d_transition` stays empty).
/// Every output vector is cleared first and keeps its capacity.
pub fn shape_batch(
    params: &RewardParams,
    env_rewards: &[f32],
    behavior_logits: &[f32],
    transition_logits: &[f32],
    out: &mut ShapedRows,
) {
    let rows = behavior_logits.len();
    out.shaped.clear();
    out.d_behavior.clear();
    out.d_transition.clear();
    out.d_behavior
        .extend(behavior_logits.iter().map(|&l| sigmoid(l)));
    out.d_transition
        .extend(transition_logits.iter().map(|&l| sigmoid(l)));
    out.shaped.extend((0..rows).map(|r| {
        let env = env_rewards.get(r).copied().unwrap_or(0.0);
        let t = transition_logits.get(r).copied().unwrap_or(0.0);
        shaped_reward(params, env, behavior_logits[r], t)
    }));
}

/// Per-row outputs of [`shape_batch`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ShapedRows {
    /// Shaped reward per row.
    pub shaped: Vec<f32>,
    /// `D_φ(s, a)` per row (unclamped).
    pub d_behavior: Vec<f32>,
    /// `D_φ̄(s, a, s')` per row (unclamped); empty when no next states were given.
    pub d_transition: Vec<f32>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn logit(d: f64) -> f32 {
        (d / (1.0 - d)).ln() as f32
    }

    fn params(mode: Mode, form: RewardForm) -> RewardParams {
        RewardParams {
            mode,
            form,
            eta: 0.05,
            logit_bound: logit_bound(1e-6),
        }
    }

    fn close(a: f32, b: f64) {
        assert!(
            (f64::from(a) - b).abs() <= 1e-5 * b.abs().max(1.0),
            "{a} vs {b}"
        );
    }

    // Hand-computed: D_φ = 0.8, D_φ̄ = 0.25, r = 1, η = 0.05.
    //   −log(1 − 0.8) = log 5 = 1.6094379
    //   log 0.8 − log 0.2 = log 4 = 1.3862944
    #[test]
    fn every_mode_and_form_on_hand_computed_values() {
        let (lb, lt, r) = (logit(0.8), logit(0.25), 1.0);
        use Mode::*;
        use RewardForm::*;
        let cases = [
            (Mappo, NegLogOneMinusD, 1.0),
            (Mappo, Logit, 1.0),
            (Magail, NegLogOneMinusD, 1.609_437_9),
            (Magail, Logit, 1.386_294_4),
            (Dm2, NegLogOneMinusD, 1.0 + 0.05 * 1.609_437_9),
            (Dm2, Logit, 1.0 + 0.05 * 1.386_294_4),
            (Pegmarl, NegLogOneMinusD, 1.0 + 0.05 * 0.25 * 1.609_437_9),
            (Pegmarl, Logit, 1.0 + 0.05 * 0.25 * 1.386_294_4),
        ];
        for (mode, form, want) in cases {
            close(shaped_reward(&params(mode, form), r, lb, lt), want);
        }
    }

    #[test]
    fn d_one_half_gives_log_two_and_zero_logit() {
        close(
            discriminator_term(RewardForm::NegLogOneMinusD, 0.0, 13.8),
            std::f64::consts::LN_2,
        );
        close(discriminator_term(RewardForm::Logit, 0.0, 13.8), 0.0);
        // D = 0.1: −log 0.9 = 0.1053605, log(1/9) = −2.1972246 (the logit form can be negative).
        close(
            discriminator_term(RewardForm::NegLogOneMinusD, logit(0.1), 13.8),
            0.105_360_5,
        );
        close(
            discriminator_term(RewardForm::Logit, logit(0.1), 13.8),
            -2.197_224_6,
        );
    }

    #[test]
    fn clamping_keeps_rewards_finite_and_matches_clamped_d() {
        let c: f64 = 1e-6;
        let p = params(Mode::Magail, RewardForm::NegLogOneMinusD);
        // D → 1 would give +∞; clamped to 1 − c it gives −log(c).
        let got = shaped_reward(&p, 0.0, 1e4, 0.0);
        close(got, -c.ln());
        let p = params(Mode::Magail, RewardForm::Logit);
        close(shaped_reward(&p, 0.0, -1e4, 0.0), (c / (1.0 - c)).ln());
        assert!(shaped_reward(&p, 0.0, f32::MAX, 0.0).is_finite());
    }

    #[test]
    fn sigmoid_and_softplus_are_stable() {
        assert_eq!(sigmoid(-200.0), 0.0);
        assert_eq!(sigmoid(200.0), 1.0);
        close(sigmoid(logit(0.3)), 0.3);
        close(softplus(50.0), 50.0);
        close(softplus(-50.0), (-50.0f64).exp());
    }

    #[test]
    fn batch_matches_rows_and_handles_missing_columns() {
        let p = params(Mode::Dm2, RewardForm::NegLogOneMinusD);
        let mut out = ShapedRows::default();
        shape_batch(&p, &[1.0, 2.0], &[0.0, logit(0.8)], &[], &mut out);
        close(out.shaped[0], 1.0 + 0.05 * std::f64::consts::LN_2);
        close(out.shaped[1], 2.0 + 0.05 * 1.609_437_9);
        close(out.d_behavior[1], 0.8);
        assert!(out.d_transition.is_empty());
        let p = params(Mode::Magail, RewardForm::NegLogOneMinusD);
        shape_batch(&p, &[], &[logit(0.8)], &[logit(0.25)], &mut out);
        close(out.shaped[0], 1.609_437_9);
        close(out.d_transition[0], 0.25);
    }

    /// The largest inputs a request may carry — η = `MAX_ETA`, |r| = `MAX_ABS_ENV_REWARD`, the
    /// smallest `d_clamp` a config accepts, saturated logits — still give finite rewards.
    #[test]
    fn every_accepted_input_gives_a_finite_reward() {
        use crate::validate::MAX_ABS_ENV_REWARD;
        use pegmarl_core::config::MAX_ETA;
        for d_clamp in [1e-6, f64::MIN_POSITIVE] {
            let cfg = DiscriminatorConfig {
                d_clamp,
                ..DiscriminatorConfig::default()
            };
            for mode in [Mode::Dm2, Mode::Pegmarl, Mode::Magail] {
                let params = RewardParams::new(mode, &cfg, MAX_ETA);
                for r in [-MAX_ABS_ENV_REWARD, MAX_ABS_ENV_REWARD] {
                    for l in [f32::MAX, -f32::MAX, 0.0] {
                        let v = shaped_reward(&params, r, l, l);
                        assert!(v.is_finite(), "{mode:?} d_clamp {d_clamp} r {r} l {l}: {v}");
                    }
                }
            }
        }
    }
}

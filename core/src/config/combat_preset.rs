//! The presets of the SMAX combat maps: the DM2 hyperparameters of the paper's Tables (IPPO and
//! GAIL), which PegMARL shares there (the paper runs both with DM2's settings).
//!
//! What maps one to one: PPO epochs (10 on 5m_vs_6m, 15 on 3s_vs_4z), clip (0.05 / 0.2), the
//! policy head's init gain 0.01, Adam's learning rate 5e-4 (DM2: lr and critic lr 5e-4), one
//! minibatch per epoch (DM2 trains on 1,023 of its 1,024 buffered episodes at once), γ 0.99, the
//! max gradient norm 10, η = the GAIL reward coefficient (0.3 / 0.05).
//!
//! What DM2 counts in episodes is mapped to env steps with ≈ 50 steps per episode (20 joint
//! episodes of the 3s_vs_4z check of scripts/experiments/joint.sh had 1,029 rows):
//! - DM2's IPPO updates once its buffer holds 1,024 episodes: `ppo.buffer_steps` = 51,200.
//! - Each update, DM2's GAIL takes `gail_epoch` = 120 gradient steps, each on a random batch of
//!   64 policy and 64 expert episodes (≈ 3,200 rows each) — about 7.5 passes over an
//!   iteration's 51,200 policy rows: `discriminator.epochs` = 8 with `discriminator.batch_size`
//!   = 3,200 (128 gradient steps per iteration).
//!
//! Not mapped: DM2's recurrent (GRU) policies (here MLPs of `ppo.hidden`), and its state-only
//! discriminator `D(s)` on 5m_vs_6m (`gail_state_discrim: True`; here dm2's behavior
//! discriminator is `D(s, a)` on both maps).

use super::RunConfig;
use crate::mode::Mode;

/// A combat map the preset knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Map {
    FiveMarinesVsSix,
    ThreeStalkersVsFourZealots,
}

fn map_of(scenario: &str) -> Option<Map> {
    match scenario {
        "smax-5m_vs_6m" => Some(Map::FiveMarinesVsSix),
        "smax-3s_vs_4z" => Some(Map::ThreeStalkersVsFourZealots),
        _ => None,
    }
}

/// Sets the DM2 values on `config` for a combat map's scenario; any other scenario is left as
/// it is. Returns whether it was a combat map.
pub(super) fn apply(config: &mut RunConfig) -> bool {
    let Some(map) = map_of(&config.scenario) else {
        return false;
    };
    let (epochs, clip, eta) = match map {
        Map::FiveMarinesVsSix => (10, 0.05, 0.3),
        Map::ThreeStalkersVsFourZealots => (15, 0.2, 0.05),
    };
    let ppo = &mut config.ppo;
    ppo.buffer_steps = DM2_BUFFER_EPISODES * STEPS_PER_EPISODE;
    ppo.epochs = epochs;
    ppo.clip = clip;
    ppo.policy_head_gain = 0.01;
    ppo.lr = 5e-4;
    ppo.minibatches = 1;
    ppo.gamma = 0.99;
    ppo.max_grad_norm = 10.0;
    ppo.entropy_coef = 0.01;
    let d = &mut config.discriminator;
    d.goal_hold_steps = 0;
    if matches!(config.mode, Mode::Pegmarl | Mode::Dm2) {
        d.eta = eta;
    }
    d.batch_size = (DM2_GAIL_BATCH_EPISODES * STEPS_PER_EPISODE) as u32;
    // 120 gradient steps of `batch_size` rows, as full passes over the iteration's rows.
    d.epochs = (DM2_GAIL_EPOCHS * u64::from(d.batch_size)).div_ceil(config.ppo.buffer_steps) as u32;
    true
}

/// Episodes DM2's IPPO buffers before each update.
const DM2_BUFFER_EPISODES: u64 = 1024;
/// Episodes of each of DM2's GAIL gradient steps (`gail_batch_size`).
const DM2_GAIL_BATCH_EPISODES: u64 = 64;
/// DM2's GAIL gradient steps per update (`gail_epoch`).
const DM2_GAIL_EPOCHS: u64 = 120;
/// Env steps per episode of these maps, to convert DM2's episode counts.
const STEPS_PER_EPISODE: u64 = 50;

#[cfg(test)]
mod tests {
    use super::*;

    /// The paper's Tables, per map: PPO epochs, clip, η; PegMARL takes DM2's values.
    #[test]
    fn combat_presets_are_the_dm2_tables() {
        for (scenario, epochs, clip, eta) in [
            ("smax-5m_vs_6m", 10, 0.05, 0.3),
            ("smax-3s_vs_4z", 15, 0.2, 0.05),
        ] {
            for mode in [Mode::Dm2, Mode::Pegmarl] {
                let c = RunConfig::preset(scenario, mode);
                assert_eq!(
                    (c.ppo.epochs, c.ppo.clip, c.discriminator.eta),
                    (epochs, clip, eta),
                    "{scenario} {mode}"
                );
                assert_eq!(c.ppo.policy_head_gain, 0.01);
                assert_eq!(c.ppo.lr, 5e-4);
                assert_eq!(c.ppo.minibatches, 1);
                // 1,024 episodes of ≈ 50 steps per update; 120 steps of 64-episode batches.
                assert_eq!(c.ppo.buffer_steps, 51_200);
                assert_eq!(c.discriminator.batch_size, 3_200);
                assert_eq!(c.discriminator.epochs, 8);
                assert_eq!(c.discriminator.goal_hold_steps, 0);
                c.validate().unwrap();
            }
            // mappo is DM2's IPPO baseline: the same PPO values.
            let m = RunConfig::preset(scenario, Mode::Mappo);
            assert_eq!((m.ppo.epochs, m.ppo.clip), (epochs, clip));
        }
        let lava = RunConfig::preset("lava-2", Mode::Dm2);
        assert_eq!(lava.ppo.epochs, 4, "other scenarios keep their presets");
    }
}

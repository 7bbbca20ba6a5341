//! The presets of the SMAX combat maps: the DM2 hyperparameters of the paper's Tables (IPPO and
//! GAIL), which PegMARL shares there (the paper runs both with DM2's settings).
//!
//! What maps one to one: PPO epochs (10 on 5m_vs_6m, 15 on 3s_vs_4z), clip (0.05 / 0.2), the
//! policy head's init gain 0.01, Adam's learning rate 5e-4 (DM2: lr and critic lr 5e-4), one
//! minibatch per epoch (DM2 trains on 1,023 of its 1,024 buffered samples at once), γ 0.99, the
//! max gradient norm 10, η = the GAIL reward coefficient (0.3 / 0.05).
//!
//! What cannot map one to one, and how it is mapped: DM2 keeps a buffer of 1,024 *episodes* and
//! updates GAIL with 120 epochs of 64-episode batches. Here an iteration is `ppo.buffer_steps`
//! env steps (4,096, about 60–100 episodes of these maps), and the discriminators train
//! `discriminator.epochs` full passes over that iteration's rows: 120 epochs with one batch of
//! the whole iteration (`discriminator.batch_size` = `ppo.buffer_steps`) is 120 gradient steps
//! per iteration on about as many rows as DM2's 64 episodes. That is ~120× the gridworlds'
//! discriminator work per iteration; docs/RESULTS.md gives the budgets it allows.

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
    d.epochs = 120;
    d.batch_size = u32::try_from(config.ppo.buffer_steps).unwrap_or(u32::MAX);
    true
}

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
                assert_eq!(c.discriminator.epochs, 120);
                assert_eq!(u64::from(c.discriminator.batch_size), c.ppo.buffer_steps);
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

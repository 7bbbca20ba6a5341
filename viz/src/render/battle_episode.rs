//! Recording an SMAX battle for rendering. The allies follow `random` (each live ally a uniformly
//! random action among its available ones, SMAX's masks as the env's `StepOutput` holds them)
//! or `heuristic` (SMAX's heuristic, the policy the enemies follow); the enemies follow the
//! heuristic as in the env.
//!
//! The battle is stepped directly rather than through a `VecEnv`, whose automatic reset would
//! replace the final state (and the enemies' last actions) before it could be drawn. It is the
//! same battle: the env's rules and settings (`make_vec_env`'s defaults), its RNG stream for
//! `seed`, its spawn, masks and step; a test replays recorded episodes through the env.

use super::RenderError;
use super::episode::{Episode, ScriptedPolicy};
use pegmarl_core::config::EnvConfig;
use pegmarl_core::env::Snapshot;
use pegmarl_core::env::output::random_available_action;
use pegmarl_core::env::smax::heuristic::{HeuristicMemory, ally_actions};
use pegmarl_core::env::smax::masks::write_ally_mask;
use pegmarl_core::env::smax::units::{MAX_UNITS, NUM_MOVEMENT_ACTIONS, STOP};
use pegmarl_core::env::smax::world::spawn;
use pegmarl_core::env::smax::{SmaxBattle, SmaxLayout, SmaxRules, SmaxSnapshot, SmaxState};
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

/// Most actions of an SMAX unit (the moves and one attack per unit of the other team).
const MAX_ACTIONS: usize = NUM_MOVEMENT_ACTIONS + MAX_UNITS;

/// How the allies choose their actions.
#[derive(Debug)]
enum AllyPolicy {
    /// Uniform over the available actions; the mask buffer is reused every step.
    Random([u8; MAX_ACTIONS]),
    /// SMAX's heuristic with each ally's memory.
    Heuristic([HeuristicMemory; MAX_UNITS]),
}

impl AllyPolicy {
    /// The allies' policy for `policy`, or why `policy` cannot play `scenario`.
    fn new(policy: ScriptedPolicy, scenario: &str) -> Result<Self, RenderError> {
        match policy {
            ScriptedPolicy::Random => Ok(AllyPolicy::Random([0; MAX_ACTIONS])),
            ScriptedPolicy::Heuristic => {
                Ok(AllyPolicy::Heuristic([HeuristicMemory::INITIAL; MAX_UNITS]))
            }
            ScriptedPolicy::Bfs | ScriptedPolicy::Oracle => Err(RenderError::Policy {
                policy: policy.name().into(),
                scenario: scenario.into(),
                reason: "an SMAX battle is rendered with `random` (uniform over the available \
                         actions) or `heuristic` (SMAX's heuristic, the enemies' policy)"
                    .into(),
            }),
        }
    }

    /// Writes every ally's action for state `s` into `actions` (`num_allies` entries).
    fn act(
        &mut self,
        rules: &SmaxRules,
        s: &SmaxState,
        rng: &mut Xoshiro256PlusPlus,
        actions: &mut [u8],
    ) {
        match self {
            AllyPolicy::Random(mask) => {
                let mask = &mut mask[..rules.map.num_ally_actions()];
                for (i, a) in actions.iter_mut().enumerate().take(rules.num_allies) {
                    write_ally_mask(rules, s, i, mask);
                    *a = random_available_action(mask, rng);
                }
            }
            AllyPolicy::Heuristic(memory) => ally_actions(rules, s, memory, rng, actions),
        }
    }
}

/// The battle's state as a frame.
fn frame(rules: &SmaxRules, battle: &SmaxBattle) -> Snapshot {
    Snapshot::Smax(SmaxSnapshot {
        state: battle.state.clone(),
        last_actions: battle.last_actions[..rules.num_units].to_vec(),
    })
}

/// Plays the first episode that `make_vec_env(name, 1, seed)` would play, with the allies under
/// `policy` (`random` or `heuristic`; the policy's draws come from a stream of their own, seeded
/// from `seed`), and records every state with the actions that led to it.
pub fn record_battle(
    name: &str,
    policy: ScriptedPolicy,
    seed: u64,
) -> Result<Episode, RenderError> {
    let layout =
        SmaxLayout::new(name, &EnvConfig::default().smax).ok_or_else(|| RenderError::Frames {
            reason: format!("`{name}` is not an SMAX battle"),
        })?;
    let mut allies = AllyPolicy::new(policy, name)?;
    let rules = &layout.rules;
    // The env's stream: env 0 of a batch draws from the seed's own stream; the batch spawns a
    // battle when built and again when reset, and its first episode is the second one.
    let mut env_rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    spawn(rules, &mut env_rng);
    let mut battle = SmaxBattle::new(spawn(rules, &mut env_rng));
    let mut policy_rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x9E37_79B9_7F4A_7C15);
    let mut ep = Episode {
        spec: layout.spec(),
        layout: None,
        smax: Some(rules.clone()),
        frames: vec![frame(rules, &battle)],
        actions: Vec::new(),
        rewards: Vec::new(),
        success: false,
        terminated: false,
        collision_steps: 0,
    };
    let mut actions = [STOP; MAX_UNITS];
    let actions = &mut actions[..rules.num_allies];
    loop {
        allies.act(rules, &battle.state, &mut policy_rng, actions);
        let step = battle.step(rules, layout.reward, actions, &mut env_rng);
        ep.actions.push(actions.to_vec());
        ep.rewards.push(step.reward);
        ep.frames.push(frame(rules, &battle));
        if step.terminated || step.truncated {
            ep.success = step.won;
            ep.terminated = step.terminated;
            return Ok(ep);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pegmarl_core::env::make_vec_env;

    fn state(frame: &Snapshot) -> &SmaxSnapshot {
        match frame {
            Snapshot::Smax(s) => s,
            other => panic!("not an SMAX frame: {other:?}"),
        }
    }

    #[test]
    fn random_allies_take_only_available_actions() {
        for name in ["smax-5m_vs_6m", "smax-3s_vs_4z"] {
            let (mut attacks, mut steps) = (0, 0);
            for seed in 0..4 {
                let ep = record_battle(name, ScriptedPolicy::Random, seed).unwrap();
                let rules = ep.smax.clone().unwrap();
                let mut mask = vec![0u8; rules.map.num_ally_actions()];
                for (t, joint) in ep.actions.iter().enumerate() {
                    let s = &state(&ep.frames[t]).state;
                    for (i, &a) in joint.iter().enumerate() {
                        write_ally_mask(&rules, s, i, &mut mask);
                        assert_eq!(
                            mask[a as usize], 1,
                            "{name} seed {seed} t {t} ally {i}: {a}"
                        );
                        attacks += usize::from(a as usize >= NUM_MOVEMENT_ACTIONS);
                    }
                    // The recorded frame holds the allies' actions of the step.
                    assert_eq!(
                        &state(&ep.frames[t + 1]).last_actions[..joint.len()],
                        &joint[..]
                    );
                }
                steps += ep.steps();
            }
            // Random allies do attack when they can (attacks are often available).
            assert!(
                attacks > 0 && steps > 0,
                "{name}: {attacks} attacks in {steps} steps"
            );
        }
    }

    #[test]
    fn a_recorded_battle_is_the_env_s_first_episode() {
        for (name, policy) in [
            ("smax-5m_vs_6m", ScriptedPolicy::Random),
            ("smax-3s_vs_4z", ScriptedPolicy::Heuristic),
        ] {
            let ep = record_battle(name, policy, 11).unwrap();
            let mut env = make_vec_env(name, 1, 11).unwrap();
            let mut out = env.new_output();
            env.reset(&mut out).unwrap();
            assert_eq!(env.snapshot(0), ep.frames[0], "{name}");
            for (t, joint) in ep.actions.iter().enumerate() {
                env.step(joint, &mut out).unwrap();
                assert_eq!(out.reward[0], ep.rewards[t], "{name} t {t}");
                if out.done(0) {
                    assert_eq!(t + 1, ep.steps());
                    assert_eq!(
                        (out.success[0], out.terminated[0]),
                        (ep.success, ep.terminated)
                    );
                } else {
                    assert_eq!(env.snapshot(0), ep.frames[t + 1], "{name} t {t}");
                }
            }
            assert!(out.done(0), "{name}: the env's episode went on");
            let last = &state(ep.frames.last().unwrap()).state;
            assert_eq!(last.step as usize, ep.steps());
        }
    }

    #[test]
    fn heuristic_allies_fight_and_other_policies_are_refused() {
        let ep = record_battle("smax-5m_vs_6m", ScriptedPolicy::Heuristic, 2).unwrap();
        let rules = ep.smax.clone().unwrap();
        let last = &state(ep.frames.last().unwrap()).state;
        // Heuristic against heuristic closes in and fights: units die.
        assert!((0..rules.num_units).any(|u| !last.alive[u]));
        assert!(
            ep.actions
                .iter()
                .flatten()
                .any(|&a| a as usize >= NUM_MOVEMENT_ACTIONS)
        );
        assert_eq!(
            ep,
            record_battle("smax-5m_vs_6m", ScriptedPolicy::Heuristic, 2).unwrap()
        );
        for policy in [ScriptedPolicy::Bfs, ScriptedPolicy::Oracle] {
            let e = record_battle("smax-3s_vs_4z", policy, 0).unwrap_err();
            assert!(matches!(e, RenderError::Policy { .. }), "{e}");
            let text = e.to_string();
            assert!(
                text.contains(policy.name()) && text.contains("smax-3s_vs_4z"),
                "{text}"
            );
        }
        assert!(record_battle("lava-4", ScriptedPolicy::Random, 0).is_err());
    }
}

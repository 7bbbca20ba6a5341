//! `pegmarl env baseline`: plays episodes of an SMAX scenario with scripted allies and reports
//! their win rate (with a 95 % Wilson interval), mean SMAC return and mean length. Episode `k`
//! is the first episode of `make_vec_env(scenario, 1, seed + k)`, played by
//! `pegmarl_viz::render::battle_episode::record_battle` (the battle `pegmarl render` draws).

use anyhow::ensure;
use clap::Args;
use pegmarl_viz::render::battle_episode::record_battle;
use pegmarl_viz::render::episode::ScriptedPolicy;
use serde::Serialize;

/// Options of `pegmarl env baseline`.
#[derive(Debug, Clone, Args)]
pub struct BaselineArgs {
    /// SMAX scenario (`smax-5m_vs_6m`, `smax-3s_vs_4z`).
    #[arg(long)]
    pub scenario: String,
    /// The allies' policy: `heuristic` (SMAX's heuristic, the enemies' own policy) or `random`
    /// (uniform over each ally's available actions).
    #[arg(long, default_value = "heuristic")]
    pub policy: ScriptedPolicy,
    /// Episodes to play.
    #[arg(long, default_value_t = 1000)]
    pub episodes: u64,
    /// Seed of the first episode (episode k uses seed + k).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print one JSON object instead of a line of text.
    #[arg(long)]
    pub json: bool,
}

/// What `pegmarl env baseline` reports.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Baseline {
    /// The scenario.
    pub scenario: String,
    /// The allies' policy.
    pub policy: &'static str,
    /// Episodes played.
    pub episodes: u64,
    /// Episodes won.
    pub wins: u64,
    /// `wins / episodes`.
    pub win_rate: f64,
    /// 95 % Wilson score interval of the win rate.
    pub win_rate_95: [f64; 2],
    /// Mean team return (the scenario's reward, SMAC's by default).
    pub mean_return: f64,
    /// Mean episode length in env steps.
    pub mean_length: f64,
}

/// Plays the episodes.
pub fn play(args: &BaselineArgs) -> anyhow::Result<Baseline> {
    ensure!(args.episodes >= 1, "--episodes must be at least 1");
    let (mut wins, mut return_sum, mut length_sum) = (0u64, 0.0f64, 0u64);
    for k in 0..args.episodes {
        let ep = record_battle(&args.scenario, args.policy, args.seed.wrapping_add(k))?;
        wins += u64::from(ep.success);
        return_sum += f64::from(ep.episode_return());
        length_sum += ep.actions.len() as u64;
    }
    let n = args.episodes as f64;
    Ok(Baseline {
        scenario: args.scenario.clone(),
        policy: args.policy.name(),
        episodes: args.episodes,
        wins,
        win_rate: wins as f64 / n,
        win_rate_95: wilson_95(wins, args.episodes),
        mean_return: return_sum / n,
        mean_length: length_sum as f64 / n,
    })
}

/// Runs `pegmarl env baseline`.
pub fn run(args: &BaselineArgs) -> anyhow::Result<()> {
    let args = &BaselineArgs {
        episodes: crate::cmd::shortened_episodes(args.episodes, "--episodes")?,
        ..args.clone()
    };
    let b = play(args)?;
    if args.json {
        println!("{}", serde_json::to_string(&b)?);
    } else {
        println!(
            "{} with {} allies: win rate {:.3} (95 % {:.3}–{:.3}, {} of {} episodes), \
             mean return {:.2}, mean length {:.1} steps",
            b.scenario,
            b.policy,
            b.win_rate,
            b.win_rate_95[0],
            b.win_rate_95[1],
            b.wins,
            b.episodes,
            b.mean_return,
            b.mean_length
        );
    }
    Ok(())
}

/// The 95 % Wilson score interval of `wins` successes in `n` trials.
fn wilson_95(wins: u64, n: u64) -> [f64; 2] {
    let z = 1.959_963_984_540_054_f64;
    let (n, p) = (n as f64, wins as f64 / n as f64);
    let denom = 1.0 + z * z / n;
    let centre = (p + z * z / (2.0 * n)) / denom;
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / denom;
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_interval_matches_reference_values() {
        // The Wilson formula in python3 (float64), z = 1.959963984540054, 30 of 100:
        // (0.2189488529, 0.3958485463).
        let [lo, hi] = wilson_95(30, 100);
        assert!((lo - 0.218_948_853).abs() < 1e-8 && (hi - 0.395_848_546).abs() < 1e-8);
        let [lo, hi] = wilson_95(0, 10);
        assert_eq!(lo, 0.0);
        assert!(hi > 0.2 && hi < 0.35);
    }

    /// The heuristic beats uniformly random allies on both maps (random ones mostly wander),
    /// and the counts add up.
    #[test]
    fn the_heuristic_wins_more_often_than_random_allies() {
        for scenario in ["smax-5m_vs_6m", "smax-3s_vs_4z"] {
            let args = |policy| BaselineArgs {
                scenario: scenario.into(),
                policy,
                episodes: 40,
                seed: 0,
                json: false,
            };
            let h = play(&args(ScriptedPolicy::Heuristic)).unwrap();
            let r = play(&args(ScriptedPolicy::Random)).unwrap();
            assert_eq!(h.episodes, 40);
            assert!(h.win_rate >= r.win_rate, "{scenario}: {h:?} vs {r:?}");
            assert!(h.mean_return > r.mean_return, "{scenario}: {h:?} vs {r:?}");
            assert!(h.mean_length >= 1.0 && h.mean_length <= 101.0);
        }
        let bad = BaselineArgs {
            scenario: "lava-2".into(),
            policy: ScriptedPolicy::Heuristic,
            episodes: 1,
            seed: 0,
            json: false,
        };
        assert!(play(&bad).unwrap_err().to_string().contains("lava-2"));
    }
}

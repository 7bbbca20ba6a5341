//! The random draws of an SMAX step, behind one trait so a replay can feed SMAX's own draws:
//! the weapon-cooldown deviation of every attack and the heuristic's choice of which visible
//! opponent to walk towards.

use super::units::TIME_PER_STEP;
use rand::Rng;
use rand_xoshiro::Xoshiro256PlusPlus;

/// Source of the random numbers a step consumes.
pub trait SmaxDraws {
    /// Deviation added to the weapon cooldown of `unit` when it attacks in world step
    /// `world_step` (SMAX: uniform in `[−TIME_PER_STEP, 2·TIME_PER_STEP)`, after pysc2's
    /// randomness notes).
    fn cooldown_deviation(&mut self, world_step: usize, unit: usize) -> f32;

    /// Which opponent a heuristic unit walks towards: unit `unit` (counted from 0 within its
    /// team; the env runs the heuristic for the enemies only) picks an index `m` into its
    /// observed opponent list (an enemy's holds the allies in reverse order) with `visible[m]`
    /// true. Called only when some opponent is visible. SMAX: uniform over the visible ones.
    fn heuristic_target(&mut self, unit: usize, visible: &[bool]) -> usize;
}

/// The draws of a live env, from its seeded RNG stream.
impl SmaxDraws for Xoshiro256PlusPlus {
    fn cooldown_deviation(&mut self, _world_step: usize, _unit: usize) -> f32 {
        -TIME_PER_STEP + 3.0 * TIME_PER_STEP * self.random::<f32>()
    }

    fn heuristic_target(&mut self, _unit: usize, visible: &[bool]) -> usize {
        let count = visible.iter().filter(|&&v| v).count();
        let pick = self.random_range(0..count.max(1));
        visible
            .iter()
            .enumerate()
            .filter(|(_, v)| **v)
            .nth(pick)
            .map_or(0, |(m, _)| m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn rng_draws_stay_in_smax_ranges() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        let visible = [false, true, false, true];
        let mut seen = [0usize; 4];
        for _ in 0..1000 {
            let d = rng.cooldown_deviation(0, 0);
            assert!((-TIME_PER_STEP..2.0 * TIME_PER_STEP).contains(&d), "{d}");
            seen[rng.heuristic_target(0, &visible)] += 1;
        }
        assert_eq!((seen[0], seen[2]), (0, 0));
        assert!(seen[1] > 400 && seen[3] > 400, "{seen:?}");
    }
}

//! Available actions of the allies (SMAX's `get_avail_actions`): stop is always available;
//! the four moves only to a live unit; attacking enemy `k` only to a live unit with enemy `k`
//! alive and strictly closer than its attack range. So a dead unit can only stop.

use super::units::{NUM_MOVEMENT_ACTIONS, STOP};
use super::world::{SmaxRules, SmaxState, distance};

/// Writes ally `i`'s mask (`num_ally_actions` entries, 1 = available) into `mask`.
pub fn write_ally_mask(rules: &SmaxRules, s: &SmaxState, i: usize, mask: &mut [u8]) {
    let alive = s.alive[i];
    mask[..STOP as usize].fill(u8::from(alive));
    mask[STOP as usize] = 1;
    let range = rules.stats[i].attack_range;
    for k in 0..rules.num_enemies() {
        let e = rules.num_allies + k;
        let shootable = alive && s.alive[e] && distance(s.pos[e], s.pos[i]) < range;
        mask[NUM_MOVEMENT_ACTIONS + k] = u8::from(shootable);
    }
}

#[cfg(test)]
mod tests {
    use super::super::world::tests::lined_up;
    use super::*;

    #[test]
    fn attacks_are_available_only_in_range_and_the_dead_can_only_stop() {
        let (rules, mut s) = lined_up();
        s.pos[5] = [14.9, 4.0]; // enemy 0: 4.9 from ally 0
        s.pos[6] = [15.0, 4.0]; // enemy 1: exactly 5, out of range
        let mut mask = [9u8; 11];
        write_ally_mask(&rules, &s, 0, &mut mask);
        assert_eq!(mask, [1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0]);
        s.alive[5] = false;
        write_ally_mask(&rules, &s, 0, &mut mask);
        assert_eq!(mask[5], 0);
        s.alive[0] = false;
        write_ally_mask(&rules, &s, 0, &mut mask);
        assert_eq!(mask, [0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0]);
    }
}

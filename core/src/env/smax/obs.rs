//! SMAX's `unit_list` observations of the allies and its world state (the critics' global
//! state), with SMAX's features and normalisation.
//!
//! Observation of ally `i` (`13·(A−1) + 13·E + 10` numbers for `A` allies, `E` enemies): one
//! block of [`UNIT_FEATURES`] per other unit — the other allies in order, then the enemies in
//! order — then its own [`OWN_FEATURES`]. A unit's block is
//! `[health / max_health, (x_j − x_i) / sight_i, (y_j − y_i) / sight_i, last_move_x,
//! last_move_y, last_attack_action / (num_actions_j − 1), clip(cooldown / type_cooldown, 0, 1),
//! one-hot type (6)]`, all zeros unless both units are alive and `j` is closer than `i`'s sight
//! range. The own block is `[health / max_health, x / 32, y / 32, clip(cooldown /
//! type_cooldown, 0, 1), one-hot type (6)]`, zeros when dead. A dead ally sees only zeros.
//!
//! World state (`12·(A+E)` numbers): per unit `[health / max_health, x, y, cooldown (raw,
//! negative while idle), one-hot type (6)]` (zeros when dead), then every unit's team (0/1),
//! then every unit's type id.

use super::units::{MAP_HEIGHT, MAP_WIDTH, NUM_UNIT_TYPES};
use super::world::{SmaxRules, SmaxState, distance};

/// Numbers per observed other unit.
pub const UNIT_FEATURES: usize = 7 + NUM_UNIT_TYPES;
/// Numbers of a unit's own block (the last ones of its observation).
pub const OWN_FEATURES: usize = 4 + NUM_UNIT_TYPES;
/// Numbers per unit in the world state's first section.
pub const STATE_UNIT_FEATURES: usize = OWN_FEATURES;

/// Observation length of an ally.
pub fn obs_dim(rules: &SmaxRules) -> usize {
    UNIT_FEATURES * (rules.num_units - 1) + OWN_FEATURES
}

/// World-state length.
pub fn state_dim(rules: &SmaxRules) -> usize {
    (STATE_UNIT_FEATURES + 2) * rules.num_units
}

/// Writes ally `i`'s observation into `o` (`obs_dim` numbers).
pub fn write_ally_obs(rules: &SmaxRules, s: &SmaxState, i: usize, o: &mut [f32]) {
    o.fill(0.0);
    let others = (0..rules.num_units).filter(|&j| j != i);
    for (slot, j) in others.enumerate() {
        let block = &mut o[slot * UNIT_FEATURES..(slot + 1) * UNIT_FEATURES];
        write_unit_features(rules, s, i, j, block);
    }
    let own = (rules.num_units - 1) * UNIT_FEATURES;
    write_own_features(rules, s, i, &mut o[own..own + OWN_FEATURES]);
}

/// Unit `j` as unit `i` sees it (a zeroed block stays zero when it does not).
fn write_unit_features(rules: &SmaxRules, s: &SmaxState, i: usize, j: usize, f: &mut [f32]) {
    let sight = rules.stats[i].sight_range;
    if !(s.alive[i] && s.alive[j] && distance(s.pos[j], s.pos[i]) < sight) {
        return;
    }
    let max_action = if j < rules.num_allies {
        rules.map.num_ally_actions() - 1
    } else {
        rules.map.num_enemy_actions() - 1
    } as f32;
    f[0] = s.health[j] / rules.stats[j].health;
    f[1] = (s.pos[j][0] - s.pos[i][0]) / sight;
    f[2] = (s.pos[j][1] - s.pos[i][1]) / sight;
    f[3] = s.prev_move[j][0];
    f[4] = s.prev_move[j][1];
    f[5] = f32::from(s.prev_attack[j]) / max_action;
    f[6] = (s.cooldown[j] / rules.stats[j].weapon_cooldown).clamp(0.0, 1.0);
    f[7 + rules.type_id[j]] = 1.0;
}

/// Unit `i`'s own block (zeros when dead); also its personal state `s_i`.
pub fn write_own_features(rules: &SmaxRules, s: &SmaxState, i: usize, f: &mut [f32]) {
    f.fill(0.0);
    if !s.alive[i] {
        return;
    }
    f[0] = s.health[i] / rules.stats[i].health;
    f[1] = s.pos[i][0] / MAP_WIDTH;
    f[2] = s.pos[i][1] / MAP_HEIGHT;
    f[3] = (s.cooldown[i] / rules.stats[i].weapon_cooldown).clamp(0.0, 1.0);
    f[4 + rules.type_id[i]] = 1.0;
}

/// Writes the world state into `g` (`state_dim` numbers).
pub fn write_world_state(rules: &SmaxRules, s: &SmaxState, g: &mut [f32]) {
    let n = rules.num_units;
    g.fill(0.0);
    for u in 0..n {
        if !s.alive[u] {
            continue;
        }
        let f = &mut g[u * STATE_UNIT_FEATURES..(u + 1) * STATE_UNIT_FEATURES];
        f[0] = s.health[u] / rules.stats[u].health;
        f[1] = s.pos[u][0];
        f[2] = s.pos[u][1];
        f[3] = s.cooldown[u];
        f[4 + rules.type_id[u]] = 1.0;
    }
    let teams = n * STATE_UNIT_FEATURES;
    for u in 0..n {
        g[teams + u] = f32::from(u8::from(u >= rules.num_allies));
        g[teams + n + u] = rules.type_id[u] as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::super::world::tests::lined_up;
    use super::*;

    #[test]
    fn dims_match_smax() {
        let (rules, _) = lined_up();
        assert_eq!((obs_dim(&rules), state_dim(&rules)), (140, 132));
        let r = SmaxRules::new(super::super::units::MAP_3S_VS_4Z, true, 100);
        assert_eq!((obs_dim(&r), state_dim(&r)), (88, 84));
    }

    #[test]
    fn observation_is_normalised_and_hides_what_is_out_of_sight() {
        let (rules, mut s) = lined_up();
        s.health[1] = 30.0;
        s.cooldown[1] = 0.305;
        s.prev_attack[1] = 7;
        s.prev_move[1] = [1.0, 0.0];
        s.pos[6] = [14.5, 4.0]; // enemy 1 within sight 9 of ally 0
        let mut o = vec![0.0; obs_dim(&rules)];
        write_ally_obs(&rules, &s, 0, &mut o);
        // Slot 0: ally 1 at (10, 7), 3 above ally 0 at (10, 4).
        let want = [
            30.0 / 45.0,
            0.0,
            3.0 / 9.0,
            1.0,
            0.0,
            7.0 / 10.0,
            0.5,
            1.0,
            0.0,
        ];
        for (k, w) in want.iter().enumerate() {
            assert!((o[k] - w).abs() < 1e-6, "feature {k}: {} vs {w}", o[k]);
        }
        // Slot 3: ally 4 at (10, 16), 12 away: out of sight → zeros.
        assert!(
            o[3 * UNIT_FEATURES..4 * UNIT_FEATURES]
                .iter()
                .all(|&x| x == 0.0)
        );
        // Slot 5: enemy 1 (unit 6), 4.5 to the right.
        let e = &o[5 * UNIT_FEATURES..6 * UNIT_FEATURES];
        assert_eq!((e[0], e[1], e[2], e[7]), (1.0, 0.5, 0.0, 1.0));
        // Own block: full health, (10/32, 4/32), weapon ready, marine.
        let own = &o[10 * UNIT_FEATURES..];
        assert_eq!(
            own,
            &[1.0, 0.3125, 0.125, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        );
        // A dead ally sees nothing.
        s.alive[0] = false;
        write_ally_obs(&rules, &s, 0, &mut o);
        assert!(o.iter().all(|&x| x == 0.0));
    }

    #[test]
    fn world_state_has_raw_positions_teams_and_types() {
        let (rules, mut s) = lined_up();
        s.cooldown[2] = -0.25;
        s.alive[3] = false;
        let mut g = vec![0.0; state_dim(&rules)];
        write_world_state(&rules, &s, &mut g);
        assert_eq!(&g[20..24], &[1.0, 10.0, 10.0, -0.25]);
        assert!(g[30..40].iter().all(|&x| x == 0.0));
        assert_eq!(&g[110..121], &[0., 0., 0., 0., 0., 1., 1., 1., 1., 1., 1.]);
        assert!(g[121..132].iter().all(|&x| x == 0.0));
    }
}

//! SMAX's world: the state of one battle, its spawn, and the physics of one env step
//! (8 world steps of movement, attacks with weapon cooldowns, deaths at the walls, and
//! pushing overlapping units apart), as `SMAX.step_env_no_decode` runs them.
//!
//! Arithmetic follows SMAX's `float32` expressions operation by operation as XLA compiles them
//! on CPU (e.g. the cooldown is set as `old + (new − old)`; XLA contracts `a·b + c` into one
//! fused multiply-add, so norms, moves and the push sums use [`fused_mul_add`] here). Pushing units
//! apart amplifies differences of one rounding, so this matters: with plain `a·b + c` the
//! positions of 3s_vs_4z's zealot clumps drifted 1e-2 from SMAX's within an episode.

use super::draws::SmaxDraws;
use super::units::{
    MAP_HEIGHT, MAP_WIDTH, MAX_UNITS, NUM_MOVEMENT_ACTIONS, SPAWN_NOISE, SPAWN_X_FRACTION, SmaxMap,
    TIME_PER_STEP, UnitStats, WORLD_STEPS_PER_ENV_STEP,
};
use rand::Rng;

/// Rules of one scenario: the map, every unit's stats, and the settings.
#[derive(Debug, Clone, PartialEq)]
pub struct SmaxRules {
    /// The map.
    pub map: SmaxMap,
    /// Allies (team 0, the agents).
    pub num_allies: usize,
    /// Allies plus enemies.
    pub num_units: usize,
    /// Stats of unit `u` (allies first).
    pub stats: [UnitStats; MAX_UNITS],
    /// Type id of unit `u`.
    pub type_id: [usize; MAX_UNITS],
    /// A unit touching the map's edge dies (SMAX's `walls_cause_death`).
    pub walls_cause_death: bool,
    /// SMAX's `max_steps`: the time limit is checked against the step counter *before* the
    /// step, so an undecided battle lasts `max_steps + 1` env steps.
    pub max_steps: u32,
    /// Unit velocity of each movement action (stop: zero).
    pub moves: [[f32; 2]; NUM_MOVEMENT_ACTIONS],
}

impl SmaxRules {
    /// Rules of `map` with the given settings.
    pub fn new(map: SmaxMap, walls_cause_death: bool, max_steps: u32) -> Self {
        let mut stats = [super::units::UnitType::Marine.stats(); MAX_UNITS];
        let mut type_id = [0; MAX_UNITS];
        for u in 0..map.num_units() {
            stats[u] = map.unit_type(u).stats();
            type_id[u] = map.unit_type(u).id();
        }
        SmaxRules {
            map,
            num_allies: map.allies.len(),
            num_units: map.num_units(),
            stats,
            type_id,
            walls_cause_death,
            max_steps,
            moves: movement_vectors(),
        }
    }

    /// Enemies (team 1).
    pub fn num_enemies(&self) -> usize {
        self.num_units - self.num_allies
    }

    /// The unit that `unit`'s action `action` attacks, if it is an attack action (see
    /// [`SmaxRules::opponent`]).
    pub fn attack_target(&self, unit: usize, action: u8) -> Option<usize> {
        let a = action as usize;
        (a >= NUM_MOVEMENT_ACTIONS).then(|| self.opponent(unit, a - NUM_MOVEMENT_ACTIONS))
    }

    /// Units of the team `unit` fights (enemies for an ally, allies for an enemy).
    pub fn num_opponents(&self, unit: usize) -> usize {
        if unit < self.num_allies {
            self.num_enemies()
        } else {
            self.num_allies
        }
    }

    /// The `k`-th unit of the other team as `unit` numbers them (its attack action `5 + k`):
    /// allies number the enemies in order, enemies number the allies in reverse order (the
    /// order they observe them in).
    pub fn opponent(&self, unit: usize, k: usize) -> usize {
        if unit < self.num_allies {
            self.num_allies + k
        } else {
            self.num_allies - 1 - k
        }
    }
}

/// SMAX's movement vectors: the diagonal `((−1)^(a/2), (−1)^(a/2 + a%2)) / √2` rotated 45°
/// anticlockwise, in `float32` as SMAX computes them (so "up" is `(0, 0.99999994)`).
fn movement_vectors() -> [[f32; 2]; NUM_MOVEMENT_ACTIONS] {
    let s = 1.0f32 / 2.0f32.sqrt();
    let mut moves = [[0.0; 2]; NUM_MOVEMENT_ACTIONS];
    for (a, m) in moves.iter_mut().enumerate().take(NUM_MOVEMENT_ACTIONS - 1) {
        let sign = |p: usize| if p.is_multiple_of(2) { 1.0f32 } else { -1.0 };
        let v = [sign(a / 2) * s, sign(a / 2 + a % 2) * s];
        *m = [s * v[0] + -s * v[1], s * v[0] + s * v[1]];
    }
    moves
}

/// State of one battle (SMAX's `State`), allies first.
#[derive(Debug, Clone, PartialEq)]
pub struct SmaxState {
    /// Unit positions `(x, y)`.
    pub pos: [[f32; 2]; MAX_UNITS],
    /// Health (0 when dead).
    pub health: [f32; MAX_UNITS],
    /// Alive (health > 0 after the last world step).
    pub alive: [bool; MAX_UNITS],
    /// Seconds until the weapon is ready; keeps falling below 0 while idle, as in SMAX.
    pub cooldown: [f32; MAX_UNITS],
    /// Movement vector of each unit's last action.
    pub prev_move: [[f32; 2]; MAX_UNITS],
    /// Last action if it was an attack, else 0.
    pub prev_attack: [u8; MAX_UNITS],
    /// Env steps taken in this episode.
    pub step: u32,
}

impl SmaxState {
    /// A fresh battle with the units at `pos` (full health, weapons ready, step 0). SMAX's
    /// reset then pushes overlapping units apart; [`spawn`] does both.
    pub fn at_positions(rules: &SmaxRules, pos: &[[f32; 2]]) -> Self {
        let mut s = SmaxState {
            pos: [[0.0; 2]; MAX_UNITS],
            health: [0.0; MAX_UNITS],
            alive: [false; MAX_UNITS],
            cooldown: [0.0; MAX_UNITS],
            prev_move: [[0.0; 2]; MAX_UNITS],
            prev_attack: [0; MAX_UNITS],
            step: 0,
        };
        for u in 0..rules.num_units {
            s.pos[u] = pos[u];
            s.health[u] = rules.stats[u].health;
            s.alive[u] = true;
        }
        s
    }

    /// All allies dead.
    pub fn allies_dead(&self, rules: &SmaxRules) -> bool {
        !self.alive[..rules.num_allies].iter().any(|&a| a)
    }

    /// All enemies dead.
    pub fn enemies_dead(&self, rules: &SmaxRules) -> bool {
        !self.alive[rules.num_allies..rules.num_units]
            .iter()
            .any(|&a| a)
    }
}

/// Spawns a battle as SMAX's reset does: team 0 around `(W/4, H/2)`, team 1 around
/// `(3W/4, H/2)`, each coordinate offset uniformly in `[−2, 2)`, then overlapping units pushed
/// apart once.
pub fn spawn(rules: &SmaxRules, rng: &mut impl Rng) -> SmaxState {
    let mut pos = [[0.0f32; 2]; MAX_UNITS];
    for (u, p) in pos.iter_mut().enumerate().take(rules.num_units) {
        let team = usize::from(u >= rules.num_allies);
        let centre = [MAP_WIDTH * SPAWN_X_FRACTION[team], MAP_HEIGHT / 2.0];
        for k in 0..2 {
            p[k] = centre[k] + rng.random_range(-SPAWN_NOISE..SPAWN_NOISE);
        }
    }
    let mut s = SmaxState::at_positions(rules, &pos);
    push_units_apart(rules, &mut s);
    s
}

/// `a·b + c` rounded once, as XLA's fused multiply-add: the product of two `f32` is exact in
/// `f64`, so only the sum rounds — to `f64`, then to `f32`. That double rounding differs from a
/// true fused `f32` multiply-add only when the `f64` sum lies exactly halfway between two `f32`
/// values (about one operation in 2^29); it avoids libm's `fmaf` call, which `f32::mul_add`
/// becomes on x86-64 builds without the `fma` target feature and which halved the step rate.
#[inline]
pub fn fused_mul_add(a: f32, b: f32, c: f32) -> f32 {
    (f64::from(a) * f64::from(b) + f64::from(c)) as f32
}

/// Length of `d` as XLA computes `jnp.linalg.norm` on CPU: `sqrt(fma(d0, d0, d1·d1))`.
#[inline]
pub fn norm(d: [f32; 2]) -> f32 {
    fused_mul_add(d[0], d[0], d[1] * d[1]).sqrt()
}

/// Distance between two points (`jnp.linalg.norm(a − b)`).
#[inline]
pub fn distance(a: [f32; 2], b: [f32; 2]) -> f32 {
    norm([a[0] - b[0], a[1] - b[1]])
}

/// Runs one env step of `s` with one action per unit (allies' then enemies' action ids,
/// already valid for their team): 8 world steps, each moving, attacking, killing units at the
/// walls, updating deaths and pushing units apart; then the step counter.
pub fn env_step(rules: &SmaxRules, s: &mut SmaxState, actions: &[u8], draws: &mut impl SmaxDraws) {
    let mut moves = [[0.0f32; 2]; MAX_UNITS];
    let mut attacks = [0u8; MAX_UNITS];
    for u in 0..rules.num_units {
        let a = actions[u] as usize;
        if a < NUM_MOVEMENT_ACTIONS {
            moves[u] = rules.moves[a];
        } else {
            attacks[u] = actions[u];
        }
    }
    for w in 0..WORLD_STEPS_PER_ENV_STEP {
        move_and_attack(rules, s, &moves, &attacks, w, draws);
        kill_units_at_walls(rules, s);
        for u in 0..rules.num_units {
            s.alive[u] = s.health[u] > 0.0;
        }
        push_units_apart(rules, s);
    }
    s.prev_move = moves;
    s.prev_attack = attacks;
    s.step += 1;
}

/// One world step of movement and attacks, every unit acting on the state before it: a live
/// unit moves by `move · velocity · dt` (clamped to the map); an attack lands if target and
/// attacker are alive, the target is closer than the attack range and the weapon is ready
/// (cooldown ≤ 0), and then sets the cooldown to the type's plus a random deviation; otherwise
/// the cooldown falls by `dt`. Damage of several attackers adds up; health stops at 0.
fn move_and_attack(
    rules: &SmaxRules,
    s: &mut SmaxState,
    moves: &[[f32; 2]; MAX_UNITS],
    attacks: &[u8; MAX_UNITS],
    world_step: usize,
    draws: &mut impl SmaxDraws,
) {
    let old_pos = s.pos;
    let mut health = s.health;
    for u in 0..rules.num_units {
        let stats = &rules.stats[u];
        if s.alive[u] {
            for k in 0..2 {
                let limit = if k == 0 { MAP_WIDTH } else { MAP_HEIGHT };
                let p = fused_mul_add(moves[u][k] * stats.velocity, TIME_PER_STEP, old_pos[u][k]);
                s.pos[u][k] = p.min(limit).max(0.0);
            }
        }
        let landed = rules.attack_target(u, attacks[u]).filter(|&t| {
            s.alive[u]
                && s.alive[t]
                && s.cooldown[u] <= 0.0
                && distance(old_pos[u], old_pos[t]) < stats.attack_range
        });
        let diff = match landed {
            Some(t) => {
                health[t] -= stats.attack;
                let cooldown = stats.weapon_cooldown + draws.cooldown_deviation(world_step, u);
                cooldown - s.cooldown[u]
            }
            None => -TIME_PER_STEP,
        };
        s.cooldown[u] += diff;
    }
    for u in 0..rules.num_units {
        s.health[u] = health[u].max(0.0);
    }
}

/// With `walls_cause_death`, a unit on or beyond the map's edge loses all its health.
fn kill_units_at_walls(rules: &SmaxRules, s: &mut SmaxState) {
    if !rules.walls_cause_death {
        return;
    }
    for u in 0..rules.num_units {
        let [x, y] = s.pos[u];
        if x <= 0.0 || y <= 0.0 || x >= MAP_WIDTH || y >= MAP_HEIGHT {
            s.health[u] = 0.0;
        }
    }
}

/// Pushes overlapping live units apart (SMAX's `_push_units_away`, firmness 1): unit `i`
/// moves by `Σ_j (p_i − p_j) · relu((r_i + r_j) / (|p_i − p_j| + 1e-6) − 1) / 2` over the
/// other live units `j` in index order, all from the positions before the push. Dead units stay
/// put. A pair at least `r_i + r_j` apart along an axis contributes exactly zero (its relu
/// argument is ≤ 0), so it is skipped before the square root; the overlapping pairs are listed
/// in `(i, j)` order, which adds every unit's terms in its partners' index order, as SMAX's sum.
pub fn push_units_apart(rules: &SmaxRules, s: &mut SmaxState) {
    let n = rules.num_units;
    let old = s.pos;
    let mut pairs = [(0usize, 0usize, 0.0f32); MAX_UNITS * (MAX_UNITS - 1) / 2];
    let mut count = 0;
    for i in (0..n).filter(|&i| s.alive[i]) {
        for j in (i + 1..n).filter(|&j| s.alive[j]) {
            let reach = rules.stats[i].radius + rules.stats[j].radius;
            let delta = [old[i][0] - old[j][0], old[i][1] - old[j][1]];
            if delta[0].abs() >= reach || delta[1].abs() >= reach {
                continue;
            }
            let overlap = (reach / (norm(delta) + 1e-6) - 1.0).max(0.0);
            if overlap > 0.0 {
                pairs[count] = (i, j, overlap);
                count += 1;
            }
        }
    }
    let mut shift = [[0.0f32; 2]; MAX_UNITS];
    for &(i, j, overlap) in &pairs[..count] {
        for k in 0..2 {
            let d = old[i][k] - old[j][k];
            shift[i][k] = fused_mul_add(d, overlap, shift[i][k]);
            shift[j][k] = fused_mul_add(-d, overlap, shift[j][k]);
        }
    }
    for &(i, j, _) in &pairs[..count] {
        for u in [i, j] {
            s.pos[u] = [old[u][0] + shift[u][0] / 2.0, old[u][1] + shift[u][1] / 2.0];
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::super::units::{MAP_3S_VS_4Z, MAP_5M_VS_6M};
    use super::*;

    /// Draws that always give the same cooldown deviation and pick the first visible ally.
    pub(crate) struct FixedDraws(pub f32);

    impl SmaxDraws for FixedDraws {
        fn cooldown_deviation(&mut self, _: usize, _: usize) -> f32 {
            self.0
        }
        fn heuristic_target(&mut self, _: usize, visible: &[bool]) -> usize {
            visible.iter().position(|&v| v).unwrap_or(0)
        }
    }

    /// 5m_vs_6m with the allies in a column at x = 10 and the enemies at x = 22, 3 apart in y.
    pub(crate) fn lined_up() -> (SmaxRules, SmaxState) {
        let rules = SmaxRules::new(MAP_5M_VS_6M, true, 100);
        let mut pos = [[0.0; 2]; MAX_UNITS];
        for (u, p) in pos.iter_mut().enumerate().take(rules.num_units) {
            let (x, row) = if u < 5 { (10.0, u) } else { (22.0, u - 5) };
            *p = [x, 4.0 + 3.0 * row as f32];
        }
        let s = SmaxState::at_positions(&rules, &pos);
        (rules, s)
    }

    fn stop_all(rules: &SmaxRules) -> Vec<u8> {
        vec![4; rules.num_units]
    }

    #[test]
    fn fused_mul_add_rounds_once() {
        // 1 + 2^-12 squared is 1 + 2^-11 + 2^-24: the last term is lost when the product is
        // rounded to f32 before subtracting 1 + 2^-11, kept when fused.
        let a = 1.0 + 2f32.powi(-12);
        let c = -(1.0 + 2f32.powi(-11));
        assert_eq!(a * a + c, 0.0);
        assert_eq!(fused_mul_add(a, a, c), 2f32.powi(-24));
        assert_eq!(fused_mul_add(a, a, c), a.mul_add(a, c));
    }

    #[test]
    fn movement_vectors_are_up_right_down_left_stop() {
        let m = movement_vectors();
        let want = [[0.0, 1.0], [1.0, 0.0], [0.0, -1.0], [-1.0, 0.0], [0.0, 0.0]];
        for (a, (got, want)) in m.iter().zip(want).enumerate() {
            for k in 0..2 {
                assert!((got[k] - want[k]).abs() < 1e-6, "action {a}: {got:?}");
            }
        }
    }

    #[test]
    fn a_unit_moves_velocity_times_half_a_second_per_env_step() {
        let (rules, mut s) = lined_up();
        let mut actions = stop_all(&rules);
        actions[0] = 1; // right
        env_step(&rules, &mut s, &actions, &mut FixedDraws(0.0));
        // 8 world steps of 1/16 s at 3.15 per second.
        assert!(
            (s.pos[0][0] - (10.0 + 3.15 * 0.5)).abs() < 1e-5,
            "{:?}",
            s.pos[0]
        );
        assert!((s.pos[0][1] - 4.0).abs() < 1e-5);
        assert_eq!(s.pos[1], [10.0, 7.0]);
        assert_eq!(s.step, 1);
        assert_eq!(s.prev_move[0], rules.moves[1]);
    }

    #[test]
    fn a_marine_in_range_deals_9_damage_and_its_cooldown_restarts() {
        let (rules, mut s) = lined_up();
        // Enemy 0 (unit 5) 4.5 from ally 0: inside the marine's range of 5.
        s.pos[5] = [14.5, 4.0];
        let mut actions = stop_all(&rules);
        actions[0] = 5; // ally 0 attacks enemy 0
        env_step(&rules, &mut s, &actions, &mut FixedDraws(0.01));
        // Ready at world step 0 → one hit; the cooldown 0.61 + 0.01 then falls by 7 · 1/16
        // over the remaining world steps (0.62 − 0.4375 = 0.1825 > 0: no second hit).
        assert_eq!(s.health[5], 45.0 - 9.0);
        assert!(
            (s.cooldown[0] - (0.62 - 7.0 / 16.0)).abs() < 1e-6,
            "{}",
            s.cooldown[0]
        );
        assert_eq!(s.prev_attack[0], 5);
        // Idle units' cooldowns keep falling below zero, as in SMAX.
        assert!((s.cooldown[1] + 0.5).abs() < 1e-6);
        // The next step: the weapon is ready again after 3 more world steps → second hit.
        env_step(&rules, &mut s, &actions, &mut FixedDraws(0.01));
        assert_eq!(s.health[5], 45.0 - 18.0);
    }

    #[test]
    fn an_attack_out_of_range_deals_nothing() {
        let (rules, mut s) = lined_up();
        s.pos[5] = [15.0, 4.0]; // exactly 5: ranges are strict
        let mut actions = stop_all(&rules);
        actions[0] = 5;
        env_step(&rules, &mut s, &actions, &mut FixedDraws(0.0));
        assert_eq!(s.health[5], 45.0);
        assert!((s.cooldown[0] + 0.5).abs() < 1e-6);
    }

    #[test]
    fn attackers_damage_adds_up_and_health_stops_at_zero() {
        let (rules, mut s) = lined_up();
        s.pos[5] = [12.0, 5.5];
        s.health[5] = 10.0;
        let mut actions = stop_all(&rules);
        actions[0] = 5;
        actions[1] = 5;
        env_step(&rules, &mut s, &actions, &mut FixedDraws(0.0));
        assert_eq!(s.health[5], 0.0);
        assert!(!s.alive[5]);
        assert!(!s.enemies_dead(&rules));
    }

    #[test]
    fn an_enemy_attack_numbers_the_allies_in_reverse() {
        let (rules, _) = lined_up();
        assert_eq!(rules.attack_target(5, 5), Some(4));
        assert_eq!(rules.attack_target(5, 9), Some(0));
        assert_eq!(rules.attack_target(0, 10), Some(10));
        assert_eq!(rules.attack_target(0, 4), None);
        assert_eq!((rules.num_opponents(0), rules.num_opponents(5)), (6, 5));
        assert_eq!((rules.opponent(1, 2), rules.opponent(7, 0)), (7, 4));
    }

    #[test]
    fn a_unit_reaching_the_wall_dies_and_dead_units_stay_put() {
        let (rules, mut s) = lined_up();
        s.pos[0] = [0.5, 4.0];
        let mut actions = stop_all(&rules);
        actions[0] = 3; // left: reaches x = 0 (clamped) in the first world step
        env_step(&rules, &mut s, &actions, &mut FixedDraws(0.0));
        assert_eq!(s.health[0], 0.0);
        assert!(!s.alive[0]);
        let at_death = s.pos[0];
        assert_eq!(at_death[0], 0.0);
        env_step(&rules, &mut s, &actions, &mut FixedDraws(0.0));
        assert_eq!(s.pos[0], at_death);
        // Without walls_cause_death the unit lives on at the clamped edge.
        let rules = SmaxRules::new(MAP_5M_VS_6M, false, 100);
        let (_, mut s) = lined_up();
        s.pos[0] = [0.5, 4.0];
        env_step(&rules, &mut s, &actions, &mut FixedDraws(0.0));
        assert!(s.alive[0] && s.pos[0][0] == 0.0);
    }

    #[test]
    fn overlapping_units_are_pushed_half_the_overlap_each() {
        let rules = SmaxRules::new(MAP_3S_VS_4Z, true, 100);
        let mut pos = [[0.0; 2]; MAX_UNITS];
        for (u, p) in pos.iter_mut().enumerate().take(7) {
            *p = [4.0 + 3.0 * u as f32, 20.0];
        }
        pos[1] = [4.5, 20.0]; // stalkers (r = 0.625) 0.5 apart: overlap factor 1.25/0.5 − 1
        let mut s = SmaxState::at_positions(&rules, &pos);
        push_units_apart(&rules, &mut s);
        let f = 1.25 / (0.5 + 1e-6) - 1.0;
        assert!(
            (s.pos[0][0] - (4.0 - 0.5 * f / 2.0)).abs() < 1e-5,
            "{:?}",
            s.pos[0]
        );
        assert!((s.pos[1][0] - (4.5 + 0.5 * f / 2.0)).abs() < 1e-5);
        assert_eq!(s.pos[2], [10.0, 20.0]);
    }

    #[test]
    fn spawn_puts_teams_around_their_centres() {
        use rand::SeedableRng;
        let rules = SmaxRules::new(MAP_5M_VS_6M, true, 100);
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(0);
        for _ in 0..50 {
            let s = spawn(&rules, &mut rng);
            for u in 0..11 {
                let cx = if u < 5 { 8.0 } else { 24.0 };
                assert!((s.pos[u][0] - cx).abs() < 2.5 && (s.pos[u][1] - 16.0).abs() < 2.5);
                assert!(s.alive[u] && s.health[u] == 45.0 && s.cooldown[u] == 0.0);
            }
        }
    }
}

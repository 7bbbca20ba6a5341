//! SMAX's heuristic policy (`create_heuristic_policy(env, team, shoot = True,
//! attack_mode = "closest")`): each live unit attacks the closest opponent it can shoot,
//! sticking to its last target while that stays shootable; otherwise it walks towards a random
//! visible opponent, or, seeing none, to the point opposite its spawn (its position rotated 180°
//! about the map's centre, fixed at its first step). The env runs it for the enemies (team 1,
//! as SMAX's `HeuristicEnemySMAX` does: [`enemy_actions`]); [`ally_actions`] runs the same policy
//! for the allies (team 0), e.g. to render a battle of heuristic against heuristic.
//!
//! SMAX's policy reads the unit's observation, which lists the opponents in the order the unit
//! numbers its attacks ([`SmaxRules::opponent`]: allies see the enemies in order, enemies see
//! the allies in reverse order); this port reads the state with the same `float32` round trip
//! (relative positions divided by the sight range, then multiplied back), so borderline range
//! tests fall the same way.

use super::draws::SmaxDraws;
use super::units::{MAP_HEIGHT, MAP_WIDTH, MAX_UNITS, NUM_MOVEMENT_ACTIONS, STOP};
use super::world::{SmaxRules, SmaxState};

/// Memory of one unit's heuristic (SMAX's `HeuristicPolicyState`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeuristicMemory {
    /// Where the unit heads when it sees no opponent; `(0, 0)` until its first step.
    pub default_target: [f32; 2],
    /// Index (in the unit's observed opponent list) of its last target, `-1` for none.
    pub last_attacked: i32,
}

impl HeuristicMemory {
    /// The memory at the start of an episode.
    pub const INITIAL: HeuristicMemory = HeuristicMemory {
        default_target: [0.0, 0.0],
        last_attacked: -1,
    };
}

/// What unit `u` sees of entry `m` of its opponent list: the opponent's position relative to
/// `u` after SMAX's observation round trip, and whether it is visible (alive and closer than
/// the sight range).
fn observed_opponent(rules: &SmaxRules, s: &SmaxState, u: usize, m: usize) -> ([f32; 2], bool) {
    let other = rules.opponent(u, m);
    let sight = rules.stats[u].sight_range;
    let visible =
        s.alive[u] && s.alive[other] && super::world::distance(s.pos[other], s.pos[u]) < sight;
    if !visible {
        return ([0.0, 0.0], false);
    }
    let rel = [
        (s.pos[other][0] - s.pos[u][0]) / sight * sight,
        (s.pos[other][1] - s.pos[u][1]) / sight * sight,
    ];
    (rel, true)
}

/// Actions of every enemy for state `s`, written to `actions[num_allies..num_units]`, with
/// each enemy's memory (`memory[k]` for enemy `k`) updated. Dead enemies get `STOP` (SMAX
/// gives them an action that the world ignores and no observation shows).
pub fn enemy_actions(
    rules: &SmaxRules,
    s: &SmaxState,
    memory: &mut [HeuristicMemory],
    draws: &mut impl SmaxDraws,
    actions: &mut [u8],
) {
    team_actions(
        rules,
        s,
        rules.num_allies..rules.num_units,
        memory,
        draws,
        actions,
    );
}

/// Actions of every ally for state `s` under the same heuristic, written to
/// `actions[..num_allies]`, with each ally's memory (`memory[i]` for ally `i`) updated; dead
/// allies get `STOP`, their only available action. `draws` picks the visible enemy an ally
/// walks towards ([`SmaxDraws::heuristic_target`] with the ally's index).
pub fn ally_actions(
    rules: &SmaxRules,
    s: &SmaxState,
    memory: &mut [HeuristicMemory],
    draws: &mut impl SmaxDraws,
    actions: &mut [u8],
) {
    team_actions(rules, s, 0..rules.num_allies, memory, draws, actions);
}

/// The heuristic's actions of the units `team` (one team's index range), memory `k` for the
/// team's unit `k`.
fn team_actions(
    rules: &SmaxRules,
    s: &SmaxState,
    team: std::ops::Range<usize>,
    memory: &mut [HeuristicMemory],
    draws: &mut impl SmaxDraws,
    actions: &mut [u8],
) {
    let first = team.start;
    for u in team {
        actions[u] = if s.alive[u] {
            unit_action(rules, s, u, &mut memory[u - first], draws)
        } else {
            STOP
        };
    }
}

/// The heuristic action of live unit `u` (see the module docs).
fn unit_action(
    rules: &SmaxRules,
    s: &SmaxState,
    u: usize,
    memory: &mut HeuristicMemory,
    draws: &mut impl SmaxDraws,
) -> u8 {
    let n = rules.num_opponents(u);
    let was_initial = *memory == HeuristicMemory::INITIAL;
    let mut rel = [[0.0f32; 2]; MAX_UNITS];
    let mut visible = [false; MAX_UNITS];
    let mut shootable = [false; MAX_UNITS];
    let mut dist = [0.0f32; MAX_UNITS];
    let no_target = (MAP_WIDTH * MAP_WIDTH + MAP_HEIGHT * MAP_HEIGHT).sqrt();
    for m in 0..n {
        (rel[m], visible[m]) = observed_opponent(rules, s, u, m);
        let d = super::world::norm(rel[m]);
        shootable[m] = visible[m] && d < rules.stats[u].attack_range;
        dist[m] = if shootable[m] { d } else { no_target };
    }
    // Closest shootable opponent (first on ties), unless the last target is still shootable.
    let closest = (0..n).fold(0, |best, m| if dist[m] < dist[best] { m } else { best });
    let last = memory.last_attacked;
    let target = if last >= 0 && shootable[last as usize] {
        last as usize
    } else {
        closest
    };
    memory.last_attacked = if shootable[target] { target as i32 } else { -1 };
    let own = s.pos[u];
    if was_initial {
        let centre = [MAP_WIDTH / 2.0, MAP_HEIGHT / 2.0];
        memory.default_target = [
            -(own[0] - centre[0]) + centre[0],
            -(own[1] - centre[1]) + centre[1],
        ];
    }
    if shootable[..n].iter().any(|&x| x) {
        return (NUM_MOVEMENT_ACTIONS + target) as u8;
    }
    let goal = if visible[..n].iter().any(|&x| x) {
        let team_index = if u < rules.num_allies {
            u
        } else {
            u - rules.num_allies
        };
        let m = draws.heuristic_target(team_index, &visible[..n]);
        [rel[m][0] + own[0], rel[m][1] + own[1]]
    } else {
        memory.default_target
    };
    move_towards([goal[0] - own[0], goal[1] - own[1]])
}

/// The movement action most aligned with `v` (up, right, down, left; the first on ties).
fn move_towards(v: [f32; 2]) -> u8 {
    let similarity = [v[1], v[0], -v[1], -v[0]];
    let mut best = 0;
    for a in 1..4 {
        if similarity[a] > similarity[best] {
            best = a;
        }
    }
    best as u8
}

#[cfg(test)]
mod tests {
    use super::super::world::tests::{FixedDraws, lined_up};
    use super::*;

    fn actions_of(rules: &SmaxRules, s: &SmaxState, memory: &mut [HeuristicMemory]) -> Vec<u8> {
        let mut actions = vec![STOP; rules.num_units];
        enemy_actions(rules, s, memory, &mut FixedDraws(0.0), &mut actions);
        actions
    }

    #[test]
    fn an_enemy_attacks_the_closest_shootable_ally() {
        let (rules, mut s) = lined_up();
        // Enemy 0 (unit 5, at (22, 4)); allies 1 and 2 within 5, ally 2 closer.
        s.pos[1] = [18.0, 4.0]; // 4.0 away
        s.pos[2] = [19.0, 5.0]; // √10 ≈ 3.16 away
        let mut memory = [HeuristicMemory::INITIAL; 6];
        let a = actions_of(&rules, &s, &mut memory);
        // Ally 2 is entry 4 − 2 = 2 of the enemy's reversed ally list.
        assert_eq!(a[5], 5 + 2);
        assert_eq!(rules.attack_target(5, a[5]), Some(2));
        assert_eq!(memory[0].last_attacked, 2);
        // The default target is the spawn point mirrored through the centre.
        assert_eq!(memory[0].default_target, [10.0, 28.0]);
        // Ally 1 comes closer, but the enemy sticks to its target while it is shootable.
        s.pos[1] = [20.0, 4.0];
        let a = actions_of(&rules, &s, &mut memory);
        assert_eq!(rules.attack_target(5, a[5]), Some(2));
        // Once ally 2 is out of range the closest one is chosen again.
        s.pos[2] = [10.0, 7.0];
        let a = actions_of(&rules, &s, &mut memory);
        assert_eq!(rules.attack_target(5, a[5]), Some(1));
    }

    #[test]
    fn an_enemy_walks_towards_a_visible_ally_or_its_default_target() {
        let (rules, mut s) = lined_up();
        let mut memory = [HeuristicMemory::INITIAL; 6];
        // Nothing within sight 9 of enemy 0 at (22, 4): walk to (10, 28), i.e. up.
        let a = actions_of(&rules, &s, &mut memory);
        assert_eq!(a[5], 0);
        // Ally 0 visible 5.85 away to the left, out of range 5: walk to it.
        s.pos[0] = [16.5, 6.0];
        let a = actions_of(&rules, &s, &mut memory);
        assert_eq!(a[5], 3);
        // Dead enemies stop.
        s.alive[5] = false;
        let a = actions_of(&rules, &s, &mut memory);
        assert_eq!(a[5], STOP);
    }

    #[test]
    fn the_allies_heuristic_attacks_the_closest_enemy_or_walks_to_the_mirrored_spawn() {
        let (rules, mut s) = lined_up();
        // Allies 0 at (10, 4) and 1 at (10, 7); enemy 1 (unit 6) 3 from ally 0, enemy 0
        // (unit 5) √17 from it: both allies shoot enemy 1 (action 5 + 1, enemies in order).
        s.pos[6] = [13.0, 4.0];
        s.pos[5] = [14.0, 5.0];
        s.alive[3] = false;
        let mut memory = [HeuristicMemory::INITIAL; 5];
        let mut actions = vec![9; rules.num_units];
        ally_actions(&rules, &s, &mut memory, &mut FixedDraws(0.0), &mut actions);
        assert_eq!(&actions[..2], &[6, 6]);
        assert_eq!(rules.attack_target(0, actions[0]), Some(6));
        assert_eq!(memory[0].last_attacked, 1);
        // Ally 4 at (10, 16) sees no enemy: it heads for (22, 16), i.e. right; dead ally 3
        // stops; the enemies' entries are left alone.
        assert_eq!(memory[4].default_target, [22.0, 16.0]);
        assert_eq!((actions[4], actions[3]), (1, STOP));
        assert!(actions[5..].iter().all(|&a| a == 9));
        // Ally 2 at (10, 10) sees enemy 1 5.83 away, out of range: it walks towards it.
        s.pos[6] = [13.0, 5.0];
        s.pos[5] = [20.0, 4.0];
        ally_actions(&rules, &s, &mut memory, &mut FixedDraws(0.0), &mut actions);
        assert_eq!(actions[2], 2);
    }

    #[test]
    fn move_towards_takes_the_most_aligned_direction() {
        assert_eq!(move_towards([0.0, 2.0]), 0);
        assert_eq!(move_towards([3.0, 1.0]), 1);
        assert_eq!(move_towards([0.5, -1.0]), 2);
        assert_eq!(move_towards([-3.0, 1.0]), 3);
        assert_eq!(move_towards([1.0, 1.0]), 0);
        assert_eq!(move_towards([0.0, 0.0]), 0);
    }
}

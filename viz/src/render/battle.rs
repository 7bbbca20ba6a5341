//! An SMAX battle drawn on a [`Canvas`]: the 32 × 32 map (`y` up) framed by its border, a line
//! from every unit whose last action was an attack to its target, every live unit as a disc of
//! its type's radius in its team's colour (allies blue, enemies red) with a health bar above it
//! (green: the fraction of its type's health left), and a small grey cross where a unit fell.
//!
//! An attack line shows the action of the step that led to the frame, so the first frame has
//! none; the attack may not have landed (the weapon can still be cooling down). A unit killed in
//! that step keeps its line in that frame.

use super::canvas::{Canvas, color};
use pegmarl_core::env::smax::units::{MAP_HEIGHT, MAP_WIDTH};
use pegmarl_core::env::smax::{SmaxRules, SmaxSnapshot, SmaxState};

/// Pixels per map unit.
pub const PX_PER_UNIT: f32 = 20.0;
/// Blank pixels around the map (room for the health bars of units at its edge).
pub const MARGIN_PX: usize = 16;
/// Side of the battle image in pixels (the map is square).
pub const BATTLE_PX: usize = (MAP_WIDTH * PX_PER_UNIT) as usize + 2 * MARGIN_PX;
/// Width of a full health bar in pixels.
pub const HEALTH_BAR_PX: usize = 18;
/// Height of a health bar in pixels.
pub const HEALTH_BAR_HEIGHT_PX: usize = 3;
/// Pixels between a unit's disc and its health bar.
const HEALTH_BAR_GAP_PX: f32 = 3.0;
/// Width of the map border in pixels.
const BORDER_PX: usize = 2;
/// Half the side of a fallen unit's cross in pixels.
const CROSS_PX: f32 = 3.5;

/// Pixel of map point `p` (`y` up).
pub fn battle_pixel(p: [f32; 2]) -> (f32, f32) {
    (
        MARGIN_PX as f32 + p[0] * PX_PER_UNIT,
        MARGIN_PX as f32 + (MAP_HEIGHT - p[1]) * PX_PER_UNIT,
    )
}

/// Radius in pixels of unit `u`'s disc.
pub fn unit_radius_px(rules: &SmaxRules, u: usize) -> f32 {
    (rules.stats[u].radius * PX_PER_UNIT).max(3.0)
}

/// The colour of unit `u`'s team.
pub fn team_color(rules: &SmaxRules, u: usize) -> u8 {
    if u < rules.num_allies {
        color::ALLY
    } else {
        color::ENEMY
    }
}

/// A frame of the battle.
pub fn draw_battle(rules: &SmaxRules, snap: &SmaxSnapshot) -> Canvas {
    let mut c = Canvas::new(BATTLE_PX, BATTLE_PX, color::BACKGROUND);
    draw_battle_into(&mut c, rules, snap);
    c
}

/// Draws a frame of the battle onto `c` (a `BATTLE_PX` square), replacing what it held.
pub fn draw_battle_into(c: &mut Canvas, rules: &SmaxRules, snap: &SmaxSnapshot) {
    c.pixels.fill(color::BACKGROUND);
    let (x0, y0) = battle_pixel([0.0, MAP_HEIGHT]);
    let (x1, y1) = battle_pixel([MAP_WIDTH, 0.0]);
    let (x0, y0) = (x0 as usize - BORDER_PX, y0 as usize - BORDER_PX);
    let (x1, y1) = (x1 as usize + BORDER_PX, y1 as usize + BORDER_PX);
    c.outline_rect(x0, y0, x1, y1, BORDER_PX, color::WALL);
    draw_attack_lines(c, rules, snap);
    draw_fallen(c, rules, &snap.state);
    for u in (0..rules.num_units).filter(|&u| snap.state.alive[u]) {
        let (x, y) = battle_pixel(snap.state.pos[u]);
        let r = unit_radius_px(rules, u);
        c.fill_circle(x, y, r + 1.5, color::BLACK);
        c.fill_circle(x, y, r, team_color(rules, u));
    }
    for u in (0..rules.num_units).filter(|&u| snap.state.alive[u]) {
        draw_health_bar(c, rules, &snap.state, u);
    }
}

/// A line from every unit whose last action was an attack to its target, in the attacker's
/// shot colour.
fn draw_attack_lines(c: &mut Canvas, rules: &SmaxRules, snap: &SmaxSnapshot) {
    for (u, &action) in snap.last_actions.iter().enumerate().take(rules.num_units) {
        let Some(target) = rules.attack_target(u, action) else {
            continue;
        };
        let shot = if u < rules.num_allies {
            color::ALLY_SHOT
        } else {
            color::ENEMY_SHOT
        };
        let from = battle_pixel(snap.state.pos[u]);
        let to = battle_pixel(snap.state.pos[target]);
        c.draw_line(from, to, 2, shot);
    }
}

/// A small cross where each dead unit fell.
fn draw_fallen(c: &mut Canvas, rules: &SmaxRules, s: &SmaxState) {
    for u in (0..rules.num_units).filter(|&u| !s.alive[u]) {
        let (x, y) = battle_pixel(s.pos[u]);
        let d = CROSS_PX;
        c.draw_line((x - d, y - d), (x + d, y + d), 2, color::FALLEN);
        c.draw_line((x - d, y + d), (x + d, y - d), 2, color::FALLEN);
    }
}

/// Pixels of unit `u`'s health bar that show health left: its health over its type's, of
/// [`HEALTH_BAR_PX`], at least one while it lives.
pub fn health_bar_fill_px(rules: &SmaxRules, s: &SmaxState, u: usize) -> usize {
    let fraction = (s.health[u] / rules.stats[u].health).clamp(0.0, 1.0);
    let fill = (fraction * HEALTH_BAR_PX as f32).round() as usize;
    if s.health[u] > 0.0 { fill.max(1) } else { 0 }
}

/// Unit `u`'s health bar, centred above its disc.
fn draw_health_bar(c: &mut Canvas, rules: &SmaxRules, s: &SmaxState, u: usize) {
    let (x, y) = battle_pixel(s.pos[u]);
    let top = y - unit_radius_px(rules, u) - HEALTH_BAR_GAP_PX - HEALTH_BAR_HEIGHT_PX as f32;
    let left = (x - HEALTH_BAR_PX as f32 / 2.0).round().max(0.0) as usize;
    let top = top.round().max(0.0) as usize;
    let bottom = top + HEALTH_BAR_HEIGHT_PX;
    let fill = health_bar_fill_px(rules, s, u);
    c.fill_rect(left, top, left + HEALTH_BAR_PX, bottom, color::HEALTH_LOST);
    c.fill_rect(left, top, left + fill, bottom, color::HEALTH);
}

/// A battle state for the renderers' tests.
#[cfg(test)]
pub(crate) mod test_state {
    use pegmarl_core::env::smax::units::{MAX_UNITS, STOP};
    use pegmarl_core::env::smax::{SmaxMap, SmaxRules, SmaxSnapshot, SmaxState};

    /// `map`'s allies in a column at x = 8, its enemies at x = 24, 3 apart in y from y = 4
    /// (every centre on a whole pixel), nobody acting.
    pub(crate) fn lined_up(map: SmaxMap) -> (SmaxRules, SmaxSnapshot) {
        let rules = SmaxRules::new(map, true, 100);
        let mut pos = [[0.0; 2]; MAX_UNITS];
        for (u, p) in pos.iter_mut().enumerate().take(rules.num_units) {
            let (x, row) = if u < rules.num_allies {
                (8.0, u)
            } else {
                (24.0, u - rules.num_allies)
            };
            *p = [x, 4.0 + 3.0 * row as f32];
        }
        let state = SmaxState::at_positions(&rules, &pos);
        let last_actions = vec![STOP; rules.num_units];
        (
            rules,
            SmaxSnapshot {
                state,
                last_actions,
            },
        )
    }
}

#[cfg(test)]
mod tests {
    use super::test_state::lined_up;
    use super::*;
    use pegmarl_core::env::smax::units::{MAP_3S_VS_4Z, MAP_5M_VS_6M};

    /// Pixels of a disc of `rules`' unit `u` centred on a whole pixel.
    fn disc_px(rules: &SmaxRules, u: usize) -> usize {
        let mut c = Canvas::new(64, 64, color::BACKGROUND);
        c.fill_circle(32.0, 32.0, unit_radius_px(rules, u), color::ALLY);
        c.count(color::ALLY)
    }

    #[test]
    fn every_live_unit_is_one_disc_of_its_team_colour_and_type_radius() {
        for map in [MAP_5M_VS_6M, MAP_3S_VS_4Z] {
            let (rules, mut snap) = lined_up(map);
            let (allies, enemies) = (rules.num_allies, rules.num_enemies());
            let c = draw_battle(&rules, &snap);
            assert_eq!((c.width, c.height), (BATTLE_PX, BATTLE_PX));
            assert_eq!(
                c.count(color::ALLY),
                allies * disc_px(&rules, 0),
                "{}",
                map.name
            );
            assert_eq!(c.count(color::ENEMY), enemies * disc_px(&rules, allies));
            let (x, y) = battle_pixel(snap.state.pos[allies]);
            assert_eq!(c.get(x as usize, y as usize), color::ENEMY);
            assert_eq!(c.count(color::FALLEN), 0);
            // A dead enemy is a grey cross, not a disc.
            snap.state.alive[allies] = false;
            snap.state.health[allies] = 0.0;
            let c = draw_battle(&rules, &snap);
            assert_eq!(
                c.count(color::ENEMY),
                (enemies - 1) * disc_px(&rules, allies)
            );
            assert_eq!(c.get(x as usize, y as usize), color::FALLEN);
        }
        // Stalkers (r = 0.625) are drawn larger than zealots (0.5) and marines (0.375).
        let (r3, _) = lined_up(MAP_3S_VS_4Z);
        let (r5, _) = lined_up(MAP_5M_VS_6M);
        assert!(disc_px(&r3, 0) > disc_px(&r3, 3) && disc_px(&r3, 3) > disc_px(&r5, 0));
    }

    #[test]
    fn the_map_border_frames_the_map() {
        let (rules, snap) = lined_up(MAP_5M_VS_6M);
        let c = draw_battle(&rules, &snap);
        let (x0, y0) = battle_pixel([0.0, MAP_HEIGHT]);
        let (x1, y1) = battle_pixel([MAP_WIDTH, 0.0]);
        let (mx, my) = ((x0 + x1) as usize / 2, (y0 + y1) as usize / 2);
        assert_eq!(c.get(x0 as usize - 1, my), color::WALL);
        assert_eq!(c.get(x1 as usize + 1, my), color::WALL);
        assert_eq!(c.get(mx, y0 as usize - 1), color::WALL);
        assert_eq!(c.get(mx, y1 as usize + 1), color::WALL);
        assert_eq!(c.get(mx, my), color::BACKGROUND);
        assert_eq!(c.get(0, 0), color::BACKGROUND);
    }

    #[test]
    fn a_health_bar_shrinks_as_health_falls() {
        let (rules, mut snap) = lined_up(MAP_5M_VS_6M);
        let full = draw_battle(&rules, &snap).count(color::HEALTH);
        assert_eq!(full, rules.num_units * HEALTH_BAR_PX * HEALTH_BAR_HEIGHT_PX);
        let mut last = HEALTH_BAR_PX;
        for health in [36.0, 22.5, 9.0, 0.5] {
            snap.state.health[0] = health;
            let c = draw_battle(&rules, &snap);
            let fill = health_bar_fill_px(&rules, &snap.state, 0);
            assert!(fill < last && fill >= 1, "{health}: {fill}");
            let lost = (HEALTH_BAR_PX - fill) * HEALTH_BAR_HEIGHT_PX;
            assert_eq!(c.count(color::HEALTH), full - lost);
            assert_eq!(c.count(color::HEALTH_LOST), lost);
            last = fill;
        }
        snap.state.health[0] = 22.5;
        assert_eq!(
            health_bar_fill_px(&rules, &snap.state, 0),
            HEALTH_BAR_PX / 2
        );
    }

    #[test]
    fn an_attack_draws_a_line_from_the_attacker_to_its_target() {
        let (rules, mut snap) = lined_up(MAP_5M_VS_6M);
        let c = draw_battle(&rules, &snap);
        assert_eq!(c.count(color::ALLY_SHOT) + c.count(color::ENEMY_SHOT), 0);
        snap.last_actions[0] = 5 + 1; // ally 0 attacks enemy 1 (unit 6)
        snap.last_actions[10] = 5; // enemy 5 attacks ally 4 (enemies number allies reversed)
        let c = draw_battle(&rules, &snap);
        let mid = |a: usize, b: usize| {
            let (p, q) = (snap.state.pos[a], snap.state.pos[b]);
            let (x, y) = battle_pixel([(p[0] + q[0]) / 2.0, (p[1] + q[1]) / 2.0]);
            c.get(x as usize, y as usize)
        };
        assert_eq!(mid(0, 6), color::ALLY_SHOT);
        assert_eq!(mid(10, 4), color::ENEMY_SHOT);
        // The line runs under the discs: both ends keep their team colours.
        let (x, y) = battle_pixel(snap.state.pos[6]);
        assert_eq!(c.get(x as usize, y as usize), color::ENEMY);
    }
}

//! An SMAX battle as text: the 32 × 32 map on a 64 × 32 character raster (a character is half a
//! map unit wide and one high, so the map looks square in a terminal; `y` up) inside a `+-|`
//! frame, then one line per team with every unit's health.
//!
//! Legend: digits the allies (the agent's index), letters the enemies (`a` for enemy 0), `*`
//! several live units in one character, `x` where a unit fell, `.` empty. A unit in the health
//! lines reads `0 m 36/45 >b`: symbol, type (SMAX's shorthand), health over its type's, and
//! `>b` when its last action attacked unit `b`.

use pegmarl_core::env::smax::units::{MAP_HEIGHT, MAP_WIDTH};
use pegmarl_core::env::smax::{SmaxRules, SmaxSnapshot};
use std::fmt::Write;

/// Columns of the raster.
pub const BATTLE_COLS: usize = 64;
/// Rows of the raster.
pub const BATTLE_ROWS: usize = 32;
/// The legend printed under every frame.
pub const BATTLE_LEGEND: &str =
    "legend: digits allies (agents), letters enemies, * several units, x fallen, >k attacked k";

/// The symbol of unit `u`: allies a digit, enemies a letter.
pub fn unit_symbol(rules: &SmaxRules, u: usize) -> char {
    if u < rules.num_allies {
        char::from(b'0' + u as u8)
    } else {
        char::from(b'a' + (u - rules.num_allies) as u8)
    }
}

/// Raster cell `(row, column)` of map point `p`, clamped to the map.
fn cell(p: [f32; 2]) -> (usize, usize) {
    let col = (p[0] / MAP_WIDTH * BATTLE_COLS as f32).max(0.0) as usize;
    let row = ((MAP_HEIGHT - p[1]) / MAP_HEIGHT * BATTLE_ROWS as f32).max(0.0) as usize;
    (row.min(BATTLE_ROWS - 1), col.min(BATTLE_COLS - 1))
}

/// The raster: fallen units first, then live ones over them.
fn raster(rules: &SmaxRules, snap: &SmaxSnapshot) -> [[u8; BATTLE_COLS]; BATTLE_ROWS] {
    let mut grid = [[b'.'; BATTLE_COLS]; BATTLE_ROWS];
    let s = &snap.state;
    for u in (0..rules.num_units).filter(|&u| !s.alive[u]) {
        let (r, c) = cell(s.pos[u]);
        grid[r][c] = b'x';
    }
    for u in (0..rules.num_units).filter(|&u| s.alive[u]) {
        let (r, c) = cell(s.pos[u]);
        let ch = &mut grid[r][c];
        *ch = if ch.is_ascii_alphanumeric() && *ch != b'x' {
            b'*'
        } else {
            unit_symbol(rules, u) as u8
        };
    }
    grid
}

/// Appends the health line of the units `units` of one team.
fn health_line(
    s: &mut String,
    rules: &SmaxRules,
    snap: &SmaxSnapshot,
    team: &str,
    units: std::ops::Range<usize>,
) {
    let _ = write!(s, "{team:<8}");
    for u in units {
        let kind = rules.map.unit_type(u).shorthand();
        let symbol = unit_symbol(rules, u);
        if !snap.state.alive[u] {
            let _ = write!(s, "  {symbol} {kind} dead");
            continue;
        }
        let max = rules.stats[u].health;
        // Rounded up: a live unit never reads 0.
        let health = snap.state.health[u].ceil();
        let _ = write!(s, "  {symbol} {kind} {health:.0}/{max:.0}");
        let action = snap.last_actions.get(u).copied().unwrap_or(0);
        if let Some(t) = rules.attack_target(u, action) {
            let _ = write!(s, " >{}", unit_symbol(rules, t));
        }
    }
    s.push('\n');
}

/// Appends the frame's top or bottom edge.
fn push_border(out: &mut String) {
    out.push('+');
    out.extend(std::iter::repeat_n('-', BATTLE_COLS));
    out.push_str("+\n");
}

/// A frame of the battle as text.
pub fn battle_ascii(rules: &SmaxRules, snap: &SmaxSnapshot) -> String {
    let s = &snap.state;
    let alive = |units: std::ops::Range<usize>| units.filter(|&u| s.alive[u]).count();
    let (n, m) = (rules.num_allies, rules.num_units);
    let mut out = String::with_capacity((BATTLE_COLS + 3) * (BATTLE_ROWS + 6));
    let _ = writeln!(
        out,
        "t = {}  allies {}/{n} alive  enemies {}/{} alive",
        s.step,
        alive(0..n),
        alive(n..m),
        m - n
    );
    push_border(&mut out);
    for row in raster(rules, snap) {
        out.push('|');
        out.extend(row.iter().map(|&b| char::from(b)));
        out.push_str("|\n");
    }
    push_border(&mut out);
    health_line(&mut out, rules, snap, "allies:", 0..n);
    health_line(&mut out, rules, snap, "enemies:", n..m);
    out.push_str(BATTLE_LEGEND);
    out.push('\n');
    out
}

#[cfg(test)]
mod tests {
    use super::super::battle::test_state::lined_up;
    use super::*;
    use pegmarl_core::env::smax::units::{MAP_3S_VS_4Z, MAP_5M_VS_6M};

    fn grid_lines(text: &str) -> Vec<&str> {
        text.lines().skip(2).take(BATTLE_ROWS).collect()
    }

    #[test]
    fn every_live_unit_appears_once_where_it_stands() {
        for map in [MAP_5M_VS_6M, MAP_3S_VS_4Z] {
            let (rules, snap) = lined_up(map);
            let text = battle_ascii(&rules, &snap);
            let grid = grid_lines(&text);
            assert_eq!(text.lines().count(), BATTLE_ROWS + 6, "{text}");
            assert!(
                grid.iter()
                    .all(|l| l.len() == BATTLE_COLS + 2 && l.starts_with('|'))
            );
            for u in 0..rules.num_units {
                let symbol = unit_symbol(&rules, u);
                let found: Vec<(usize, usize)> = grid
                    .iter()
                    .enumerate()
                    .flat_map(|(r, l)| {
                        l.char_indices()
                            .filter(move |&(_, ch)| ch == symbol)
                            .map(move |(c, _)| (r, c - 1))
                    })
                    .collect();
                assert_eq!(
                    found,
                    vec![cell(snap.state.pos[u])],
                    "{} unit {u}",
                    map.name
                );
            }
        }
        // Ally 0 at (8, 4): column 16, row 28; enemy a at (24, 4): column 48.
        let (rules, snap) = lined_up(MAP_5M_VS_6M);
        let text = battle_ascii(&rules, &snap);
        assert_eq!(&grid_lines(&text)[28][17..18], "0");
        assert_eq!(&grid_lines(&text)[28][49..50], "a");
        assert!(text.starts_with("t = 0  allies 5/5 alive  enemies 6/6 alive\n"));
        assert!(text.contains("allies:   0 m 45/45  1 m 45/45"));
        assert!(text.ends_with(&format!("{BATTLE_LEGEND}\n")));
    }

    #[test]
    fn health_lines_show_damage_deaths_and_attacks() {
        let (rules, mut snap) = lined_up(MAP_3S_VS_4Z);
        snap.state.health[1] = 97.0;
        snap.state.alive[4] = false;
        snap.state.health[4] = 0.0;
        snap.last_actions[1] = 5 + 2; // stalker 1 attacks zealot c (unit 5)
        snap.last_actions[3] = 5; // zealot a attacks ally 2 (the enemies' list is reversed)
        let text = battle_ascii(&rules, &snap);
        assert!(
            text.contains("allies:   0 s 160/160  1 s 97/160 >c  2 s 160/160\n"),
            "{text}"
        );
        assert!(
            text.contains("enemies:  a Z 150/150 >2  b Z dead  c Z 150/150"),
            "{text}"
        );
        assert!(text.contains("enemies 3/4 alive"));
        let grid = grid_lines(&text).join("\n");
        assert!(!grid.contains('b') && grid.contains('x'));
        // Two units in one character show as `*`.
        snap.state.pos[0] = snap.state.pos[1];
        let grid = grid_lines(&battle_ascii(&rules, &snap)).join("\n");
        assert!(grid.contains('*') && !grid.contains('0') && !grid.contains('1'));
    }
}

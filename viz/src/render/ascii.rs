//! Text frames for the terminal.
//!
//! Gridworld legend: `0`–`3` agents, `a`–`d` the goal of agent 0–3, `#` wall, `~` lava, `+` closed
//! door, `/` open door, `.` empty; row 0 is printed last (at the bottom). coopnav: the world
//! square `[-1.2, 1.2]²` on a 48 × 24 character raster, `#` wall, `*` landmark, digits agents.

use super::scene::COOPNAV_EXTENT;
use pegmarl_core::env::coopnav::{
    CoopNavSnapshot, LANDMARKS, WALL_CENTER, WALL_HEIGHT, WALL_WIDTH,
};
use pegmarl_core::env::grid::{GridLayout, GridSnapshot};
use std::fmt::Write;

/// Columns of the coopnav raster.
pub const COOPNAV_COLS: usize = 48;
/// Rows of the coopnav raster.
pub const COOPNAV_ROWS: usize = 24;

/// A gridworld frame; `slots` gives each agent's number in the joint scenario.
pub fn grid_ascii(layout: &GridLayout, snap: &GridSnapshot, slots: &[usize]) -> String {
    let mut s = String::new();
    let door = if layout.door.is_none() {
        String::new()
    } else if snap.door_open {
        "  door open".into()
    } else {
        "  door closed".into()
    };
    let _ = writeln!(s, "t = {}{door}", snap.t);
    for i in (0..layout.rows).rev() {
        for j in 0..layout.cols {
            let cell = (i, j);
            let slot = |a: usize| slots.get(a).copied().unwrap_or(a);
            let ch = if let Some(a) = snap.positions.iter().position(|&p| p == cell) {
                char::from(b'0' + slot(a) as u8)
            } else if let Some(a) = layout.goals.iter().position(|&g| g == cell) {
                char::from(b'a' + slot(a) as u8)
            } else if layout.is_wall(cell) {
                '#'
            } else if layout.is_lava(cell) {
                '~'
            } else if layout.door.as_ref().is_some_and(|d| d.cell == cell) {
                if snap.door_open { '/' } else { '+' }
            } else {
                '.'
            };
            s.push(ch);
        }
        s.push('\n');
    }
    s
}

/// Raster cell of world point `p`, if inside the shown square.
fn raster(p: [f32; 2]) -> Option<(usize, usize)> {
    let fx = (p[0] + COOPNAV_EXTENT) / (2.0 * COOPNAV_EXTENT) * COOPNAV_COLS as f32;
    let fy = (COOPNAV_EXTENT - p[1]) / (2.0 * COOPNAV_EXTENT) * COOPNAV_ROWS as f32;
    (fx >= 0.0 && fy >= 0.0 && (fx as usize) < COOPNAV_COLS && (fy as usize) < COOPNAV_ROWS)
        .then_some((fy as usize, fx as usize))
}

/// A coopnav frame.
pub fn coopnav_ascii(snap: &CoopNavSnapshot, slots: &[usize]) -> String {
    let mut grid = vec![vec!['.'; COOPNAV_COLS]; COOPNAV_ROWS];
    for (r, row) in grid.iter_mut().enumerate() {
        for (c, ch) in row.iter_mut().enumerate() {
            let x = (c as f32 + 0.5) / COOPNAV_COLS as f32 * 2.0 * COOPNAV_EXTENT - COOPNAV_EXTENT;
            let y = COOPNAV_EXTENT - (r as f32 + 0.5) / COOPNAV_ROWS as f32 * 2.0 * COOPNAV_EXTENT;
            if (x - WALL_CENTER[0]).abs() <= WALL_WIDTH / 2.0
                && (y - WALL_CENTER[1]).abs() <= WALL_HEIGHT / 2.0
            {
                *ch = '#';
            }
        }
    }
    for l in LANDMARKS {
        if let Some((r, c)) = raster(l) {
            grid[r][c] = '*';
        }
    }
    for (a, &p) in snap.positions.iter().enumerate() {
        if let Some((r, c)) = raster(p) {
            grid[r][c] = char::from(b'0' + slots.get(a).copied().unwrap_or(a) as u8);
        }
    }
    let mut s = format!("t = {}\n", snap.t);
    for row in grid {
        s.extend(row);
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use pegmarl_core::env::registry::grid_layout;

    #[test]
    fn door_hard_start_frame() {
        let layout = grid_layout("door-hard").unwrap();
        let snap = GridSnapshot {
            positions: vec![(2, 0), (2, 5)],
            door_open: false,
            t: 0,
        };
        let expected = "t = 0  door closed\n\
                        ...#...#..\n\
                        ...#...#..\n\
                        0..+.1.#.a\n\
                        ...#...#..\n\
                        ...#...b..\n";
        assert_eq!(grid_ascii(&layout, &snap, &[0, 1]), expected);
    }

    #[test]
    fn lava_frame_and_personalized_slots() {
        let layout = grid_layout("lava-4:agent2").unwrap();
        let snap = GridSnapshot {
            positions: vec![(9, 9)],
            door_open: false,
            t: 3,
        };
        let text = grid_ascii(&layout, &snap, &[2]);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], "t = 3");
        assert_eq!(lines[1], ".........2");
        assert_eq!(lines[5], "..~~~~~~..");
        assert_eq!(lines[10], "c.........");
    }

    #[test]
    fn coopnav_frame_shows_wall_landmarks_and_agents() {
        let snap = CoopNavSnapshot {
            positions: vec![[-0.9, 0.45], [-0.55, 0.275]],
            velocities: vec![[0.0; 2]; 2],
            t: 7,
        };
        let text = coopnav_ascii(&snap, &[0, 1]);
        assert_eq!(text.lines().count(), COOPNAV_ROWS + 1);
        assert!(text.starts_with("t = 7\n"));
        assert_eq!(text.matches('*').count(), 2);
        assert!(text.contains('0') && text.contains('1') && text.contains('#'));
    }
}

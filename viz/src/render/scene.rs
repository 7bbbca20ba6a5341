//! A scenario state drawn on a [`Canvas`]: map, goals, door, agents.

use super::canvas::{Canvas, color};
use pegmarl_core::env::coopnav::{
    AGENT_SIZE, LANDMARK_SIZE, LANDMARKS, WALL_CENTER, WALL_HEIGHT, WALL_WIDTH,
};
use pegmarl_core::env::grid::{GridLayout, GridSnapshot};
use pegmarl_core::env::{ScenarioSpec, coopnav::CoopNavSnapshot};

/// Side of a gridworld cell in pixels.
pub const CELL_PX: usize = 40;
/// Side of the coopnav image in pixels.
pub const COOPNAV_PX: usize = 480;
/// Half-width of the world square the coopnav image shows (`[-1.2, 1.2]²`).
pub const COOPNAV_EXTENT: f32 = 1.2;

/// Colour slot of each agent of `spec`: a personalized MDP keeps its agent's colour from the
/// joint scenario (door-hard:agent1 is green).
pub fn agent_slots(spec: &ScenarioSpec) -> Vec<usize> {
    match spec.personal_agent {
        Some(a) => vec![a],
        None => (0..spec.num_agents).collect(),
    }
}

/// Top-left pixel of cell `(i, j)` (row 0 at the bottom).
pub fn cell_origin(layout: &GridLayout, (i, j): (usize, usize)) -> (usize, usize) {
    (j * CELL_PX, (layout.rows - 1 - i) * CELL_PX)
}

/// Draws the static map: background, grid lines, walls, lava, door and goals. `door_open`
/// picks the door's colour; `slots` gives each agent's colour slot.
pub fn draw_grid_map(layout: &GridLayout, door_open: bool, slots: &[usize]) -> Canvas {
    let mut c = Canvas::new(
        layout.cols * CELL_PX,
        layout.rows * CELL_PX,
        color::BACKGROUND,
    );
    for i in 0..layout.rows {
        for j in 0..layout.cols {
            let (x, y) = cell_origin(layout, (i, j));
            let fill = if layout.is_wall((i, j)) {
                color::WALL
            } else if layout.is_lava((i, j)) {
                color::LAVA
            } else {
                color::BACKGROUND
            };
            c.fill_rect(x, y, x + CELL_PX, y + CELL_PX, fill);
            c.outline_rect(x, y, x + CELL_PX, y + CELL_PX, 1, color::GRID);
        }
    }
    if let Some(door) = &layout.door {
        let (x, y) = cell_origin(layout, door.cell);
        let fill = if door_open {
            color::DOOR_OPEN
        } else {
            color::DOOR_CLOSED
        };
        c.fill_rect(x + 1, y + 1, x + CELL_PX - 1, y + CELL_PX - 1, fill);
    }
    for (a, &goal) in layout.goals.iter().enumerate() {
        let slot = slots.get(a).copied().unwrap_or(a) as u8;
        let (x, y) = cell_origin(layout, goal);
        c.fill_rect(
            x + 3,
            y + 3,
            x + CELL_PX - 3,
            y + CELL_PX - 3,
            color::GOAL + slot,
        );
        c.outline_rect(
            x + 3,
            y + 3,
            x + CELL_PX - 3,
            y + CELL_PX - 3,
            2,
            color::AGENT + slot,
        );
    }
    c
}

/// Draws agents as discs on `c`.
pub fn draw_grid_agents(
    c: &mut Canvas,
    layout: &GridLayout,
    positions: &[(usize, usize)],
    slots: &[usize],
) {
    for (a, &p) in positions.iter().enumerate() {
        let slot = slots.get(a).copied().unwrap_or(a) as u8;
        let (x, y) = cell_origin(layout, p);
        let (cx, cy) = ((x + CELL_PX / 2) as f32, (y + CELL_PX / 2) as f32);
        let r = CELL_PX as f32 * 0.34;
        c.fill_circle(cx, cy, r + 1.5, color::BLACK);
        c.fill_circle(cx, cy, r, color::AGENT + slot);
    }
}

/// A gridworld frame.
pub fn draw_grid(layout: &GridLayout, snap: &GridSnapshot, slots: &[usize]) -> Canvas {
    let mut c = draw_grid_map(layout, snap.door_open, slots);
    draw_grid_agents(&mut c, layout, &snap.positions, slots);
    c
}

/// Pixel of world point `p` in the coopnav image (`y` up).
pub fn coopnav_pixel(p: [f32; 2]) -> (f32, f32) {
    let scale = COOPNAV_PX as f32 / (2.0 * COOPNAV_EXTENT);
    (
        (p[0] + COOPNAV_EXTENT) * scale,
        (COOPNAV_EXTENT - p[1]) * scale,
    )
}

/// The coopnav map: background, the `[-1, 1]²` frame, the wall and the landmarks.
pub fn draw_coopnav_map() -> Canvas {
    let mut c = Canvas::new(COOPNAV_PX, COOPNAV_PX, color::BACKGROUND);
    let (x0, y0) = coopnav_pixel([-1.0, 1.0]);
    let (x1, y1) = coopnav_pixel([1.0, -1.0]);
    c.outline_rect(
        x0 as usize,
        y0 as usize,
        x1 as usize,
        y1 as usize,
        1,
        color::GRID,
    );
    let (wx0, wy0) = coopnav_pixel([
        WALL_CENTER[0] - WALL_WIDTH / 2.0,
        WALL_CENTER[1] + WALL_HEIGHT / 2.0,
    ]);
    let (wx1, wy1) = coopnav_pixel([
        WALL_CENTER[0] + WALL_WIDTH / 2.0,
        WALL_CENTER[1] - WALL_HEIGHT / 2.0,
    ]);
    c.fill_rect(
        wx0.round() as usize,
        wy0.round() as usize,
        wx1.round() as usize,
        wy1.round() as usize,
        color::WALL,
    );
    draw_landmarks(&mut c);
    c
}

/// Draws the landmarks as small dark discs.
pub fn draw_landmarks(c: &mut Canvas) {
    let scale = COOPNAV_PX as f32 / (2.0 * COOPNAV_EXTENT);
    for l in LANDMARKS {
        let (x, y) = coopnav_pixel(l);
        c.fill_circle(x, y, (LANDMARK_SIZE * scale).max(3.0), color::LANDMARK);
    }
}

/// A coopnav frame.
pub fn draw_coopnav(snap: &CoopNavSnapshot, slots: &[usize]) -> Canvas {
    let mut c = draw_coopnav_map();
    let scale = COOPNAV_PX as f32 / (2.0 * COOPNAV_EXTENT);
    for (a, &p) in snap.positions.iter().enumerate() {
        let slot = slots.get(a).copied().unwrap_or(a) as u8;
        let (x, y) = coopnav_pixel(p);
        c.fill_circle(x, y, AGENT_SIZE * scale + 1.5, color::BLACK);
        c.fill_circle(x, y, AGENT_SIZE * scale, color::AGENT + slot);
    }
    draw_landmarks(&mut c);
    c
}

#[cfg(test)]
mod tests {
    use super::*;
    use pegmarl_core::env::registry::grid_layout;

    #[test]
    fn grid_frame_puts_walls_lava_goals_and_agents_in_their_cells() {
        let layout = grid_layout("door-hard").unwrap();
        let snap = GridSnapshot {
            positions: vec![(2, 0), (2, 5)],
            door_open: false,
            t: 0,
        };
        let c = draw_grid(&layout, &snap, &[0, 1]);
        assert_eq!((c.width, c.height), (400, 200));
        let centre = |cell| {
            let (x, y) = cell_origin(&layout, cell);
            c.get(x + CELL_PX / 2, y + CELL_PX / 2)
        };
        assert_eq!(centre((0, 3)), color::WALL);
        assert_eq!(centre((2, 3)), color::DOOR_CLOSED);
        assert_eq!(centre((2, 0)), color::AGENT);
        assert_eq!(centre((2, 5)), color::AGENT + 1);
        assert_eq!(centre((2, 9)), color::GOAL);
        assert_eq!(centre((0, 7)), color::GOAL + 1);
        assert_eq!(centre((1, 1)), color::BACKGROUND);
        // Row 0 is drawn at the bottom.
        assert_eq!(cell_origin(&layout, (0, 0)), (0, 160));
        let open = draw_grid_map(&layout, true, &[0, 1]);
        let (x, y) = cell_origin(&layout, (2, 3));
        assert_eq!(open.get(x + 20, y + 20), color::DOOR_OPEN);
        let lava = grid_layout("lava-2").unwrap();
        let m = draw_grid_map(&lava, false, &[0, 1]);
        let (x, y) = cell_origin(&lava, (4, 4));
        assert_eq!(m.get(x + 20, y + 20), color::LAVA);
    }

    #[test]
    fn coopnav_frame_draws_wall_landmarks_and_agents() {
        let snap = CoopNavSnapshot {
            positions: vec![[-0.9, 0.45], [0.5, 0.8]],
            velocities: vec![[0.0; 2]; 2],
            t: 0,
        };
        let c = draw_coopnav(&snap, &[0, 1]);
        let at = |p| {
            let (x, y) = coopnav_pixel(p);
            c.get(x as usize, y as usize)
        };
        assert_eq!(at(WALL_CENTER), color::WALL);
        assert_eq!(at(LANDMARKS[0]), color::LANDMARK);
        assert_eq!(at([-0.9, 0.45]), color::AGENT);
        assert_eq!(at([0.5, 0.8]), color::AGENT + 1);
        assert_eq!(at([0.5, -0.9]), color::BACKGROUND);
    }
}

//! State-visitation heatmaps: counts per agent and cell (gridworld) or per agent and bin of
//! the plane (coopnav), drawn one panel per agent with a logarithmic colour scale
//! (`log(1 + n) / log(1 + max)`; cells never visited stay white).

use super::canvas::{Canvas, color, ramp_index};
use super::scene::{CELL_PX, COOPNAV_EXTENT, COOPNAV_PX, cell_origin, draw_coopnav_map};
use pegmarl_core::env::EnvError;
use pegmarl_core::env::ExpertRollout;
use pegmarl_core::env::grid::GridLayout;
use pegmarl_core::env::vec::Snapshot;

/// Pixels between panels.
pub const PANEL_GAP: usize = 12;
/// Bins per axis of a coopnav heatmap.
pub const PLANE_BINS: usize = 48;

/// Visit counts of every agent on every cell of a gridworld.
#[derive(Debug, Clone, PartialEq)]
pub struct GridVisits {
    /// Rows of the grid.
    pub rows: usize,
    /// Columns of the grid.
    pub cols: usize,
    /// `counts[agent][i * cols + j]`.
    pub counts: Vec<Vec<u64>>,
}

impl GridVisits {
    /// Zero counts for `agents` agents on `layout`'s grid.
    pub fn new(layout: &GridLayout, agents: usize) -> Self {
        GridVisits {
            rows: layout.rows,
            cols: layout.cols,
            counts: vec![vec![0; layout.rows * layout.cols]; agents],
        }
    }

    /// Counts one visit of `agent` to `(i, j)`.
    pub fn add(&mut self, agent: usize, (i, j): (usize, usize)) {
        self.counts[agent][i * self.cols + j] += 1;
    }

    /// Counts every state of gridworld frames (as recorded by
    /// [`record_episode`](super::record::record_episode)).
    pub fn add_frames(&mut self, frames: &[Snapshot]) {
        for f in frames {
            if let Snapshot::Grid(g) = f {
                for (a, &p) in g.positions.iter().enumerate() {
                    self.add(a, p);
                }
            }
        }
    }

    /// Counts the states of expert demonstrations of `agent`: every `s_i` and each episode's
    /// last `s_i'`.
    pub fn add_rollout(
        &mut self,
        layout: &GridLayout,
        agent: usize,
        rollout: &ExpertRollout,
    ) -> Result<(), EnvError> {
        let pd = rollout.personal_dim;
        for row in rollout.states.chunks_exact(pd) {
            self.add(agent, layout.from_personal(row)?);
        }
        for &end in &rollout.episode_starts[1..] {
            self.add(
                agent,
                layout.from_personal(&rollout.next_states[pd * (end - 1)..pd * end])?,
            );
        }
        Ok(())
    }
}

/// Intensity in `[0, 1]` of `count` on a log scale whose top is `max`.
fn intensity(count: u64, max: u64) -> f32 {
    if max == 0 {
        0.0
    } else {
        ((1.0 + count as f64).ln() / (1.0 + max as f64).ln()) as f32
    }
}

/// One heat panel per agent: visited cells coloured by frequency, walls and lava as on the
/// map, the door outlined in brown, the agent's start marked by a small disc and its goal by
/// an outline in its colour.
pub fn grid_heatmap(layout: &GridLayout, visits: &GridVisits, slots: &[usize]) -> Canvas {
    let panels: Vec<Canvas> = visits
        .counts
        .iter()
        .enumerate()
        .map(|(a, counts)| {
            let max = counts.iter().copied().max().unwrap_or(0);
            let heat: Vec<Option<f32>> = counts
                .iter()
                .map(|&n| (n > 0).then(|| intensity(n, max)))
                .collect();
            let slot = slots.get(a).copied().unwrap_or(a);
            grid_panel(layout, &heat, a, slot)
        })
        .collect();
    Canvas::hstack(&panels, PANEL_GAP, color::WHITE)
}

/// One panel over a gridworld for agent `agent` (colour slot `slot`): every cell with a heat
/// value (`heat[i * cols + j]`, in `[0, 1]`) coloured on the ramp, walls and the cells without
/// one as on the map (lava orange, the rest white), the door outlined in brown, the agent's
/// goal outlined in its colour and its start marked by a small disc. Walls are walls whatever
/// their value.
pub fn grid_panel(layout: &GridLayout, heat: &[Option<f32>], agent: usize, slot: usize) -> Canvas {
    let mut c = Canvas::new(layout.cols * CELL_PX, layout.rows * CELL_PX, color::WHITE);
    for i in 0..layout.rows {
        for j in 0..layout.cols {
            let (x, y) = cell_origin(layout, (i, j));
            let fill = if layout.is_wall((i, j)) {
                color::WALL
            } else if let Some(h) = heat[i * layout.cols + j] {
                ramp_index(h)
            } else if layout.is_lava((i, j)) {
                color::LAVA
            } else {
                color::WHITE
            };
            c.fill_rect(x, y, x + CELL_PX, y + CELL_PX, fill);
            c.outline_rect(x, y, x + CELL_PX, y + CELL_PX, 1, color::GRID);
        }
    }
    if let Some(door) = &layout.door {
        let (x, y) = cell_origin(layout, door.cell);
        c.outline_rect(x, y, x + CELL_PX, y + CELL_PX, 3, color::DOOR_CLOSED);
    }
    let slot = slot as u8;
    if let Some(&goal) = layout.goals.get(agent) {
        let (x, y) = cell_origin(layout, goal);
        c.outline_rect(
            x + 2,
            y + 2,
            x + CELL_PX - 2,
            y + CELL_PX - 2,
            3,
            color::AGENT + slot,
        );
    }
    if let Some(&start) = layout.starts.get(agent) {
        let (x, y) = cell_origin(layout, start);
        let (cx, cy) = ((x + CELL_PX / 2) as f32, (y + CELL_PX / 2) as f32);
        c.fill_circle(cx, cy, 7.5, color::BLACK);
        c.fill_circle(cx, cy, 6.0, color::AGENT + slot);
    }
    c.outline_rect(0, 0, c.width, c.height, 2, color::BLACK);
    c
}

/// Visit counts of every agent on a `PLANE_BINS²` binning of the coopnav image square.
#[derive(Debug, Clone, PartialEq)]
pub struct PlaneVisits {
    /// `counts[agent][row * PLANE_BINS + col]`, row 0 at the top (largest `y`).
    pub counts: Vec<Vec<u64>>,
}

impl PlaneVisits {
    /// Zero counts for `agents` agents.
    pub fn new(agents: usize) -> Self {
        PlaneVisits {
            counts: vec![vec![0; PLANE_BINS * PLANE_BINS]; agents],
        }
    }

    /// Counts one visit of `agent` at world point `p` (points outside the square are dropped).
    pub fn add(&mut self, agent: usize, p: [f32; 2]) {
        let fx = (p[0] + COOPNAV_EXTENT) / (2.0 * COOPNAV_EXTENT) * PLANE_BINS as f32;
        let fy = (COOPNAV_EXTENT - p[1]) / (2.0 * COOPNAV_EXTENT) * PLANE_BINS as f32;
        if fx >= 0.0 && fy >= 0.0 && (fx as usize) < PLANE_BINS && (fy as usize) < PLANE_BINS {
            self.counts[agent][fy as usize * PLANE_BINS + fx as usize] += 1;
        }
    }

    /// Counts every state of coopnav frames.
    pub fn add_frames(&mut self, frames: &[Snapshot]) {
        for f in frames {
            if let Snapshot::CoopNav(s) = f {
                for (a, &p) in s.positions.iter().enumerate() {
                    self.add(a, p);
                }
            }
        }
    }
}

/// One heat panel per agent over the coopnav map (wall and landmarks drawn on top).
pub fn coopnav_heatmap(visits: &PlaneVisits) -> Canvas {
    let bin_px = COOPNAV_PX / PLANE_BINS;
    let panels: Vec<Canvas> = visits
        .counts
        .iter()
        .map(|counts| {
            let max = counts.iter().copied().max().unwrap_or(0);
            let mut c = Canvas::new(COOPNAV_PX, COOPNAV_PX, color::WHITE);
            for (k, &n) in counts.iter().enumerate() {
                if n > 0 {
                    let (r, col) = (k / PLANE_BINS, k % PLANE_BINS);
                    c.fill_rect(
                        col * bin_px,
                        r * bin_px,
                        (col + 1) * bin_px,
                        (r + 1) * bin_px,
                        ramp_index(intensity(n, max)),
                    );
                }
            }
            let map = draw_coopnav_map();
            for (dst, &m) in c.pixels.iter_mut().zip(&map.pixels) {
                if m == color::WALL || m == color::LANDMARK || m == color::GRID {
                    *dst = m;
                }
            }
            c.outline_rect(0, 0, c.width, c.height, 2, color::BLACK);
            c
        })
        .collect();
    Canvas::hstack(&panels, PANEL_GAP, color::WHITE)
}

#[cfg(test)]
mod tests {
    use super::*;
    use pegmarl_core::env::expert::rollout_expert;
    use pegmarl_core::env::registry::grid_layout;

    #[test]
    fn expert_visits_follow_shortest_paths_and_the_image_shows_them() {
        let layout = grid_layout("door-hard").unwrap();
        let mut visits = GridVisits::new(&layout, 2);
        for a in 0..2 {
            let name = format!("door-hard:agent{a}");
            let r = rollout_expert(&name, 50, 1).unwrap();
            visits.add_rollout(&layout, a, &r).unwrap();
            // Every episode visits its path's cells once: start and goal 50 times each.
            let start = layout.cell_index(layout.starts[a]);
            let goal = layout.cell_index(layout.goals[a]);
            assert_eq!(visits.counts[a][start], 50);
            assert_eq!(visits.counts[a][goal], 50);
            let total: u64 = visits.counts[a].iter().sum();
            assert_eq!(total as usize, r.len() + r.episodes());
        }
        // Red's only way is the door row: (2,3) is visited in every episode.
        assert_eq!(visits.counts[0][layout.cell_index((2, 3))], 50);
        // Walls are never visited.
        assert!(
            layout
                .walls
                .iter()
                .all(|&w| visits.counts[0][layout.cell_index(w)] == 0)
        );
        let img = grid_heatmap(&layout, &visits, &[0, 1]);
        assert_eq!(img.width, 2 * 400 + PANEL_GAP);
        let (x, y) = cell_origin(&layout, (2, 3));
        assert_eq!(img.get(x + 20, y + 20), ramp_index(1.0));
        let (x, y) = cell_origin(&layout, (4, 0));
        assert_eq!(img.get(x + 20, y + 20), color::WHITE);
        let (x, y) = cell_origin(&layout, (0, 3));
        assert_eq!(img.get(x + 20, y + 20), color::WALL);
    }

    #[test]
    fn log_intensity_is_bounded_and_monotone() {
        assert_eq!(intensity(0, 0), 0.0);
        assert_eq!(intensity(0, 10), 0.0);
        assert!((intensity(10, 10) - 1.0).abs() < 1e-6);
        assert!(intensity(3, 10) < intensity(4, 10));
    }

    #[test]
    fn plane_visits_bin_points_and_drop_outside_ones() {
        let mut v = PlaneVisits::new(1);
        v.add(0, [0.0, 0.0]);
        v.add(0, [0.01, 0.01]);
        v.add(0, [5.0, 0.0]);
        assert_eq!(v.counts[0].iter().sum::<u64>(), 2);
        let img = coopnav_heatmap(&v);
        assert_eq!((img.width, img.height), (COOPNAV_PX, COOPNAV_PX));
    }
}

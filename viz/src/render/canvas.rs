//! An indexed-colour pixel canvas with the few primitives the renderers need.
//!
//! Every frame uses one fixed 256-entry palette ([`palette`]): named colours for the map and the
//! agents, then a sequential ramp for heatmaps. One palette for everything means PNGs are
//! written as indexed images and GIF frames need no colour quantisation. No text is drawn, so
//! rendering needs no fonts.

/// Named palette entries.
pub mod color {
    /// Background of an empty cell.
    pub const BACKGROUND: u8 = 0;
    /// Grid lines.
    pub const GRID: u8 = 1;
    /// Walls.
    pub const WALL: u8 = 2;
    /// Lava.
    pub const LAVA: u8 = 3;
    /// A closed door.
    pub const DOOR_CLOSED: u8 = 4;
    /// An open door.
    pub const DOOR_OPEN: u8 = 5;
    /// Landmarks (coopnav).
    pub const LANDMARK: u8 = 6;
    /// White (empty heatmap cells, frame borders).
    pub const WHITE: u8 = 7;
    /// Black (outlines).
    pub const BLACK: u8 = 8;
    /// SMAX allies (team 0, the agents).
    pub const ALLY: u8 = 9;
    /// SMAX enemies (team 1, the heuristic).
    pub const ENEMY: u8 = 10;
    /// An SMAX ally's attack line (the ally colour, lighter).
    pub const ALLY_SHOT: u8 = 11;
    /// An SMAX enemy's attack line (the enemy colour, lighter).
    pub const ENEMY_SHOT: u8 = 12;
    /// The health left in an SMAX health bar.
    pub const HEALTH: u8 = 13;
    /// The health lost in an SMAX health bar.
    pub const HEALTH_LOST: u8 = 14;
    /// The cross where an SMAX unit fell.
    pub const FALLEN: u8 = 15;
    /// First agent colour; agent `k` uses `AGENT + k`.
    pub const AGENT: u8 = 16;
    /// First goal tint; agent `k`'s goal uses `GOAL + k`.
    pub const GOAL: u8 = 24;
    /// First entry of the heatmap ramp.
    pub const RAMP: u8 = 32;
    /// Number of ramp entries.
    pub const RAMP_LEN: usize = 224;
}

/// Agent colours: red, green, blue, amber (door: agent 0 red, agent 1 green, as in the paper).
const AGENT_RGB: [[u8; 3]; 4] = [[214, 39, 40], [44, 160, 44], [31, 119, 180], [230, 150, 10]];

/// The shared 256-colour palette, as `r, g, b` triples.
pub fn palette() -> Vec<u8> {
    let mut p = vec![0u8; 256 * 3];
    let mut set = |k: usize, rgb: [u8; 3]| p[3 * k..3 * k + 3].copy_from_slice(&rgb);
    set(color::BACKGROUND as usize, [240, 240, 236]);
    set(color::GRID as usize, [205, 205, 200]);
    set(color::WALL as usize, [64, 64, 70]);
    set(color::LAVA as usize, [236, 112, 36]);
    set(color::DOOR_CLOSED as usize, [128, 80, 36]);
    set(color::DOOR_OPEN as usize, [222, 196, 150]);
    set(color::LANDMARK as usize, [40, 40, 40]);
    set(color::WHITE as usize, [255, 255, 255]);
    set(color::BLACK as usize, [0, 0, 0]);
    set(color::ALLY as usize, [31, 119, 180]);
    set(color::ENEMY as usize, [214, 39, 40]);
    set(color::ALLY_SHOT as usize, [120, 175, 225]);
    set(color::ENEMY_SHOT as usize, [240, 130, 110]);
    set(color::HEALTH as usize, [44, 160, 44]);
    set(color::HEALTH_LOST as usize, [70, 70, 70]);
    set(color::FALLEN as usize, [150, 150, 150]);
    for (k, rgb) in AGENT_RGB.iter().enumerate() {
        set(color::AGENT as usize + k, *rgb);
        // Goal tint: the agent colour mixed 35/65 with white.
        let tint = rgb.map(|c| (0.35 * f32::from(c) + 0.65 * 255.0) as u8);
        set(color::GOAL as usize + k, tint);
    }
    for k in 0..color::RAMP_LEN {
        set(
            color::RAMP as usize + k,
            ramp_rgb(k as f32 / (color::RAMP_LEN - 1) as f32),
        );
    }
    p
}

/// A sequential colour map from yellow (rare) through green, teal and blue to dark purple
/// (frequent) — viridis reversed, piecewise linear between five stops; it never looks like
/// lava orange.
fn ramp_rgb(x: f32) -> [u8; 3] {
    const STOPS: [[f32; 3]; 5] = [
        [253.0, 231.0, 37.0],
        [94.0, 201.0, 98.0],
        [33.0, 145.0, 140.0],
        [59.0, 82.0, 139.0],
        [68.0, 1.0, 84.0],
    ];
    let x = x.clamp(0.0, 1.0) * (STOPS.len() - 1) as f32;
    let k = (x.floor() as usize).min(STOPS.len() - 2);
    let f = x - k as f32;
    let mut out = [0u8; 3];
    for c in 0..3 {
        out[c] = (STOPS[k][c] * (1.0 - f) + STOPS[k + 1][c] * f).round() as u8;
    }
    out
}

/// Palette index of heatmap intensity `x` in `[0, 1]`.
pub fn ramp_index(x: f32) -> u8 {
    let k = (x.clamp(0.0, 1.0) * (color::RAMP_LEN - 1) as f32).round() as usize;
    color::RAMP + k as u8
}

/// An image of palette indices, row 0 at the top.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Canvas {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `height × width` palette indices.
    pub pixels: Vec<u8>,
}

impl Canvas {
    /// A canvas filled with `fill`.
    pub fn new(width: usize, height: usize, fill: u8) -> Self {
        Canvas {
            width,
            height,
            pixels: vec![fill; width * height],
        }
    }

    /// Palette index at `(x, y)`.
    pub fn get(&self, x: usize, y: usize) -> u8 {
        self.pixels[y * self.width + x]
    }

    /// Fills the rectangle `[x0, x1) × [y0, y1)`, clipped to the canvas.
    pub fn fill_rect(&mut self, x0: usize, y0: usize, x1: usize, y1: usize, c: u8) {
        let (x1, y1) = (x1.min(self.width), y1.min(self.height));
        for y in y0.min(y1)..y1 {
            self.pixels[y * self.width + x0.min(x1)..y * self.width + x1].fill(c);
        }
    }

    /// Draws a `thickness`-pixel outline inside the rectangle `[x0, x1) × [y0, y1)`.
    pub fn outline_rect(&mut self, x0: usize, y0: usize, x1: usize, y1: usize, t: usize, c: u8) {
        self.fill_rect(x0, y0, x1, y0 + t, c);
        self.fill_rect(x0, y1.saturating_sub(t), x1, y1, c);
        self.fill_rect(x0, y0, x0 + t, y1, c);
        self.fill_rect(x1.saturating_sub(t), y0, x1, y1, c);
    }

    /// Fills the disc of radius `r` centred at `(cx, cy)` (pixel units), clipped.
    pub fn fill_circle(&mut self, cx: f32, cy: f32, r: f32, c: u8) {
        let x0 = (cx - r).floor().max(0.0) as usize;
        let y0 = (cy - r).floor().max(0.0) as usize;
        let x1 = ((cx + r).ceil() as usize + 1).min(self.width);
        let y1 = ((cy + r).ceil() as usize + 1).min(self.height);
        for y in y0..y1 {
            for x in x0..x1 {
                let (dx, dy) = (x as f32 + 0.5 - cx, y as f32 + 0.5 - cy);
                if dx * dx + dy * dy <= r * r {
                    self.pixels[y * self.width + x] = c;
                }
            }
        }
    }

    /// Draws the segment from `from` to `to` (pixel units) as `width × width` squares one
    /// pixel step apart, clipped.
    pub fn draw_line(&mut self, from: (f32, f32), to: (f32, f32), width: usize, c: u8) {
        let (dx, dy) = (to.0 - from.0, to.1 - from.1);
        let steps = dx.abs().max(dy.abs()).ceil().max(1.0) as usize;
        let half = width as f32 / 2.0;
        for k in 0..=steps {
            let f = k as f32 / steps as f32;
            let (x, y) = (from.0 + f * dx - half, from.1 + f * dy - half);
            if x < -half || y < -half {
                continue;
            }
            let (x, y) = (x.round().max(0.0) as usize, y.round().max(0.0) as usize);
            self.fill_rect(x, y, x + width, y + width, c);
        }
    }

    /// Pixels of colour `c`.
    pub fn count(&self, c: u8) -> usize {
        self.pixels.iter().filter(|&&p| p == c).count()
    }

    /// Copies `other` onto this canvas with its top-left corner at `(x, y)`, clipped.
    pub fn blit(&mut self, other: &Canvas, x: usize, y: usize) {
        for row in 0..other.height.min(self.height.saturating_sub(y)) {
            let w = other.width.min(self.width.saturating_sub(x));
            let dst = (y + row) * self.width + x;
            self.pixels[dst..dst + w]
                .copy_from_slice(&other.pixels[row * other.width..row * other.width + w]);
        }
    }

    /// Places canvases side by side with `gap` pixels of `fill` between them.
    pub fn hstack(panels: &[Canvas], gap: usize, fill: u8) -> Canvas {
        let width =
            panels.iter().map(|p| p.width).sum::<usize>() + gap * panels.len().saturating_sub(1);
        let height = panels.iter().map(|p| p.height).max().unwrap_or(0);
        let mut out = Canvas::new(width, height, fill);
        let mut x = 0;
        for p in panels {
            out.blit(p, x, 0);
            x += p.width + gap;
        }
        out
    }

    /// The image as `r, g, b` bytes with the shared palette.
    pub fn to_rgb(&self) -> Vec<u8> {
        let pal = palette();
        self.pixels
            .iter()
            .flat_map(|&k| pal[3 * k as usize..3 * k as usize + 3].iter().copied())
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitives_draw_where_asked_and_clip() {
        let mut c = Canvas::new(10, 8, color::BACKGROUND);
        c.fill_rect(2, 1, 5, 3, color::WALL);
        assert_eq!(c.get(2, 1), color::WALL);
        assert_eq!(c.get(4, 2), color::WALL);
        assert_eq!(c.get(5, 2), color::BACKGROUND);
        assert_eq!(c.get(4, 3), color::BACKGROUND);
        c.fill_rect(8, 6, 100, 100, color::LAVA);
        assert_eq!(c.get(9, 7), color::LAVA);
        c.fill_circle(5.0, 4.0, 2.0, color::AGENT);
        assert_eq!(c.get(5, 4), color::AGENT);
        assert_eq!(c.get(4, 3), color::AGENT);
        assert_eq!(c.get(0, 0), color::BACKGROUND);
        c.fill_circle(-3.0, -3.0, 2.0, color::AGENT);
        c.outline_rect(0, 0, 10, 8, 1, color::BLACK);
        assert_eq!(c.get(0, 5), color::BLACK);
        assert_eq!(c.get(9, 0), color::BLACK);
        let s = Canvas::hstack(&[c.clone(), c.clone()], 3, color::WHITE);
        assert_eq!((s.width, s.height), (23, 8));
        assert_eq!(s.get(11, 4), color::WHITE);
        assert_eq!(s.get(13, 0), color::BLACK);
        assert_eq!(c.to_rgb().len(), 10 * 8 * 3);
    }

    #[test]
    fn lines_join_their_ends_and_clip() {
        let mut c = Canvas::new(20, 10, color::BACKGROUND);
        c.draw_line((2.0, 2.0), (12.0, 2.0), 1, color::WALL);
        assert_eq!(c.count(color::WALL), 11);
        assert_eq!((c.get(2, 2), c.get(12, 2)), (color::WALL, color::WALL));
        c.draw_line((0.0, 0.0), (9.0, 9.0), 2, color::LAVA);
        assert_eq!((c.get(5, 5), c.get(9, 9)), (color::LAVA, color::LAVA));
        assert_eq!(c.get(9, 0), color::BACKGROUND);
        c.draw_line((-30.0, 5.0), (40.0, 5.0), 1, color::AGENT);
        assert_eq!(c.count(color::AGENT), 20);
    }

    #[test]
    fn ramp_is_monotone_in_darkness() {
        let pal = palette();
        let lum = |k: u8| {
            let p = &pal[3 * k as usize..3 * k as usize + 3];
            0.3 * f32::from(p[0]) + 0.59 * f32::from(p[1]) + 0.11 * f32::from(p[2])
        };
        let mut last = f32::INFINITY;
        for k in 0..color::RAMP_LEN {
            let l = lum(color::RAMP + k as u8);
            assert!(
                l <= last + 1.0,
                "ramp entry {k} is lighter than the previous one"
            );
            last = l;
        }
        assert_eq!(ramp_index(0.0), color::RAMP);
        assert_eq!(ramp_index(1.0), 255);
    }
}

//! Figures of titled panels: canvases (gridworld panels, say) in a grid with a title over each,
//! a figure title and subtitle, and a colour bar with value labels for the heat ramp. The one
//! renderer that draws text: the panels and the bar are drawn on an indexed [`Canvas`] as
//! everywhere else, then the text goes on top with the embedded font of [`crate::plot`], and the
//! figure is written as an RGB PNG.

use super::RenderError;
use super::canvas::{Canvas, color, ramp_index};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

/// Space around the figure and between panels, in pixels.
const MARGIN: usize = 16;
/// Height of the figure title line.
const TITLE_PX: usize = 30;
/// Height of the subtitle line (when there is one).
const SUBTITLE_PX: usize = 22;
/// Height of a panel's title line.
const PANEL_TITLE_PX: usize = 24;
/// Width of the colour bar.
const BAR_WIDTH: usize = 20;
/// Room right of the colour bar for its tick labels.
const BAR_LABELS_PX: usize = 76;
/// Tick labels on the colour bar (both ends included).
const BAR_TICKS: usize = 5;

/// One panel and its title.
#[derive(Debug, Clone, PartialEq)]
pub struct Panel {
    /// Shown above the panel.
    pub title: String,
    /// The image.
    pub canvas: Canvas,
}

/// What the heat ramp of the panels means: intensity 0 is `low`, 1 is `high`.
#[derive(Debug, Clone, PartialEq)]
pub struct ColourBar {
    /// Value at intensity 0 (the bar's bottom).
    pub low: f64,
    /// Value at intensity 1 (the bar's top).
    pub high: f64,
    /// Shown above the bar.
    pub label: String,
}

/// Panels in rows of `columns`, a title (and optional subtitle) above them, an optional colour
/// bar at the right.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    /// The figure's title.
    pub title: String,
    /// A second line under the title (legend of the map's symbols, settings).
    pub subtitle: Option<String>,
    /// The panels, row by row.
    pub panels: Vec<Panel>,
    /// Panels per row (at least 1).
    pub columns: usize,
    /// The colour bar.
    pub colour_bar: Option<ColourBar>,
}

/// Pixel geometry of a figure.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Geometry {
    width: usize,
    height: usize,
    panel: (usize, usize),
    columns: usize,
    /// Top of the first row of panel titles.
    top: usize,
}

impl Geometry {
    /// Top-left pixel of panel `k` (below its title line).
    fn panel_origin(&self, k: usize) -> (usize, usize) {
        let (w, h) = self.panel;
        let (row, col) = (k / self.columns, k % self.columns);
        (
            MARGIN + col * (w + MARGIN),
            self.top + PANEL_TITLE_PX + row * (PANEL_TITLE_PX + h + MARGIN),
        )
    }

    /// Left pixel of the colour bar.
    fn bar_x(&self) -> usize {
        MARGIN + self.columns * (self.panel.0 + MARGIN)
    }
}

impl Figure {
    fn geometry(&self) -> Geometry {
        let w = self
            .panels
            .iter()
            .map(|p| p.canvas.width)
            .max()
            .unwrap_or(0);
        let h = self
            .panels
            .iter()
            .map(|p| p.canvas.height)
            .max()
            .unwrap_or(0);
        let columns = self.columns.clamp(1, self.panels.len().max(1));
        let rows = self.panels.len().div_ceil(columns);
        let top = MARGIN + TITLE_PX + self.subtitle.as_ref().map_or(0, |_| SUBTITLE_PX);
        let bar = self
            .colour_bar
            .as_ref()
            .map_or(0, |_| BAR_WIDTH + BAR_LABELS_PX + MARGIN);
        Geometry {
            width: MARGIN + columns * (w + MARGIN) + bar,
            height: top + rows * (PANEL_TITLE_PX + h + MARGIN),
            panel: (w, h),
            columns,
            top,
        }
    }

    /// The panels and the colour bar on a white canvas (no text yet).
    fn draw_canvas(&self, g: &Geometry) -> Canvas {
        let mut c = Canvas::new(g.width, g.height, color::WHITE);
        for (k, p) in self.panels.iter().enumerate() {
            let (x, y) = g.panel_origin(k);
            c.blit(&p.canvas, x, y);
        }
        if self.colour_bar.is_some() {
            let (x, y0) = (g.bar_x(), g.panel_origin(0).1);
            let h = g.panel.1.max(2);
            for dy in 0..h {
                // The top row is intensity 1.
                let v = 1.0 - dy as f32 / (h - 1) as f32;
                c.fill_rect(x, y0 + dy, x + BAR_WIDTH, y0 + dy + 1, ramp_index(v));
            }
            c.outline_rect(x, y0, x + BAR_WIDTH, y0 + h, 1, color::BLACK);
        }
        c
    }

    /// The figure as `width × height` RGB bytes.
    fn render(&self, path: &Path) -> Result<(Geometry, Vec<u8>), RenderError> {
        crate::plot::register_embedded_font();
        let g = self.geometry();
        let mut rgb = self.draw_canvas(&g).to_rgb();
        let err = |e: String| RenderError::Png {
            path: path.to_path_buf(),
            message: e,
        };
        {
            let root = BitMapBackend::with_buffer(&mut rgb, (g.width as u32, g.height as u32))
                .into_drawing_area();
            let style = |size: u32, h: HPos| {
                ("sans-serif", size)
                    .into_font()
                    .color(&BLACK)
                    .pos(Pos::new(h, VPos::Top))
            };
            let text = |s: &str, size: u32, h: HPos, (x, y): (usize, usize)| {
                root.draw_text(s, &style(size, h), (x as i32, y as i32))
                    .map_err(|e| err(e.to_string()))
            };
            text(&self.title, 20, HPos::Left, (MARGIN, MARGIN))?;
            if let Some(sub) = &self.subtitle {
                text(sub, 14, HPos::Left, (MARGIN, MARGIN + TITLE_PX))?;
            }
            for (k, p) in self.panels.iter().enumerate() {
                let (x, y) = g.panel_origin(k);
                text(
                    &p.title,
                    15,
                    HPos::Center,
                    (x + g.panel.0 / 2, y - PANEL_TITLE_PX + 4),
                )?;
            }
            if let Some(bar) = &self.colour_bar {
                let (x, y0) = (g.bar_x(), g.panel_origin(0).1);
                text(&bar.label, 14, HPos::Left, (x, y0 - PANEL_TITLE_PX + 4))?;
                let h = g.panel.1.max(2);
                for t in 0..BAR_TICKS {
                    let f = t as f64 / (BAR_TICKS - 1) as f64;
                    let value = bar.high - f * (bar.high - bar.low);
                    let y = y0 + (f * (h - 1) as f64) as usize;
                    // Labels centred on their tick, kept inside the bar's span.
                    let y = y.saturating_sub(7).clamp(y0, y0 + h - 14);
                    text(&format_value(value), 13, HPos::Left, (x + BAR_WIDTH + 6, y))?;
                }
            }
            root.present().map_err(|e| err(e.to_string()))?;
        }
        Ok((g, rgb))
    }

    /// Draws the figure and writes it to the PNG file `path`.
    pub fn write_png(&self, path: &Path) -> Result<(), RenderError> {
        let (g, rgb) = self.render(path)?;
        super::png::write_rgb_png(g.width, g.height, &rgb, path)
    }
}

/// A colour-bar label: 3 significant decimals for values of order 1, scientific beyond.
fn format_value(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e4).contains(&a) {
        format!("{v:.2e}")
    } else {
        format!("{v:.3}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::canvas::palette;

    fn read_rgb(path: &Path) -> (u32, u32, Vec<u8>) {
        let file = std::fs::File::open(path).unwrap();
        let mut reader = ::png::Decoder::new(std::io::BufReader::new(file))
            .read_info()
            .unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!(info.color_type, ::png::ColorType::Rgb);
        buf.truncate(info.buffer_size());
        (info.width, info.height, buf)
    }

    #[test]
    fn panels_bar_and_text_land_where_the_geometry_says() {
        let panel = |fill| Panel {
            title: "left".into(),
            canvas: Canvas::new(50, 40, fill),
        };
        let fig = Figure {
            title: "lava-2 agent 0".into(),
            subtitle: Some("walls grey".into()),
            panels: vec![panel(color::LAVA), panel(color::WALL), panel(color::GRID)],
            columns: 2,
            colour_bar: Some(ColourBar {
                low: 0.0,
                high: 1.0,
                label: "D".into(),
            }),
        };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("fig.png");
        fig.write_png(&path).unwrap();
        let g = fig.geometry();
        let (w, h, rgb) = read_rgb(&path);
        assert_eq!((w as usize, h as usize), (g.width, g.height));
        let pal = palette();
        let at = |x: usize, y: usize| &rgb[3 * (y * g.width + x)..3 * (y * g.width + x) + 3];
        let colour = |k: u8| &pal[3 * k as usize..3 * k as usize + 3];
        // Two columns, so the third panel starts a second row.
        for (k, fill) in [(0, color::LAVA), (1, color::WALL), (2, color::GRID)] {
            let (x, y) = g.panel_origin(k);
            assert_eq!(at(x + 25, y + 20), colour(fill), "panel {k}");
        }
        assert!(g.panel_origin(2).1 > g.panel_origin(1).1);
        // The bar runs from the top of the ramp down to its bottom over the panel height (40
        // rows: row dy is intensity 1 − dy/39; rows 0 and 39 are its outline).
        let (bx, by) = (g.bar_x() + BAR_WIDTH / 2, g.panel_origin(0).1);
        assert_eq!(at(bx, by + 1), colour(ramp_index(1.0 - 1.0 / 39.0)));
        assert_eq!(at(bx, by + 38), colour(ramp_index(1.0 / 39.0)));
        assert_eq!(at(bx, by), colour(color::BLACK));
        // The title was drawn: dark pixels on the white title line.
        let dark = (MARGIN..MARGIN + 20)
            .flat_map(|y| (MARGIN..MARGIN + 100).map(move |x| (x, y)))
            .filter(|&(x, y)| at(x, y).iter().all(|&c| c < 128))
            .count();
        assert!(dark > 20, "title pixels: {dark}");
    }

    #[test]
    fn labels_are_short() {
        assert_eq!(format_value(0.5), "0.500");
        assert_eq!(format_value(0.0), "0.000");
        assert_eq!(format_value(2.5e-5), "2.50e-5");
    }
}

//! Learning-curve plots (PNG): mean ± standard deviation across seeds, one colour per group
//! (mode), optionally with the scenario's oracle return as a dashed line.
//!
//! Text is drawn with an embedded DejaVu Sans (`viz/assets/`, its license beside it), so plots
//! render the same on a machine without any system font.

use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};
use std::path::Path;
use std::sync::Once;

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

pub(crate) fn register_embedded_font() {
    REGISTER.call_once(|| {
        // The font is compiled in and known to parse; a failure here would be a packaging bug.
        let _ = register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// Why a plot could not be drawn.
#[derive(Debug, thiserror::Error)]
#[error("cannot draw plot {path}: {message}")]
pub struct PlotError {
    /// The output file.
    pub path: String,
    /// What failed.
    pub message: String,
}

/// One group of runs (e.g. one mode), each run a sequence of `(x, y)` points with the same x
/// positions (the same iterations).
#[derive(Debug, Clone, PartialEq)]
pub struct CurveGroup {
    /// Legend label.
    pub label: String,
    /// One series per seed.
    pub runs: Vec<Vec<(f64, f64)>>,
}

impl CurveGroup {
    /// Mean and standard deviation across runs at each x, over the common prefix of the runs
    /// and skipping points where a run has no finite value.
    pub fn mean_std(&self) -> Vec<(f64, f64, f64)> {
        let len = self.runs.iter().map(Vec::len).min().unwrap_or(0);
        (0..len)
            .filter_map(|i| {
                let ys: Vec<f64> = self
                    .runs
                    .iter()
                    .map(|r| r[i].1)
                    .filter(|y| y.is_finite())
                    .collect();
                if ys.is_empty() {
                    return None;
                }
                let n = ys.len() as f64;
                let mean = ys.iter().sum::<f64>() / n;
                let var = ys.iter().map(|y| (y - mean).powi(2)).sum::<f64>() / n;
                Some((self.runs[0][i].0, mean, var.sqrt()))
            })
            .collect()
    }
}

/// What to draw.
#[derive(Debug, Clone, PartialEq)]
pub struct CurvePlot<'a> {
    /// Title above the plot.
    pub title: &'a str,
    /// X-axis label.
    pub x_label: &'a str,
    /// Y-axis label.
    pub y_label: &'a str,
    /// Groups, one colour each.
    pub groups: &'a [CurveGroup],
    /// Horizontal reference line (e.g. the oracle return), with its label.
    pub reference: Option<(f64, &'a str)>,
}

const COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// Axis labels for step counts: `250k`, `1.5M`.
fn format_steps(x: f64) -> String {
    if x.abs() >= 1e6 {
        format!("{}M", (x / 1e5).round() / 10.0)
    } else if x.abs() >= 1e3 {
        format!("{}k", (x / 1e2).round() / 10.0)
    } else {
        format!("{x}")
    }
}

/// Draws `plot` into a PNG of `width × height` pixels at `path`.
pub fn draw_curves(
    path: &Path,
    plot: &CurvePlot<'_>,
    (width, height): (u32, u32),
) -> Result<(), PlotError> {
    register_embedded_font();
    let err = |e: String| PlotError {
        path: path.display().to_string(),
        message: e,
    };
    let stats: Vec<Vec<(f64, f64, f64)>> = plot.groups.iter().map(CurveGroup::mean_std).collect();
    let points = stats.iter().flatten();
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for &(x, m, s) in points {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(m - s);
        y1 = y1.max(m + s);
    }
    if let Some((r, _)) = plot.reference {
        y0 = y0.min(r);
        y1 = y1.max(r);
    }
    if !x0.is_finite() {
        return Err(err("no finite points to plot".into()));
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    let pad = ((y1 - y0) * 0.05).max(1e-3);
    let (y0, y1) = (y0 - pad, y1 + pad);

    let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(plot.title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| err(e.to_string()))?;
    chart
        .configure_mesh()
        .x_desc(plot.x_label)
        .y_desc(plot.y_label)
        .x_label_formatter(&|x| format_steps(*x))
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| err(e.to_string()))?;
    for (i, (group, s)) in plot.groups.iter().zip(&stats).enumerate() {
        let colour = COLOURS[i % COLOURS.len()];
        let band: Vec<(f64, f64)> = s
            .iter()
            .map(|&(x, m, sd)| (x, m + sd))
            .chain(s.iter().rev().map(|&(x, m, sd)| (x, m - sd)))
            .collect();
        chart
            .draw_series(std::iter::once(Polygon::new(
                band,
                colour.mix(0.18).filled(),
            )))
            .map_err(|e| err(e.to_string()))?;
        chart
            .draw_series(LineSeries::new(
                s.iter().map(|&(x, m, _)| (x, m)),
                colour.stroke_width(2),
            ))
            .map_err(|e| err(e.to_string()))?
            .label(format!("{} (n={})", group.label, group.runs.len()))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2))
            });
    }
    if let Some((r, label)) = plot.reference {
        chart
            .draw_series(DashedLineSeries::new(
                vec![(x0, r), (x1, r)],
                6,
                4,
                BLACK.stroke_width(1),
            ))
            .map_err(|e| err(e.to_string()))?
            .label(label.to_owned())
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .position(SeriesLabelPosition::LowerRight)
        .draw()
        .map_err(|e| err(e.to_string()))?;
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_labels_are_short() {
        assert_eq!(format_steps(200_000.0), "200k");
        assert_eq!(format_steps(1_500_000.0), "1.5M");
        assert_eq!(format_steps(12.0), "12");
    }

    #[test]
    fn mean_and_std_across_seeds() {
        let g = CurveGroup {
            label: "pegmarl".into(),
            runs: vec![
                vec![(1.0, 1.0), (2.0, 3.0)],
                vec![(1.0, 3.0), (2.0, f64::NAN), (3.0, 9.0)],
            ],
        };
        let s = g.mean_std();
        assert_eq!(s.len(), 2, "common prefix only");
        assert_eq!(s[0], (1.0, 2.0, 1.0));
        assert_eq!(s[1], (2.0, 3.0, 0.0), "NaN points are skipped");
    }

    #[test]
    fn draws_a_png() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("curve.png");
        let groups = [CurveGroup {
            label: "mappo".into(),
            runs: vec![
                (0..20)
                    .map(|i| (f64::from(i) * 4096.0, f64::from(i).sqrt()))
                    .collect(),
            ],
        }];
        draw_curves(
            &path,
            &CurvePlot {
                title: "lava-2",
                x_label: "env steps",
                y_label: "return",
                groups: &groups,
                reference: Some((4.0, "oracle")),
            },
            (640, 400),
        )
        .unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        assert!(bytes.len() > 2000);
        let empty = [CurveGroup {
            label: "x".into(),
            runs: vec![vec![(0.0, f64::NAN)]],
        }];
        let e = draw_curves(
            &path,
            &CurvePlot {
                title: "t",
                x_label: "x",
                y_label: "y",
                groups: &empty,
                reference: None,
            },
            (64, 64),
        );
        assert!(e.is_err());
    }
}

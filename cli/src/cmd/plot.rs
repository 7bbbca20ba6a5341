//! `pegmarl plot`: learning curves (mean ± std across seeds) of one or more run directories,
//! grouped by mode; `pegmarl train` also draws one for its own run.

use anyhow::{Context, bail};
use clap::Args;
use pegmarl_core::config::RunConfig;
use pegmarl_core::mode::Mode;
use pegmarl_viz::plot::{CurveGroup, CurvePlot, draw_curves};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Arguments of `pegmarl plot`.
#[derive(Debug, Args)]
pub struct PlotArgs {
    /// Run directories (each with config.toml and metrics.csv); runs of the same mode are one
    /// curve with mean ± std across them. A run that scripts/experiments/stop_at_bar.py stopped
    /// after it met the bar (stopped_at_bar.json) is held at the mean of its last 10 iterations
    /// up to the longest run's end, so the mean across seeds does not end at the earliest stop.
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// Column of metrics.csv to plot against env_steps.
    #[arg(long, default_value = "mean_return")]
    metric: String,
    /// Output PNG.
    #[arg(long)]
    out: PathBuf,
    /// Title (default: the scenario).
    #[arg(long)]
    title: Option<String>,
    /// Appended to the legend label of every mode that learns from demonstrations (not mappo),
    /// e.g. `*` for runs on suboptimal demonstrations as in the paper's legends (`pegmarl*`).
    #[arg(long, default_value = "")]
    label_suffix: String,
    /// What makes runs one curve: `mode`; `eta` (the discriminator's base η, for η ablations
    /// of one mode); `mode-eta` (both); or `dir` (the name of each run directory's parent, for
    /// any other ablation laid out as `VARIANT/seedN`).
    #[arg(long, value_enum, default_value_t = GroupBy::Mode)]
    group_by: GroupBy,
}

/// How `pegmarl plot` groups run directories into curves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum GroupBy {
    /// One curve per mode.
    Mode,
    /// One curve per base η.
    Eta,
    /// One curve per (mode, η).
    ModeEta,
    /// One curve per parent directory name.
    Dir,
}

impl GroupBy {
    /// The curve a run belongs to. Curves sort by this key; η keys sort numerically because
    /// they are zero-padded in the sort key and shown without padding.
    fn key(self, run: &Path, config: &RunConfig) -> (String, String) {
        let eta = config.discriminator.eta;
        let eta_sort = format!("{eta:020.10}");
        match self {
            GroupBy::Mode => (config.mode.to_string(), config.mode.to_string()),
            GroupBy::Eta => (eta_sort, format!("η = {eta}")),
            GroupBy::ModeEta => (
                format!("{} {eta_sort}", config.mode),
                format!("{} η = {eta}", config.mode),
            ),
            GroupBy::Dir => {
                let parent = run
                    .parent()
                    .and_then(Path::file_name)
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default();
                (parent.clone(), parent)
            }
        }
    }
}

/// `(env_steps, metric)` of every row of a run's metrics.csv.
pub fn read_metric(run_dir: &Path, metric: &str) -> anyhow::Result<Vec<(f64, f64)>> {
    let [points] = read_metrics(run_dir, [metric])?;
    Ok(points)
}

/// `(env_steps, metric)` of every row of a run's metrics.csv for each of `metrics`, from one
/// read of the file; an empty cell (an iteration without episodes) is `NaN`.
pub fn read_metrics<const N: usize>(
    run_dir: &Path,
    metrics: [&str; N],
) -> anyhow::Result<[Vec<(f64, f64)>; N]> {
    let path = run_dir.join("metrics.csv");
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines
        .next()
        .context("metrics.csv is empty")?
        .split(',')
        .collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .with_context(|| format!("{}: no column `{name}`", path.display()))
    };
    let xc = col("env_steps")?;
    let mut ycs = [0; N];
    for (yc, metric) in ycs.iter_mut().zip(metrics) {
        *yc = col(metric)?;
    }
    let mut columns: [Vec<(f64, f64)>; N] = std::array::from_fn(|_| Vec::new());
    for (i, line) in lines.enumerate() {
        let cells: Vec<&str> = line.split(',').collect();
        if cells.len() != header.len() {
            bail!(
                "{} line {}: {} cells, header has {}",
                path.display(),
                i + 2,
                cells.len(),
                header.len()
            );
        }
        let x: f64 = cells[xc]
            .parse()
            .with_context(|| format!("{} line {}: env_steps", path.display(), i + 2))?;
        for ((points, &yc), metric) in columns.iter_mut().zip(&ycs).zip(metrics) {
            let y = if cells[yc].is_empty() {
                f64::NAN
            } else {
                cells[yc]
                    .parse()
                    .with_context(|| format!("{} line {}: {metric}", path.display(), i + 2))?
            };
            points.push((x, y));
        }
    }
    Ok(columns)
}

/// The mean of the finite values among the last `window` points (`None` if there are none).
pub fn tail_mean(points: &[(f64, f64)], window: usize) -> Option<f64> {
    let tail: Vec<f64> = points[points.len().saturating_sub(window)..]
        .iter()
        .map(|p| p.1)
        .filter(|y| y.is_finite())
        .collect();
    (!tail.is_empty()).then(|| tail.iter().sum::<f64>() / tail.len() as f64)
}

/// The marker scripts/experiments/stop_at_bar.py leaves in a run it stopped after the bar.
const STOPPED_AT_BAR: &str = "stopped_at_bar.json";

/// Iterations whose mean a stopped run is held at.
const HOLD_WINDOW: usize = 10;

/// Extends `points` to env step `end` at its last spacing, at the mean of its last
/// [`HOLD_WINDOW`] finite values (a stopped run that solved its task stays where it was).
fn hold_to(points: &mut Vec<(f64, f64)>, end: f64) {
    let n = points.len();
    if n < 2 {
        return;
    }
    let step = points[n - 1].0 - points[n - 2].0;
    let Some(level) = tail_mean(points, HOLD_WINDOW) else {
        return;
    };
    if step <= 0.0 {
        return;
    }
    let mut x = points[n - 1].0 + step;
    while x <= end {
        points.push((x, level));
        x += step;
    }
}

/// Draws `learning_curve.png` (mean return) and `success_rate.png` of one run into its
/// directory, and (with `tensorboard = true`) adds them to its `tb/` as images
/// `curves/mean_return` and `curves/success_rate` at the run's last env steps.
pub fn plot_run(run_dir: &Path, config: &RunConfig) -> anyhow::Result<()> {
    let mut drawn = Vec::new();
    let oracle = pegmarl_core::env::scenario_spec(&config.scenario)?
        .oracle_return
        .map(f64::from);
    for (metric, file, label) in [
        ("mean_return", "learning_curve.png", "mean return"),
        ("success_rate", "success_rate.png", "success rate"),
    ] {
        let points = read_metric(run_dir, metric)?;
        if !points.iter().any(|p| p.1.is_finite()) {
            continue;
        }
        let groups = [CurveGroup {
            label: config.mode.to_string(),
            runs: vec![points],
        }];
        let title = format!(
            "{} — {} (seed {})",
            config.scenario, config.mode, config.seed
        );
        let reference = if metric == "mean_return" {
            oracle.map(|o| (o, "oracle"))
        } else {
            None
        };
        let last_step = groups[0].runs[0].last().map_or(0.0, |p| p.0);
        draw_curves(
            &run_dir.join(file),
            &CurvePlot {
                title: &title,
                x_label: "env steps",
                y_label: label,
                groups: &groups,
                reference,
            },
            (800, 480),
        )?;
        drawn.push((metric, run_dir.join(file), last_step as i64));
    }
    if config.tensorboard && !drawn.is_empty() {
        let tb = run_dir.join(pegmarl_learner::metrics::TENSORBOARD_DIR);
        let mut events = pegmarl_learner::tensorboard::EventWriter::create(&tb)?;
        for (metric, file, step) in drawn {
            let png =
                std::fs::read(&file).with_context(|| format!("reading {}", file.display()))?;
            events.png(step, &format!("curves/{metric}"), png)?;
        }
    }
    Ok(())
}

/// `suffix` for a mode that learns from demonstrations, nothing for mappo.
fn demo_suffix(mode: Mode, suffix: &str) -> &str {
    if mode.uses_discriminator() {
        suffix
    } else {
        ""
    }
}

/// Runs `pegmarl plot`.
pub fn run(args: PlotArgs) -> anyhow::Result<()> {
    let mut loaded = Vec::with_capacity(args.runs.len());
    let mut scenario = None;
    for run in &args.runs {
        let config = RunConfig::load(&run.join("config.toml"))?;
        scenario.get_or_insert(config.scenario.clone());
        let (key, mut label) = args.group_by.key(run, &config);
        if matches!(args.group_by, GroupBy::Mode | GroupBy::ModeEta) {
            label.push_str(demo_suffix(config.mode, &args.label_suffix));
        }
        let points = read_metric(run, &args.metric)?;
        loaded.push((key, label, points, run.join(STOPPED_AT_BAR).exists()));
    }
    let end = loaded
        .iter()
        .filter_map(|(_, _, points, _)| points.last().map(|p| p.0))
        .fold(0.0_f64, f64::max);
    let mut curves: BTreeMap<String, CurveGroup> = BTreeMap::new();
    for (key, label, mut points, stopped) in loaded {
        if stopped {
            hold_to(&mut points, end);
        }
        curves
            .entry(key)
            .or_insert_with(|| CurveGroup {
                label,
                runs: Vec::new(),
            })
            .runs
            .push(points);
    }
    let scenario = scenario.unwrap_or_default();
    let oracle = pegmarl_core::env::scenario_spec(&scenario)
        .ok()
        .and_then(|s| s.oracle_return)
        .map(f64::from);
    let groups: Vec<CurveGroup> = curves.into_values().collect();
    let title = args.title.unwrap_or_else(|| scenario.clone());
    let reference = if args.metric == "mean_return" {
        oracle.map(|o| (o, "oracle"))
    } else {
        None
    };
    draw_curves(
        &args.out,
        &CurvePlot {
            title: &title,
            x_label: "env steps",
            y_label: &args.metric,
            groups: &groups,
            reference,
        },
        (900, 540),
    )?;
    println!("{}", args.out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_stopped_run_is_held_at_its_last_mean_to_the_end() {
        let mut points: Vec<(f64, f64)> = (1..=12)
            .map(|i| (f64::from(i) * 10.0, f64::from(i)))
            .collect();
        super::hold_to(&mut points, 150.0);
        assert_eq!(points.len(), 15);
        assert_eq!(points[12].0, 130.0);
        assert_eq!(points[14].0, 150.0);
        // Mean of the last 10 values 3..=12.
        assert!(points[12..].iter().all(|p| (p.1 - 7.5).abs() < 1e-12));
        // Nothing to hold past a run that is already the longest.
        let mut long = points.clone();
        super::hold_to(&mut long, 150.0);
        assert_eq!(long, points);
    }

    use super::*;

    #[test]
    fn the_suffix_marks_only_modes_that_learn_from_demonstrations() {
        assert_eq!(demo_suffix(Mode::Pegmarl, "*"), "*");
        assert_eq!(demo_suffix(Mode::Magail, "*"), "*");
        assert_eq!(demo_suffix(Mode::Mappo, "*"), "");
        assert_eq!(demo_suffix(Mode::Dm2, ""), "");
    }

    #[test]
    fn runs_group_by_mode_eta_or_parent_directory() {
        let mut config = RunConfig::preset("door-hard", Mode::Dm2);
        config.discriminator.eta = 0.005;
        let run = Path::new("sweep/door-hard/dm2-eta0.005/seed3/");
        assert_eq!(GroupBy::Mode.key(run, &config).1, "dm2");
        assert_eq!(GroupBy::Eta.key(run, &config).1, "η = 0.005");
        assert_eq!(GroupBy::ModeEta.key(run, &config).1, "dm2 η = 0.005");
        assert_eq!(GroupBy::Dir.key(run, &config).1, "dm2-eta0.005");
        // η curves sort by value, not by their text (0.1 after 0.02).
        let key = |eta| {
            let mut c = config.clone();
            c.discriminator.eta = eta;
            GroupBy::Eta.key(run, &c).0
        };
        assert!(key(0.02) < key(0.1) && key(0.005) < key(0.02));
    }
}

#!/usr/bin/env python3
"""Summarises learning runs made by scripts/experiments/learning.sh, suboptimal.sh and paper.sh
(plain Python, no packages).

For every scenario/mode it reports the mean return and success rate over the last `WINDOW`
iterations (mean ± std across seeds), how many seeds reach the bar — the first env step at which
the `WINDOW`-iteration moving averages reach both 0.9 × oracle return and 90 % success — the
steps to the bar per seed and their median (a seed that never reaches it counts as infinitely
late, so the median is "—" when half the seeds or more miss it). Only finished runs count:
summary.json with "interrupted": false, or a run that stop_at_bar.py stopped after it met the bar
(stopped_at_bar.json; its "final" columns are then the last iterations before the stop). Prints a
Markdown table.

A scenario without an oracle return (coopnav-wall) has no return bar: `--success S` (default 0.9)
alone decides, e.g. `--success 0.5` for coopnav's "steps to 50 % success".

Usage: scripts/experiments/summarize.py [--window N] [--success S] RESULTS_DIR...
  RESULTS_DIR/<scenario>/<mode>/seed<N>/ are run directories. With more than one RESULTS_DIR
  (paper.sh: OUT/optimal OUT/suboptimal) a first column names each one's directory.
  The older form `summarize.py RESULTS_DIR [WINDOW]` still works.
"""
import csv
import json
import math
import pathlib
import sys

ORACLE = {"lava-2": 8.38, "lava-3": 8.38, "lava-4": 8.38, "door-easy": 8.92, "door-hard": 8.65}


def rows(path):
    with open(path, newline="") as f:
        out = []
        for r in csv.DictReader(f):
            ret = float(r["mean_return"]) if r["mean_return"] else float("nan")
            suc = float(r["success_rate"]) if r["success_rate"] else float("nan")
            out.append((int(r["env_steps"]), ret, suc))
        return out


def moving(values, window):
    out = []
    for i in range(len(values)):
        w = [v for v in values[max(0, i - window + 1) : i + 1] if v == v]
        out.append(sum(w) / len(w) if w else float("nan"))
    return out


def median(values):
    """Median with None (never reached) as +inf; None if the median is not finite."""
    xs = sorted(math.inf if v is None else v for v in values)
    n = len(xs)
    m = xs[n // 2] if n % 2 else (xs[n // 2 - 1] + xs[n // 2]) / 2
    return None if math.isinf(m) else m


def steps(h):
    return f"{h / 1e6:.2f}M" if h is not None else "—"


def finished(run_dir):
    """Whether a run ended by itself, or was stopped by stop_at_bar.py after meeting the bar."""
    summary = run_dir / "summary.json"
    if (run_dir / "stopped_at_bar.json").exists():
        return True
    return summary.exists() and not json.loads(summary.read_text())["interrupted"]


def bar_step(data, target, window, success=0.9):
    """First env step at which the moving averages reach `target` return and `success`."""
    ret = moving([d[1] for d in data], window)
    suc = moving([d[2] for d in data], window)
    return next((s for s, r, p in zip((d[0] for d in data), ret, suc) if r >= target and p >= success), None)


def seed_results(mode_dir, target, window, success=0.9):
    """(final return, final success, steps to the bar or None) of every finished seed."""
    out = []
    for seed in sorted(p for p in mode_dir.glob("seed*") if p.is_dir()):
        m = seed / "metrics.csv"
        if not m.exists() or not finished(seed):
            continue
        data = rows(m)
        ret = moving([d[1] for d in data], window)
        suc = moving([d[2] for d in data], window)
        out.append((ret[-1], suc[-1], bar_step(data, target, window, success)))
    return out


def parse_args(argv):
    window, success, roots = 10, 0.9, []
    i = 0
    while i < len(argv):
        if argv[i] in ("--window", "--success"):
            if i + 1 >= len(argv):
                sys.exit(f"{argv[i]} needs a value\n\n{__doc__}")
            if argv[i] == "--window":
                window = int(argv[i + 1])
            else:
                success = float(argv[i + 1])
            i += 2
            continue
        if argv[i].isdigit() and roots:
            window = int(argv[i])
        else:
            roots.append(pathlib.Path(argv[i]))
        i += 1
    if not roots:
        sys.exit(__doc__)
    return window, success, roots


def main():
    window, success, roots = parse_args(sys.argv[1:])
    label = len(roots) > 1
    bar = f"0.9×oracle & {100 * success:.0f} %" if success == 0.9 else f"{100 * success:.0f} % (& 0.9×oracle where known)"
    head = f"| scenario | mode | seeds | final return (mean ± std) | final success | seeds reaching {bar} | steps to reach (per seed) | median steps to reach |"
    rule = "|---|---|---|---|---|---|---|---|"
    print(("| demos " if label else "") + head)
    print(("|---" if label else "") + rule)
    for root in roots:
        for scenario_dir in sorted(p for p in root.iterdir() if p.is_dir()):
            scenario = scenario_dir.name
            # No oracle: the success rate alone is the bar.
            target = 0.9 * ORACLE[scenario] if scenario in ORACLE else -math.inf
            for mode_dir in sorted(p for p in scenario_dir.iterdir() if p.is_dir()):
                results = seed_results(mode_dir, target, window, success)
                n = len(results)
                if n == 0:
                    continue
                finals = [r[0] for r in results]
                mean = sum(finals) / n
                std = (sum((x - mean) ** 2 for x in finals) / n) ** 0.5
                reached = [r[2] for r in results]
                ok = sum(1 for h in reached if h is not None)
                print(
                    (f"| {root.name} " if label else "")
                    + f"| {scenario} | {mode_dir.name} | {n} | {mean:.2f} ± {std:.2f} | "
                    f"{100 * sum(r[1] for r in results) / n:.0f} % | {ok}/{n} | "
                    f"{', '.join(steps(h) for h in reached)} | {steps(median(reached))} |"
                )


if __name__ == "__main__":
    main()

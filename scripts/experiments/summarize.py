#!/usr/bin/env python3
"""Summarises learning runs made by scripts/experiments/learning.sh (plain Python, no packages).

For every scenario/mode it reports, per seed, the mean return and success rate over the last
`WINDOW` iterations and the first env step at which the `WINDOW`-iteration moving averages reach
both 0.9 x oracle return and 90 % success; then how many seeds reached it. Prints a Markdown table.

Usage: scripts/experiments/summarize.py RESULTS_DIR [WINDOW]
"""
import csv
import json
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


def main():
    root = pathlib.Path(sys.argv[1])
    window = int(sys.argv[2]) if len(sys.argv) > 2 else 10
    print(f"| scenario | mode | seeds | final return (mean ± std) | final success | seeds reaching 0.9×oracle & 90 % | steps to reach (per seed) |")
    print("|---|---|---|---|---|---|---|")
    for scenario_dir in sorted(p for p in root.iterdir() if p.is_dir()):
        scenario = scenario_dir.name
        target = 0.9 * ORACLE.get(scenario, float("inf"))
        for mode_dir in sorted(p for p in scenario_dir.iterdir() if p.is_dir()):
            finals, successes, reached = [], [], []
            seeds = sorted(mode_dir.glob("seed*"))
            for seed in seeds:
                m = seed / "metrics.csv"
                summary = seed / "summary.json"
                if not summary.exists() or not m.exists() or json.loads(summary.read_text())["interrupted"]:
                    continue
                data = rows(m)
                steps = [d[0] for d in data]
                ret = moving([d[1] for d in data], window)
                suc = moving([d[2] for d in data], window)
                finals.append(ret[-1])
                successes.append(suc[-1])
                hit = next((s for s, r, p in zip(steps, ret, suc) if r >= target and p >= 0.9), None)
                reached.append(hit)
            n = len(finals)
            if n == 0:
                continue
            mean = sum(finals) / n
            std = (sum((x - mean) ** 2 for x in finals) / n) ** 0.5
            ok = sum(1 for h in reached if h is not None)
            hits = ", ".join(f"{h / 1e6:.2f}M" if h is not None else "—" for h in reached)
            print(
                f"| {scenario} | {mode_dir.name} | {n} | {mean:.2f} ± {std:.2f} | "
                f"{100 * sum(successes) / n:.0f} % | {ok}/{n} | {hits} |"
            )


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Markdown table of the demonstration sets collected by demos.sh.

    scripts/experiments/demos.sh OUT_DIR > sets.txt
    scripts/experiments/demos_table.py OUT_DIR sets.txt

One row per set and agent: state dims, actions, samples, episodes, mean episodic reward (min,
max) as `pegmarl demos inspect` measured it, and the suboptimal ε from collection.json.
"""
import json
import sys
from pathlib import Path


def main(out_dir: str, listing: str) -> None:
    print("| scenario | source | quality | agent | state dims | actions | samples | episodes "
          "| average episodic reward (min, max) | ε |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for line in Path(listing).read_text().splitlines():
        scenario, source, quality, report = line.split(" ", 3)
        report = json.loads(report)
        record = json.loads(
            (Path(out_dir) / f"{scenario}-{source}-{quality}" / "collection.json").read_text())
        eps = {a["agent"]: a["epsilon"] for a in record["agents"]}
        for a in report["agents"]:
            e = eps[a["agent"]]
            print(f"| {scenario} | {source} | {quality} | {a['agent']} | {a['state_dims']} "
                  f"| {a['num_actions']} | {a['samples']} | {a['episodes']} "
                  f"| {a['mean_return']:.2f} ({a['min_return']:.2f}, {a['max_return']:.2f}) "
                  f"| {e:.3f} |" if quality == "suboptimal" else
                  f"| {scenario} | {source} | {quality} | {a['agent']} | {a['state_dims']} "
                  f"| {a['num_actions']} | {a['samples']} | {a['episodes']} "
                  f"| {a['mean_return']:.2f} ({a['min_return']:.2f}, {a['max_return']:.2f}) | — |")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])

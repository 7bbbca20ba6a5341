#!/usr/bin/env python3
"""Stops a learning run soon after it solved its task, to spend the step budget only where it
decides something (plain Python, no packages).

Polls RUN_DIR/metrics.csv every few seconds; once the 10-iteration moving averages reach the bar of
summarize.py (0.9 x the scenario's oracle return and 90 % success) and the run has trained MARGIN
more env steps, sends SIGINT to PID (`pegmarl train` then stops all three processes and writes its
checkpoint) and records {"bar_env_steps", "stopped_at_env_steps", "margin"} in
RUN_DIR/stopped_at_bar.json, which summarize.py and train_run.sh count as a finished run. A run
that never meets the bar trains its whole budget. Exits when PID does.

Usage: stop_at_bar.py RUN_DIR SCENARIO MARGIN PID
"""
import json
import os
import pathlib
import signal
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from summarize import ORACLE, bar_step, rows  # noqa: E402

POLL_S = 5.0


def alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def main():
    if len(sys.argv) != 5:
        sys.exit(__doc__)
    run_dir, scenario = pathlib.Path(sys.argv[1]), sys.argv[2]
    margin, pid = int(sys.argv[3]), int(sys.argv[4])
    if scenario not in ORACLE:
        sys.exit(f"stop_at_bar.py: no oracle return for scenario {scenario!r} (known: {', '.join(ORACLE)})")
    target = 0.9 * ORACLE[scenario]
    metrics = run_dir / "metrics.csv"
    while alive(pid):
        time.sleep(POLL_S)
        if not metrics.exists():
            continue
        try:
            data = rows(metrics)
        except (ValueError, KeyError):
            continue  # a line being written; read again at the next poll
        hit = bar_step(data, target, 10) if data else None
        if hit is not None and data[-1][0] >= hit + margin:
            stop = {"bar_env_steps": hit, "stopped_at_env_steps": data[-1][0], "margin": margin}
            (run_dir / "stopped_at_bar.json").write_text(json.dumps(stop) + "\n")
            os.kill(pid, signal.SIGINT)
            return


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Reads a run's TensorBoard event files with TensorBoard itself and compares them with the
run's metrics.csv: every numeric cell of every row (but the step counters) must be the scalar of
its column at the row's env steps, and TensorBoard must hold nothing else; the learning-curve
PNGs of the run must be its images `curves/mean_return` and `curves/success_rate`.

Usage (in a venv with tensorboard): check_tensorboard.py RUN_DIR

Also runs `tensorboard --inspect --logdir RUN_DIR` (what a user runs to see what a log dir
holds) and checks that it lists every column. Prints the tags and counts; exit 1 on a mismatch.
"""

import csv
import math
import shutil
import struct
import subprocess
import sys
from pathlib import Path

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

STEP_COLUMNS = {"iteration", "env_steps"}


def expected_scalars(csv_path: Path) -> dict[str, dict[int, float]]:
    """Column → {env steps: value} of the finite numeric cells of metrics.csv."""
    want: dict[str, dict[int, float]] = {}
    with open(csv_path, newline="") as f:
        for row in csv.DictReader(f):
            step = int(row["env_steps"])
            for column, cell in row.items():
                if column in STEP_COLUMNS or cell in ("", None):
                    continue
                try:
                    value = float(cell)
                except ValueError:
                    continue  # a list cell such as actor_ids
                if math.isfinite(value):
                    # The event file stores f32 (`simple_value`).
                    want.setdefault(column, {})[step] = struct.unpack("f", struct.pack("f", value))[0]
    return want


def main() -> int:
    run = Path(sys.argv[1])
    want = expected_scalars(run / "metrics.csv")
    acc = EventAccumulator(str(run / "tb"), size_guidance={"scalars": 0})
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    problems = []
    if tags != set(want):
        problems.append(f"tags only in tb/: {sorted(tags - set(want))}; "
                        f"columns only in metrics.csv: {sorted(set(want) - tags)}")
    for column in sorted(set(want) & tags):
        got = {e.step: e.value for e in acc.Scalars(column)}
        if set(got) != set(want[column]):
            problems.append(f"{column}: steps {sorted(got)} in tb/, {sorted(want[column])} in csv")
            continue
        for step, value in want[column].items():
            if not math.isclose(got[step], value, rel_tol=1e-6, abs_tol=1e-30):
                problems.append(f"{column} at step {step}: {got[step]} in tb/, {value} in csv")
    # The learning-curve images pegmarl train draws at the end, as TensorBoard images.
    images = 0
    for metric, png in (("mean_return", "learning_curve.png"), ("success_rate", "success_rate.png")):
        if not (run / png).exists():
            continue
        tag = f"curves/{metric}"
        if tag not in acc.Tags()["images"]:
            problems.append(f"{png}: no image {tag} in tb/ (images: {acc.Tags()['images']})")
        elif acc.Images(tag)[-1].encoded_image_string != (run / png).read_bytes():
            problems.append(f"{png}: image {tag} in tb/ is not the file's bytes")
        else:
            images += 1
    rows = max(len(v) for v in want.values()) if want else 0
    print(f"check_tensorboard: {run}: {len(tags)} scalar tags, {rows} rows, "
          f"{sum(len(v) for v in want.values())} values compared with metrics.csv, "
          f"{images} learning-curve image(s) compared with their PNG files")
    tensorboard = shutil.which("tensorboard") or str(Path(sys.executable).parent / "tensorboard")
    inspect = subprocess.run([tensorboard, "--inspect", "--logdir", str(run)],
                             capture_output=True, text=True, timeout=120)
    listed = {line.strip() for line in inspect.stdout.splitlines()}
    missing = sorted(set(want) - listed)
    if inspect.returncode != 0 or missing:
        problems.append(f"`tensorboard --inspect --logdir {run}` (exit {inspect.returncode}) "
                        f"does not list {missing}")
    else:
        print(f"check_tensorboard: `tensorboard --inspect --logdir {run}` lists all "
              f"{len(want)} scalars")
    for p in problems:
        print(f"check_tensorboard: MISMATCH {p}")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""Exit 0 when the run directory's summary.json says its last segment ended without Ctrl-C
(`"interrupted": false` at the top level; earlier segments of a resumed run do not count).

Usage: scripts/experiments/run_finished.py RUN_DIR
"""
import json
import pathlib
import sys

try:
    summary = json.loads((pathlib.Path(sys.argv[1]) / "summary.json").read_text())
except (IndexError, OSError, ValueError):
    sys.exit(1)
sys.exit(0 if isinstance(summary, dict) and summary.get("interrupted") is False else 1)

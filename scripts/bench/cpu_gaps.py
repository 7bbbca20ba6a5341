#!/usr/bin/env python3
"""How often this machine takes a core away from a busy thread.

Spins on one core for a few seconds reading the clock and counts the gaps between consecutive
reads that exceed 0.1, 0.5 and 1 ms. On an idle machine those gaps are time the thread did not
run: interrupts, other processes, or (in a VM) the hypervisor running something else. Run it
before and after a latency benchmark to see whether the machine was quiet.

    python3 scripts/bench/cpu_gaps.py [--core N] [--seconds S]
"""

import argparse
import os
import time


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--core", type=int, default=0, help="CPU to pin to (default 0)")
    parser.add_argument("--seconds", type=float, default=5.0, help="how long to spin (default 5)")
    args = parser.parse_args()
    if not 0 < args.seconds <= 600:
        parser.error(f"--seconds must be in (0, 600], got {args.seconds}")
    try:
        os.sched_setaffinity(0, {args.core})
    except (OSError, ValueError) as e:
        parser.error(f"--core {args.core}: {e}")

    gaps = []
    clock = time.perf_counter
    end = clock() + args.seconds
    last = clock()
    while last < end:
        now = clock()
        if now - last > 100e-6:
            gaps.append(now - last)
        last = now
    over = {t: sum(g > t * 1e-3 for g in gaps) for t in (0.1, 0.5, 1.0)}
    print(
        f"core {args.core}, {args.seconds:g} s: gaps > 0.1 ms {over[0.1]}, > 0.5 ms {over[0.5]}, "
        f"> 1 ms {over[1.0]}, longest {max(gaps, default=0.0) * 1e3:.2f} ms"
    )


if __name__ == "__main__":
    main()

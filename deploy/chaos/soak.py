#!/usr/bin/env python3
"""Chaos soak of a real training run: `pegmarl train` on lava-4 (pegmarl, 3 actors) while a
seeded schedule SIGKILLs actors, the discriminator service and the learner.

- A killed actor or service is started again by the launcher itself (its supervision: the
  actor under its id, the service on its address from its checkpoint).
- A killed learner ends the launch; the soak starts `pegmarl train --resume` on the run.

At the end it checks and reports, as one JSON object (also written to OUT/soak.json):
- the run finished its step budget;
- metrics.csv has every iteration once, 1..N, with env steps rising by one batch each;
- the chunk accounting of every launch that ended normally: received = accepted + rejected,
  accepted = used + unused by reason (a killed learner's counters die with it; the iterations
  after its last checkpoint run again and are counted by the resumed one);
- the final policy, evaluated, next to an unperturbed run of the same seed (run first, or
  given with --baseline);
- no file of the run's iceoryx2 prefix is left in /dev/shm.

Usage: deploy/chaos/soak.py --pegmarl target/release/pegmarl --out runs/soak
       [--steps 8000000] [--seed 1] [--fault-seed 7] [--faults 12] [--every 15:35]
"""

import argparse
import csv
import glob
import json
import math
import os
import random
import re
import signal
import subprocess
import sys
import threading
import tomllib
import time
from pathlib import Path

STARTED = re.compile(r'child="?(?P<name>[\w-]+)"? pid=(?P<pid>\d+)')


class Launch:
    """One `pegmarl train` process, its children's pids read from its log as they start."""

    def __init__(self, cmd: list[str], log: Path):
        self.pids: dict[str, int] = {}
        self.lock = threading.Lock()
        self.proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                     env=dict(os.environ, NO_COLOR="1"), text=True)
        self.thread = threading.Thread(target=self._read, args=(log,), daemon=True)
        self.thread.start()

    def _read(self, log: Path) -> None:
        with open(log, "a") as out:
            for line in self.proc.stderr:
                out.write(line)
                m = STARTED.search(line)
                if m and " started" in line:
                    with self.lock:
                        self.pids[m["name"]] = int(m["pid"])

    def pid(self, name: str) -> int | None:
        with self.lock:
            return self.pids.get(name)


def train_cmd(args, run_dir: Path, resume: bool) -> list[str]:
    cmd = [args.pegmarl, "train", "--scenario", "lava-4", "--mode", "pegmarl", "--actors", "3",
           "--steps", str(args.steps), "--seed", str(args.seed), "--run-dir", str(run_dir),
           "--no-progress"]
    return cmd + (["--resume"] if resume else [])


def alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ")[-1].split()[0] != "Z"
    except OSError:
        return False


def soak(args, run_dir: Path, log: Path) -> dict:
    """Trains with faults until the budget is spent; the faults injected and the launches."""
    rng = random.Random(args.fault_seed)
    low, high = (float(x) for x in args.every.split(":"))
    targets = ["actor-0", "actor-1", "actor-2", "discriminator", "learner"]
    faults, launches = [], 1
    launch = Launch(train_cmd(args, run_dir, resume=False), log)
    next_fault = time.monotonic() + rng.uniform(low, high)
    while True:
        code = launch.proc.poll()
        if code is not None:
            launch.thread.join()
            if code == 0:
                break
            if not faults or faults[-1]["target"] != "learner" or faults[-1].get("resumed"):
                raise SystemExit(f"the launcher failed (exit {code}) without a learner kill; see {log}")
            faults[-1]["resumed"] = True
            launches += 1
            launch = Launch(train_cmd(args, run_dir, resume=True), log)
            next_fault = time.monotonic() + rng.uniform(low, high)
            continue
        if len(faults) < args.faults and time.monotonic() >= next_fault:
            target = rng.choice(targets)
            pid = launch.pid(target)
            if pid is not None and alive(pid):
                os.kill(pid, signal.SIGKILL)
                faults.append({"t_s": round(time.monotonic() - START, 1), "target": target,
                               "pid": pid})
                print(f"soak: SIGKILL {target} (pid {pid}) at {faults[-1]['t_s']} s",
                      flush=True)
            next_fault = time.monotonic() + rng.uniform(low, high)
        time.sleep(0.2)
    return {"faults": faults, "launches": launches}


def check_metrics(run_dir: Path, batch: int) -> dict:
    with open(run_dir / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    iterations = [int(r["iteration"]) for r in rows]
    steps = [int(r["env_steps"]) for r in rows]
    return {
        "rows": len(rows),
        "iterations_contiguous": iterations == list(range(1, len(rows) + 1)),
        "full_batches": all(s == (i + 1) * batch for i, s in enumerate(steps)),
        "final_env_steps": steps[-1] if steps else 0,
        "batch": batch,
        "short_iterations": [i + 1 for i, s in enumerate(steps) if s != (i + 1) * batch],
    }


def check_accounting(summary: dict) -> dict:
    """Chunk accounting of every launch whose learner reported (ended normally)."""
    out = {"segments_reported": 0, "balanced": True, "received": 0, "accepted": 0,
           "rejected": 0, "used": 0, "unused": 0, "sequence_gaps": 0, "actor_restarts": {}}
    for seg in summary.get("segments", []):
        learner = seg.get("learner")
        if not learner:
            continue
        out["segments_reported"] += 1
        unused = sum(learner["unused"].values())
        ok = (learner["chunks_received"] == learner["chunks_accepted"] + learner["chunks_rejected"]
              and learner["chunks_accepted"] == learner["chunks_used"] + unused)
        out["balanced"] &= ok
        for k, v in (("received", learner["chunks_received"]), ("accepted", learner["chunks_accepted"]),
                     ("rejected", learner["chunks_rejected"]), ("used", learner["chunks_used"]),
                     ("unused", unused)):
            out[k] += v
        out["sequence_gaps"] += sum(a["sequence_gaps"] for a in learner["per_actor"])
        for name, n in seg.get("restarts", {}).items():
            out["actor_restarts"][name] = out["actor_restarts"].get(name, 0) + n
    # Per actor id of the last launch: what the learner received from the id is what its
    # last process published (its report) plus what processes killed before it published
    # (their reports died with them); with no sequence gap, nothing between was lost.
    last = next((s for s in reversed(summary.get("segments", [])) if s.get("learner")), None)
    if last:
        received = {a["actor_id"]: a for a in last["learner"]["per_actor"]}
        out["per_actor"] = []
        for actor in last["actors"]:
            got = received.get(actor["actor_id"], {"received": 0, "sequence_gaps": 0})
            out["per_actor"].append({
                "actor_id": actor["actor_id"], "published_by_last_process": actor["chunks_published"],
                "received": got["received"], "from_killed_processes": got["received"] - actor["chunks_published"],
                "sequence_gaps": got["sequence_gaps"]})
            out["balanced"] &= got["received"] >= actor["chunks_published"]
    return out


def evaluate(args, run_dir: Path) -> dict:
    out = subprocess.run([args.pegmarl, "eval", "--run-dir", str(run_dir), "--episodes",
                          str(args.eval_episodes), "--json"], check=True, capture_output=True,
                         text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def wilson(successes: float, n: int) -> tuple[float, float]:
    p, z = successes / n, 1.96
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return centre - half, centre + half


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pegmarl", required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--steps", type=int, default=8_000_000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--fault-seed", type=int, default=7)
    ap.add_argument("--faults", type=int, default=12, help="faults to inject (at least 10)")
    ap.add_argument("--every", default="15:35", help="seconds between faults, LOW:HIGH")
    ap.add_argument("--eval-episodes", type=int, default=400)
    ap.add_argument("--baseline", type=Path, help="an unperturbed run of the same seed")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    baseline = args.baseline
    if baseline is None:
        baseline = args.out / "baseline"
        if not (baseline / "summary.json").exists():
            print("soak: the unperturbed run first", flush=True)
            subprocess.run(train_cmd(args, baseline, resume=False), check=True,
                           stdout=subprocess.DEVNULL, stderr=open(args.out / "baseline.log", "w"))
    run_dir = args.out / "run"
    global START
    START = time.monotonic()
    injected = soak(args, run_dir, args.out / "soak.log")
    wall_s = time.monotonic() - START
    config = tomllib.loads((run_dir / "config.toml").read_text())
    prefix = config["transport"]["prefix"]
    # One iteration: every actor's share, buffer_steps split over actors × envs.
    envs = config["actors"]["count"] * config["actors"]["envs_per_actor"]
    batch = envs * max(config["ppo"]["buffer_steps"] // envs, 1)
    summary = json.load(open(run_dir / "summary.json"))
    perturbed, unperturbed = evaluate(args, run_dir), evaluate(args, baseline)
    n = args.eval_episodes
    low, high = wilson(unperturbed["success_rate"] * n, n)
    by_kind: dict[str, int] = {}
    for f in injected["faults"]:
        kind = "actor" if f["target"].startswith("actor") else f["target"]
        by_kind[kind] = by_kind.get(kind, 0) + 1
    report = {
        "wall_s": round(wall_s, 1),
        "faults": len(injected["faults"]),
        "faults_by_kind": by_kind,
        "launches": injected["launches"],
        "budget": args.steps,
        "whole_run": summary["whole_run"],
        "metrics": check_metrics(run_dir, batch),
        "accounting": check_accounting(summary),
        "eval": {"perturbed": perturbed, "unperturbed": unperturbed,
                 "unperturbed_success_95": [round(low, 3), round(high, 3)]},
        "shm_left": sorted(glob.glob(f"/dev/shm/{prefix}*")),
        "fault_log": injected["faults"],
    }
    m, a = report["metrics"], report["accounting"]
    report["pass"] = bool(
        len(injected["faults"]) >= 10
        and m["final_env_steps"] >= args.steps and m["iterations_contiguous"] and m["full_batches"]
        and a["balanced"]
        and low <= perturbed["success_rate"] <= max(high, 1.0)
        and not report["shm_left"])
    (args.out / "soak.json").write_text(json.dumps(report, indent=2))
    print(json.dumps({k: v for k, v in report.items() if k != "fault_log"}))
    return 0 if report["pass"] else 1


if __name__ == "__main__":
    sys.exit(main())

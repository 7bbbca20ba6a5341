#!/usr/bin/env python3
"""Cross-check of PegMARL-rs's SMAX port against JaxMARL's SMAX, step for step.

Usage (from the repository root):

    python3 scripts/crosscheck/smax.py [--episodes 24] [--min-steps 1000] [--seed 0]
    python3 scripts/crosscheck/smax.py --bench [--bench-envs 256]

The Rust side runs `cargo run --release -p pegmarl -- env replay ...` (or the binary named by
PEGMARL_BIN). It creates its own virtual environment (default `target/smax-crosscheck-venv`, override with
SMAX_VENV), pip-installs `jaxmarl==0.2.0` and CPU `jax==0.10.2` into it, and re-runs itself there
with jax limited to one CPU thread.

For each scenario (smax-5m_vs_6m = SMAX's "5m_vs_6m"; smax-3s_vs_4z = SMAX `Scenario` with unit
types [2, 2, 2, 3, 3, 3, 3]) it plays episodes of `HeuristicEnemySMAX` with uniformly random
*available* ally actions (every second episode: allies that can attack focus the weakest enemy in
range, so that some battles are won) until it has at least --episodes episodes and --min-steps
steps. Every eighth episode starts with the step counter at 92 so the time limit is exercised,
and two in eight start with all enemies but the first dead (health 0) so that wins are. All randomness
is taken from SMAX and fed to Rust: the reset state (unit positions after SMAX's push), the
cooldown deviation of every unit in every world step, and each heuristic enemy's draw of which
visible ally to walk to (both recomputed from the PRNG keys exactly as `HeuristicEnemySMAX.step_env`
splits them). The Rust side replays the same episodes through `pegmarl env replay` and the script
compares positions, health, cooldowns, alive flags, both rewards (SMAX's, and SMAC's computed here
from SMAX's health), dones, win flags, observations, world states, available actions and the
heuristic enemies' actions; it prints the largest deviation per field and fails unless every float
field is within 1e-4 and every discrete field is identical.

--bench measures SMAX's own throughput on CPU (one thread): `jax.jit(jax.vmap(step))` over
--bench-envs envs with random available actions, env steps per second of wall time.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
VENV = os.environ.get("SMAX_VENV", os.path.join(ROOT, "target", "smax-crosscheck-venv"))
PACKAGES = ["jaxmarl==0.2.0", "jax[cpu]==0.10.2"]
TOLERANCE = 1e-4
SCENARIOS = ["smax-5m_vs_6m", "smax-3s_vs_4z"]
TIME_LIMIT_START_STEP = 92


def ensure_venv():
    """Re-executes this script inside its venv (creating it first) with jax on one thread."""
    python = os.path.join(VENV, "bin", "python")
    if os.path.realpath(sys.prefix) == os.path.realpath(VENV):
        return
    if not os.path.exists(python):
        print(f"creating {VENV} and installing {' '.join(PACKAGES)}", file=sys.stderr)
        subprocess.check_call([sys.executable, "-m", "venv", VENV])
        subprocess.check_call([python, "-m", "pip", "install", "-q", *PACKAGES])
    env = dict(os.environ)
    env["XLA_FLAGS"] = "--xla_force_host_platform_device_count=1 --xla_cpu_multi_thread_eigen=false"
    env["JAX_PLATFORMS"] = "cpu"
    for var in ["OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"]:
        env[var] = "1"
    os.execve(python, [python, *sys.argv], env)


def make_env(name):
    import jax.numpy as jnp
    from jaxmarl.environments.smax import HeuristicEnemySMAX, Scenario, map_name_to_scenario

    if name == "smax-5m_vs_6m":
        scenario = map_name_to_scenario("5m_vs_6m")
    elif name == "smax-3s_vs_4z":
        scenario = Scenario(jnp.array([2, 2, 2, 3, 3, 3, 3], dtype=jnp.uint8), 3, 4, False, False)
    else:
        raise ValueError(name)
    return HeuristicEnemySMAX(scenario=scenario)


class Recorder:
    """Plays SMAX episodes and records what Rust needs and what it must reproduce."""

    def __init__(self, env, seed):
        import jax
        import numpy as np

        self.jax, self.np, self.env = jax, np, env
        self.smax = env._env
        self.na, self.ne = env.num_allies, env.num_enemies
        self.n = self.na + self.ne
        self.rng = np.random.default_rng(seed)
        self.key = jax.random.PRNGKey(seed)
        self.dt = self.smax.time_per_step
        self.feat = len(self.smax.unit_features)
        self.step_env = jax.jit(env.step_env)
        self.avail = jax.jit(env.get_avail_actions)
        self.unit_obs = jax.jit(self.smax.get_obs_unit_list)
        self.enemy_actions = jax.jit(env.get_enemy_actions)
        health = self.smax.unit_type_health[self.smax.scenario[self.na :]]
        # SMAC's max_reward: every enemy's health + 10 per kill + 200 for the win.
        self.smac_scale = (float(health.sum()) + 10.0 * self.ne + 200.0) / 20.0

    def split(self):
        self.key, sub = self.jax.random.split(self.key)
        return sub

    def heuristic_targets(self, state, action_key):
        """Each enemy's draw of a visible ally, as its policy makes it from its split key."""
        jax, jnp = self.jax, self.jax.numpy
        obs = self.unit_obs(state.state)
        keys = jax.random.split(action_key, num=self.ne)
        first, own = (self.ne - 1) * self.feat, (self.n - 1) * self.feat
        targets = []
        for k in range(self.ne):
            o = obs[f"enemy_{k}"]
            visible = o[first:own:self.feat] > 0
            if not bool(visible.any()):
                targets.append(0)
                continue
            walk_key, _attack_key = jax.random.split(keys[k])
            p = visible / jnp.sum(visible)
            targets.append(int(jax.random.choice(walk_key, jnp.arange(self.na), p=p)))
        return targets, obs

    def cooldown_deviations(self, world_key):
        """The deviation SMAX draws for every unit in each of the 8 world steps."""
        jax = self.jax
        rows, step_key = [], world_key
        for _ in range(self.smax.world_steps_per_env_step):
            step_key, world_step_key = jax.random.split(step_key)
            keys = jax.random.split(world_step_key, num=self.n)
            rows.append([
                float(jax.random.uniform(keys[u], minval=-self.dt, maxval=2 * self.dt))
                for u in range(self.n)
            ])
        return rows

    def ally_actions(self, state, focus_fire):
        """Uniformly random available actions; with `focus_fire`, every ally that can attack
        attacks the weakest enemy in its range instead (so that some battles are won)."""
        np = self.np
        avail = self.avail(state)
        health = np.asarray(state.state.unit_health)[self.na :]
        actions = []
        for i in range(self.na):
            ok = np.flatnonzero(np.asarray(avail[f"ally_{i}"]))
            attacks = ok[ok >= 5]
            if focus_fire and attacks.size:
                actions.append(int(attacks[np.argmin(health[attacks - 5])]))
            else:
                actions.append(int(self.rng.choice(ok)))
        return actions

    def snapshot(self, state, obs, smax_reward, smac_reward, done, actions):
        np = self.np
        s = state.state
        alive = np.asarray(s.unit_alive)
        avail = self.avail(state)
        return {
            "actions": actions,
            "positions": np.asarray(s.unit_positions).tolist(),
            "health": np.asarray(s.unit_health).tolist(),
            "cooldowns": np.asarray(s.unit_weapon_cooldowns).tolist(),
            "alive": alive.tolist(),
            "reward_smax": smax_reward,
            "reward_smac": smac_reward,
            "done": done,
            "won": bool(not alive[self.na :].any() and alive[: self.na].any()),
            "obs": [np.asarray(obs[f"ally_{i}"]).tolist() for i in range(self.na)],
            "world_state": np.asarray(obs["world_state"]).tolist(),
            "avail_actions": [np.asarray(avail[f"ally_{i}"]).astype(int).tolist() for i in range(self.na)],
        }

    def episode(self, start_step, focus_fire, outnumbered):
        jnp, np = self.jax.numpy, self.np
        _, state = self.env.reset(self.split())
        if start_step:
            state = state.replace(state=state.state.replace(step=jnp.array(start_step)))
        if outnumbered:
            # Only the first enemy starts alive, so that the allies win some battles.
            s = state.state
            health = s.unit_health.at[self.na + 1 :].set(0.0)
            state = state.replace(state=s.replace(unit_health=health, unit_alive=health > 0))
        start = {"positions": np.asarray(state.state.unit_positions).tolist(), "step": start_step,
                 "health": np.asarray(state.state.unit_health).tolist()}
        steps, records = [], []
        while True:
            ally = self.ally_actions(state, focus_fire)
            step_key = self.split()
            world_key, action_key = self.jax.random.split(step_key)
            targets, unit_obs = self.heuristic_targets(state, action_key)
            enemy_obs = jnp.array([unit_obs[a] for a in self.env.enemy_agents])
            enemy, _ = self.enemy_actions(action_key, state.enemy_policy_state, enemy_obs)
            deviations = self.cooldown_deviations(world_key)
            health_before = np.asarray(state.state.unit_health)
            actions = {f"ally_{i}": jnp.array(a) for i, a in enumerate(ally)}
            obs, state, rewards, dones, _ = self.step_env(step_key, state, actions)
            health_after = np.asarray(state.state.unit_health)
            done = bool(dones["__all__"])
            rec = self.snapshot(state, obs, float(rewards["ally_0"]), 0.0, done,
                                ally + [int(enemy[f"enemy_{k}"]) for k in range(self.ne)])
            rec["reward_smac"] = self.smac_reward(health_before, health_after, rec["won"])
            steps.append({"ally_actions": ally, "heuristic_targets": targets,
                          "cooldown_deviations": deviations})
            records.append(rec)
            if done:
                return start, {"steps": steps}, records

    def smac_reward(self, before, after, won):
        e = slice(self.na, self.n)
        damage = float((before[e] - after[e]).sum())
        kills = int(((before[e] > 0) & (after[e] <= 0)).sum())
        return (damage + 10.0 * kills + (200.0 if won else 0.0)) / self.smac_scale


def run_rust(name, starts, actions):
    with tempfile.TemporaryDirectory() as tmp:
        state_path, actions_path = os.path.join(tmp, "state.json"), os.path.join(tmp, "actions.json")
        with open(state_path, "w") as f:
            json.dump({"scenario": name, "episodes": starts}, f)
        with open(actions_path, "w") as f:
            json.dump({"episodes": actions}, f)
        binary = os.environ.get("PEGMARL_BIN")
        prefix = [binary] if binary else ["cargo", "run", "-q", "--release", "-p", "pegmarl", "--"]
        cmd = prefix + ["env", "replay", "--scenario", name, "--state", state_path,
                        "--actions", actions_path, "--json"]
        out = subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True, text=True).stdout
    return json.loads(out)["episodes"]


FLOAT_FIELDS = ["positions", "health", "cooldowns", "reward_smax", "reward_smac", "obs", "world_state"]
EXACT_FIELDS = ["alive", "done", "won", "avail_actions", "enemy_actions"]


def compare(na, smax_episodes, rust_episodes):
    import numpy as np

    worst = {f: 0.0 for f in FLOAT_FIELDS}
    mismatches = {f: 0 for f in EXACT_FIELDS}
    if len(smax_episodes) != len(rust_episodes):
        raise SystemExit(f"episode counts differ: smax {len(smax_episodes)}, rust {len(rust_episodes)}")
    for s_ep, r_ep in zip(smax_episodes, rust_episodes):
        if len(s_ep) != len(r_ep):
            raise SystemExit(f"episode lengths differ: smax {len(s_ep)}, rust {len(r_ep)}")
        for s, r in zip(s_ep, r_ep):
            for f in FLOAT_FIELDS:
                d = np.abs(np.asarray(s[f], dtype=np.float64) - np.asarray(r[f], dtype=np.float64))
                worst[f] = max(worst[f], float(d.max()) if d.size else 0.0)
            for f in ["alive", "done", "won", "avail_actions"]:
                mismatches[f] += int(np.asarray(s[f] != r[f]).any()) if f in ("done", "won") else \
                    int((np.asarray(s[f]) != np.asarray(r[f])).sum())
            # Enemy actions matter only for enemies alive before the step (dead ones are ignored).
            alive_before = s["alive_before"]
            mismatches["enemy_actions"] += sum(
                1 for u in range(na, len(s["actions"]))
                if alive_before[u] and s["actions"][u] != r["actions"][u])
    return worst, mismatches


def crosscheck(name, episodes, min_steps, seed):
    env = make_env(name)
    rec = Recorder(env, seed)
    starts, actions, smax_eps = [], [], []
    total = 0
    while len(starts) < episodes or total < min_steps:
        start_step = TIME_LIMIT_START_STEP if len(starts) % 8 == 7 else 0
        k = len(starts)
        start, steps, records = rec.episode(start_step, focus_fire=k % 2 == 1,
                                            outnumbered=k % 8 in (3, 5))
        alive = [h > 0 for h in start["health"]]
        for r in records:
            r["alive_before"] = alive
            alive = r["alive"]
        starts.append(start)
        actions.append(steps)
        smax_eps.append(records)
        total += len(records)
    rust_eps = run_rust(name, starts, actions)
    worst, mismatches = compare(rec.na, smax_eps, rust_eps)
    wins = sum(ep[-1]["won"] for ep in smax_eps)
    limits = sum(1 for ep in smax_eps
                 if any(ep[-1]["alive"][: rec.na]) and any(ep[-1]["alive"][rec.na:]))
    print(f"{name}: {len(starts)} episodes, {total} steps, {wins} won, {limits} ended by the time limit")
    ok = True
    for f in FLOAT_FIELDS:
        good = worst[f] <= TOLERANCE
        ok &= good
        print(f"  {f:<14} max |smax - rust| = {worst[f]:.3e}  {'ok' if good else 'FAIL'}")
    for f in EXACT_FIELDS:
        good = mismatches[f] == 0
        ok &= good
        print(f"  {f:<14} mismatches       = {mismatches[f]}  {'ok' if good else 'FAIL'}")
    return ok


def bench(name, num_envs, seconds):
    import jax
    import jax.numpy as jnp

    env = make_env(name)
    na = env.num_allies

    def random_step(key, state):
        avail = env.get_avail_actions(state)
        keys = jax.random.split(key, na + 1)
        actions = {a: jax.random.categorical(keys[i], jnp.log(avail[a].astype(jnp.float32)))
                   for i, a in enumerate(env.agents)}
        _, state, _, _, _ = env.step(keys[-1], state, actions)
        return state

    step = jax.jit(jax.vmap(random_step))
    next_keys = jax.jit(jax.vmap(lambda k: jax.random.split(k)[0]))
    keys = jax.random.split(jax.random.PRNGKey(0), num_envs)
    _, state = jax.jit(jax.vmap(env.reset))(keys)
    # Two warm-up calls: the state returned by a step has other weak types than the reset's,
    # so the second call compiles again.
    for _ in range(2):
        keys = next_keys(keys)
        state = step(keys, state)
    jax.block_until_ready(state)
    calls, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        keys = next_keys(keys)
        state = step(keys, state)
        jax.block_until_ready(state)
        calls += 1
    elapsed = time.perf_counter() - start
    rate = calls * num_envs / elapsed
    print(json.dumps({"scenario": name, "num_envs": num_envs, "threads": 1,
                      "jax": jax.__version__, "smax_steps_per_s": round(rate)}))


def main():
    ensure_venv()
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=24)
    p.add_argument("--min-steps", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scenario", choices=SCENARIOS, action="append")
    p.add_argument("--bench", action="store_true")
    p.add_argument("--bench-envs", type=int, default=256)
    p.add_argument("--bench-seconds", type=float, default=10.0)
    args = p.parse_args()
    scenarios = args.scenario or SCENARIOS
    if args.bench:
        for name in scenarios:
            bench(name, args.bench_envs, args.bench_seconds)
        return
    ok = all([crosscheck(name, args.episodes, args.min_steps, args.seed) for name in scenarios])
    print("PASS" if ok else "FAIL")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()

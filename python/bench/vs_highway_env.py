#!/usr/bin/env python3
"""laneplay.gym against highway-env's highway-v0: simulated seconds per wall second with 50
vehicles on the road, the agent acting at a fixed action, each at its own default physics rate,
whole processes in alternation, median ratio. docs/python.md ("Speed") has the result.

    python3 python/bench/vs_highway_env.py --laneplay-python target/py-venv/bin/python \
        --highway-python /tmp/hw/bin/python --runs 5

The laneplay Python needs the laneplay package (and gymnasium) installed, the highway one
`pip install highway-env` (1.x). One child run: `vs_highway_env.py child laneplay|highway SECONDS`.
"""

import argparse
import statistics
import subprocess
import sys
import time

VEHICLES = 50  # on the road, the ego included
EPISODE_S = 40.0


def child_laneplay(budget_s):
    import gymnasium

    import laneplay.gym  # noqa: F401 (registers the environment)
    from laneplay import _laneplay

    # The bundled road with the traffic held at VEHICLES - 1 besides the ego.
    text = _laneplay.GYM_SCENARIO.replace("density = 30", f"density = {VEHICLES - 1}")
    assert text != _laneplay.GYM_SCENARIO
    env = gymnasium.make("laneplay/Highway-v0", scenario=text, duration=EPISODE_S).unwrapped
    keep = [0, 3]  # keep the lane, 0 m/s²
    simulated, seed = 0.0, 0
    start = time.perf_counter()
    while time.perf_counter() - start < budget_s:
        seed += 1
        env.reset(seed=seed)
        while True:
            _, _, terminated, truncated, info = env.step(keep)
            if terminated or truncated:
                break
        simulated += info["time"]
    wall = time.perf_counter() - start
    print(f"{simulated / wall:.3f} {simulated:.1f} {wall:.3f} physics_dt=0.01 agent_every=0.1")


def child_highway(budget_s):
    import gymnasium
    import highway_env  # noqa: F401 (registers highway-v0)

    config = {
        "vehicles_count": VEHICLES - 1,
        "duration": EPISODE_S,
        "policy_frequency": 10,  # the agent every 0.1 s...
        "offscreen_rendering": True,
    }
    env = gymnasium.make("highway-v0", config=config).unwrapped
    frequency = env.config["simulation_frequency"]  # ...at its own default physics rate
    frames = int(frequency // env.config["policy_frequency"])
    idle = env.action_type.actions_indexes["IDLE"]
    simulated, seed = 0.0, 0
    start = time.perf_counter()
    while time.perf_counter() - start < budget_s:
        seed += 1
        env.reset(seed=seed)
        steps = 0
        while True:
            _, _, terminated, truncated, _ = env.step(idle)
            steps += 1
            if terminated or truncated:
                break
        simulated += steps * frames / frequency
    wall = time.perf_counter() - start
    print(f"{simulated / wall:.3f} {simulated:.1f} {wall:.3f} physics_dt={1 / frequency:.4f} agent_every={frames / frequency:.4f}")


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "child":
        {"laneplay": child_laneplay, "highway": child_highway}[sys.argv[2]](float(sys.argv[3]))
        return
    p = argparse.ArgumentParser()
    p.add_argument("--laneplay-python", required=True)
    p.add_argument("--highway-python", required=True)
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--seconds", type=float, default=10.0, help="wall seconds per child run")
    a = p.parse_args()
    ratios = []
    for k in range(a.runs):
        out = {}
        for name, py in [("laneplay", a.laneplay_python), ("highway", a.highway_python)]:
            line = subprocess.run([py, __file__, "child", name, str(a.seconds)], check=True,
                                  capture_output=True, text=True).stdout.split()
            out[name] = float(line[0])
            print(f"run {k + 1} {name:9s} {line[0]:>10s} simulated s per wall s ({line[1]} s in {line[2]} s; {line[3]} {line[4]})")
        ratios.append(out["laneplay"] / out["highway"])
    print(f"median ratio laneplay / highway-env: {statistics.median(ratios):.1f} (runs: {', '.join(f'{r:.1f}' for r in ratios)})")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""laneplay.gym as a Ray RLlib environment: register it with Ray Tune (`ray.tune.register_env`,
through `laneplay.gym.register_rllib`) and train RLlib's PPO in it for a short budget, on
whatever Ray cluster `ray.init()` reaches (a local one by default; `--address` for a cluster's
head). Each RLlib env runner builds its own HighwayEnv from the env_config, on the engine's own
physics, among the scenario's Stackelberg and IDM drivers.

    python training/rllib_ppo.py --iterations 3
    python training/rllib_ppo.py --address 127.0.0.1:6379 --env-runners 4

Needs training/requirements-rllib.txt (RLlib trains with PyTorch, whose Linux wheels from PyPI
bring CUDA libraries of several GB: kept out of CI; the registration itself is tested by
python/tests/test_ray.py) and the laneplay package (`pip install ./python`). Prints one line per
training iteration: steps sampled, episodes, mean episode return.
"""

import argparse

import ray
from ray.rllib.algorithms.ppo import PPOConfig

import laneplay.gym


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--iterations", type=int, default=3, help="PPO training iterations")
    ap.add_argument("--env-runners", type=int, default=1, help="RLlib env runners (each with its environment)")
    ap.add_argument("--address", default=None, help="a Ray cluster's head (default: start a local one)")
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds per episode")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()

    ray.init(address=a.address)
    name = laneplay.gym.register_rllib()
    config = (
        PPOConfig()
        .environment(name, env_config={"action": "discrete", "duration": a.duration})
        .env_runners(num_env_runners=a.env_runners, rollout_fragment_length="auto")
        .training(train_batch_size=1000, minibatch_size=250, num_epochs=5, lr=3e-4)
        .debugging(seed=a.seed)
    )
    algo = config.build_algo()
    for i in range(1, a.iterations + 1):
        result = algo.train()
        runners = result.get("env_runners", {})
        print(
            f"iteration {i}: {result.get('num_env_steps_sampled_lifetime', '?')} steps sampled, "
            f"{runners.get('num_episodes_lifetime', '?')} episodes, "
            f"mean return {runners.get('episode_return_mean', float('nan')):.2f}",
            flush=True,
        )
    algo.stop()
    ray.shutdown()


if __name__ == "__main__":
    main()

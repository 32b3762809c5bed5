"""Ray: `laneplay.sweep(executor="ray")` on a local Ray cluster the test starts (`ray start
--head` on loopback, as a cluster's head node is started), the shards run as Ray tasks and
merged to the table and files of a local sweep; and the Gymnasium environment registered with
Ray Tune (`laneplay.gym.register_rllib`) built from its env_config on a Ray worker, as RLlib
builds it, passing Gymnasium's checker there."""

import os
import pathlib
import secrets
import signal
import socket
import subprocess
import sys
import tempfile

import pandas as pd
import pytest
import ray

import laneplay
import laneplay.gym


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def cluster():
    ray_cli = pathlib.Path(sys.executable).with_name("ray")
    # Ray's sockets live under its temp dir, whose path must stay short (AF_UNIX: 107 bytes).
    temp = tempfile.mkdtemp(prefix="lpray-", dir="/tmp")
    # Ray 2.61 starts a cluster with token authentication unless told otherwise, and refuses to
    # start one without a token. A token of this cluster's own, given to the head (and so its
    # workers) and to this driver by environment: nothing written to ~/.ray.
    token = secrets.token_hex(32)
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0", RAY_AUTH_TOKEN=token)
    os.environ["RAY_AUTH_TOKEN"] = token
    port = free_port()
    started = subprocess.run(
        [str(ray_cli), "start", "--head", f"--port={port}", "--node-ip-address=127.0.0.1",
         "--num-cpus=2", "--include-dashboard=false", "--disable-usage-stats", f"--temp-dir={temp}"],
        env=env, capture_output=True, text=True,
    )
    assert started.returncode == 0, f"ray start failed:\n{started.stdout}\n{started.stderr}"
    # ray.init installs a SIGINT handler of its own in the driver; the tests after these need
    # Python's (Ctrl-C as KeyboardInterrupt).
    sigint = signal.getsignal(signal.SIGINT)
    ray.init(address=f"127.0.0.1:{port}", log_to_driver=False)
    yield f"127.0.0.1:{port}"
    ray.shutdown()
    signal.signal(signal.SIGINT, sigint)
    subprocess.run([str(ray_cli), "stop", "--force"], env=env, capture_output=True)
    del os.environ["RAY_AUTH_TOKEN"]


def test_a_sweep_on_ray_gives_the_local_sweeps_table_and_files(cluster, root, tmp_path):
    sweep = root / "scenarios/paper/montecarlo.toml"
    local = laneplay.sweep(sweep, runs=7, jobs=1, out=tmp_path / "local")
    on_ray = laneplay.sweep(sweep, runs=7, executor="ray", shards=3, out=tmp_path / "ray")
    assert len(on_ray) == 21
    pd.testing.assert_frame_equal(on_ray, local)
    for name in ("runs.jsonl", "runs.csv", "summary.json", "league.csv"):
        assert (tmp_path / "ray" / name).read_bytes() == (tmp_path / "local" / name).read_bytes(), name
    # As many shards as the cluster has CPUs when not told, the same table.
    pd.testing.assert_frame_equal(laneplay.sweep(sweep, runs=7, executor="ray"), local)


def test_a_bad_sweep_on_ray_is_laneplays_error(cluster, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nruns = 2\n[[case]]\nname = "a"\nscenario = "missing.toml"\n')
    with pytest.raises(laneplay.SweepError, match="missing.toml"):
        laneplay.sweep(bad, executor="ray", shards=2)
    with pytest.raises(ValueError, match="executor"):
        laneplay.sweep(bad, executor="dask")


@ray.remote
def episode_on_a_worker(name, env_config):
    """What RLlib does on each of its workers: build the env by name, then step it."""
    from gymnasium.utils.env_checker import check_env
    from ray.tune.registry import ENV_CREATOR, _global_registry

    env = _global_registry.get(ENV_CREATOR, name)(env_config)
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=3)
    steps, done = 0, False
    while not done and steps < 50:
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        steps, done = steps + 1, terminated or truncated
    env.close()
    return steps, obs.shape


def test_the_environment_registered_with_ray_tune_builds_and_runs_on_a_worker(cluster):
    name = laneplay.gym.register_rllib("laneplay-highway-test")
    steps, shape = ray.get(episode_on_a_worker.remote(name, {"action": "continuous", "duration": 3.0}))
    assert steps > 0
    assert shape == (len(laneplay._laneplay.FEATURE_NAMES),)

"""A wheel that stands alone: the wheel scripts/build-wheel.sh makes (LANEPLAY_WHEEL, set by
scripts/test-python.sh), installed into a fresh virtual environment in a folder with no clone,
runs the demo, a sweep, a learned (ONNX) driver with its bundled model, an isolated plugin and the
Gymnasium environment there, with its own plugins: nothing of the clone it was built in."""

import json
import os
import pathlib
import re
import subprocess
import sys
import venv

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
WHEEL = os.environ.get("LANEPLAY_WHEEL")

# Run inside the fresh environment, from a folder with no clone, with no laneplay variables set.
SCRIPT = r'''
import json, os, pathlib, sys
import laneplay, laneplay.gym, gymnasium

here = pathlib.Path.cwd()
package = pathlib.Path(laneplay.__file__).parent
report = {
    "package": str(package),
    "plugin_dir": os.environ["LANEPLAY_PLUGIN_DIR"],
    "plugin_host": os.environ.get("LANEPLAY_PLUGIN_HOST"),
    "bundled": sorted(p.name for p in (package / "plugins").iterdir()),
    "models": sorted(p.name for p in (package / "plugins" / "models").iterdir()),
}

# The bundled demo: Stackelberg and IDM drivers, logged.
report["demo"] = laneplay.Simulation(seed=1, log=str(here / "demo.mcap")).run()

# A sweep of two runs of the demo, from a sweep file written here.
(here / "demo.toml").write_text(laneplay.DEMO_SCENARIO)
(here / "sweep.toml").write_text('name = "alone"\nseed = 3\nruns = 2\n[[case]]\nname = "demo"\nscenario = "demo.toml"\n')
report["sweep_rows"] = len(laneplay.sweep(str(here / "sweep.toml"), jobs=1))

# The ONNX plugin with the bundled behaviour clone, beside an IDM driver run in a process of
# its own by the bundled laneplay-plugin-host.
learned = """
name = "learned"
duration = 2.0
seed = 1
[road]
lanes = 3
length = 400.0
[[vehicle]]
id = "clone"
lane = 2
x = 50.0
speed = 28.0
plugin = "onnx"
config = { model = "bc" }
[[vehicle]]
id = "isolated"
lane = 1
x = 20.0
speed = 28.0
plugin = "idm"
[plugins.idm]
isolation = "process"
"""
report["learned"] = laneplay.Simulation(learned, origin=str(here / "learned.toml")).run()

env = gymnasium.make("laneplay/Highway-v0", duration=2.0)
obs, _ = env.reset(seed=1)
steps = 0
done = False
while not done:
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    steps += 1
    done = terminated or truncated
env.close()
report["gym_steps"] = steps
print(json.dumps(report))
'''


def pins():
    """The pinned versions of the package's dependencies, as the test environment has them."""
    lines = []
    for f in ["training/requirements.txt", "python/requirements-test.txt"]:
        for line in (ROOT / f).read_text().splitlines():
            line = line.split("#")[0].strip()
            if line and not line.startswith("-"):
                # A constraint names a package, not its extras: ray[tune]==2.61.0 -> ray==2.61.0.
                lines.append(re.sub(r"\[.*\]", "", line))
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def alone(tmp_path_factory):
    if not WHEEL:
        assert "CI" not in os.environ, "CI must set LANEPLAY_WHEEL (scripts/test-python.sh builds it)"
        pytest.skip("set LANEPLAY_WHEEL to a wheel built by scripts/build-wheel.sh")
    home = tmp_path_factory.mktemp("alone")
    env_dir = home / "venv"
    venv.create(env_dir, with_pip=True)
    python = env_dir / "bin" / "python"
    constraints = home / "constraints.txt"
    constraints.write_text(pins())
    subprocess.run(
        [python, "-m", "pip", "install", "--quiet", "--disable-pip-version-check", "-c", constraints, f"{WHEEL}[gym]"],
        check=True,
    )
    work = home / "work"
    work.mkdir()
    clean = {k: v for k, v in os.environ.items() if not k.startswith("LANEPLAY_")}
    out = subprocess.run([python, "-c", SCRIPT], cwd=work, env=clean, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.splitlines()[-1]), env_dir, work


def test_the_wheel_carries_the_plugins_the_host_and_the_model(alone):
    report, env_dir, _ = alone
    assert report["package"].startswith(str(env_dir)), report["package"]
    assert report["bundled"] == [
        "laneplay-plugin-host",
        "liblaneplay_idm.so",
        "liblaneplay_onnx.so",
        "liblaneplay_stackelberg.so",
        "models",
    ]
    assert "bc.onnx" in report["models"]
    # Only the wheel's own folder: nothing of the clone it was built in.
    assert report["plugin_dir"] == str(pathlib.Path(report["package"]) / "plugins")
    assert report["plugin_host"] == str(pathlib.Path(report["package"]) / "plugins" / "laneplay-plugin-host")
    assert os.access(report["plugin_host"], os.X_OK)


def test_the_demo_runs_from_the_installed_wheel_and_logs(alone):
    report, _, work = alone
    demo = report["demo"]
    assert demo["outcome"] == "completed", demo
    assert demo["crashes"] == 0
    assert {r["plugin"] for r in demo["plugins"]} == {"org.laneplay.idm", "org.laneplay.stackelberg"}
    assert (work / "demo.mcap").stat().st_size > 100_000


def test_a_sweep_runs_from_the_installed_wheel(alone):
    assert alone[0]["sweep_rows"] == 2


def test_the_onnx_plugin_finds_its_bundled_model_and_the_host_runs_an_isolated_plugin(alone):
    learned = alone[0]["learned"]
    assert learned["outcome"] == "completed", learned
    assert {r["plugin"] for r in learned["plugins"]} == {"org.laneplay.onnx", "org.laneplay.idm"}


def test_the_gym_environment_runs_from_the_installed_wheel(alone):
    # 2 s at the agent's 0.1 s decisions.
    assert alone[0]["gym_steps"] == 20


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))

"""The Python package drives the engine itself: the same run, figures and log bytes as
`laneplay run`, its state as NumPy arrays, and laneplay's errors as Python exceptions."""

import json
import subprocess

import numpy as np
import pandas as pd
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

import laneplay

# What differs between two runs of one scenario and seed: how long they took, and where.
VARYING = {"wall_time_s", "vehicle_steps_per_s", "peak_rss_mb", "log"}


def cli_run(laneplay_bin, tmp_path, *args):
    summary = tmp_path / "cli-summary.json"
    subprocess.run([str(laneplay_bin), "run", *args, "--summary-json", str(summary)], check=True, capture_output=True)
    return json.loads(summary.read_text())


def without_varying(summary):
    return {k: v for k, v in summary.items() if k not in VARYING}


def test_the_log_of_a_python_run_is_the_command_lines_byte_for_byte(laneplay_bin, root, tmp_path):
    scenario = root / "scenarios" / "demo.toml"
    cli_log = tmp_path / "cli.mcap"
    cli = cli_run(laneplay_bin, tmp_path, str(scenario), "--seed", "3", "-o", str(cli_log))
    py_log = tmp_path / "py.mcap"
    sim = laneplay.Simulation(scenario, seed=3, log=py_log)
    while not sim.step(37):  # steps asked for in any grouping make the same run
        pass
    summary = sim.close()
    assert py_log.read_bytes() == cli_log.read_bytes()
    assert without_varying(summary) == without_varying(cli)
    assert summary["seed"] == 3 and summary["outcome"] == "completed"


def test_the_same_seed_gives_the_same_log_and_another_seed_another(tmp_path):
    logs = []
    for i, seed in enumerate([5, 5, 6]):
        log = tmp_path / f"run{i}.mcap"
        laneplay.Simulation(seed=seed, log=log, duration=3.0).run()
        logs.append(log.read_bytes())
    assert logs[0] == logs[1]
    assert logs[0] != logs[2]


def test_time_steps_and_the_end(tmp_path):
    sim = laneplay.Simulation(duration=0.5)
    assert (sim.time, sim.steps, sim.finished) == (0.0, 0, False)
    assert sim.step(10) is False
    assert sim.steps == 10 and sim.time == pytest.approx(0.1)
    assert sim.step(1000) is True  # stops at the end
    assert sim.steps == 50 and sim.finished
    summary = sim.run()  # a finished run ends
    assert summary["steps"] == 50 and summary["simulated_s"] == pytest.approx(0.5)
    assert sim.step() is True and sim.steps == 50  # an ended run stays ended
    # What the run ended with stays readable.
    assert sim.summary() == summary and sim.time == pytest.approx(0.5)
    assert len(sim.state()["x"]) == summary["vehicles"]


def test_the_state_is_arrays_by_field_and_matches_the_log(tmp_path):
    log = tmp_path / "state.mcap"
    sim = laneplay.Simulation(log=log, duration=2.0)
    sim.step(123)
    state = sim.state()
    fields = {"index", "id", "plugin", "x", "y", "heading", "speed", "lateral_speed", "accel",
              "lane", "target_lane", "q", "icol", "peak_icol"}
    assert set(state) == fields
    n = len(state["x"])
    assert n == 9 and all(len(v) == n for v in state.values())
    assert state["x"].dtype == np.float64 and state["lane"].dtype == np.uint32
    assert list(state["id"][:2]) == ["v1", "v2"]
    assert "org.laneplay.idm" in set(state["plugin"])
    at_123 = {k: v.copy() for k, v in state.items()}
    sim.close()

    # The log's /laneplay/vehicles message of step 123 holds the same numbers, bit for bit.
    with open(log, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        logged = [m for _, _, _, m in reader.iter_decoded_messages(topics=["/laneplay/vehicles"]) if m.step == 123]
    assert len(logged) == 1
    by_id = {v.id: v for v in logged[0].vehicles}
    for i, vid in enumerate(at_123["id"]):
        v = by_id[str(vid)]
        assert (v.x, v.y, v.heading, v.speed) == (at_123["x"][i], at_123["y"][i], at_123["heading"][i], at_123["speed"][i])
        assert (v.lane, v.q, v.plugin) == (at_123["lane"][i], at_123["q"][i], at_123["plugin"][i])


def test_the_summary_matches_the_command_lines(laneplay_bin, root, tmp_path):
    scenario = root / "scenarios" / "mixed-traffic.toml"
    cli = cli_run(laneplay_bin, tmp_path, str(scenario), "--duration", "8", "--no-log")
    sim = laneplay.Simulation(str(scenario), duration=8.0)
    so_far = sim.summary()
    assert so_far["steps"] == 0
    summary = sim.run()
    assert without_varying(summary) == without_varying(cli)
    assert summary["log"] is None


def test_a_scenario_as_toml_text():
    text = laneplay.DEMO_SCENARIO.replace("duration = 20.0", "duration = 1.0")
    assert text != laneplay.DEMO_SCENARIO
    assert laneplay.Simulation(text).run()["steps"] == 100


def test_a_bad_scenario_is_a_scenario_error_with_its_place(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\nduration = 5.0\n[road]\nlanes = 3\nlength = 1000.0\n\n[[vehicle]]\nid = "a"\nlane = 7\nx = 10.0\nspeed = 30.0\nplugin = "idm"\n')
    with pytest.raises(laneplay.ScenarioError) as e:
        laneplay.Simulation(bad)
    assert "bad.toml:9:" in str(e.value) and "lane 7" in str(e.value)
    assert isinstance(e.value, laneplay.LaneplayError)
    with pytest.raises(laneplay.ScenarioError, match=r"^<scenario>:\d+:\d+: "):
        laneplay.Simulation('name = \n"unterminated\n')
    with pytest.raises(laneplay.ScenarioError, match="no-such.toml"):
        laneplay.Simulation(tmp_path / "no-such.toml")
    missing_plugin = bad.read_text().replace("lane = 7", "lane = 1").replace('"idm"', '"no-such-plugin"')
    with pytest.raises(laneplay.ScenarioError, match="plugin `no-such-plugin` not found"):
        laneplay.Simulation(missing_plugin)
    with pytest.raises(TypeError):
        laneplay.Simulation(42)


def test_a_log_that_cannot_be_written_is_a_run_error(tmp_path):
    (tmp_path / "file").write_text("not a folder")
    with pytest.raises(laneplay.RunError) as e:
        laneplay.Simulation(log=tmp_path / "file" / "run.mcap")
    assert "run.mcap" in str(e.value)
    assert e.value.summary["outcome"] == "failed"


def test_sweep_gives_the_per_run_table_of_the_command_line(laneplay_bin, root, tmp_path):
    sweep_file = root / "scenarios" / "paper" / "montecarlo.toml"
    subprocess.run([str(laneplay_bin), "sweep", str(sweep_file), "--runs", "3", "--jobs", "2",
                    "--out", str(tmp_path / "cli")], check=True, capture_output=True)
    table = laneplay.sweep(sweep_file, runs=3, jobs=2)
    assert isinstance(table, pd.DataFrame) and len(table) == 9
    pd.testing.assert_frame_equal(table, pd.read_csv(tmp_path / "cli" / "runs.csv"))
    kept = laneplay.sweep(sweep_file, runs=1, jobs=1, out=tmp_path / "kept")
    assert len(kept) == 3 and (tmp_path / "kept" / "summary.json").is_file()
    with pytest.raises(laneplay.SweepError, match="--runs 0"):
        laneplay.sweep(sweep_file, runs=0)


def test_ctrl_c_ends_the_run_as_interrupted_with_its_log_finished(tmp_path):
    import os

    import signal

    log = tmp_path / "interrupted.mcap"
    sim = laneplay.Simulation(laneplay._laneplay.GYM_SCENARIO, duration=3600.0, log=log)
    # Python's own handler, as an interactive Python has it: the test must not depend on how
    # pytest was started (a background job inherits SIGINT ignored) or on what an earlier test's
    # library (Ray's core worker) left installed at the C level.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        # From another process, as a terminal's Ctrl-C comes: a Python thread could not run
        # while the run holds the interpreter.
        killer = subprocess.Popen(["sh", "-c", f"sleep 0.5; kill -INT {os.getpid()}"])
        with pytest.raises(KeyboardInterrupt):
            sim.run()
        killer.wait()
    finally:
        signal.signal(signal.SIGINT, previous)
    summary = sim.summary()
    assert summary["outcome"] == "interrupted" and 0 < summary["simulated_s"] < 3600
    assert log.is_file() and not (tmp_path / "interrupted.mcap.partial").exists()
    with open(log, "rb") as f:
        outcome = [m for m in make_reader(f).iter_metadata() if m.name == "laneplay.outcome"]
    assert outcome and outcome[0].metadata["outcome"] == "interrupted"


def test_a_plugin_failing_mid_run_is_a_run_error_naming_plugin_vehicle_and_step(root, tmp_path):
    plugin = tmp_path / "libbad_plugin.so"
    subprocess.run(["cc", "-std=c99", "-O2", "-fPIC", "-shared", "-fvisibility=hidden",
                    "-I", str(root / "plugins" / "abi" / "include"),
                    str(root / "tests" / "fixtures" / "bad_plugin.c"), "-lm", "-o", str(plugin)], check=True)
    scenario = tmp_path / "bad.toml"
    scenario.write_text(f'name = "bad"\nduration = 5.0\n[road]\nlanes = 3\nlength = 1000.0\n\n[[vehicle]]\nid = "b1"\nlane = 2\nx = 10.0\nspeed = 30.0\nplugin = "{plugin}"\nconfig = {{ fault = "error", at = 1.0 }}\n')
    log = tmp_path / "bad.mcap"
    sim = laneplay.Simulation(scenario, log=log)
    with pytest.raises(laneplay.RunError) as e:
        sim.run()
    message = str(e.value)
    assert "failed at step 100" in message and "b1" in message
    assert e.value.summary["outcome"] == "failed" and e.value.summary["steps"] == 100
    assert sim.finished and log.is_file()  # the log of the run until then, finished


def test_a_simulation_dropped_unended_still_finishes_its_log(tmp_path):
    import gc

    log = tmp_path / "dropped.mcap"
    sim = laneplay.Simulation(log=log)
    sim.step(50)
    del sim
    gc.collect()
    assert log.is_file() and not (tmp_path / "dropped.mcap.partial").exists()
    with open(log, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        steps = [m.step for _, _, _, m in reader.iter_decoded_messages(topics=["/laneplay/vehicles"])]
    assert steps == list(range(51))

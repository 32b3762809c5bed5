"""train_bc.py end to end on a small export: laneplay's own runs in, a model out that the ONNX
plugin loads, drives with and whose choices equal the trained graph's on the same features.

Needs the laneplay just built (LANEPLAY_BIN, set by scripts/test-python.sh) and the plugins
beside it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest
from mcap.reader import make_reader
from onnx.reference import ReferenceEvaluator

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))
import train_bc  # noqa: E402

#: Epochs for the tests: enough for a model that changes lanes at all, small enough for CI.
EPOCHS = 8


def laneplay(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    binary = os.environ.get("LANEPLAY_BIN", str(REPO / "target" / "debug" / "laneplay"))
    return subprocess.run([binary, *args], cwd=cwd, capture_output=True, text=True, check=False)


def ok(result: subprocess.CompletedProcess) -> subprocess.CompletedProcess:
    assert result.returncode == 0, f"{result.args}\n{result.stdout}\n{result.stderr}"
    return result


@pytest.fixture(scope="module")
def export(tmp_path_factory) -> Path:
    """A small export of the teacher's road: 8 runs of training/teacher-sweep.toml."""
    work = tmp_path_factory.mktemp("teacher")
    ok(laneplay("sweep", str(HERE / "teacher-sweep.toml"), "--runs", "8", "--keep-logs", "--out", str(work / "sweep"), cwd=work))
    ok(laneplay("export", str(work / "sweep"), "--out", str(work / "teacher.parquet"), cwd=work))
    return work / "teacher.parquet"


def train(export: Path, out: Path, *extra: str) -> int:
    """train_bc.py with the tests' small budget."""
    return train_bc.main([str(export), "--out-dir", str(out), "--max-iter", str(EPOCHS), "--hidden", "32,32", *extra])


@pytest.fixture(scope="module")
def trained(export, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("model")
    assert train(export, out) == 0
    return out


def test_the_export_holds_teacher_decisions_of_every_kind(export):
    table = pq.read_table(export)
    assert set(table.column("plugin").to_pylist()) == {"org.laneplay.stackelberg"}
    actions = set(table.column("lane_action").to_pylist())
    assert actions == {-1, 0, 1}, actions
    assert table.num_rows > 1000


def test_the_model_carries_its_contract(trained):
    model = onnx.load(trained / "bc.onnx")
    meta = {p.key: p.value for p in model.metadata_props}
    assert meta["laneplay.features"] == "laneplay.features.v1"
    assert meta["laneplay.long_output"] == "accel"
    assert json.loads(meta["laneplay.training"])["seed"] == 7
    assert [o.name for o in model.graph.output] == ["probabilities", "variable"]
    assert [i.name for i in model.graph.input] == ["features"]
    # Only standard operators remain: skl2onnx's label (ai.onnx.ml) is cut out.
    assert {n.domain for n in model.graph.node} <= {""}
    report = json.loads((trained / "bc.report.json").read_text())
    assert report["onnx_vs_sklearn_max_abs"] <= 1e-5
    held = report["held_out"]
    assert 0.0 <= held["lane_accuracy"] <= 1.0 and held["accel_rmse_mps2"] > 0.0


def test_training_is_deterministic_for_a_seed(export, trained, tmp_path):
    again = tmp_path / "again"
    assert train(export, again) == 0
    assert (again / "bc.onnx").read_bytes() == (trained / "bc.onnx").read_bytes()
    other = tmp_path / "other"
    assert train(export, other, "--seed", "8") == 0
    assert (other / "bc.onnx").read_bytes() != (trained / "bc.onnx").read_bytes()


def policy_trace(log: Path) -> dict[tuple[int, str], list[float]]:
    """(step, vehicle) -> [p_keep, p_left, p_right] from the plugin's /policy trace."""
    probabilities = {}
    with open(log, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(topics=["/policy"]):
            tick = json.loads(message.data)
            for v in tick["vehicles"]:
                probabilities[(tick["step"], v["vehicle"])] = [v["p_keep"], v["p_left"], v["p_right"]]
    return probabilities


def test_the_plugin_drives_with_it_and_chooses_as_the_graph_does(trained, tmp_path):
    scenario = (REPO / "scenarios" / "learned-vs-teacher.toml").read_text()
    scenario = scenario.replace('model = "bc"', f"model = {json.dumps(str(trained / 'bc.onnx'))}")
    scenario = scenario.replace("duration = 120.0", "duration = 30.0")
    (tmp_path / "s.toml").write_text(scenario)
    ok(laneplay("run", "s.toml", "-o", "s.mcap", cwd=tmp_path))
    replay = ok(laneplay("replay", "s.mcap", cwd=tmp_path))
    assert "the logs agree" in replay.stdout

    trace = policy_trace(tmp_path / "s.mcap")
    assert trace, "the learned vehicles logged no /policy trace"
    ok(laneplay("export", "s.mcap", "--out", "s.parquet", cwd=tmp_path))
    table = pq.read_table(tmp_path / "s.parquet")
    learned = table.filter(pc.equal(table.column("plugin"), "org.laneplay.onnx"))
    assert learned.num_rows == len(trace)
    columns = train_bc.feature_columns(learned.column_names)
    x = np.stack([learned.column(c).to_numpy() for c in columns], axis=1).astype(np.float32)
    p_graph, _ = ReferenceEvaluator(onnx.load(trained / "bc.onnx")).run(None, {"features": x})
    keys = zip(learned.column("step").to_pylist(), learned.column("vehicle").to_pylist())
    p_plugin = np.array([trace[k] for k in keys], dtype=np.float64)
    assert np.max(np.abs(p_plugin - p_graph)) <= 1e-5


def test_data_that_is_not_an_export_is_refused(tmp_path, capsys):
    bad = tmp_path / "bad.parquet"
    pq.write_table(pa.table({"x": [1.0, 2.0]}), bad)
    assert train_bc.main([str(bad), "--out-dir", str(tmp_path / "out")]) == 1
    assert "give a file `laneplay export` wrote" in capsys.readouterr().err
    # An export of another encoding version is refused by name.
    other = tmp_path / "other.parquet"
    pq.write_table(pa.table({"x": [1.0]}).replace_schema_metadata({"laneplay.features": "laneplay.features.v0"}), other)
    assert train_bc.main([str(other), "--out-dir", str(tmp_path / "out")]) == 1
    assert "laneplay.features.v0" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()

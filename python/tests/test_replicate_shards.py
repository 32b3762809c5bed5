"""scripts/replicate-shards.py, which writes the shards of a sweep too big to simulate here
(docs/performance.md, "Scale on paper"): replicated to the real sweep's own size it writes the
real shards byte for byte, and replicated larger it writes shards that `laneplay merge` checks
and merges as real ones (every line relabelled with the seed its (case, run) gets)."""

import json
import subprocess
import sys


def run(args, **kw):
    return subprocess.run([str(a) for a in args], check=True, capture_output=True, text=True, **kw)


def test_replicas_are_real_shards(laneplay_bin, root, tmp_path):
    sweep = root / "scenarios/paper/montecarlo.toml"
    for k in (1, 2):
        run([laneplay_bin, "sweep", sweep, "--runs", "3", "--shard", f"{k}/2", "--out", tmp_path / f"s{k}"])
    script = root / "scripts/replicate-shards.py"
    real = [tmp_path / "s1", tmp_path / "s2"]

    run([sys.executable, script, *real, "--runs-per-case", "3", "--shards", "2", "--out", tmp_path / "same"])
    for k in (1, 2):
        assert (tmp_path / "same" / str(k) / "runs.jsonl").read_bytes() == (real[k - 1] / "runs.jsonl").read_bytes()
        assert json.loads((tmp_path / "same" / str(k) / "shard.json").read_text()) == json.loads(
            (real[k - 1] / "shard.json").read_text()
        )

    run([sys.executable, script, *real, "--runs-per-case", "10", "--shards", "3", "--out", tmp_path / "big"])
    out = run([laneplay_bin, "merge", *(tmp_path / "big" / str(k) for k in (1, 2, 3)), "--out", tmp_path / "m"])
    assert "wrote 30 runs" in out.stdout + out.stderr
    lines = [json.loads(l) for l in (tmp_path / "m" / "runs.jsonl").read_text().splitlines()]
    assert [(l["case"], l["run"]) for l in lines][:11] == [(lines[0]["case"], r) for r in range(10)] + [
        (lines[10]["case"], 0)
    ]
    assert len({l["seed"] for l in lines}) == 30
    assert all(l["summary"]["seed"] == l["seed"] for l in lines)

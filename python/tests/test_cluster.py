"""`laneplay sweep --shards N --emit k8s` against the Kubernetes API schema, offline, with
kubernetes-validate (which bundles the schemas): the Indexed Job of the shards and the merge Job
are valid batch/v1 Jobs, strictly (an unknown field is an error). It was not run on a cluster
here (docs/experiments.md says so); the Slurm path is run end to end by tests/slurm.rs."""

import copy
import subprocess

import kubernetes_validate
import pytest
import yaml

# The oldest Kubernetes with Indexed Jobs' backoffLimitPerIndex generally available.
K8S = "1.33.0"


def emitted(laneplay_bin, root, tmp_path, shards=4):
    out = tmp_path / "sweep"
    subprocess.run(
        [str(laneplay_bin), "sweep", str(root / "scenarios/paper/montecarlo.toml"), "--runs", "4",
         "--shards", str(shards), "--emit", "k8s", "--out", str(out)],
        check=True, capture_output=True,
    )
    with open(out / "k8s" / "jobs.yaml") as f:
        return list(yaml.safe_load_all(f)), out


def test_the_emitted_jobs_are_valid_kubernetes_jobs(laneplay_bin, root, tmp_path):
    docs, out = emitted(laneplay_bin, root, tmp_path, shards=4)
    assert [d["kind"] for d in docs] == ["Job", "Job"]
    for doc in docs:
        kubernetes_validate.validate(doc, K8S, strict=True)
    shards, merge = docs
    assert shards["spec"]["completionMode"] == "Indexed"
    assert shards["spec"]["completions"] == 4
    command = shards["spec"]["template"]["spec"]["containers"][0]["command"]
    assert command[:2] == ["sh", "-c"]
    assert "--shard $((JOB_COMPLETION_INDEX + 1))/4" in command[2]
    assert f"'{out}/shards'/$((JOB_COMPLETION_INDEX + 1))" in command[2]
    merged = merge["spec"]["template"]["spec"]["containers"][0]["command"][2]
    assert all(f"'{out}/shards/{k}'" in merged for k in range(1, 5))


def test_the_validator_does_refuse_a_wrong_job(laneplay_bin, root, tmp_path):
    docs, _ = emitted(laneplay_bin, root, tmp_path)
    bad = copy.deepcopy(docs[0])
    bad["spec"]["complettions"] = bad["spec"].pop("completions")
    with pytest.raises(kubernetes_validate.ValidationError):
        kubernetes_validate.validate(bad, K8S, strict=True)
    bad = copy.deepcopy(docs[0])
    bad["spec"]["completions"] = "four"
    with pytest.raises(kubernetes_validate.ValidationError):
        kubernetes_validate.validate(bad, K8S, strict=True)

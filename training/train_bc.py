#!/usr/bin/env python3
"""Behaviour cloning of the Stackelberg driver: laneplay's logged decisions in, one ONNX model out.

The data is what `laneplay export` writes (one row per decision, the features of
`laneplay.features.v1`, docs/features.md); the model is what `plugin = "onnx"` runs
(docs/plugins.md, "The ONNX plugin"). Two small scikit-learn MLPs are trained:

- lane: an MLPClassifier over keep / left / right (classes 0, 1, 2), on the decisions taken
  while no lane change was under way (during a change the plugin carries on to the target lane
  whatever the model says, so those rows teach nothing about the choice);
- long: an MLPRegressor of the acceleration that followed each decision (`next_accel`), on
  every row. The teacher asks for its desired speed and the engine's speed controller makes the
  acceleration, so the clone has to learn the car-following too.

q is an input (feature 4), so one model clones the three dispositions. Runs are split, not
rows: the held-out runs (the last `--held-out` share of the logs, by name) are never seen in
training, and the agreement figures are measured on them.

Both are exported with skl2onnx and put into one ONNX graph with one input `features`
[N, 34] and the outputs `probabilities` [N, 3] and `variable` [N, 1], the metadata
`laneplay.features = laneplay.features.v1` and `laneplay.long_output = accel`. Before the file
is written, the graph is run with onnx's reference evaluator and must equal scikit-learn's
outputs within 1e-5; a fixture batch (`NAME.check.json`: held-out rows and scikit-learn's
outputs on them) is written beside it for the Rust test that checks the plugin the same way.

Why scikit-learn and not PyTorch: the model is small, scikit-learn is deterministic for a seed on
one CPU thread, and skl2onnx exports it with no tracing step; PyTorch's Linux wheels from PyPI
pull several GB of CUDA libraries, too much for CI to download.

    python training/train_bc.py target/training/teacher.parquet --out-dir plugins/onnx/models
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

# One BLAS thread: the same seed and data must give the same weights (and the same bytes).
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import warnings  # noqa: E402

import numpy as np  # noqa: E402
import onnx  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402
import sklearn  # noqa: E402
import skl2onnx  # noqa: E402
from onnx import helper  # noqa: E402
from onnx.reference import ReferenceEvaluator  # noqa: E402
from skl2onnx import to_onnx  # noqa: E402
from skl2onnx.common.data_types import FloatTensorType  # noqa: E402
from sklearn.exceptions import ConvergenceWarning  # noqa: E402
from sklearn.neural_network import MLPClassifier, MLPRegressor  # noqa: E402


FEATURES_VERSION = "laneplay.features.v1"
WIDTH = 34
#: The feature columns of `laneplay export`, in the encoding's order.
CHANGING = 8  # index of `changing` in laneplay.features.v1
LANE_CLASSES = ("keep", "left", "right")
#: How many held-out rows the check fixture carries.
CHECK_ROWS = 32
TOLERANCE = 1e-5


class DataError(Exception):
    """The data cannot be trained on; the message says why and what to do."""


def feature_columns(names: list[str]) -> list[str]:
    columns = sorted(n for n in names if len(n) > 3 and n[0] == "f" and n[1:3].isdigit() and n[3] == "_")
    if len(columns) != WIDTH or [int(c[1:3]) for c in columns] != list(range(WIDTH)):
        raise DataError(
            f"expected the {WIDTH} feature columns f00_.. f33_ of {FEATURES_VERSION}, found "
            f"{len(columns)}; is this a `laneplay export` file?"
        )
    return columns


def load(paths: list[Path], plugin: str) -> dict[str, np.ndarray]:
    """The export's rows of one plugin, as arrays (features float32, labels, accel, run)."""
    tables = []
    for path in paths:
        try:
            meta = pq.ParquetFile(path).metadata.metadata or {}
            table = pq.read_table(path)
        except (OSError, ValueError) as e:
            raise DataError(f"{path}: cannot read it as parquet: {e}") from e
        # `laneplay export` names its encoding in the file's key-value metadata.
        version = meta.get(b"laneplay.features")
        if version is None:
            raise DataError(f"{path}: no `laneplay.features` in its metadata; give a file `laneplay export` wrote")
        if version.decode() != FEATURES_VERSION:
            raise DataError(f"{path}: its features are {version.decode()}, this script trains {FEATURES_VERSION}")
        tables.append((path, table))
    xs, actions, accels, runs = [], [], [], []
    for path, table in tables:
        columns = feature_columns(table.column_names)
        for needed in ("plugin", "lane_action", "next_accel", "log"):
            if needed not in table.column_names:
                raise DataError(f"{path}: no column `{needed}`; is this a `laneplay export` file?")
        mask = np.array([p == plugin for p in table.column("plugin").to_pylist()])
        x = np.stack([table.column(c).to_numpy(zero_copy_only=False) for c in columns], axis=1)
        xs.append(x[mask].astype(np.float32))
        actions.append(np.asarray(table.column("lane_action").to_numpy(zero_copy_only=False))[mask])
        accel = table.column("next_accel").to_pylist()
        accels.append(np.array([np.nan if a is None else a for a in accel], dtype=np.float64)[mask])
        runs.append(np.array([f"{path.name}:{r}" for r in table.column("log").to_pylist()])[mask])
    data = {
        "x": np.concatenate(xs),
        "action": np.concatenate(actions).astype(np.int64),
        "accel": np.concatenate(accels),
        "run": np.concatenate(runs),
    }
    if len(data["x"]) == 0:
        raise DataError(f"no rows of plugin `{plugin}` in {', '.join(map(str, paths))}")
    return data


def lane_class(action: np.ndarray) -> np.ndarray:
    """Export's lane_action (-1 left, 0 keep, +1 right) as the plugin's classes (0 keep, 1 left, 2 right)."""
    return np.select([action == 0, action < 0], [0, 1], 2)


def split(runs: np.ndarray, held_out: float) -> np.ndarray:
    """True for rows of the held-out runs: the last share of the run names, sorted."""
    names = sorted(set(runs.tolist()))
    count = max(1, round(len(names) * held_out)) if len(names) > 1 else 0
    test = set(names[len(names) - count :])
    return np.array([r in test for r in runs])


def merge(lane: onnx.ModelProto, long: onnx.ModelProto, metadata: dict[str, str]) -> onnx.ModelProto:
    """One graph computing both models from the one input: every name of each but the input is
    prefixed, the outputs are `probabilities` and `variable`, and the nodes no output needs
    (skl2onnx's `label`) are left out."""
    graphs = []
    for prefix, model, output in (("lane_", lane, "probabilities"), ("long_", long, "variable")):
        g = onnx.compose.add_prefix(model, prefix, rename_inputs=False, rename_outputs=True).graph
        graphs.append((prefix, g, prefix + output, output))
    nodes, initializers, outputs = [], [], []
    for prefix, g, produced, name in graphs:
        needed = {produced}
        kept = []
        for node in reversed(list(g.node)):
            if any(o in needed for o in node.output):
                kept.append(node)
                needed.update(node.input)
        for node in reversed(kept):
            node.output[:] = [name if o == produced else o for o in node.output]
            nodes.append(node)
        initializers += [i for i in g.initializer if i.name in needed]
        out = next(o for o in g.output if o.name == produced)
        out.name = name
        outputs.append(out)
    graph = helper.make_graph(nodes, "laneplay_bc", [lane.graph.input[0]], outputs, initializers)
    opsets = {}
    for model in (lane, long):
        for op in model.opset_import:
            opsets[op.domain] = max(opsets.get(op.domain, 0), op.version)
    used = {n.domain for n in nodes}
    merged = helper.make_model(
        graph,
        opset_imports=[helper.make_opsetid(d, v) for d, v in sorted(opsets.items()) if d in used or d == ""],
        producer_name="laneplay training/train_bc.py",
        doc_string="Behaviour clone of laneplay's Stackelberg driver (training/README.md)",
    )
    merged.ir_version = min(lane.ir_version, long.ir_version)
    helper.set_model_props(merged, metadata)
    onnx.checker.check_model(merged, full_check=True)
    return merged


def agreement(clf, reg, x_lane, classes, x_long, accel) -> dict:
    """How often the clone does what the teacher did, on rows it never saw."""
    predicted = clf.predict(x_lane)
    confusion = [[int(np.sum((classes == t) & (predicted == p))) for p in range(3)] for t in range(3)]
    per_class = {}
    for c, name in enumerate(LANE_CLASSES):
        truth, said = classes == c, predicted == c
        per_class[name] = {
            "rows": int(truth.sum()),
            "recall": float((truth & said).sum() / truth.sum()) if truth.any() else None,
            "precision": float((truth & said).sum() / said.sum()) if said.any() else None,
        }
    finite = np.isfinite(accel)
    error = reg.predict(x_long[finite]) - accel[finite]
    spread = accel[finite] - accel[finite].mean()
    return {
        "lane_rows": int(len(classes)),
        "lane_accuracy": float(np.mean(predicted == classes)),
        "lane_accuracy_always_keep": float(np.mean(classes == 0)),
        "lane_confusion_rows_truth_cols_predicted": confusion,
        "lane_per_class": per_class,
        "accel_rows": int(finite.sum()),
        "accel_mae_mps2": float(np.mean(np.abs(error))),
        "accel_rmse_mps2": float(np.sqrt(np.mean(error**2))),
        "accel_rmse_predicting_mean_mps2": float(np.sqrt(np.mean(spread**2))),
        "accel_r2": float(1.0 - np.sum(error**2) / np.sum(spread**2)),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("data", nargs="+", type=Path, help="parquet files from `laneplay export`")
    parser.add_argument("--out-dir", type=Path, required=True, help="where NAME.onnx, NAME.check.json and NAME.report.json go")
    parser.add_argument("--name", default="bc", help="the model's name (default bc: `model = \"bc\"`)")
    parser.add_argument("--plugin", default="org.laneplay.stackelberg", help="the teacher's plugin id in the export")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--hidden", default="64,64", help="hidden layer sizes, comma-separated")
    parser.add_argument("--max-iter", type=int, default=60, help="training epochs of each MLP")
    parser.add_argument("--held-out", type=float, default=0.2, help="share of the runs kept for the agreement figures")
    args = parser.parse_args(argv)
    try:
        hidden = tuple(int(h) for h in args.hidden.split(","))
        if not hidden or min(hidden) < 1:
            raise ValueError
    except ValueError:
        parser.error(f"--hidden {args.hidden!r}: give positive layer sizes such as 64,64")
    if not 0.0 <= args.held_out < 1.0:
        parser.error(f"--held-out {args.held_out}: give a share in [0, 1)")

    try:
        data = load(args.data, args.plugin)
    except DataError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    test = split(data["run"], args.held_out)
    classes = lane_class(data["action"])
    choosing = data["x"][:, CHANGING] == 0
    lane_train = choosing & ~test
    long_train = np.isfinite(data["accel"]) & ~test
    present = sorted(set(classes[lane_train].tolist()))
    if present != [0, 1, 2]:
        print(
            f"error: the training rows hold lane classes {present}, not all of keep, left and right "
            f"(0, 1, 2); export more runs (a lane change to each side is needed)",
            file=sys.stderr,
        )
        return 1

    common = dict(hidden_layer_sizes=hidden, activation="relu", solver="adam", random_state=args.seed,
                  max_iter=args.max_iter, batch_size=256, learning_rate_init=1e-3, tol=0.0, n_iter_no_change=args.max_iter)
    with warnings.catch_warnings():
        # A fixed number of epochs (tol = 0) always "has not converged": the fixed budget is
        # what makes the result depend on the seed and the data alone.
        warnings.simplefilter("ignore", ConvergenceWarning)
        clf = MLPClassifier(**common).fit(data["x"][lane_train], classes[lane_train])
        reg = MLPRegressor(**common).fit(data["x"][long_train], data["accel"][long_train])

    schema = [("features", FloatTensorType([None, WIDTH]))]
    lane = to_onnx(clf, initial_types=schema, options={id(clf): {"zipmap": False}}, target_opset=15)
    long = to_onnx(reg, initial_types=schema, target_opset=15)
    rows = {"lane": int(lane_train.sum()), "long": int(long_train.sum())}
    metadata = {
        "laneplay.features": FEATURES_VERSION,
        "laneplay.long_output": "accel",
        "laneplay.training": json.dumps(
            {"script": "training/train_bc.py", "teacher": args.plugin, "seed": args.seed, "hidden": list(hidden),
             "max_iter": args.max_iter, "rows": rows, "scikit-learn": sklearn.__version__, "skl2onnx": skl2onnx.__version__},
            sort_keys=True,
        ),
    }
    model = merge(lane, long, metadata)

    held = np.flatnonzero(test & choosing)
    check_rows = held[:: max(1, len(held) // CHECK_ROWS)][:CHECK_ROWS] if len(held) else np.flatnonzero(lane_train)[:CHECK_ROWS]
    x_check = data["x"][check_rows]
    p_sklearn = clf.predict_proba(x_check).astype(np.float32)
    a_sklearn = reg.predict(x_check).astype(np.float32)
    p_onnx, a_onnx = ReferenceEvaluator(model).run(None, {"features": x_check})
    worst = max(float(np.max(np.abs(p_onnx - p_sklearn))), float(np.max(np.abs(a_onnx.ravel() - a_sklearn))))
    if worst > TOLERANCE:
        print(f"error: the ONNX graph differs from scikit-learn by {worst:.3g} (> {TOLERANCE}) on the check batch", file=sys.stderr)
        return 1

    report = {
        "model": f"{args.name}.onnx",
        "data": [str(p) for p in args.data],
        "runs": {"train": len(set(data["run"][~test].tolist())), "held_out": len(set(data["run"][test].tolist()))},
        "training_rows": rows,
        "epochs": {"lane": int(clf.n_iter_), "long": int(reg.n_iter_)},
        "onnx_vs_sklearn_max_abs": worst,
        "held_out": agreement(clf, reg, data["x"][test & choosing], classes[test & choosing], data["x"][test], data["accel"][test])
        if test.any()
        else None,
    }
    args.out_dir.mkdir(parents=True, exist_ok=True)
    onnx.save(model, args.out_dir / f"{args.name}.onnx")
    check = {
        "model": f"{args.name}.onnx",
        "tolerance": TOLERANCE,
        "features": x_check.tolist(),
        "probabilities": p_sklearn.tolist(),
        "accel": a_sklearn.tolist(),
    }
    (args.out_dir / f"{args.name}.check.json").write_text(json.dumps(check) + "\n")
    (args.out_dir / f"{args.name}.report.json").write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

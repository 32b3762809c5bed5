#!/usr/bin/env bash
# Remake the bundled model plugins/onnx/models/bc.onnx (and its check batch and report) from
# scratch: the teacher's runs, their export, the training. One command, about a minute after
# the release build; the same machine and library versions give the same bytes.
#
#   training/make-bundled.sh            # needs python3; makes target/train-venv on first use
set -euo pipefail
cd "$(dirname "$0")/.."
venv="target/train-venv"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
fi
"$venv/bin/pip" install --quiet --disable-pip-version-check -r training/requirements.txt
cargo build --release
work="target/training"
rm -rf "$work/teacher" "$work/teacher.parquet"
mkdir -p "$work"
./target/release/laneplay sweep training/teacher-sweep.toml --keep-logs --out "$work/teacher"
./target/release/laneplay export "$work/teacher" --out "$work/teacher.parquet"
"$venv/bin/python" training/train_bc.py "$work/teacher.parquet" --out-dir plugins/onnx/models

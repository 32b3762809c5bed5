#!/usr/bin/env bash
# The Python tests (training/): a virtual environment of their own with the pinned requirements,
# made on first use in target/py-venv, then pytest against the laneplay just built
# (`cargo build --workspace`: target/debug/laneplay and its plugins). Part of the README's test
# command.
set -euo pipefail
cd "$(dirname "$0")/.."
venv="target/py-venv"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
fi
"$venv/bin/pip" install --quiet --disable-pip-version-check -r training/requirements-test.txt
export LANEPLAY_BIN="${LANEPLAY_BIN:-$PWD/target/debug/laneplay}"
exec "$venv/bin/python" -m pytest -q training "$@"

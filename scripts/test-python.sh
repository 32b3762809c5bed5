#!/usr/bin/env bash
# The Python tests: a virtual environment of their own with the pinned requirements, made on
# first use in target/py-venv; the Python package (python/) built from this checkout as the
# stand-alone wheel (scripts/build-wheel.sh: the plugins and the plugin host inside) and
# installed into it; then pytest, for the training scripts (training/) and the package
# (python/tests/, test_wheel.py installing the same wheel into a fresh environment of its own),
# against the laneplay just built (`cargo build --workspace`: target/debug/laneplay and its
# plugins). Part of scripts/test.sh, the README's test command.
#
#   scripts/test-python.sh [--setup-only] [PYTEST ARGS...]
#
# --setup-only makes (or updates) the environment and stops: scripts/test.sh does that first,
# since the Rust tests read logs with its official MCAP readers.
set -euo pipefail
cd "$(dirname "$0")/.."
venv="target/py-venv"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
fi
"$venv/bin/pip" install --quiet --disable-pip-version-check -r training/requirements-test.txt -r python/requirements-test.txt
if [ "${1:-}" = "--setup-only" ]; then
  exit 0
fi
# The dev profile, as `cargo build --workspace` built the engine: only the extension is compiled.
MATURIN="$PWD/$venv/bin/maturin" scripts/build-wheel.sh --profile dev --out target/wheels
wheel="$(ls target/wheels/laneplay-*.whl)"
"$venv/bin/pip" install --quiet --disable-pip-version-check --force-reinstall --no-deps "$wheel"
export LANEPLAY_WHEEL="$PWD/$wheel"
export LANEPLAY_BIN="${LANEPLAY_BIN:-$PWD/target/debug/laneplay}"
# Ray's tests in a process of their own: a Ray driver leaves threads and signal handlers behind
# in its process after ray.shutdown(), which the other tests (Ctrl-C ending a run) must not see.
# pytest's 5 is "no test selected", which a -k given here may mean for one of the two.
run() { "$venv/bin/python" -m pytest -q "$@" || { s=$?; [ "$s" -eq 5 ] || exit "$s"; }; }
run training python/tests --ignore=python/tests/test_ray.py "$@"
run python/tests/test_ray.py "$@"

#!/usr/bin/env bash
# The Python tests: a virtual environment of their own with the pinned requirements, made on
# first use in target/py-venv; the Python package (python/) built from this checkout with maturin
# and installed into it; then pytest, for the training scripts (training/) and the package
# (python/tests/), against the laneplay just built (`cargo build --workspace`: target/debug/laneplay
# and its plugins). Part of the README's test command.
set -euo pipefail
cd "$(dirname "$0")/.."
venv="target/py-venv"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
fi
"$venv/bin/pip" install --quiet --disable-pip-version-check -r training/requirements-test.txt -r python/requirements-test.txt
# The dev profile, as `cargo build --workspace` built the engine: only the extension is compiled.
rm -rf target/wheels
"$venv/bin/maturin" build --quiet --profile dev --manifest-path python/Cargo.toml -o target/wheels
"$venv/bin/pip" install --quiet --disable-pip-version-check --force-reinstall --no-deps target/wheels/laneplay-*.whl
export LANEPLAY_BIN="${LANEPLAY_BIN:-$PWD/target/debug/laneplay}"
# Ray's tests in a process of their own: a Ray driver leaves threads and signal handlers behind
# in its process after ray.shutdown(), which the other tests (Ctrl-C ending a run) must not see.
# pytest's 5 is "no test selected", which a -k given here may mean for one of the two.
run() { "$venv/bin/python" -m pytest -q "$@" || { s=$?; [ "$s" -eq 5 ] || exit "$s"; }; }
run training python/tests --ignore=python/tests/test_ray.py "$@"
run python/tests/test_ray.py "$@"

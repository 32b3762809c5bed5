#!/usr/bin/env bash
# Seed the cargo-fuzz corpus (fuzz/corpus/TARGET, not committed) from the bundled files: every
# scenario and sweep file, the golden logs. The shard target starts from nothing: libFuzzer
# finds the JSON shape from the sweep files' text.
set -euo pipefail
cd "$(dirname "$0")/.."
mkdir -p fuzz/corpus/scenario fuzz/corpus/sweep_file fuzz/corpus/log fuzz/corpus/shard
for f in scenarios/*.toml scenarios/paper/*.toml; do
  cp "$f" "fuzz/corpus/scenario/$(basename "$f")"
  cp "$f" "fuzz/corpus/sweep_file/$(basename "$f")"
done
cp tests/golden/*.mcap fuzz/corpus/log/
echo "seeded fuzz/corpus from scenarios/ and tests/golden/"

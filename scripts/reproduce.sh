#!/usr/bin/env bash
# Regenerate docs/reproduction.md: run the paper's bulk experiments (section IV.C-D) with the
# release build, then write the document from their outputs. About 15 minutes on 2 cores, most
# of it the conflict-resolution ablation (22 variants x 2000 runs).
#
#   bash scripts/reproduce.sh            # outputs in out/, the document in docs/
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --workspace
bin=./target/release/laneplay
$bin sweep scenarios/paper/montecarlo.toml --out out/montecarlo
$bin sweep scenarios/paper/traffic-density6.toml --out out/traffic6
$bin sweep scenarios/paper/traffic-density8.toml --out out/traffic8
$bin sweep scenarios/league.toml --out out/league
$bin sweep scenarios/paper/ablation.toml --out out/ablation
$bin report --montecarlo out/montecarlo --traffic6 out/traffic6 --traffic8 out/traffic8 \
  --ablation out/ablation -o docs/reproduction.md
echo "wrote docs/reproduction.md"

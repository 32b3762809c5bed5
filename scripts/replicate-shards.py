#!/usr/bin/env python3
"""Write the shard folders of a sweep far larger than can be simulated here, from a real one,
to measure `laneplay merge` at that size (docs/performance.md, "Scale on paper").

    scripts/replicate-shards.py SHARD_DIR... --runs-per-case R --shards N --out DIR

Reads the shard folders of a real sweep (`laneplay sweep FILE --shard K/N`), and writes DIR/1 ..
DIR/N: the same sweep with R runs per case. Run r of case c is the summary of a real run of
case c (run r modulo the runs there are) relabelled with its new run number and the seed the
sweep seed gives it (the summary's own `seed` too); every shard.json is the real one with the
new counts and both digests recomputed as `laneplay sweep` computes them, so `laneplay merge`
checks and merges the folders exactly as it would real shards. Only the merge is measured this
way: the runs' numbers repeat, so the merged tables say nothing about traffic.
"""

import argparse
import hashlib
import json
import pathlib
import sys

MASK = (1 << 64) - 1


def derive_seed(seed, stream):
    """engine/src/sim/seeds.rs, derive_seed (SplitMix64)."""
    z = (seed ^ (stream * 0x9E3779B97F4A7C15)) & MASK
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
    return z ^ (z >> 31)


def run_seed(sweep_seed, case, run):
    """cli/src/sweep/spec.rs, run_seed."""
    return derive_seed(derive_seed(sweep_seed, case + 1), run + 1)


def own_digest(shard):
    """cli/src/sweep/shard.rs, ShardFile::own_digest: sha256 of the compact JSON, fields in
    order, with `sha256` empty."""
    copy = dict(shard, sha256="")
    text = json.dumps(copy, separators=(",", ":"), ensure_ascii=False)
    return hashlib.sha256(text.encode()).hexdigest()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sources", nargs="+", type=pathlib.Path, help="shard folders of a real sweep")
    ap.add_argument("--runs-per-case", type=int, required=True)
    ap.add_argument("--shards", type=int, required=True)
    ap.add_argument("--out", type=pathlib.Path, required=True)
    a = ap.parse_args()
    if a.shards < 1 or a.runs_per_case < 1:
        sys.exit("--shards and --runs-per-case are at least 1")

    template = json.loads((a.sources[0] / "shard.json").read_text(encoding="utf-8"))
    meta = template["meta"]
    cases = meta["cases"]
    by_case = {c: [] for c in cases}
    for d in a.sources:
        # Lines end at "\n" alone, as laneplay writes them (splitlines would also split at
        # U+2028 and others, which JSON strings may hold unescaped).
        for line in (d / "runs.jsonl").read_text(encoding="utf-8").split("\n"):
            if not line:
                continue
            head = json.loads(line[: line.index(',"summary":')] + "}")
            by_case[head["case"]].append((head["run"], head["seed"], line))
    for c in cases:
        if not by_case[c]:
            sys.exit(f"{c}: no runs of this case in the sources")
        by_case[c].sort()

    n, per_case = a.shards, a.runs_per_case
    total = len(cases) * per_case
    outs, hashes, counts = [], [], []
    for k in range(1, n + 1):
        (a.out / str(k)).mkdir(parents=True, exist_ok=True)
        outs.append(open(a.out / str(k) / "runs.jsonl", "w", encoding="utf-8", newline="\n"))
        hashes.append(hashlib.sha256())
        counts.append(0)
    for ci, c in enumerate(cases):
        src = by_case[c]
        for run in range(per_case):
            old_run, old_seed, line = src[run % len(src)]
            seed = run_seed(meta["seed"], meta["seed_cases"][ci], run)
            prefix = json.dumps({"case": c, "run": old_run}, separators=(",", ":"), ensure_ascii=False)[:-1]
            new_prefix = json.dumps({"case": c, "run": run}, separators=(",", ":"), ensure_ascii=False)[:-1]
            assert line.startswith(prefix + ","), line[:80]
            rest = line[len(prefix):]
            # The run's seed and its summary's, nothing else.
            assert rest.count(f'"seed":{old_seed}') == 2, line[:80]
            text = new_prefix + rest.replace(f'"seed":{old_seed}', f'"seed":{seed}') + "\n"
            k = (ci * per_case + run) % n
            outs[k].write(text)
            hashes[k].update(text.encode())
            counts[k] += 1
    for k in range(n):
        outs[k].close()
        shard = dict(template)
        shard["meta"] = dict(meta, runs_per_case=per_case)
        shard.update(shard=k + 1, shards=n, total_runs=total, runs_in_shard=counts[k],
                     runs_sha256=hashes[k].hexdigest())
        shard["sha256"] = own_digest(shard)
        (a.out / str(k + 1) / "shard.json").write_text(
            json.dumps(shard, indent=2, ensure_ascii=False) + "\n", encoding="utf-8"
        )
    print(f"{a.out}: {n} shards of {total} runs ({len(cases)} cases x {per_case})")


if __name__ == "__main__":
    main()

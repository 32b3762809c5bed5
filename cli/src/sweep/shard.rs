//! `shard.json` and the checks `laneplay merge` makes of each shard folder before it joins the
//! runs: that the folder is what `laneplay sweep --shard K/N` wrote and nothing since. A shard
//! records the sha256 of its runs.jsonl bytes and of its own fields; every line's run must
//! belong to the shard, appear once and in (case, run) order, and carry the seed the sweep seed
//! gives its (case, run); the lines must be all of the shard's runs. Whatever is edited,
//! dropped, repeated or moved is refused with the folder, the file and line, and what differs.
//! These checks read only the two texts (runs.jsonl as a stream), so the fuzz harness calls
//! them directly ([`super::fuzz_merge`]). [`interleave`] then streams the checked shards' lines
//! into the merged runs.jsonl, which is never held in memory.

use std::collections::{BTreeMap, BTreeSet};
use std::io::{BufRead, Write};

use serde::{Deserialize, Serialize};
use serde_json::Value as Json;
use sha2::{Digest, Sha256};

use super::aggregate::{self, Run};
use super::spec::run_seed;
use super::spec::{SweepMeta, SweepSpec, hex};

pub(crate) const SHARD_FILE: &str = "shard.json";

/// The shard.json format. 1 (no `format` key): before the digests; such a shard is refused
/// with a request to re-run it, since nothing in it can be checked.
pub(crate) const FORMAT: u64 = 2;

const RERUN: &str =
    "re-run the shard with `laneplay sweep FILE --shard K/N`: a shard is only merged as the sweep wrote it";

/// `shard.json`: which sweep a shard output came from, which part of it it holds, and digests
/// of both.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct ShardFile {
    pub format: u64,
    pub sweep: String,
    /// The sweep file as `laneplay sweep` was given it: errors found after the runs point
    /// into it. Not compared between shards (machines name it differently).
    pub sweep_file: String,
    /// sha256 of the sweep file.
    pub sweep_sha256: String,
    /// sha256 of the sweep file and every case's scenario text: a changed scenario is a
    /// different sweep even when the sweep file is the same.
    pub inputs_sha256: String,
    pub engine_version: String,
    pub shard: u64,
    pub shards: u64,
    pub total_runs: u64,
    pub runs_in_shard: u64,
    /// sha256 of the shard's runs.jsonl, byte for byte.
    pub runs_sha256: String,
    pub meta: SweepMeta,
    /// sha256 of this file's fields with this one empty (compact JSON in field order): an
    /// edited count or setting is found even when the runs agree with it.
    pub sha256: String,
}

impl ShardFile {
    pub fn new(spec: &SweepSpec, shard: super::Shard, runs_jsonl: &[u8], runs: usize) -> ShardFile {
        let mut s = ShardFile {
            format: FORMAT,
            sweep: spec.meta.name.clone(),
            sweep_file: spec.file.clone(),
            sweep_sha256: spec.sha256.clone(),
            inputs_sha256: spec.inputs_sha256.clone(),
            engine_version: laneplay::VERSION.into(),
            shard: shard.k,
            shards: shard.n,
            total_runs: spec.cases.len() as u64 * spec.meta.runs_per_case,
            runs_in_shard: runs as u64,
            runs_sha256: hex(&Sha256::digest(runs_jsonl)),
            meta: spec.meta.clone(),
            sha256: String::new(),
        };
        s.sha256 = s.own_digest();
        s
    }

    fn own_digest(&self) -> String {
        let mut copy = self.clone();
        copy.sha256 = String::new();
        // Serializing plain strings, integers and lists cannot fail; an empty digest would
        // then simply not match.
        let bytes = serde_json::to_vec(&copy).unwrap_or_default();
        hex(&Sha256::digest(&bytes))
    }
}

/// The number of runs of shard `k` of `n` among `total`: the global indices i < total with
/// i % n == k - 1 (1 <= k <= n).
pub(crate) fn runs_of_shard(total: u64, k: u64, n: u64) -> u64 {
    if total >= k { (total - k) / n + 1 } else { 0 }
}

/// One shard folder, checked: its file and its runs with their global index, in the order of
/// its runs.jsonl (increasing). The lines themselves are not kept: [`interleave`] reads them
/// again, so a merge holds the parsed runs and never the text.
#[derive(Debug)]
pub(crate) struct Checked {
    pub dir: String,
    pub file: ShardFile,
    pub runs: Vec<(u64, Run)>,
    /// The bytes of runs.jsonl read.
    pub bytes: u64,
}

/// The next line of `reader` into `buf` (bytes as read, with its `\n`), hashed into `hash`:
/// false at the end.
fn next_line(reader: &mut impl BufRead, buf: &mut Vec<u8>, hash: &mut Sha256) -> std::io::Result<bool> {
    buf.clear();
    if reader.read_until(b'\n', buf)? == 0 {
        return Ok(false);
    }
    hash.update(&buf[..]);
    Ok(true)
}

/// A line as `str::lines` gives it: without its `\n` or `\r\n` (a last line without `\n`
/// keeps a `\r` it ends with).
fn line_text(buf: &[u8]) -> &[u8] {
    match buf.strip_suffix(b"\n") {
        Some(l) => l.strip_suffix(b"\r").unwrap_or(l),
        None => buf,
    }
}

/// Check a shard folder's two files, runs.jsonl read as a stream from `runs_jsonl`; `dir`
/// names the folder in messages.
pub(crate) fn check(dir: &str, shard_json: &str, mut runs_jsonl: impl BufRead) -> Result<Checked, String> {
    let at_file = format!("{dir}/{SHARD_FILE}");
    let edited = |what: String| format!("{at_file}: {what}\n  help: {RERUN}");
    let json: Json =
        serde_json::from_str(shard_json).map_err(|e| format!("{at_file}: not a shard file: {e}"))?;
    match json.get("format").map(Json::as_u64) {
        None => {
            return Err(format!(
                "{at_file}: written by an older laneplay, without the digests `merge` checks a shard against\n  help: {RERUN}"
            ));
        }
        Some(Some(FORMAT)) => {}
        Some(other) => {
            return Err(format!(
                "{at_file}: format {}, but this laneplay reads format {FORMAT}\n  help: {RERUN}",
                other.map_or("(not a number)".into(), |f| f.to_string())
            ));
        }
    }
    let file: ShardFile =
        serde_json::from_value(json).map_err(|e| format!("{at_file}: not a shard file: {e}"))?;
    let meta = &file.meta;
    if file.shards == 0 || file.shard == 0 || file.shard > file.shards {
        return Err(edited(format!(
            "shard {} of {} does not exist",
            file.shard, file.shards
        )));
    }
    if meta.runs_per_case == 0 || meta.cases.is_empty() {
        return Err(edited(format!(
            "{} cases of {} runs: a sweep has at least one of each",
            meta.cases.len(),
            meta.runs_per_case
        )));
    }
    if meta.cases.iter().collect::<BTreeSet<_>>().len() != meta.cases.len() {
        return Err(edited("two cases have one name".into()));
    }
    if meta.seed_cases.len() != meta.cases.len() || meta.seed_cases.iter().any(|&c| c >= meta.cases.len()) {
        return Err(edited("its cases' seeds do not match its cases".into()));
    }
    let total = (meta.cases.len() as u64).checked_mul(meta.runs_per_case);
    if total != Some(file.total_runs) {
        return Err(edited(format!(
            "total_runs = {}, but its {} cases of {} runs make {}",
            file.total_runs,
            meta.cases.len(),
            meta.runs_per_case,
            total.map_or("more than 2^64".into(), |t| t.to_string())
        )));
    }
    let (total, k, n) = (file.total_runs, file.shard, file.shards);
    let runs_file = format!("{dir}/runs.jsonl");

    let mut runs: Vec<(u64, Run)> = Vec::new();
    let mut seen: BTreeMap<(usize, u64), usize> = BTreeMap::new();
    let (mut buf, mut hash, mut bytes) = (Vec::new(), Sha256::new(), 0u64);
    let mut i = 0;
    while next_line(&mut runs_jsonl, &mut buf, &mut hash)
        .map_err(|e| format!("{runs_file}: cannot read it: {e}"))?
    {
        bytes += buf.len() as u64;
        i += 1;
        let at = format!("{runs_file}:{i}");
        let edited_line = |what: String| format!("{at}: {what}\n  help: {RERUN}");
        let text = std::str::from_utf8(line_text(&buf)).map_err(|e| {
            edited_line(format!(
                "not UTF-8 text (byte {} of the line)",
                e.valid_up_to() + 1
            ))
        })?;
        let r = aggregate::parse_line(meta, text, &at).map_err(|e| format!("{e}\n  help: {RERUN}"))?;
        let (case, run) = (meta.cases[r.case].as_str(), r.run);
        if run >= meta.runs_per_case {
            return Err(edited_line(format!(
                "run {run} of case `{case}` is beyond the sweep's {} runs per case",
                meta.runs_per_case
            )));
        }
        let global = r.case as u64 * meta.runs_per_case + run;
        if global % n != k - 1 {
            return Err(format!(
                "{at}: case `{case}` run {run} belongs to shard {} of {n}, but this folder is shard {k}\n  help: merge the folders as the sweep wrote them; {RERUN}",
                global % n + 1
            ));
        }
        let want = run_seed(meta.seed, meta.seed_cases[r.case], run);
        if r.seed != want {
            return Err(edited_line(format!(
                "case `{case}` run {run} has seed {}, but the sweep seed {} gives it {want}",
                r.seed, meta.seed
            )));
        }
        if r.summary_seed.as_ref().and_then(Json::as_u64) != Some(want) {
            return Err(edited_line(format!(
                "case `{case}` run {run}: its summary's seed is {}, not the run's {want}",
                r.summary_seed.as_ref().map_or("missing".into(), Json::to_string)
            )));
        }
        let mut keys: Vec<&String> = r.vary.keys().collect();
        keys.sort();
        let mut want_keys: Vec<&String> = meta.vary.iter().collect();
        want_keys.sort();
        if keys != want_keys {
            return Err(edited_line(format!(
                "case `{case}` run {run}: its vary keys are {keys:?}, the sweep's {want_keys:?}"
            )));
        }
        if let Some(first) = seen.insert((r.case, run), i) {
            return Err(format!(
                "{at}: case `{case}` run {run} is also on line {first}: a run is given once\n  help: {RERUN}"
            ));
        }
        if let Some((before, _)) = runs.last().filter(|(g, _)| *g > global) {
            let (c, r) = (
                (before / meta.runs_per_case) as usize,
                before % meta.runs_per_case,
            );
            return Err(edited_line(format!(
                "case `{case}` run {run} comes after case `{}` run {r}: a shard's runs are in (case, run) order",
                meta.cases[c]
            )));
        }
        runs.push((global, r));
    }

    let expected = runs_of_shard(total, k, n);
    if (runs.len() as u64) < expected {
        // Every line is one of the shard's runs, once: some are missing. The first few are
        // found among the shard's first runs, so the search is bounded by the lines there are.
        let mut missing = Vec::new();
        let mut global = k - 1;
        while global < total && missing.len() < 3 {
            let (case, run) = (
                (global / meta.runs_per_case) as usize,
                global % meta.runs_per_case,
            );
            if !seen.contains_key(&(case, run)) {
                missing.push(format!("case `{}` run {run}", meta.cases[case]));
            }
            global = match global.checked_add(n) {
                Some(g) => g,
                None => break,
            };
        }
        return Err(format!(
            "{runs_file}: holds {} of shard {k}'s {expected} runs; missing {}\n  help: {RERUN}",
            runs.len(),
            missing.join(", ")
        ));
    }
    if file.runs_in_shard != runs.len() as u64 {
        return Err(edited(format!(
            "runs_in_shard = {}, but {runs_file} holds {} runs (all of the shard's)",
            file.runs_in_shard,
            runs.len()
        )));
    }
    let runs_sha256 = hex(&hash.finalize());
    if runs_sha256 != file.runs_sha256 {
        return Err(format!(
            "{runs_file}: changed since the sweep wrote it: its sha256 is {runs_sha256}, {at_file} records {}\n  help: {RERUN}",
            file.runs_sha256
        ));
    }
    let own = file.own_digest();
    if own != file.sha256 {
        return Err(edited(format!(
            "changed since the sweep wrote it: the sha256 of its fields is {own}, its `sha256` says {}",
            file.sha256
        )));
    }
    Ok(Checked {
        dir: dir.to_owned(),
        file,
        runs,
        bytes,
    })
}

/// The shards of one sweep, checked and joined: their runs in (case, run) order, and for
/// [`interleave`] the place in the list given of each shard K (1-based, index K - 1).
pub(crate) struct Joined {
    pub file: ShardFile,
    pub runs: Vec<Run>,
    pub order: Vec<usize>,
    /// Each shard's runs.jsonl sha256, in the order given.
    pub digests: Vec<String>,
}

/// Check that `shards` are the parts of one sweep, given once each, and together all of it.
pub(crate) fn join(shards: Vec<Checked>) -> Result<Joined, String> {
    let Some(first) = shards.first() else {
        return Err("give the shard folders to merge".into());
    };
    let mut given: BTreeMap<u64, &str> = BTreeMap::new();
    for s in &shards {
        let (a, b) = (&first.file, &s.file);
        let differs = |what: &str, x: &str, y: &str| {
            format!(
                "{} and {} are shards of different sweeps: {what} {x} vs {y}\n  help: merge only the shards of one sweep file, run with the same --runs and the same binaries",
                first.dir, s.dir
            )
        };
        let checks = [
            ("sweep", &a.sweep, &b.sweep),
            ("sweep file sha256", &a.sweep_sha256, &b.sweep_sha256),
            (
                "sha256 of the sweep file and its scenarios",
                &a.inputs_sha256,
                &b.inputs_sha256,
            ),
            ("engine version", &a.engine_version, &b.engine_version),
        ];
        for (what, x, y) in checks {
            if x != y {
                return Err(differs(what, x, y));
            }
        }
        if a.shards != b.shards {
            return Err(differs(
                "shard count N",
                &a.shards.to_string(),
                &b.shards.to_string(),
            ));
        }
        if a.meta != b.meta {
            return Err(differs(
                "runs per case",
                &a.meta.runs_per_case.to_string(),
                &format!("{} (or another setting)", b.meta.runs_per_case),
            ));
        }
        if let Some(other) = given.insert(b.shard, &s.dir) {
            return Err(format!(
                "shard {} of {} is in both {other} and {}: give each shard once",
                b.shard, b.shards, s.dir
            ));
        }
    }
    let (total, n) = (first.file.total_runs, first.file.shards);
    let found: u64 = shards.iter().map(|s| s.runs.len() as u64).sum();
    if found < total {
        // Each shard given is whole (checked), so the runs missing are those of shards not
        // given: the first few of those, found without walking all N.
        let mut absent = Vec::new();
        let mut k = 1;
        // Shards past the total hold no runs, so the walk stops there.
        while k <= n.min(total) && absent.len() < 5 {
            if !given.contains_key(&k) && runs_of_shard(total, k, n) > 0 {
                absent.push(k);
            }
            k += 1;
        }
        let per_case = first.file.meta.runs_per_case;
        let mut globals: Vec<u64> = absent
            .iter()
            .flat_map(|&k| (0..5).map(move |j| (k - 1).saturating_add(n.saturating_mul(j))))
            .filter(|&g| g < total)
            .collect();
        globals.sort_unstable();
        let missing: Vec<String> = globals
            .iter()
            .take(5)
            .map(|g| {
                format!(
                    "case `{}` run {}",
                    first.file.meta.cases[(g / per_case) as usize],
                    g % per_case
                )
            })
            .collect();
        return Err(format!(
            "the shards cover {found} of the sweep's {total} runs; missing e.g. {}\n  help: add the output of shard(s) {}{} of {n}",
            missing.join(", "),
            absent.iter().map(u64::to_string).collect::<Vec<_>>().join(", "),
            if absent.len() == 5 { ", ..." } else { "" }
        ));
    }
    let file = first.file.clone();
    // Shard K at index K - 1; shards past the total hold no runs and may be absent.
    let mut order = vec![usize::MAX; n.min(total) as usize];
    for (i, s) in shards.iter().enumerate() {
        if let Some(slot) = order.get_mut((s.file.shard - 1) as usize) {
            *slot = i;
        }
    }
    let digests = shards.iter().map(|s| s.file.runs_sha256.clone()).collect();
    let mut runs: Vec<(u64, Run)> = shards.into_iter().flat_map(|s| s.runs).collect();
    runs.sort_unstable_by_key(|(g, _)| *g);
    Ok(Joined {
        file,
        runs: runs.into_iter().map(|(_, r)| r).collect(),
        order,
        digests,
    })
}

/// Write the runs.jsonl of the joined sweep to `out` from the shards' own runs.jsonl, read
/// again as streams (`sources` in the order the shards were given to [`join`]): run i of the
/// sweep is the next line of shard i mod N + 1, written as `str::lines` gives it plus `\n`, as
/// a sweep writes its lines. Each source is hashed again as it is read, so a file changed
/// since it was checked is found (the error names it) rather than merged.
pub(crate) fn interleave<R: BufRead>(
    joined: &Joined,
    sources: &mut [(String, R)],
    out: &mut (impl Write + ?Sized),
    out_label: &str,
) -> Result<(), String> {
    let (total, n) = (joined.file.total_runs, joined.file.shards);
    let mut hashes: Vec<Sha256> = sources.iter().map(|_| Sha256::new()).collect();
    let mut buf = Vec::new();
    let changed = |dir: &str| {
        format!(
            "{dir}/runs.jsonl: changed while it was being merged\n  help: merge again once nothing writes to the shard folders"
        )
    };
    for g in 0..total {
        // Every shard that holds runs was given (join checked it), so the lookup finds one.
        let Some(&i) = joined.order.get((g % n) as usize) else {
            return Err(format!("shard {} of {n} was not given", g % n + 1));
        };
        let Some((dir, reader)) = sources.get_mut(i) else {
            return Err(format!("shard {} of {n} was not given", g % n + 1));
        };
        let more = next_line(reader, &mut buf, &mut hashes[i])
            .map_err(|e| format!("{dir}/runs.jsonl: cannot read it: {e}"))?;
        if !more {
            return Err(changed(dir));
        }
        out.write_all(line_text(&buf))
            .and_then(|()| out.write_all(b"\n"))
            .map_err(|e| format!("cannot write {out_label}: {e}"))?;
    }
    // What is left of a source (nothing, as checked) still counts in its digest.
    for ((dir, reader), (mut hash, want)) in sources.iter_mut().zip(hashes.into_iter().zip(&joined.digests)) {
        while next_line(reader, &mut buf, &mut hash)
            .map_err(|e| format!("{dir}/runs.jsonl: cannot read it: {e}"))?
        {}
        if hex(&hash.finalize()) != *want {
            return Err(changed(dir));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shard_sizes() {
        let total = 7;
        let sizes: Vec<u64> = (1..=3).map(|k| runs_of_shard(total, k, 3)).collect();
        assert_eq!(sizes, [3, 2, 2]);
        assert_eq!(runs_of_shard(2, 3, 5), 0);
        assert_eq!(runs_of_shard(u64::MAX, 1, 1), u64::MAX);
    }

    /// Shard `k` of `n` of a one-case sweep of `total` runs, as `laneplay sweep` writes it:
    /// (shard.json, runs.jsonl).
    fn shard_texts(k: u64, n: u64, total: u64) -> (String, String) {
        let meta: SweepMeta = serde_json::from_value(serde_json::json!({
            "name": "s", "description": "", "seed": 3, "runs_per_case": total,
            "cases": ["a"], "seed_cases": [0], "vary": [], "plot": null,
        }))
        .unwrap();
        let lines: String = (0..total)
            .filter(|g| g % n == k - 1)
            .map(|run| {
                let seed = run_seed(3, 0, run);
                format!(
                    "{{\"case\":\"a\",\"run\":{run},\"seed\":{seed},\"summary\":{{\"seed\":{seed},\"vehicles\":2,\"crashes\":{},\"near_crashes\":0,\"max_icol\":0.5,\"lane_changes\":[],\"vehicle_miles\":1.5,\"cumulative_collision_possibility\":0.25}}}}\n",
                    run % 2
                )
            })
            .collect();
        let mut file = ShardFile {
            format: FORMAT,
            sweep: "s".into(),
            sweep_file: "s.toml".into(),
            sweep_sha256: String::new(),
            inputs_sha256: String::new(),
            engine_version: "0".into(),
            shard: k,
            shards: n,
            total_runs: total,
            runs_in_shard: runs_of_shard(total, k, n),
            runs_sha256: hex(&Sha256::digest(lines.as_bytes())),
            meta,
            sha256: String::new(),
        };
        file.sha256 = file.own_digest();
        (serde_json::to_string(&file).unwrap(), lines)
    }

    fn joined(shards: &[(String, String)]) -> Joined {
        let checked = shards
            .iter()
            .enumerate()
            .map(|(i, (json, runs))| check(&format!("s{i}"), json, runs.as_bytes()).unwrap())
            .collect();
        join(checked).unwrap()
    }

    #[test]
    fn lines_end_as_str_lines_ends_them() {
        for text in ["a\nb\r\nc", "a\r\n\r\nb\r", "\r\r\n\n", "x\r"] {
            let mut reader = text.as_bytes();
            let (mut buf, mut hash, mut got) = (Vec::new(), Sha256::new(), Vec::new());
            while next_line(&mut reader, &mut buf, &mut hash).unwrap() {
                got.push(String::from_utf8(line_text(&buf).to_vec()).unwrap());
            }
            assert_eq!(got, text.lines().collect::<Vec<_>>(), "{text:?}");
        }
    }

    #[test]
    fn interleave_streams_the_shards_in_run_order() {
        let whole = shard_texts(1, 1, 7).1;
        // Given in any order, the shards' lines come back as the one-shard sweep wrote them.
        let parts: Vec<(String, String)> = [3, 1, 2].map(|k| shard_texts(k, 3, 7)).to_vec();
        let j = joined(&parts);
        assert_eq!(
            j.runs.iter().map(|r| r.run).collect::<Vec<_>>(),
            (0..7).collect::<Vec<_>>()
        );
        let mut sources: Vec<(String, &[u8])> = parts
            .iter()
            .map(|(_, r)| ("s".to_owned(), r.as_bytes()))
            .collect();
        let mut out = Vec::new();
        interleave(&j, &mut sources, &mut out, "out").unwrap();
        assert_eq!(String::from_utf8(out).unwrap(), whole);
    }

    #[test]
    fn a_shard_changed_between_check_and_stream_is_not_merged() {
        let parts: Vec<(String, String)> = [1, 2].map(|k| shard_texts(k, 2, 4)).to_vec();
        let j = joined(&parts);
        let edited = parts[1].1.replacen("\"max_icol\":0.5", "\"max_icol\":0.9", 1);
        let shorter = parts[1].1.lines().next().unwrap().to_owned() + "\n";
        let longer = parts[1].1.clone() + &shorter;
        for changed in [edited, shorter, longer] {
            let mut sources: Vec<(String, &[u8])> = vec![
                ("s0".into(), parts[0].1.as_bytes()),
                ("s1".into(), changed.as_bytes()),
            ];
            let err = interleave(&j, &mut sources, &mut Vec::new(), "out").unwrap_err();
            assert!(
                err.contains("s1/runs.jsonl: changed while it was being merged"),
                "{err}"
            );
        }
    }
}

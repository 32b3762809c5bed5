//! The files a sweep writes, all rendered from the parsed `runs.jsonl` lines so that a sweep
//! and a merge of its shards write the same bytes: `runs.jsonl`, `runs.csv`, `summary.json`,
//! `league.csv`, with two or more cases `populations.png` and `populations.svg`, and with
//! `[plot]`, `plot.png` and `plot.svg`; and the console tables.
//!
//! Numbers are written exactly: floats with Rust's shortest round-trip form (`{}`), JSON by
//! serde_json (also shortest round-trip), so nothing is lost between the files.

use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;
use serde_json::Value as Json;

use super::aggregate::{self, BOOTSTRAP_RESAMPLES, Fit, LeagueRow, Population, Run};
use super::spec::SweepMeta;

/// Every output file of a (possibly sharded) sweep except `runs.jsonl` (written first, from
/// the lines: [`jsonl`] or a merge's stream) and `shard.json`, by name, in the order they are
/// written.
pub(crate) struct Outputs {
    pub files: Vec<(&'static str, Vec<u8>)>,
    pub populations: Vec<Population>,
    pub league: Vec<LeagueRow>,
    /// Set when the `[plot]` or `populations.png` could not be drawn; every other file is still
    /// written.
    pub plot_error: Option<String>,
}

#[derive(Serialize)]
struct SummaryFile<'a> {
    name: &'a str,
    description: &'a str,
    seed: u64,
    runs_per_case: u64,
    /// Runs in this output (less than cases x runs_per_case for one shard).
    runs: usize,
    bootstrap: Bootstrap,
    populations: &'a [Population],
    league: &'a [LeagueRow],
    #[serde(skip_serializing_if = "Option::is_none")]
    plot: Option<PlotSummary<'a>>,
}

#[derive(Serialize)]
struct Bootstrap {
    resamples: usize,
    confidence: f64,
    method: &'static str,
}

#[derive(Serialize)]
struct PlotSummary<'a> {
    x: &'a str,
    y: &'a str,
    fits: Vec<&'a Fit>,
}

/// runs.jsonl from its lines in (case, run) order: each with its `\n`.
pub(crate) fn jsonl(lines: &[String]) -> Vec<u8> {
    let mut out = Vec::with_capacity(lines.iter().map(|l| l.len() + 1).sum());
    for l in lines {
        out.extend_from_slice(l.as_bytes());
        out.push(b'\n');
    }
    out
}

/// Render every file but runs.jsonl from `runs`, the parsed runs.jsonl lines of this output
/// in (case, run) order; `file` labels the sweep file in the `[plot]`'s errors.
pub(crate) fn render(meta: &SweepMeta, runs: &[Run], file: &str) -> Result<Outputs, String> {
    let populations = aggregate::populations(meta, runs);
    let league = aggregate::league(meta, runs);
    let (points, plot_error) = match aggregate::plot_points(meta, runs, file) {
        Ok(p) => (p, None),
        Err(e) => (Vec::new(), Some(e)),
    };
    let summary = SummaryFile {
        name: &meta.name,
        description: &meta.description,
        seed: meta.seed,
        runs_per_case: meta.runs_per_case,
        runs: runs.len(),
        bootstrap: Bootstrap {
            resamples: BOOTSTRAP_RESAMPLES,
            confidence: 0.95,
            method: "percentile bootstrap over the case's runs; rates are ratios of sums",
        },
        populations: &populations,
        league: &league,
        plot: meta
            .plot
            .as_ref()
            .filter(|_| plot_error.is_none())
            .map(|p| PlotSummary {
                x: &p.x,
                y: &p.y,
                fits: points.iter().filter_map(|c| c.fit.as_ref()).collect(),
            }),
    };
    let summary_json =
        serde_json::to_string_pretty(&summary).map_err(|e| format!("cannot write summary.json: {e}"))? + "\n";
    let mut files = vec![
        ("runs.csv", runs_csv(meta, runs).into_bytes()),
        ("summary.json", summary_json.into_bytes()),
        ("league.csv", league_csv(&league).into_bytes()),
    ];
    let mut plot_error = plot_error;
    if let (Some(spec), None) = (&meta.plot, &plot_error) {
        match super::plot::render(spec, &points) {
            Ok((png, svg)) => {
                files.push(("plot.png", png));
                files.push(("plot.svg", svg));
            }
            Err(e) => plot_error = Some(e),
        }
    }
    if populations.len() >= 2 {
        match super::bars::render(&meta.name, &populations) {
            Ok((png, svg)) => {
                files.push(("populations.png", png));
                files.push(("populations.svg", svg));
            }
            Err(e) => {
                plot_error.get_or_insert(e);
            }
        }
    }
    Ok(Outputs {
        files,
        populations,
        league,
        plot_error,
    })
}

/// Write `files` into `dir`, creating it; each through a temporary file renamed into place.
pub(crate) fn write(dir: &Path, files: &[(&str, &[u8])]) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    for (name, bytes) in files {
        super::files::write_atomic(&dir.join(name), bytes)?;
    }
    Ok(())
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) || s.starts_with(' ') || s.ends_with(' ') {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_owned()
    }
}

/// Shortest round-trip digits; in exponent form for the very small and very large, where `{}`
/// would write every leading or trailing zero (peak I_col of far pairs is around 1e-11).
fn num(x: f64) -> String {
    if !x.is_finite() {
        String::new()
    } else if x != 0.0 && !(1e-4..1e15).contains(&x.abs()) {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

fn opt(x: Option<f64>) -> String {
    x.map(num).unwrap_or_default()
}

fn json_cell(v: &Json) -> String {
    match v {
        Json::Null => String::new(),
        Json::String(s) => s.clone(),
        Json::Number(n) => match (n.as_u64(), n.as_i64(), n.as_f64()) {
            (Some(u), _, _) => u.to_string(),
            (None, Some(i), _) => i.to_string(),
            (None, None, Some(f)) => num(f),
            _ => n.to_string(),
        },
        other => other.to_string(),
    }
}

pub(crate) fn pair_columns(runs: &[Run]) -> Vec<String> {
    let set: BTreeSet<&String> = runs.iter().flat_map(|r| r.pair_peak_icol.keys()).collect();
    set.into_iter().cloned().collect()
}

fn runs_csv(meta: &SweepMeta, runs: &[Run]) -> String {
    let pairs = pair_columns(runs);
    let mut header: Vec<String> = ["case", "run", "seed"].map(String::from).to_vec();
    header.extend(meta.vary.iter().cloned());
    header.extend(
        [
            "crashes",
            "near_crashes",
            "max_icol",
            "lane_changes",
            "lane_change_aborts",
            "vehicles",
            "vehicle_miles",
            "cumulative_collision_possibility",
        ]
        .map(String::from),
    );
    header.extend(pairs.iter().map(|p| format!("pair_peak_icol.{p}")));
    let mut out = header.iter().map(|h| csv_field(h)).collect::<Vec<_>>().join(",") + "\n";
    for r in runs {
        let mut row = vec![meta.cases[r.case].clone(), r.run.to_string(), r.seed.to_string()];
        row.extend(
            meta.vary
                .iter()
                .map(|k| r.vary.get(k).map(json_cell).unwrap_or_default()),
        );
        row.extend([
            r.crashes.to_string(),
            r.near_crashes.to_string(),
            num(r.max_icol),
            r.lane_changes.to_string(),
            r.lane_change_aborts.to_string(),
            r.vehicles.to_string(),
            num(r.vehicle_miles),
            num(r.ccp),
        ]);
        row.extend(
            pairs
                .iter()
                .map(|p| r.pair_peak_icol.get(p).map(|x| num(*x)).unwrap_or_default()),
        );
        out += &(row.iter().map(|f| csv_field(f)).collect::<Vec<_>>().join(",") + "\n");
    }
    out
}

fn league_csv(rows: &[LeagueRow]) -> String {
    let mut out = String::from(
        "case,plugin,vehicles,vehicle_miles,crashes,near_crashes,crashes_per_mvmt,near_crashes_per_mvmt,mean_speed_mps,lane_changes,lane_changes_per_km,min_ttc_s,rms_jerk_mps3\n",
    );
    for r in rows {
        let row = [
            csv_field(&r.case),
            csv_field(&r.plugin),
            r.vehicles.to_string(),
            num(r.vehicle_miles),
            r.crashes.to_string(),
            r.near_crashes.to_string(),
            opt(r.crashes_per_mvmt),
            opt(r.near_crashes_per_mvmt),
            opt(r.mean_speed_mps),
            r.lane_changes.to_string(),
            opt(r.lane_changes_per_km),
            opt(r.min_ttc_s),
            opt(r.rms_jerk_mps3),
        ];
        out += &(row.join(",") + "\n");
    }
    out
}

fn short(x: Option<f64>) -> String {
    match x {
        None => "-".into(),
        Some(v) if v != 0.0 && v.abs() < 0.01 => format!("{v:.2e}"),
        Some(v) if v.abs() >= 1e4 => format!("{v:.0}"),
        Some(v) => format!("{v:.3}"),
    }
}

fn with_ci(x: Option<f64>, ci: Option<[f64; 2]>) -> String {
    match ci {
        Some([lo, hi]) => format!("{} [{}, {}]", short(x), short(Some(lo)), short(Some(hi))),
        None => short(x),
    }
}

/// The populations and the league as aligned text tables, for the end of `sweep` and `merge`.
pub(crate) fn tables(o: &Outputs) -> String {
    let mut rows: Vec<Vec<String>> = vec![
        [
            "case",
            "runs",
            "crashes",
            "near",
            "veh miles",
            "crashes/MVMT [95% CI]",
            "near/MVMT [95% CI]",
            "CCP/vehicle [95% CI]",
        ]
        .map(String::from)
        .to_vec(),
    ];
    let mut pair_rows = Vec::new();
    for p in &o.populations {
        let ci = |k: &str| p.ci95.get(k).copied().flatten();
        rows.push(vec![
            p.name.clone(),
            p.runs.to_string(),
            p.crashes.to_string(),
            p.near_crashes.to_string(),
            short(Some(p.vehicle_miles)),
            with_ci(p.crashes_per_mvmt, ci("crashes_per_mvmt")),
            with_ci(p.near_crashes_per_mvmt, ci("near_crashes_per_mvmt")),
            with_ci(p.ccp_per_vehicle, ci("ccp_per_vehicle")),
        ]);
        for (pair, e) in &p.mean_pair_peak_icol {
            pair_rows.push(vec![p.name.clone(), pair.clone(), with_ci(e.value, e.ci95)]);
        }
    }
    let mut out = String::from("populations\n");
    out += &align(&rows);
    if !pair_rows.is_empty() {
        pair_rows.insert(
            0,
            ["case", "pair", "mean peak I_col [95% CI]"]
                .map(String::from)
                .to_vec(),
        );
        out += "\ntracked pairs\n";
        out += &align(&pair_rows);
    }
    let mut league = vec![
        [
            "case",
            "plugin",
            "vehicles",
            "veh miles",
            "crashes",
            "near",
            "crashes/MVMT",
            "near/MVMT",
            "mean speed m/s",
            "lane ch/km",
            "min TTC s",
            "RMS jerk m/s3",
        ]
        .map(String::from)
        .to_vec(),
    ];
    for r in &o.league {
        league.push(vec![
            r.case.clone(),
            r.plugin.clone(),
            r.vehicles.to_string(),
            short(Some(r.vehicle_miles)),
            r.crashes.to_string(),
            r.near_crashes.to_string(),
            short(r.crashes_per_mvmt),
            short(r.near_crashes_per_mvmt),
            short(r.mean_speed_mps),
            short(r.lane_changes_per_km),
            short(r.min_ttc_s),
            short(r.rms_jerk_mps3),
        ]);
    }
    out += "\nleague\n";
    out += &align(&league);
    out
}

fn align(rows: &[Vec<String>]) -> String {
    let cols = rows.iter().map(Vec::len).max().unwrap_or(0);
    let width: Vec<usize> = (0..cols)
        .map(|c| {
            rows.iter()
                .filter_map(|r| r.get(c))
                .map(|s| s.chars().count())
                .max()
                .unwrap_or(0)
        })
        .collect();
    let mut out = String::new();
    for r in rows {
        let mut line = String::new();
        for (c, cell) in r.iter().enumerate() {
            let _ = write!(line, "{cell:<w$}  ", w = width[c]);
        }
        out += line.trim_end();
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_quotes_only_when_needed() {
        assert_eq!(csv_field("plain"), "plain");
        assert_eq!(csv_field("a,b"), "\"a,b\"");
        assert_eq!(csv_field("say \"hi\""), "\"say \"\"hi\"\"\"");
        assert_eq!(num(0.1 + 0.2), "0.30000000000000004");
        assert_eq!(num(100.0), "100");
        assert_eq!(num(4.0827074203157523e-11), "4.0827074203157523e-11");
        assert_eq!(
            num(4.0827074203157523e-11).parse::<f64>(),
            Ok(4.0827074203157523e-11)
        );
    }
}

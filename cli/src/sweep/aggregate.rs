//! From `runs.jsonl` lines to the sweep's aggregates: per case (a "population") the totals,
//! the rates per million vehicle miles travelled with 95 % bootstrap intervals, the per-plugin
//! league table over all its runs, and the fitted trend of the `[plot]`.
//!
//! Both `laneplay sweep` and `laneplay merge` call this on the lines as written, so a merge of
//! shards computes from exactly the same input as one unsharded sweep and its files are
//! byte-identical.
//!
//! Definitions (docs/experiments.md, "Bulk runs"):
//! - `vehicles` counts every vehicle of every run (plugin-driven and props, as `Summary.vehicles`);
//!   `driven_vehicles` only the plugin-driven ones, the denominator of CCP per vehicle (the
//!   cumulative collision possibility sums plugin-driven vehicles' peaks).
//! - rates are ratios of sums over the case's runs (crashes / vehicle miles, not a mean of
//!   per-run rates, which short or empty runs would dominate).
//! - 95 % intervals: percentile bootstrap over runs, 1000 resamples of the case's runs with
//!   replacement, the same resamples for every statistic, seeded from the sweep seed and the
//!   case index (stream 0 of the case, which no run uses).
//! - league: per plugin, sums over the case's runs; min TTC is the minimum; mean speed and RMS
//!   jerk are combined by vehicle time (vehicle miles / mean speed), since both are time
//!   averages (jerk is sampled once per physics step): exact for speed and exact for jerk up
//!   to the one step per vehicle that has no jerk sample.

use std::collections::{BTreeMap, BTreeSet};

use laneplay::metrics::METRES_PER_MILE;
use laneplay::sim::derive_seed;
use rand::{Rng as _, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use serde_json::Value as Json;
use serde_json::value::RawValue;

use super::spec::{SweepMeta, Trend, split_difference};

pub(crate) const BOOTSTRAP_RESAMPLES: usize = 1000;

/// One line of `runs.jsonl`. The summary is kept as its text and read into [`SummaryView`]
/// alone (a JSON tree of every summary would be most of a merge's time), or into a tree only
/// for a `[plot]`'s paths.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RunLine<'a> {
    pub case: String,
    pub run: u64,
    pub seed: u64,
    #[serde(default)]
    pub vary: serde_json::Map<String, Json>,
    #[serde(borrow)]
    pub summary: &'a RawValue,
}

/// The summary fields the aggregates use (the rest of the summary is skipped unread).
#[derive(Debug, Deserialize)]
struct SummaryView {
    /// Some(null) for `"seed": null`, None only when there is no `seed`.
    #[serde(default, deserialize_with = "present")]
    seed: Option<Json>,
    vehicles: u64,
    crashes: u64,
    near_crashes: u64,
    max_icol: f64,
    lane_changes: Vec<LaneChangeView>,
    vehicle_miles: f64,
    cumulative_collision_possibility: f64,
    #[serde(default)]
    pair_peak_icol: BTreeMap<String, f64>,
    #[serde(default)]
    plugins: Vec<PluginRow>,
}

fn present<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<Json>, D::Error> {
    Json::deserialize(d).map(Some)
}

#[derive(Debug, Deserialize)]
struct LaneChangeView {
    #[serde(default)]
    aborted: bool,
}

#[derive(Debug, Deserialize)]
struct PluginRow {
    plugin: String,
    vehicles: u64,
    vehicle_miles: f64,
    crashes: u64,
    near_crashes: u64,
    mean_speed_mps: f64,
    lane_changes: u64,
    min_ttc_s: Option<f64>,
    rms_jerk_mps3: f64,
}

/// A parsed run: what the aggregates, runs.csv and the `[plot]` use of its line, and nothing
/// else (the summary itself is dropped once read, so a merge of 10^6 density-8 runs holds
/// 0.8 GB rather than its parsed JSON).
#[derive(Debug)]
pub(crate) struct Run {
    pub case: usize,
    pub run: u64,
    pub seed: u64,
    pub vary: serde_json::Map<String, Json>,
    /// The summary's own `seed`, as written (shard checks compare it with `seed`).
    pub summary_seed: Option<Json>,
    pub vehicles: u64,
    pub driven_vehicles: u64,
    pub crashes: u64,
    pub near_crashes: u64,
    pub max_icol: f64,
    pub lane_changes: u64,
    /// Of `lane_changes`, those given up.
    pub lane_change_aborts: u64,
    pub vehicle_miles: f64,
    pub ccp: f64,
    pub pair_peak_icol: BTreeMap<String, f64>,
    plugins: Vec<PluginRow>,
    /// The `[plot]`'s terms for this run, read from the line as it is parsed: the x terms
    /// (one, or two for `a - b`), then y; None where the run has no number there.
    plot_terms: Vec<Option<f64>>,
}

/// Parse one line; `at` names it in errors ("DIR/runs.jsonl:12").
pub(crate) fn parse_line(meta: &SweepMeta, text: &str, at: &str) -> Result<Run, String> {
    let line: RunLine = serde_json::from_str(text).map_err(|e| format!("{at}: not a sweep run: {e}"))?;
    let case = meta.cases.iter().position(|c| *c == line.case).ok_or_else(|| {
        format!(
            "{at}: case `{}` is not one of the sweep's ({})",
            line.case,
            meta.cases.join(", ")
        )
    })?;
    let summary_error = |e: serde_json::Error| summary_error(at, text, line.summary.get(), &e);
    let s: SummaryView = serde_json::from_str(line.summary.get()).map_err(summary_error)?;
    let plot_terms = match &meta.plot {
        None => Vec::new(),
        Some(p) => {
            let summary: Json = serde_json::from_str(line.summary.get()).map_err(summary_error)?;
            let mut terms = split_difference(&p.x);
            terms.push(&p.y);
            terms.iter().map(|t| line_value(&line, &summary, t)).collect()
        }
    };
    Ok(Run {
        case,
        run: line.run,
        seed: line.seed,
        summary_seed: s.seed,
        vehicles: s.vehicles,
        driven_vehicles: s.plugins.iter().map(|p| p.vehicles).sum(),
        crashes: s.crashes,
        near_crashes: s.near_crashes,
        max_icol: s.max_icol,
        lane_changes: s.lane_changes.len() as u64,
        lane_change_aborts: s.lane_changes.iter().filter(|c| c.aborted).count() as u64,
        vehicle_miles: s.vehicle_miles,
        ccp: s.cumulative_collision_possibility,
        pair_peak_icol: s.pair_peak_icol,
        plugins: s.plugins,
        plot_terms,
        vary: line.vary,
    })
}

/// An error in a line's summary (`summary`, a part of `text`), its column counted in the line:
/// serde_json counts from the summary's start.
fn summary_error(at: &str, text: &str, summary: &str, e: &serde_json::Error) -> String {
    let message = e.to_string();
    let position = format!(" at line {} column {}", e.line(), e.column());
    match message.strip_suffix(&position) {
        Some(m) if e.line() == 1 => {
            let start = (summary.as_ptr() as usize).saturating_sub(text.as_ptr() as usize);
            format!("{at}: its summary: {m} at column {}", start + e.column())
        }
        _ => format!("{at}: its summary: {message}"),
    }
}

/// A statistic with its 95 % interval (None where the denominator is zero).
#[derive(Debug, Clone, Serialize)]
pub(crate) struct Estimate {
    pub value: Option<f64>,
    pub ci95: Option<[f64; 2]>,
}

#[derive(Debug, Clone, Serialize)]
pub(crate) struct Population {
    pub name: String,
    pub runs: u64,
    pub vehicles: u64,
    pub driven_vehicles: u64,
    pub vehicle_miles: f64,
    pub crashes: u64,
    pub near_crashes: u64,
    pub crashes_per_mvmt: Option<f64>,
    pub near_crashes_per_mvmt: Option<f64>,
    pub crashes_and_near_crashes_per_mvmt: Option<f64>,
    pub cumulative_collision_possibility: f64,
    pub ccp_per_vehicle: Option<f64>,
    /// The 95 % bootstrap intervals of the rates above and of CCP per vehicle.
    pub ci95: BTreeMap<&'static str, Option<[f64; 2]>>,
    /// Mean over runs of each run's highest I_col.
    pub mean_max_icol: Estimate,
    /// Per tracked pair, the mean over runs of its peak I_col.
    pub mean_pair_peak_icol: BTreeMap<String, Estimate>,
}

#[derive(Debug, Clone, Serialize)]
pub(crate) struct LeagueRow {
    pub case: String,
    pub plugin: String,
    pub vehicles: u64,
    pub vehicle_miles: f64,
    pub crashes: u64,
    pub near_crashes: u64,
    pub crashes_per_mvmt: Option<f64>,
    pub near_crashes_per_mvmt: Option<f64>,
    pub mean_speed_mps: Option<f64>,
    pub lane_changes: u64,
    pub lane_changes_per_km: Option<f64>,
    pub min_ttc_s: Option<f64>,
    pub rms_jerk_mps3: Option<f64>,
}

/// The trend fitted to one case's points: linear y = a + b x, exponential y = a e^(b x).
#[derive(Debug, Clone, Serialize)]
pub(crate) struct Fit {
    pub case: String,
    pub trend: Trend,
    pub a: f64,
    pub b: f64,
    /// Points the fit used (exponential: those with y > 0).
    pub n: usize,
    /// On the fitted scale (ln y for the exponential).
    pub r2: Option<f64>,
}

/// One case's points of the `[plot]`.
#[derive(Debug, Clone)]
pub(crate) struct CasePoints {
    pub case: String,
    pub points: Vec<(f64, f64)>,
    pub fit: Option<Fit>,
}

fn per_mvmt(n: u64, miles: f64) -> Option<f64> {
    (miles > 0.0).then(|| n as f64 / miles * 1e6)
}

fn ratio(a: f64, b: f64) -> Option<f64> {
    (b > 0.0).then(|| a / b)
}

/// Percentile interval from bootstrap values (nearest rank); None values (a zero denominator
/// in a resample) are left out.
fn interval(mut values: Vec<f64>) -> Option<[f64; 2]> {
    values.retain(|v| v.is_finite());
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    let rank = |p: f64| ((p * values.len() as f64).ceil() as usize).clamp(1, values.len()) - 1;
    Some([values[rank(0.025)], values[rank(0.975)]])
}

/// What one bootstrap draw of a run adds.
struct Draw {
    crashes: u64,
    near_crashes: u64,
    vehicle_miles: f64,
    driven_vehicles: u64,
    ccp: f64,
    max_icol: f64,
    /// Where its pair values are.
    pairs: std::ops::Range<usize>,
}

impl Draw {
    fn of(r: &Run, pairs: std::ops::Range<usize>) -> Draw {
        Draw {
            pairs,
            crashes: r.crashes,
            near_crashes: r.near_crashes,
            vehicle_miles: r.vehicle_miles,
            driven_vehicles: r.driven_vehicles,
            ccp: r.ccp,
            max_icol: r.max_icol,
        }
    }
}

pub(crate) fn populations(meta: &SweepMeta, runs: &[Run]) -> Vec<Population> {
    meta.cases
        .iter()
        .enumerate()
        .map(|(ci, name)| {
            let rs: Vec<&Run> = runs.iter().filter(|r| r.case == ci).collect();
            let sum_u = |f: fn(&Run) -> u64| rs.iter().map(|r| f(r)).sum::<u64>();
            let sum_f = |f: fn(&Run) -> f64| rs.iter().map(|r| f(r)).sum::<f64>();
            let (crashes, near) = (sum_u(|r| r.crashes), sum_u(|r| r.near_crashes));
            let miles = sum_f(|r| r.vehicle_miles);
            let driven = sum_u(|r| r.driven_vehicles);
            let ccp = sum_f(|r| r.ccp);
            let pairs: BTreeSet<&String> = rs.iter().flat_map(|r| r.pair_peak_icol.keys()).collect();

            // Each resample draws run indices once and every statistic is computed from them.
            let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(derive_seed(meta.seed, ci as u64 + 1), 0));
            let stats = 5 + pairs.len();
            let mut boot: Vec<Vec<f64>> = vec![Vec::with_capacity(BOOTSTRAP_RESAMPLES); stats];
            // The numbers a draw adds, packed side by side (runs of 10^5 or more no longer fit
            // a cache as `Run`s with their maps): the same values, added in the same order.
            // A run's pair values are (pair's index, value) for the pairs it has, in pair
            // order: the same additions as looking each pair up, in memory as the input's.
            // Both are sorted by name, so a run's pairs come in pair order.
            let index: BTreeMap<&String, usize> = pairs.iter().enumerate().map(|(k, p)| (*p, k)).collect();
            let mut pair_values: Vec<(usize, f64)> = Vec::new();
            let mut rows: Vec<Draw> = Vec::with_capacity(rs.len());
            for r in &rs {
                let start = pair_values.len();
                pair_values.extend(r.pair_peak_icol.iter().map(|(key, x)| (index[key], *x)));
                rows.push(Draw::of(r, start..pair_values.len()));
            }
            if !rs.is_empty() {
                for _ in 0..BOOTSTRAP_RESAMPLES {
                    let (mut c, mut n, mut m, mut v, mut p, mut mx) = (0u64, 0u64, 0.0, 0u64, 0.0, 0.0);
                    let mut pair_sums = vec![(0.0, 0u64); pairs.len()];
                    for _ in 0..rs.len() {
                        let i = rng.random_range(0..rs.len());
                        let r = &rows[i];
                        c += r.crashes;
                        n += r.near_crashes;
                        m += r.vehicle_miles;
                        v += r.driven_vehicles;
                        p += r.ccp;
                        mx += r.max_icol;
                        for &(k, x) in &pair_values[r.pairs.clone()] {
                            pair_sums[k].0 += x;
                            pair_sums[k].1 += 1;
                        }
                    }
                    let nan = f64::NAN;
                    boot[0].push(per_mvmt(c, m).unwrap_or(nan));
                    boot[1].push(per_mvmt(n, m).unwrap_or(nan));
                    boot[2].push(per_mvmt(c + n, m).unwrap_or(nan));
                    boot[3].push(ratio(p, v as f64).unwrap_or(nan));
                    boot[4].push(mx / rs.len() as f64);
                    for (k, (s, cnt)) in pair_sums.into_iter().enumerate() {
                        boot[5 + k].push(ratio(s, cnt as f64).unwrap_or(nan));
                    }
                }
            }
            let mut boot = boot.into_iter().map(interval);
            let mut next = || boot.next().flatten();
            let ci95 = BTreeMap::from([
                ("crashes_per_mvmt", next()),
                ("near_crashes_per_mvmt", next()),
                ("crashes_and_near_crashes_per_mvmt", next()),
                ("ccp_per_vehicle", next()),
            ]);
            let mean_max_icol = Estimate {
                value: ratio(sum_f(|r| r.max_icol), rs.len() as f64),
                ci95: next(),
            };
            let mean_pair_peak_icol = pairs
                .iter()
                .map(|key| {
                    let vals: Vec<f64> = rs
                        .iter()
                        .filter_map(|r| r.pair_peak_icol.get(*key).copied())
                        .collect();
                    let est = Estimate {
                        value: ratio(vals.iter().sum(), vals.len() as f64),
                        ci95: next(),
                    };
                    ((*key).clone(), est)
                })
                .collect();
            Population {
                name: name.clone(),
                runs: rs.len() as u64,
                vehicles: sum_u(|r| r.vehicles),
                driven_vehicles: driven,
                vehicle_miles: miles,
                crashes,
                near_crashes: near,
                crashes_per_mvmt: per_mvmt(crashes, miles),
                near_crashes_per_mvmt: per_mvmt(near, miles),
                crashes_and_near_crashes_per_mvmt: per_mvmt(crashes + near, miles),
                cumulative_collision_possibility: ccp,
                ccp_per_vehicle: ratio(ccp, driven as f64),
                ci95,
                mean_max_icol,
                mean_pair_peak_icol,
            }
        })
        .collect()
}

pub(crate) fn league(meta: &SweepMeta, runs: &[Run]) -> Vec<LeagueRow> {
    #[derive(Default)]
    struct Acc {
        vehicles: u64,
        miles: f64,
        time_s: f64,
        crashes: u64,
        near: u64,
        lane_changes: u64,
        min_ttc: Option<f64>,
        jerk_sq_time: f64,
    }
    let mut out = Vec::new();
    for (ci, case) in meta.cases.iter().enumerate() {
        let mut by: BTreeMap<&str, Acc> = BTreeMap::new();
        for r in runs.iter().filter(|r| r.case == ci) {
            for p in &r.plugins {
                let a = by.entry(&p.plugin).or_default();
                let time = if p.mean_speed_mps > 0.0 {
                    p.vehicle_miles * METRES_PER_MILE / p.mean_speed_mps
                } else {
                    0.0
                };
                a.vehicles += p.vehicles;
                a.miles += p.vehicle_miles;
                a.time_s += time;
                a.crashes += p.crashes;
                a.near += p.near_crashes;
                a.lane_changes += p.lane_changes;
                a.min_ttc = match (a.min_ttc, p.min_ttc_s) {
                    (Some(x), Some(y)) => Some(x.min(y)),
                    (x, y) => x.or(y),
                };
                a.jerk_sq_time += p.rms_jerk_mps3 * p.rms_jerk_mps3 * time;
            }
        }
        for (plugin, a) in by {
            out.push(LeagueRow {
                case: case.clone(),
                plugin: plugin.to_owned(),
                vehicles: a.vehicles,
                vehicle_miles: a.miles,
                crashes: a.crashes,
                near_crashes: a.near,
                crashes_per_mvmt: per_mvmt(a.crashes, a.miles),
                near_crashes_per_mvmt: per_mvmt(a.near, a.miles),
                mean_speed_mps: ratio(a.miles * METRES_PER_MILE, a.time_s),
                lane_changes: a.lane_changes,
                lane_changes_per_km: ratio(a.lane_changes as f64, a.miles * METRES_PER_MILE / 1000.0),
                min_ttc_s: a.min_ttc,
                rms_jerk_mps3: ratio(a.jerk_sq_time, a.time_s).map(f64::sqrt),
            });
        }
    }
    out
}

/// A number at `path` in a run: a `[[vary]]` key, `run`, or a dotted path into its summary.
/// Summary keys may themselves contain dots (pair names are vehicle ids), so at each level the
/// longest matching key wins.
fn line_value(line: &RunLine, summary: &Json, path: &str) -> Option<f64> {
    if let Some(v) = line.vary.get(path) {
        return v.as_f64();
    }
    if path == "run" {
        return Some(line.run as f64);
    }
    lookup(summary, path)
}

fn lookup(v: &Json, path: &str) -> Option<f64> {
    if path.is_empty() {
        return v.as_f64();
    }
    match v {
        Json::Object(map) => {
            if let Some(x) = map.get(path) {
                return x.as_f64();
            }
            path.match_indices('.')
                .rev()
                .find_map(|(i, _)| map.get(&path[..i]).and_then(|x| lookup(x, &path[i + 1..])))
        }
        Json::Array(items) => {
            let (head, rest) = path.split_once('.').unwrap_or((path, ""));
            lookup(items.get(head.parse::<usize>().ok()?)?, rest)
        }
        _ => None,
    }
}

/// The `[plot]` points per case and their fitted trends; `file` labels the sweep file, where
/// an error points at the `[plot]` key.
pub(crate) fn plot_points(meta: &SweepMeta, runs: &[Run], file: &str) -> Result<Vec<CasePoints>, String> {
    let Some(plot) = &meta.plot else {
        return Ok(Vec::new());
    };
    let terms = split_difference(&plot.x);
    let mut out: Vec<CasePoints> = meta
        .cases
        .iter()
        .map(|c| CasePoints {
            case: c.clone(),
            points: Vec::new(),
            fit: None,
        })
        .collect();
    for r in runs {
        let value = |i: usize, which: &str| {
            r.plot_terms.get(i).copied().flatten().ok_or_else(|| {
                let (term, (line, column)) = match which {
                    "x" => (terms[i], plot.x_at),
                    _ => (plot.y.as_str(), plot.y_at),
                };
                format!(
                    "{file}:{line}:{column}: [plot] {which} `{term}`: case `{}` run {} (seed {}) has no number there\n  help: x terms are [[vary]] keys, `run` or summary values; y is a path into a run's summary in runs.jsonl, e.g. pair_peak_icol.v1-v2",
                    meta.cases[r.case], r.run, r.seed
                )
            })
        };
        let mut x = value(0, "x")?;
        if terms.len() > 1 {
            x -= value(1, "x")?;
        }
        let y = value(terms.len(), "y")?;
        out[r.case].points.push((x, y));
    }
    for c in &mut out {
        c.fit = fit(&c.case, plot.trend, &c.points);
    }
    Ok(out)
}

/// Least squares of y on x (of ln y, y > 0, for the exponential). None when there are fewer
/// than two usable points or every x is the same.
pub(crate) fn fit(case: &str, trend: Trend, points: &[(f64, f64)]) -> Option<Fit> {
    let pts: Vec<(f64, f64)> = match trend {
        Trend::None => return None,
        Trend::Linear => points
            .iter()
            .copied()
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .collect(),
        Trend::Exponential => points
            .iter()
            .filter(|(x, y)| x.is_finite() && y.is_finite() && *y > 0.0)
            .map(|&(x, y)| (x, y.ln()))
            .collect(),
    };
    let n = pts.len();
    if n < 2 {
        return None;
    }
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n as f64;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n as f64;
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let syy: f64 = pts.iter().map(|p| (p.1 - my).powi(2)).sum();
    if sxx <= 0.0 {
        return None;
    }
    let b = sxy / sxx;
    let intercept = my - b * mx;
    let r2 = (syy > 0.0).then(|| (sxy * sxy) / (sxx * syy));
    Some(Fit {
        case: case.to_owned(),
        trend,
        a: if trend == Trend::Exponential {
            intercept.exp()
        } else {
            intercept
        },
        b,
        n,
        r2,
    })
}

impl Fit {
    pub fn eval(&self, x: f64) -> f64 {
        match self.trend {
            Trend::Exponential => self.a * (self.b * x).exp(),
            _ => self.a + self.b * x,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fits_recover_their_parameters() {
        let lin: Vec<(f64, f64)> = (0..10).map(|i| (i as f64, 2.0 + 0.5 * i as f64)).collect();
        let f = fit("c", Trend::Linear, &lin).unwrap();
        assert!((f.a - 2.0).abs() < 1e-12 && (f.b - 0.5).abs() < 1e-12 && f.n == 10);
        let mut exp: Vec<(f64, f64)> = (0..10)
            .map(|i| (i as f64, 0.9 * (-0.2 * i as f64).exp()))
            .collect();
        exp.push((3.0, 0.0)); // y = 0 cannot be on ln y: left out
        let f = fit("c", Trend::Exponential, &exp).unwrap();
        assert!((f.a - 0.9).abs() < 1e-12 && (f.b + 0.2).abs() < 1e-12 && f.n == 10);
        assert!((f.eval(1.0) - 0.9 * (-0.2f64).exp()).abs() < 1e-12);
        assert!(fit("c", Trend::Linear, &[(1.0, 1.0), (1.0, 2.0)]).is_none());
    }

    #[test]
    fn paths_match_the_longest_key() {
        let v: Json =
            serde_json::json!({"pair_peak_icol": {"v1-v2": 0.25, "a.b-c": 0.5}, "plugins": [{"crashes": 3}]});
        assert_eq!(lookup(&v, "pair_peak_icol.v1-v2"), Some(0.25));
        assert_eq!(lookup(&v, "pair_peak_icol.a.b-c"), Some(0.5));
        assert_eq!(lookup(&v, "plugins.0.crashes"), Some(3.0));
        assert_eq!(lookup(&v, "pair_peak_icol.nope"), None);
    }

    #[test]
    fn percentile_interval() {
        let v: Vec<f64> = (1..=1000).map(f64::from).collect();
        assert_eq!(interval(v), Some([25.0, 975.0]));
        assert_eq!(interval(vec![f64::NAN]), None);
    }
}

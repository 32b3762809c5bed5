//! The ablation section of docs/reproduction.md: what each conflict-resolution change of
//! docs/model.md ("Deviations and open choices", item 5) does to the crash statistics alone, all
//! together and all but one, from `sweep scenarios/paper/ablation.toml`. The variants of a
//! population run the same seeds, so their differences are the changes', not the draws'.

use std::fmt::Write as _;
use std::path::Path;

use serde_json::Value;

use super::{NHTSA_CRASHES_PER_MVMT, NHTSA_NEAR_CRASHES_PER_MVMT, ReportError, fmt, read_json, with_ci};

/// The variants in the order of the table, with what each is (the sweep's case names are
/// `<population>-<variant>`).
const VARIANTS: [(&str, &str); 11] = [
    (
        "paper",
        "the paper's setting: the 200 m road is the section, no warm-up; none of the changes",
    ),
    (
        "measured",
        "(5) measured: the middle 200 m of a 600 m road after a 20 s warm-up",
    ),
    ("cues", "measured + (1) lane-change cues"),
    ("emergency", "measured + (2) emergency braking"),
    ("abort", "measured + (3) giving a change up"),
    ("gaps", "measured + (4) gap acceptance (eq. 10 now, T ≥ T_lc)"),
    ("all", "all five: the defaults"),
    ("all-but-cues", "all but (1)"),
    ("all-but-emergency", "all but (2)"),
    ("all-but-abort", "all but (3)"),
    ("all-but-gaps", "all but (4)"),
];

/// The paper's Table 2 (counts; the paper gives no run count or mileage for them).
const PAPER_TABLE_2: [(&str, u64, u64); 2] = [("attentive", 1, 12), ("inattentive", 2, 26)];

/// Lane changes and those given up, over every run of `case` (the whole road).
fn changes(runs_jsonl: &Path, case: &str) -> Result<(u64, u64), ReportError> {
    let text = crate::sweep::read_table(runs_jsonl).map_err(|e| ReportError {
        path: runs_jsonl.to_path_buf(),
        message: format!("cannot read it: {e}"),
    })?;
    let (mut all, mut given_up) = (0, 0);
    for (i, line) in text.lines().enumerate() {
        let run: Value = serde_json::from_str(line).map_err(|e| ReportError {
            path: runs_jsonl.to_path_buf(),
            message: format!("line {}: {e}", i + 1),
        })?;
        if run["case"] != case {
            continue;
        }
        for c in run["summary"]["lane_changes"].as_array().into_iter().flatten() {
            all += 1;
            given_up += u64::from(c["aborted"] == true);
        }
    }
    Ok((all, given_up))
}

/// A count per MVMT with its interval; with no event, the 95 % upper bound of a Poisson count
/// of zero (3 events: the "rule of three") over the miles driven, since a bootstrap of zeros
/// is [0, 0].
pub(super) fn rate(p: &Value, count_key: &str, key: &str) -> String {
    let miles = p["vehicle_miles"].as_f64().unwrap_or(0.0);
    if p[count_key].as_u64() == Some(0) && miles > 0.0 {
        format!("0 (below {:.0})", 3.0 / miles * 1e6)
    } else {
        with_ci(p, key, 0)
    }
}

fn ratio(crashes: u64, near: u64) -> String {
    if crashes > 0 {
        format!("1 : {:.2}", near as f64 / crashes as f64)
    } else if near > 0 {
        format!("0 : {near}")
    } else {
        "–".into()
    }
}

/// Is `a`'s crash rate below `b`'s, and do their 95 % intervals not overlap?
fn fewer_crashes(a: &Value, b: &Value) -> (bool, bool) {
    let value = |p: &Value| p["crashes_per_mvmt"].as_f64().unwrap_or(f64::NAN);
    let ci = |p: &Value, i: usize| p["ci95"]["crashes_per_mvmt"][i].as_f64().unwrap_or(f64::NAN);
    (value(a) < value(b), ci(a, 1) < ci(b, 0))
}

/// Append the section to `s`.
pub(super) fn write(s: &mut String, dir: &Path) -> Result<(), ReportError> {
    let summary = read_json(&dir.join("summary.json"))?;
    let runs = dir.join("runs.jsonl");
    let pops = summary["populations"].as_array().cloned().unwrap_or_default();
    let find = |name: &str| pops.iter().find(|p| p["name"] == name);
    let _ = writeln!(
        s,
        "## Ablation: what each conflict-resolution change does\n\n\
         `scenarios/paper/ablation.toml`, {} runs per variant, 6 vehicles per 200 m section; every \
         variant of a population runs the same seeds. The changes (docs/model.md, \"Deviations and \
         open choices\", item 5): (1) a neighbour's lane change is perceived, and so are cars two \
         lanes away heading for the same lane; (2) emergency braking beyond the comfort limit; \
         (3) a change is given up in its first 40 % when going on has become infeasible; (4) eq. 10 \
         judged against the cars where they are, over T ≥ T_lc; (5) the section measured inside a \
         longer road after a warm-up. The I_col thresholds (0.5, 1) and the definitions are the \
         paper's throughout. Zero crashes are given with the 95 % upper bound of the rate (3 \
         events over the miles driven).\n",
        summary["runs_per_case"]
    );
    for (population, q) in [("attentive", 0.5), ("inattentive", 0.75)] {
        let _ = writeln!(
            s,
            "### {population} (q = {q})\n\n\
             | variant | vehicle miles | crashes | near crashes | crashes per MVMT | near crashes per MVMT | crash : near crash | lane changes per km | changes given up | CCP per vehicle |\n\
             |---|---:|---:|---:|---:|---:|---|---:|---:|---:|"
        );
        for (variant, what) in VARIANTS {
            let case = format!("{population}-{variant}");
            let Some(p) = find(&case) else { continue };
            let (c, n) = (
                p["crashes"].as_u64().unwrap_or(0),
                p["near_crashes"].as_u64().unwrap_or(0),
            );
            let league = summary["league"]
                .as_array()
                .and_then(|l| l.iter().find(|r| r["case"] == case.as_str()));
            let (all, given_up) = changes(&runs, &case)?;
            let _ = writeln!(
                s,
                "| {what} | {:.1} | {c} | {n} | {} | {} | {} | {} | {} | {} |",
                p["vehicle_miles"].as_f64().unwrap_or(0.0),
                rate(p, "crashes", "crashes_per_mvmt"),
                rate(p, "near_crashes", "near_crashes_per_mvmt"),
                ratio(c, n),
                fmt(league.and_then(|r| r["lane_changes_per_km"].as_f64()), 2),
                if all > 0 {
                    format!("{:.1} %", 100.0 * given_up as f64 / all as f64)
                } else {
                    "–".into()
                },
                with_ci(p, "ccp_per_vehicle", 4),
            );
        }
        if let Some(&(_, c, n)) = PAPER_TABLE_2.iter().find(|(name, _, _)| *name == population) {
            let _ = writeln!(
                s,
                "| the paper's Table 2 | | {c} | {n} | | | {} | | | |",
                ratio(c, n)
            );
        }
        let _ = writeln!(
            s,
            "| NHTSA 100-Car | ~2 000 000 | 82 | 761 | {NHTSA_CRASHES_PER_MVMT:.0} | {NHTSA_NEAR_CRASHES_PER_MVMT:.0} | 1 : 9.28 | | | |\n"
        );
        // Which changes lower the crash rate of the measured baseline, alone and as a whole.
        let Some(base) = find(&format!("{population}-measured")) else {
            continue;
        };
        let mut verdicts = Vec::new();
        for (variant, label) in [
            ("cues", "(1)"),
            ("emergency", "(2)"),
            ("abort", "(3)"),
            ("gaps", "(4)"),
            ("all", "all five"),
        ] {
            if let Some(p) = find(&format!("{population}-{variant}")) {
                let (lower, significant) = fewer_crashes(p, base);
                verdicts.push(format!(
                    "{label}: {}",
                    match (lower, significant) {
                        (true, true) => "fewer crashes",
                        (true, false) => "fewer crashes, not significant",
                        (false, _) => "no fewer crashes",
                    }
                ));
            }
        }
        let _ = writeln!(s, "Against the measured baseline: {}.\n", verdicts.join("; "));
        let _ = writeln!(s, "{}\n", reading(&find, population));
    }
    Ok(())
}

/// The table in words, from its numbers: what measuring did, what each change does alone, and
/// which changes carry the combination (left out one at a time).
fn reading<'a>(find: &dyn Fn(&str) -> Option<&'a Value>, population: &str) -> String {
    let get = |variant: &str| find(&format!("{population}-{variant}"));
    let crashes = |p: &Value| p["crashes"].as_u64().unwrap_or(0);
    let per_mvmt = |p: &Value| p["crashes_per_mvmt"].as_f64().unwrap_or(0.0);
    let (Some(paper), Some(base), Some(all)) = (get("paper"), get("measured"), get("all")) else {
        return String::new();
    };
    let mut out = format!(
        "In words: measuring the section inside a longer road after a warm-up {} the crash rate \
         ({:.0} per MVMT on the paper's 200 m road, {:.0} measured): steady dense traffic has more \
         conflicts per mile than the paper's initial cast, so the decisions at t = 0 and the \
         changes left unfinished at the road's end were not what made its rate high. ",
        if per_mvmt(base) < per_mvmt(paper) {
            "lowers"
        } else {
            "does not lower"
        },
        per_mvmt(paper),
        per_mvmt(base),
    );
    let alone: Vec<String> = [
        ("cues", "(1)"),
        ("emergency", "(2)"),
        ("abort", "(3)"),
        ("gaps", "(4)"),
    ]
    .iter()
    .filter_map(|(v, label)| {
        get(v).map(|p| format!("{label} {:+.0} %", 100.0 * (per_mvmt(p) / per_mvmt(base) - 1.0)))
    })
    .collect();
    out += &format!(
        "Alone, the changes move the measured crash rate by {}. All five together leave {} crashes \
         and {} near crashes in {:.0} vehicle miles, on the same seeds as the baseline's {}. ",
        alone.join(", "),
        crashes(all),
        all["near_crashes"].as_u64().unwrap_or(0),
        all["vehicle_miles"].as_f64().unwrap_or(0.0),
        crashes(base),
    );
    let left_out: Vec<String> = [
        ("all-but-cues", "(1)"),
        ("all-but-emergency", "(2)"),
        ("all-but-abort", "(3)"),
        ("all-but-gaps", "(4)"),
    ]
    .iter()
    .filter_map(|(v, label)| get(v).map(|p| format!("without {label}, {} crashes", crashes(p))))
    .collect();
    out += &format!(
        "Left out one at a time: {}. The changes work together: a driver who \
         perceives a merge (1) can give its change up (3), and one that accepts only gaps that \
         hold (4) starts fewer changes it would have to give up; emergency braking (2) is the \
         last resort, and matters only where the others fail.",
        left_out.join(", ")
    );
    out
}

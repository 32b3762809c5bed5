//! The sweep file: TOML in, a validated [`SweepSpec`] out, and the overrides that turn a case's
//! scenario into the scenario of one run.
//!
//! Everything that can be checked before the first run is checked here, so a typo costs
//! seconds, not a sweep: the file's own keys (serde, `deny_unknown_fields`), every case's
//! scenario as written, the case's `set` overrides applied, and every `[[vary]]` key applied
//! alone at the ends of its range (or each of its choices). Errors carry the sweep file's
//! line and column, like scenario errors ([`ScenarioError`], reused for its format).
//!
//! Override keys address the scenario's TOML document, not the resolved `Scenario`, so any
//! scenario key can be varied without this module knowing it: `vehicle.<id>.<field>` and
//! `prop.<id>.<field>` pick the `[[vehicle]]`/`[[prop]]` entry with that id; any other dotted
//! key is a path of tables, created as needed. The document is serialized back and parsed by
//! [`Scenario::from_str`], so the scenario's own validation applies and a run's log attaches
//! exactly the text that ran.

use std::collections::{BTreeMap, BTreeSet};
use std::ops::Range;
use std::path::{Path, PathBuf};

use laneplay::scenario::{Scenario, ScenarioError, line_col};
use laneplay::sim::{SimOptions, Simulation, derive_seed};
use rand::{Rng as _, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use toml::{Spanned, Value};

use super::files::{MAX_TOML_BYTES, read_text};
use super::overrides::{Override, OverrideError, key_path, realize};
use super::terms;

/// What `laneplay merge` needs besides the runs themselves to write the same files as the
/// sweep; stored in every shard's `shard.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct SweepMeta {
    pub name: String,
    pub description: String,
    pub seed: u64,
    pub runs_per_case: u64,
    pub cases: Vec<String>,
    /// Per case, whose run seeds it uses (`Case::seed_case`): `merge` recomputes every run's
    /// seed from these and the sweep seed.
    pub seed_cases: Vec<usize>,
    pub vary: Vec<String>,
    pub plot: Option<PlotSpec>,
}

/// `[plot]`, as written (the x expression is split when the plot is drawn).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct PlotSpec {
    pub x: String,
    pub y: String,
    pub x_label: String,
    pub y_label: String,
    pub title: String,
    pub trend: Trend,
    /// Line and column of x's and y's values in the sweep file, for errors found after the
    /// runs (a merge has no sweep file to find them in).
    pub x_at: (usize, usize),
    pub y_at: (usize, usize),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub(crate) enum Trend {
    Linear,
    Exponential,
    None,
}

/// A validated sweep file.
#[derive(Debug)]
pub(crate) struct SweepSpec {
    pub meta: SweepMeta,
    pub cases: Vec<Case>,
    pub vary: Vec<Vary>,
    /// Label for messages (the path as given) and the sweep file's text, for positions.
    pub file: String,
    pub text: String,
    /// sha256 of the sweep file, and of the sweep file followed by every case's scenario text:
    /// shards are merged only when both agree.
    pub sha256: String,
    pub inputs_sha256: String,
    /// Line and column of `runs` (1:1 without it), where a sweep too large is reported.
    pub runs_at: (usize, usize),
}

/// One `[[case]]`: a scenario with its `set` overrides applied.
#[derive(Debug)]
pub(crate) struct Case {
    pub name: String,
    pub scenario_path: PathBuf,
    /// The scenario's TOML document after `set`.
    pub doc: toml::Table,
    /// Whose run seeds the case uses: its own index, or that of the case its `seeds` names
    /// (an ablation compares variants on the same runs).
    pub seed_case: usize,
    /// Byte range of the case's name in the sweep file: where its run errors point.
    pub span: Range<usize>,
}

#[derive(Debug)]
pub(crate) struct Vary {
    pub key: String,
    pub path: Vec<String>,
    pub dist: Dist,
    /// Byte range of the key in the sweep file.
    pub span: Range<usize>,
}

#[derive(Debug, Clone)]
pub(crate) enum Dist {
    Uniform { low: f64, high: f64 },
    Normal { mean: f64, sd: f64 },
    Choice(Vec<Value>),
}

impl Case {
    /// The case's document with `overrides` applied, and the scenario it validates to
    /// (`overrides::realize`).
    pub fn realize(&self, overrides: &[Override]) -> Result<(toml::Table, Scenario), OverrideError> {
        realize(&self.doc, &self.scenario_path, overrides)
    }
}

impl Dist {
    /// One value from `rng`. The uniform and normal draws are written out rather than taken
    /// from rand's distributions so a rand upgrade cannot change every sweep's numbers.
    pub fn draw(&self, rng: &mut ChaCha8Rng) -> Value {
        let unit = |rng: &mut ChaCha8Rng| (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
        match self {
            Dist::Uniform { low, high } => Value::Float(low + (high - low) * unit(rng)),
            Dist::Normal { mean, sd } => {
                // Box-Muller; 1 - u is in (0, 1], so the logarithm is finite.
                let (u1, u2) = (1.0 - unit(rng), unit(rng));
                let z = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
                Value::Float(mean + sd * z)
            }
            Dist::Choice(values) => values[rng.random_range(0..values.len())].clone(),
        }
    }

    /// Values that must each give a valid scenario: the ends of a uniform range, the mean of a
    /// normal, every choice.
    fn probes(&self) -> Vec<Value> {
        match self {
            Dist::Uniform { low, high } => vec![Value::Float(*low), Value::Float(*high)],
            Dist::Normal { mean, .. } => vec![Value::Float(*mean)],
            Dist::Choice(values) => values.clone(),
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSweep {
    name: Option<Spanned<String>>,
    description: Option<String>,
    seed: Option<Spanned<i64>>,
    runs: Option<Spanned<i64>>,
    #[serde(default)]
    case: Vec<Spanned<RawCase>>,
    #[serde(default)]
    vary: Vec<Spanned<RawVary>>,
    plot: Option<Spanned<RawPlot>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCase {
    name: Spanned<String>,
    scenario: Spanned<String>,
    #[serde(default)]
    set: BTreeMap<Spanned<String>, Spanned<Value>>,
    seeds: Option<Spanned<String>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawVary {
    key: Spanned<String>,
    uniform: Option<Spanned<Vec<f64>>>,
    normal: Option<Spanned<RawNormal>>,
    choice: Option<Spanned<Vec<Value>>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawNormal {
    mean: f64,
    sd: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPlot {
    x: Spanned<String>,
    y: Spanned<String>,
    x_label: Option<String>,
    y_label: Option<String>,
    title: Option<String>,
    trend: Option<Spanned<String>>,
}

struct Ctx<'a> {
    text: &'a str,
    file: String,
}

impl Ctx<'_> {
    fn err(&self, span: Range<usize>, message: impl Into<String>, help: Option<&str>) -> ScenarioError {
        let (line, column) = line_col(self.text, span.start);
        ScenarioError {
            file: self.file.clone(),
            line,
            column,
            message: message.into(),
            help: help.map(str::to_owned),
        }
    }
}

/// Names that become file names (`logs/<case>-<run>.mcap`, `sweep-<name>`) are kept to a safe
/// alphabet rather than escaped, so they read the same in the shell and in the CSV.
fn safe_name(s: &str) -> bool {
    !s.is_empty()
        && !s.starts_with('.')
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
}

const NAME_HELP: &str = "use letters, digits, `-`, `_` and `.` (not first): the name is used in file names";

fn finite(ctx: &Ctx, span: Range<usize>, what: &str, x: f64) -> Result<f64, ScenarioError> {
    if x.is_finite() {
        Ok(x)
    } else {
        Err(ctx.err(span, format!("{what} must be a finite number, not {x}"), None))
    }
}

impl SweepSpec {
    pub fn from_file(path: &Path) -> Result<SweepSpec, ScenarioError> {
        let text = read_text(path, MAX_TOML_BYTES).map_err(|e| ScenarioError {
            file: path.display().to_string(),
            line: 0,
            column: 0,
            message: format!("cannot read the sweep file: {e}"),
            help: Some("check the path and that the file is readable".into()),
        })?;
        SweepSpec::from_str(&text, path)
    }

    /// Parse and validate sweep text; `path` locates the case scenarios (relative to its folder)
    /// and labels errors.
    pub fn from_str(text: &str, path: &Path) -> Result<SweepSpec, ScenarioError> {
        let ctx = Ctx {
            text,
            file: path.display().to_string(),
        };
        let raw: RawSweep = toml::from_str(text).map_err(|e| {
            let message = e
                .message()
                .trim()
                .replace('\n', "; ")
                .replace("expected i64", "expected an integer")
                .replace("expected f64", "expected a number");
            let help = if message.starts_with("unknown field") {
                Some("remove the key or correct its spelling")
            } else if message.starts_with("missing field") {
                Some("add it to this table")
            } else {
                None
            };
            ctx.err(e.span().unwrap_or(0..0), message, help)
        })?;
        let base_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();

        let name = match &raw.name {
            Some(n) if !safe_name(n.get_ref()) => {
                return Err(ctx.err(
                    n.span(),
                    format!("name `{}` is not allowed", n.get_ref()),
                    Some(NAME_HELP),
                ));
            }
            Some(n) => n.get_ref().clone(),
            None => path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .filter(|s| safe_name(s))
                .unwrap_or_else(|| "sweep".into()),
        };
        let seed = match &raw.seed {
            None => 0,
            Some(s) => u64::try_from(*s.get_ref())
                .map_err(|_| ctx.err(s.span(), "seed must be an integer >= 0", None))?,
        };
        let runs = match &raw.runs {
            None => 1,
            Some(r) if *r.get_ref() >= 1 => *r.get_ref() as u64,
            Some(r) => {
                return Err(ctx.err(
                    r.span(),
                    format!("runs = {}: a case needs at least one run", r.get_ref()),
                    Some("runs is the number of runs per case, e.g. runs = 100"),
                ));
            }
        };
        if raw.case.is_empty() {
            return Err(ctx.err(
                0..0,
                "the sweep has no [[case]]",
                Some("add one: [[case]] name = \"base\" scenario = \"my-scenario.toml\""),
            ));
        }

        // Vary keys first: they are probed against every case below.
        let mut vary = Vec::new();
        let mut seen_keys = BTreeSet::new();
        for v in &raw.vary {
            let v = v.get_ref();
            let key = v.key.get_ref().clone();
            let path = key_path(&key).map_err(|m| ctx.err(v.key.span(), m, None))?;
            if !seen_keys.insert(key.clone()) {
                return Err(ctx.err(v.key.span(), format!("key `{key}` is varied twice"), None));
            }
            let given = [v.uniform.is_some(), v.normal.is_some(), v.choice.is_some()];
            if given.iter().filter(|g| **g).count() != 1 {
                return Err(ctx.err(
                    v.key.span(),
                    format!("vary `{key}` needs exactly one distribution"),
                    Some("give one of uniform = [low, high], normal = { mean = .., sd = .. }, choice = [..]"),
                ));
            }
            let dist = if let Some(u) = &v.uniform {
                let [low, high] = u.get_ref()[..] else {
                    return Err(ctx.err(u.span(), "uniform takes two numbers: [low, high]", None));
                };
                let low = finite(&ctx, u.span(), "uniform's low end", low)?;
                let high = finite(&ctx, u.span(), "uniform's high end", high)?;
                if low > high {
                    return Err(ctx.err(
                        u.span(),
                        format!("uniform = [{low}, {high}]: the low end is above the high end"),
                        Some("write [low, high]"),
                    ));
                }
                Dist::Uniform { low, high }
            } else if let Some(n) = &v.normal {
                let RawNormal { mean, sd } = *n.get_ref();
                let mean = finite(&ctx, n.span(), "normal's mean", mean)?;
                let sd = finite(&ctx, n.span(), "normal's sd", sd)?;
                if sd < 0.0 {
                    return Err(ctx.err(n.span(), format!("normal's sd = {sd} must be >= 0"), None));
                }
                Dist::Normal { mean, sd }
            } else if let Some(c) = &v.choice {
                if c.get_ref().is_empty() {
                    return Err(ctx.err(c.span(), "choice needs at least one value", None));
                }
                if c.get_ref()
                    .iter()
                    .any(|x| x.as_float().is_some_and(|f| !f.is_finite()))
                {
                    return Err(ctx.err(c.span(), "choice values must be finite numbers", None));
                }
                Dist::Choice(c.get_ref().clone())
            } else {
                unreachable!("exactly one distribution was checked above")
            };
            vary.push(Vary {
                key,
                path,
                dist,
                span: v.key.span(),
            });
        }

        let mut cases = Vec::new();
        let mut names = BTreeSet::new();
        let mut hasher = Sha256::new();
        hasher.update(text.as_bytes());
        let mut scenarios_for_plot = Vec::new();
        for c in &raw.case {
            let c = c.get_ref();
            let cname = c.name.get_ref().clone();
            if !safe_name(&cname) {
                return Err(ctx.err(
                    c.name.span(),
                    format!("case name `{cname}` is not allowed"),
                    Some(NAME_HELP),
                ));
            }
            if !names.insert(cname.clone()) {
                return Err(ctx.err(c.name.span(), format!("two cases are named `{cname}`"), None));
            }
            let scenario_path = base_dir.join(c.scenario.get_ref());
            let at_scenario = |m: String, h: Option<&str>| ctx.err(c.scenario.span(), m, h);
            let stext = read_text(&scenario_path, MAX_TOML_BYTES).map_err(|e| {
                at_scenario(
                    format!(
                        "case `{cname}`: cannot read scenario {}: {e}",
                        scenario_path.display()
                    ),
                    Some("scenario paths are relative to the sweep file's folder"),
                )
            })?;
            let base = Scenario::from_str(&stext, Some(&scenario_path)).map_err(|e| {
                at_scenario(
                    format!("case `{cname}`: its scenario does not load:\n  {e}"),
                    None,
                )
            })?;
            // Plugins are loaded (and their configs checked) once here, from the scenario as
            // written: a missing plugin stops the sweep before any run, with positions in the
            // user's file rather than in the text rewritten with the overrides.
            Simulation::new(&base, &SimOptions::default()).map_err(|e| {
                at_scenario(format!("case `{cname}`: its scenario cannot start:\n  {e}"), None)
            })?;
            hasher.update(b"\0");
            hasher.update(stext.as_bytes());
            let doc: toml::Table = toml::from_str(&stext)
                .map_err(|e| at_scenario(format!("case `{cname}`: {}", e.message().trim()), None))?;

            // `set` in file order: a later key may refine an earlier one.
            let mut set: Vec<(&Spanned<String>, &Spanned<Value>)> = c.set.iter().collect();
            set.sort_by_key(|(k, _)| k.span().start);
            let mut paths = Vec::new();
            for (k, _) in &set {
                let p = key_path(k.get_ref()).map_err(|m| {
                    ctx.err(
                        k.span(),
                        format!("case `{cname}`: {m}"),
                        Some("in set = { .. }, quote dotted keys: set = { \"vehicle.v1.q\" = 0.5 }"),
                    )
                })?;
                paths.push(p);
            }
            let overrides: Vec<Override> = paths
                .iter()
                .zip(&set)
                .map(|(p, (_, v))| Override {
                    path: p,
                    value: v.get_ref().clone(),
                })
                .collect();
            let (doc, scenario) = realize(&doc, &scenario_path, &overrides).map_err(|e| {
                match set.get(e.index) {
                    Some((k, v)) => ctx.err(
                        k.span(),
                        format!(
                            "case `{cname}`: set `{}` = {}: {}",
                            k.get_ref(),
                            v.get_ref(),
                            e.message
                        ),
                        // `set = { vehicle.v1.q = 0.5 }` is TOML for nested tables.
                        (!k.get_ref().contains('.') && v.get_ref().is_table()).then_some(
                            "in set = { .. }, quote dotted keys: set = { \"vehicle.v1.q\" = 0.5 }",
                        ),
                    ),
                    None => at_scenario(format!("case `{cname}`: {}", e.message), None),
                }
            })?;
            if let (Some((k, _)), Err(e)) = (set.first(), Simulation::new(&scenario, &SimOptions::default()))
            {
                return Err(ctx.err(
                    k.span(),
                    format!(
                        "case `{cname}`: with its set overrides, the scenario cannot start:\n  {e}\n  note: positions in {} are those of the scenario rewritten with the overrides",
                        scenario_path.display()
                    ),
                    None,
                ));
            }
            let case = Case {
                name: cname.clone(),
                scenario_path,
                doc,
                seed_case: cases.len(),
                span: c.name.span(),
            };
            for v in &vary {
                for probe in v.dist.probes() {
                    let o = [Override {
                        path: &v.path,
                        value: probe.clone(),
                    }];
                    let at_key = |m: String| {
                        ctx.err(
                            v.span.clone(),
                            format!("case `{cname}`: vary `{}` = {probe}: {m}", v.key),
                            None,
                        )
                    };
                    let (_, probed) = case.realize(&o).map_err(|e| at_key(e.message))?;
                    // A varied plugin or config is loaded here too, not first in run 57.
                    Simulation::new(&probed, &SimOptions::default()).map_err(|e| {
                        at_key(format!(
                            "the scenario cannot start:\n  {e}\n  note: positions in {} are those of the scenario rewritten with the overrides",
                            case.scenario_path.display()
                        ))
                    })?;
                }
            }
            scenarios_for_plot.push(scenario);
            cases.push(case);
        }
        for (i, c) in raw.case.iter().enumerate() {
            let Some(seeds) = &c.get_ref().seeds else { continue };
            let Some(j) = cases.iter().position(|k: &Case| k.name == *seeds.get_ref()) else {
                let known: Vec<&str> = cases.iter().map(|k| k.name.as_str()).collect();
                return Err(ctx.err(
                    seeds.span(),
                    format!(
                        "seeds = `{}` names no case; the cases are {}",
                        seeds.get_ref(),
                        known.join(", ")
                    ),
                    Some("seeds names the case whose run seeds this one reuses"),
                ));
            };
            cases[i].seed_case = cases[j].seed_case;
        }
        // The first run of each case, as it will run: a draw can break a scenario that both
        // ends of the range did not (a normal's tail, two keys together).
        let at = Located {
            file: &ctx.file,
            text,
            vary: &vary,
        };
        for case in &cases {
            let run_seed = run_seed(seed, case.seed_case, 0);
            let o = draws(&vary, run_seed);
            case.realize(&o)
                .map_err(|e| realize_error(&at, case, 0, run_seed, &o, e))?;
        }

        let plot = match &raw.plot {
            None => None,
            Some(p) => {
                let p = p.get_ref();
                let trend = match p.trend.as_ref().map(|t| t.get_ref().as_str()) {
                    None | Some("none") => Trend::None,
                    Some("linear") => Trend::Linear,
                    Some("exponential") => Trend::Exponential,
                    Some(other) => {
                        let span = p.trend.as_ref().map_or(0..0, |t| t.span());
                        return Err(ctx.err(
                            span,
                            format!("trend `{other}` is not known"),
                            Some(
                                "use \"linear\", \"exponential\" (y = a e^(b x), fitted on ln y) or \"none\"",
                            ),
                        ));
                    }
                };
                let x_terms = split_difference(p.x.get_ref());
                if x_terms.iter().any(|t| t.is_empty()) || p.y.get_ref().trim().is_empty() {
                    return Err(ctx.err(
                        p.x.span(),
                        "plot needs x (a run column, or `a - b`) and y (a summary value)",
                        None,
                    ));
                }
                let vary_terms: Vec<terms::VaryTerm> = vary
                    .iter()
                    .map(|v| terms::VaryTerm {
                        key: &v.key,
                        choices: match &v.dist {
                            Dist::Choice(c) => Some(c),
                            _ => None,
                        },
                    })
                    .collect();
                let case_terms: Vec<(&str, &Scenario)> = cases
                    .iter()
                    .map(|c| c.name.as_str())
                    .zip(&scenarios_for_plot)
                    .collect();
                for (term, span) in x_terms
                    .iter()
                    .map(|t| (*t, p.x.span()))
                    .chain([(p.y.get_ref().trim(), p.y.span())])
                {
                    terms::check(term, &vary_terms, &case_terms).map_err(|m| ctx.err(span, m, None))?;
                }
                Some(PlotSpec {
                    x: p.x.get_ref().clone(),
                    y: p.y.get_ref().trim().to_owned(),
                    x_label: p.x_label.clone().unwrap_or_else(|| p.x.get_ref().clone()),
                    y_label: p.y_label.clone().unwrap_or_else(|| p.y.get_ref().clone()),
                    title: p.title.clone().unwrap_or_else(|| match &raw.description {
                        Some(d) if !d.is_empty() => format!("{name}: {d}"),
                        _ => name.clone(),
                    }),
                    trend,
                    x_at: line_col(text, p.x.span().start),
                    y_at: line_col(text, p.y.span().start),
                })
            }
        };

        Ok(SweepSpec {
            meta: SweepMeta {
                name,
                description: raw.description.clone().unwrap_or_default(),
                seed,
                runs_per_case: runs,
                cases: cases.iter().map(|c| c.name.clone()).collect(),
                seed_cases: cases.iter().map(|c| c.seed_case).collect(),
                vary: vary.iter().map(|v| v.key.clone()).collect(),
                plot,
            },
            cases,
            vary,
            file: ctx.file.clone(),
            text: text.to_owned(),
            sha256: hex(&Sha256::digest(text.as_bytes())),
            inputs_sha256: hex(&hasher.finalize()),
            runs_at: raw
                .runs
                .as_ref()
                .map_or((1, 1), |r| line_col(text, r.span().start)),
        })
    }

    /// Keep only the cases named (`laneplay sweep --case`), in the file's order. A case keeps its
    /// seeds (from its place in the file, or from the case its `seeds` names, kept or not), so its
    /// runs are exactly its runs in the whole sweep (the bootstrap's resamples, seeded by a case's
    /// place among the cases run, are others). `meta.seed_cases` then still counts in the file's
    /// cases, which is why a selection is never a shard (`--case` conflicts with them).
    pub fn keep_cases(&mut self, names: &[String]) -> Result<(), String> {
        if let Some(missing) = names.iter().find(|n| !self.meta.cases.contains(n)) {
            return Err(format!(
                "--case {missing}: {} has no case of that name\n  help: its cases are {}",
                self.file,
                self.meta.cases.join(", ")
            ));
        }
        let keep = |name: &String| names.contains(name);
        self.cases.retain(|c| keep(&c.name));
        (self.meta.cases, self.meta.seed_cases) = self
            .meta
            .cases
            .iter()
            .zip(&self.meta.seed_cases)
            .filter(|(name, _)| keep(name))
            .map(|(name, seeds)| (name.clone(), *seeds))
            .unzip();
        Ok(())
    }
}

/// `a - b` -> [a, b]; anything else -> [x]. The minus needs spaces around it, because keys and
/// pair names contain hyphens (`pair_peak_icol.v1-v2`).
pub(crate) fn split_difference(x: &str) -> Vec<&str> {
    match x.split_once(" - ") {
        Some((a, b)) => vec![a.trim(), b.trim()],
        None => vec![x.trim()],
    }
}

/// The seed of run `run` of the case whose seeds are `case`'s (docs/experiments.md, "Seeds").
pub(crate) fn run_seed(sweep_seed: u64, case: usize, run: u64) -> u64 {
    derive_seed(derive_seed(sweep_seed, case as u64 + 1), run + 1)
}

/// A run's `[[vary]]` values, drawn in order from a ChaCha8 stream seeded with its seed.
pub(crate) fn draws(vary: &[Vary], seed: u64) -> Vec<Override<'_>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    vary.iter()
        .map(|v| Override {
            path: &v.path,
            value: v.dist.draw(&mut rng),
        })
        .collect()
}

/// A case's scenario that does not validate with one run's drawn values, located at the
/// `[[vary]]` key whose value broke it (or at the case, when no single one did).
pub(crate) fn realize_error(
    at: &Located,
    case: &Case,
    run: u64,
    seed: u64,
    overrides: &[Override],
    e: OverrideError,
) -> ScenarioError {
    let span = at.vary.get(e.index).map_or(case.span.start, |v| v.span.start);
    let what = match (at.vary.get(e.index), overrides.get(e.index)) {
        (Some(v), Some(o)) => format!(" vary `{}` = {}:", v.key, o.value),
        _ => String::new(),
    };
    at.err(
        span,
        format!(
            "case `{}` run {run} (seed {seed}):{what} {}",
            case.name, e.message
        ),
        Some("narrow the [[vary]] range so every drawn value gives a valid scenario"),
    )
}

/// What a located error needs: the sweep file's label and text, and the vary keys.
pub(crate) struct Located<'a> {
    pub file: &'a str,
    pub text: &'a str,
    pub vary: &'a [Vary],
}

impl Located<'_> {
    pub fn err(&self, offset: usize, message: String, help: Option<&str>) -> ScenarioError {
        let (line, column) = laneplay::scenario::line_col(self.text, offset);
        ScenarioError {
            file: self.file.to_owned(),
            line,
            column,
            message,
            help: help.map(str::to_owned),
        }
    }
}

pub(crate) fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_stay_in_range_and_are_seeded() {
        let u = Dist::Uniform {
            low: 100.0,
            high: 150.0,
        };
        let mut a = ChaCha8Rng::seed_from_u64(7);
        let mut b = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..1000 {
            let x = u.draw(&mut a).as_float().unwrap();
            assert!((100.0..150.0).contains(&x));
            assert_eq!(Some(x), u.draw(&mut b).as_float());
        }
        let n = Dist::Normal { mean: 10.0, sd: 2.0 };
        let xs: Vec<f64> = (0..20000).map(|_| n.draw(&mut a).as_float().unwrap()).collect();
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let sd = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64).sqrt();
        assert!(
            (mean - 10.0).abs() < 0.05 && (sd - 2.0).abs() < 0.05,
            "{mean} {sd}"
        );
    }
}

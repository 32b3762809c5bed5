//! `[traffic]`: the density held by inflow and outflow, spawn speeds and lanes, the safe gap and
//! who drives (`[[traffic.population]]` shares), checked (docs/model.md, "Props and traffic runs").

use toml::Spanned;

use super::limits::{self, Limit};
use super::located::{Ctx, Result};
use super::raw::RawTraffic;
use super::types::{Arrivals, DEFAULT_Q, PopulationEntry, SafeGap, SpeedDist, TrafficSpec};
use super::units::num;
use super::values::{VehicleTypes, check_q, config_to_json};

pub(super) fn resolve_traffic(
    ctx: &Ctx,
    raw: &Spanned<RawTraffic>,
    lanes: u32,
    types: &VehicleTypes,
) -> Result<TrafficSpec> {
    let t = raw.get_ref();
    let whole = |v: &Spanned<i64>, what: &str, help: &str, limit: &Limit| -> Result<u32> {
        match u32::try_from(*v.get_ref()) {
            Ok(n) if n >= 1 => {
                let what = format!("[traffic] `{what}`");
                Ok(ctx.within(v.span(), f64::from(n), limit, &what)? as u32)
            }
            _ => Err(ctx.err(
                v.span(),
                format!(
                    "[traffic] `{what}` must be a whole number of at least 1, not {}",
                    v.get_ref()
                ),
                Some(help.into()),
            )),
        }
    };
    // Without a density, the entries' flows bring the traffic (checked with the entries).
    let density = match &t.density {
        Some(d) => whole(
            d,
            "density",
            "the number of vehicles kept on the road, e.g. 6",
            &limits::DENSITY,
        )?,
        None => 0,
    };
    let arrivals = match &t.arrivals {
        None => Arrivals::Uniform,
        Some(a) => match a.get_ref().as_str() {
            "uniform" => Arrivals::Uniform,
            "poisson" => Arrivals::Poisson,
            other => {
                return Err(ctx.err(
                    a.span(),
                    format!("[traffic] `arrivals` is \"uniform\" or \"poisson\", not \"{other}\""),
                    Some("uniform: equal headways of 3600 / flow s, as SUMO's vehsPerHour".into()),
                ));
            }
        },
    };
    let groups = match &t.groups {
        Some(g) => whole(
            g,
            "groups",
            "a run ends after density × groups vehicles have left",
            &limits::GROUPS,
        )?,
        None => 1,
    };
    let d = t.spawn_speed.get_ref();
    let spawn_speed = match (&d.fixed, &d.uniform, &d.normal) {
        (Some(v), None, None) => SpeedDist::Fixed(ctx.speed(v, "[traffic] `spawn_speed.fixed`")?),
        (None, Some(range), None) if range.len() == 2 => {
            let lo = ctx.speed(&range[0], "[traffic] `spawn_speed.uniform`")?;
            let hi = ctx.speed(&range[1], "[traffic] `spawn_speed.uniform`")?;
            if hi < lo {
                return Err(ctx.err(
                    t.spawn_speed.span(),
                    "[traffic] `spawn_speed.uniform` must be [low, high] with low <= high",
                    None,
                ));
            }
            SpeedDist::Uniform(lo, hi)
        }
        (None, None, Some(n)) => SpeedDist::Normal {
            mean_mps: ctx.speed(&n.mean, "[traffic] `spawn_speed.normal.mean`")?,
            sd_mps: ctx.speed(&n.sd, "[traffic] `spawn_speed.normal.sd`")?,
            min_mps: match &n.min {
                Some(m) => ctx.speed(m, "[traffic] `spawn_speed.normal.min`")?.max(1.0),
                None => 1.0,
            },
        },
        _ => {
            return Err(ctx.err(
                t.spawn_speed.span(),
                "[traffic] `spawn_speed` needs exactly one of `fixed`, `uniform = [low, high]` or `normal = { mean, sd }`",
                Some("e.g. spawn_speed = { uniform = [\"90 km/h\", \"120 km/h\"] }".into()),
            ));
        }
    };
    let lanes_allowed = match &t.lanes {
        None => (1..=lanes).collect(),
        Some(l) => {
            let mut out = Vec::new();
            for &lane in l.get_ref() {
                match u32::try_from(lane) {
                    Ok(v) if (1..=lanes).contains(&v) && !out.contains(&v) => out.push(v),
                    _ => {
                        return Err(ctx.err(
                            l.span(),
                            format!(
                                "[traffic] `lanes` must list distinct lanes of 1..={lanes}, found {lane}"
                            ),
                            None,
                        ));
                    }
                }
            }
            if out.is_empty() {
                return Err(ctx.err(l.span(), "[traffic] `lanes` must not be empty", None));
            }
            out
        }
    };
    let mut safe_gap = SafeGap::default();
    if let Some(g) = &t.safe_gap {
        for (field, target, limit) in [
            (
                &g.standstill,
                &mut safe_gap.standstill_m,
                &limits::SAFE_GAP_STANDSTILL,
            ),
            (&g.headway, &mut safe_gap.headway_s, &limits::SAFE_GAP_TIME),
            (&g.closing, &mut safe_gap.closing_s, &limits::SAFE_GAP_TIME),
        ] {
            if let Some(v) = field {
                let x = ctx.finite(v, "[traffic] `safe_gap`")?;
                if x < 0.0 {
                    return Err(ctx.err(v.span(), "[traffic] `safe_gap` terms must not be negative", None));
                }
                *target = ctx.within(v.span(), x, limit, "[traffic] `safe_gap` term")?;
            }
        }
    }
    if t.population.is_empty() {
        return Err(ctx.err(
            raw.span(),
            "[traffic] needs at least one [[traffic.population]] entry: who drives the new vehicles",
            Some("e.g. [[traffic.population]] share = 1.0, plugin = \"stackelberg\", q = 0.5".into()),
        ));
    }
    let mut population = Vec::new();
    let mut total = 0.0;
    for (i, entry) in t.population.iter().enumerate() {
        let p = entry.get_ref();
        let who = format!("traffic population {}", i + 1);
        let share = ctx.finite(&p.share, &format!("{who}: `share`"))?;
        if !(share > 0.0 && share <= 1.0) {
            return Err(ctx.err(
                p.share.span(),
                format!("{who}: `share` must be in (0, 1], not {}", num(share)),
                None,
            ));
        }
        total += share;
        if p.plugin.get_ref().trim().is_empty() {
            return Err(ctx.err(
                p.plugin.span(),
                format!("{who}: `plugin` must not be empty"),
                None,
            ));
        }
        let (vehicle_type, params) = types.get(ctx, &p.vehicle_type, &who)?;
        population.push(PopulationEntry {
            share,
            plugin: p.plugin.get_ref().clone(),
            q: match &p.q {
                Some(q) => check_q(ctx, q, &who)?,
                None => DEFAULT_Q,
            },
            config_json: config_to_json(ctx, p.config.as_ref(), &who)?,
            vehicle_type,
            params,
            dynamics: match &p.dynamics {
                Some(d) => Some(super::dynamics::resolve(ctx, d, &who)?),
                None => None,
            },
            span: ctx.source_span(entry.span()),
        });
    }
    if (total - 1.0).abs() > 1e-6 {
        return Err(ctx.err(
            raw.span(),
            format!("[traffic] population shares add up to {}, not 1", num(total)),
            Some("give each entry's fraction of the new vehicles, e.g. 0.5 and 0.5".into()),
        ));
    }
    Ok(TrafficSpec {
        density,
        density_at: ctx.source_span(t.density.as_ref().map_or(raw.span(), |d| d.span())),
        groups,
        spawn_speed,
        lanes: lanes_allowed,
        safe_gap,
        population,
        entries: Vec::new(),
        routes: Vec::new(),
        arrivals,
    })
}

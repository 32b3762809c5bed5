//! `[road]`: the straight highway (`lanes`, `lane_width`, `length`), or with `opendrive =
//! "roads/x.xodr"` a road network. The file is read (path
//! relative to the scenario's folder) and checked by `crate::opendrive`, whose located error
//! is shown under the scenario's own; vehicles are placed by road, lane number and s. What a
//! network run does not have yet (traffic inflow, props, `[measure]`) is refused here, at the
//! table that asks for it.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use toml::Spanned;

use super::limits;
use super::located::{Ctx, Result};
use super::raw::{RawRoad, RawScenario, RawVehicle};
use super::types::{DEFAULT_LANE_WIDTH_M, DEFAULT_LANES, DEFAULT_ROAD_LENGTH_M, NetworkSpec, RoadSpec};
use super::units::num;
use crate::road::Network;

/// The network `[road] opendrive` names, if it names one.
pub(super) fn resolve_network(
    ctx: &Ctx,
    raw: &RawScenario,
    path: Option<&Path>,
) -> Result<Option<NetworkSpec>> {
    let Some(road) = raw.road.as_ref() else {
        return Ok(None);
    };
    let Some(file) = road.opendrive.as_ref() else {
        return Ok(None);
    };
    refuse_straight_keys(ctx, road)?;
    let written = file.get_ref().clone();
    let folder = path
        .and_then(Path::parent)
        .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
    let opened = folder.join(&written);
    let read = crate::opendrive::read_file(&opened).map_err(|e| {
        ctx.err(
            file.span(),
            format!("[road] `opendrive`: the road file cannot be used:\n  {e}"),
            Some("the path is relative to the scenario's folder; docs/roads.md lists what is read".into()),
        )
    })?;
    let network = read.network;
    let drivable = network.roads.iter().enumerate().any(|(r, road)| {
        road.lanes
            .sections
            .iter()
            .enumerate()
            .any(|(k, sec)| !network.driving_lanes(r, k, sec.s).is_empty())
    });
    if !drivable {
        return Err(ctx.err(
            file.span(),
            format!("[road] `opendrive`: \"{written}\" has no lane to drive on"),
            Some("vehicles drive on the right-hand lanes of a driving type (docs/roads.md)".into()),
        ));
    }
    if let Some(t) = raw.traffic.as_ref() {
        return Err(not_yet(
            ctx,
            t.span(),
            "[traffic]",
            "place the vehicles with [[vehicle]] tables",
        ));
    }
    if let Some(p) = raw.prop.first() {
        return Err(not_yet(
            ctx,
            p.span(),
            "[[prop]]",
            "use a [[vehicle]] with the idm plugin",
        ));
    }
    if let Some(m) = raw.measure.as_ref() {
        return Err(not_yet(
            ctx,
            m.span(),
            "[measure]",
            "leave it out: the whole run is counted",
        ));
    }
    Ok(Some(NetworkSpec {
        file: written,
        opened,
        network: Arc::new(network),
        notices: read.notices.iter().map(|n| n.to_string()).collect(),
    }))
}

fn not_yet(ctx: &Ctx, span: std::ops::Range<usize>, what: &str, help: &str) -> super::ScenarioError {
    ctx.err(
        span,
        format!("{what} is not available on an OpenDRIVE road yet (issue 26 brings it)"),
        Some(help.into()),
    )
}

/// `lanes`, `lane_width` and `length` describe the straight highway: beside `opendrive` they
/// would be ignored, so they are refused.
fn refuse_straight_keys(ctx: &Ctx, road: &RawRoad) -> Result<()> {
    let spans = [
        ("lanes", road.lanes.as_ref().map(Spanned::span)),
        ("lane_width", road.lane_width.as_ref().map(Spanned::span)),
        ("length", road.length.as_ref().map(Spanned::span)),
    ];
    for (key, span) in spans {
        if let Some(span) = span {
            return Err(ctx.err(
                span,
                format!("[road] `{key}` and `opendrive` do not go together: the road file gives the lanes"),
                Some(format!("remove `{key}`")),
            ));
        }
    }
    Ok(())
}

/// The lane count and width plugins are created with: the most lanes driven side by side
/// anywhere, and the width of the first one driven at the start of the first road that has one.
pub(super) fn road_spec_of(network: &Network) -> RoadSpec {
    let mut lanes = 1;
    let mut width = None;
    let mut length: f64 = 0.0;
    for (r, road) in network.roads.iter().enumerate() {
        length = length.max(road.length);
        for (k, sec) in road.lanes.sections.iter().enumerate() {
            let ids = network.driving_lanes(r, k, sec.s);
            lanes = lanes.max(ids.len() as u32);
            if width.is_none()
                && let Some(&id) = ids.first()
            {
                width = Some(road.lanes.width(k, id, sec.s));
            }
        }
    }
    RoadSpec {
        lanes,
        lane_width_m: width.unwrap_or(3.5),
        length_m: length,
    }
}

/// A `[[vehicle]]` on the network: its road (the `road` key, or the first road not inside a
/// junction), `x` as s along it, its lane number among the lanes driven there.
pub(super) fn place_vehicle(
    ctx: &Ctx,
    v: &RawVehicle,
    who: &str,
    spec: &NetworkSpec,
) -> Result<(usize, u32, f64)> {
    let net = &spec.network;
    let r = match &v.road {
        Some(id) => net.road_index(id.get_ref()).ok_or_else(|| {
            let ids: Vec<&str> = net.roads.iter().map(|r| r.id.as_str()).take(12).collect();
            ctx.err(
                id.span(),
                format!("{who}: \"{}\" is not a road of {}", id.get_ref(), spec.file),
                Some(format!("its roads are {}", ids.join(", "))),
            )
        })?,
        None => net.roads.iter().position(|r| r.junction.is_none()).unwrap_or(0),
    };
    let road = &net.roads[r];
    let s = ctx.finite(&v.x, &format!("{who}: `x`"))?;
    if !(0.0..=road.length).contains(&s) {
        return Err(ctx.err(
            v.x.span(),
            format!(
                "{who} is off its road: x = {} m, but road \"{}\" runs from s = 0 to s = {} m",
                num(s),
                road.id,
                num(road.length)
            ),
            Some("on an OpenDRIVE road, `x` is s along the vehicle's `road`".into()),
        ));
    }
    let section = road.lanes.section_at(s);
    let lanes = net.driving_lanes(r, section, s);
    let lane = *v.lane.get_ref();
    match u32::try_from(lane) {
        Ok(l) if l >= 1 && l as usize <= lanes.len() => Ok((r, l, s)),
        _ => Err(ctx.err(
            v.lane.span(),
            format!(
                "{who}: lane {lane} is not driven at s = {} m of road \"{}\", which has lanes 1..={} there (1 = leftmost)",
                num(s),
                road.id,
                lanes.len()
            ),
            Some("lanes are numbered from the left among the right-hand driving lanes".into()),
        )),
    }
}

/// `road` on the straight highway, which is one road: refused.
pub(super) fn refuse_road_key(ctx: &Ctx, v: &RawVehicle, who: &str) -> Result<()> {
    match &v.road {
        Some(r) => Err(ctx.err(
            r.span(),
            format!("{who}: `road` names a road of an OpenDRIVE file, and [road] has no `opendrive`"),
            Some("remove `road`: the straight highway is one road".into()),
        )),
        None => Ok(()),
    }
}

/// `[road]`.
pub(super) fn resolve_road(ctx: &Ctx, raw: Option<&RawRoad>) -> Result<RoadSpec> {
    let default = RawRoad::default();
    let road_raw = raw.unwrap_or(&default);
    let lanes = match &road_raw.lanes {
        Some(v) => match u32::try_from(*v.get_ref()) {
            Ok(l) if l >= 1 => ctx.within(v.span(), f64::from(l), &limits::LANES, "`lanes`")? as u32,
            _ => {
                return Err(ctx.err(
                    v.span(),
                    format!("`lanes` must be at least 1, not {}", v.get_ref()),
                    Some("the number of lanes of the road, e.g. 3".to_owned()),
                ));
            }
        },
        None => DEFAULT_LANES,
    };
    let road = RoadSpec {
        lanes,
        lane_width_m: match &road_raw.lane_width {
            Some(v) => {
                let w = ctx.positive(v, "`lane_width`", "the lane width is in metres, e.g. 3.3")?;
                ctx.within(v.span(), w, &limits::LANE_WIDTH, "`lane_width`")?
            }
            None => DEFAULT_LANE_WIDTH_M,
        },
        length_m: match &road_raw.length {
            Some(v) => {
                let l = ctx.positive(v, "`length`", "the road length is in metres, e.g. 1000.0")?;
                ctx.within(v.span(), l, &limits::ROAD_LENGTH, "`length`")?
            }
            None => DEFAULT_ROAD_LENGTH_M,
        },
    };
    Ok(road)
}

//! A decoded message of our own topics as a flat list of (field path, value), so two messages
//! can be walked side by side and the first field that differs named: `vehicles[1](v2).speed`.
//! Every other topic (Foxglove's, plugin traces) is compared as bytes.

use prost::Message as _;

use super::format::topic;
use super::schema as pb;

#[derive(Debug, Clone, PartialEq)]
pub(super) enum Val {
    F(f64),
    U(u64),
    I(i64),
    B(bool),
    S(String),
}

impl std::fmt::Display for Val {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            // `{:?}` prints the shortest text that reads back as the same f64, so two values
            // that differ in the last bit never print alike.
            Val::F(x) => write!(f, "{x:?}"),
            Val::U(x) => write!(f, "{x}"),
            Val::I(x) => write!(f, "{x}"),
            Val::B(x) => write!(f, "{x}"),
            Val::S(x) => write!(f, "{x:?}"),
        }
    }
}

pub(super) fn same(a: &Val, b: &Val, tolerance: f64) -> bool {
    match (a, b) {
        (Val::F(x), Val::F(y)) => x == y || (x.is_nan() && y.is_nan()) || (x - y).abs() <= tolerance,
        _ => a == b,
    }
}

pub(super) struct Field {
    pub path: String,
    pub vehicle: Option<String>,
    pub val: Val,
}

/// A decoded message as a flat list of (path, value), in a fixed order. A repeated field gives
/// its length before its elements and an optional one its presence before its fields, so while
/// the values agree the paths of A and B stay aligned and a plain walk finds the first difference.
#[derive(Default)]
pub(super) struct Flat {
    pub step: Option<u64>,
    pub fields: Vec<Field>,
    prefix: String,
    vehicle: Option<String>,
}

impl Flat {
    fn put(&mut self, name: &str, val: Val) {
        self.fields.push(Field {
            path: format!("{}{name}", self.prefix),
            vehicle: self.vehicle.clone(),
            val,
        });
    }
    fn f(&mut self, name: &str, v: f64) {
        self.put(name, Val::F(v));
    }
    fn u(&mut self, name: &str, v: u64) {
        self.put(name, Val::U(v));
    }
    fn i(&mut self, name: &str, v: i64) {
        self.put(name, Val::I(v));
    }
    fn b(&mut self, name: &str, v: bool) {
        self.put(name, Val::B(v));
    }
    fn s(&mut self, name: &str, v: &str) {
        self.put(name, Val::S(v.to_string()));
    }
    /// `name[i](label).field` for each item; `is_vehicle` makes the label the vehicle reported.
    fn list<T>(
        &mut self,
        name: &str,
        items: &[T],
        label: impl Fn(&T) -> String,
        is_vehicle: bool,
        mut each: impl FnMut(&mut Flat, &T),
    ) {
        self.u(&format!("{name}.len"), items.len() as u64);
        for (i, item) in items.iter().enumerate() {
            let l = label(item);
            let saved = (self.prefix.clone(), self.vehicle.clone());
            self.prefix = format!("{}{name}[{i}]({l}).", saved.0);
            if is_vehicle {
                self.vehicle = Some(l);
            }
            each(self, item);
            (self.prefix, self.vehicle) = saved;
        }
    }
    fn nested<T>(&mut self, name: &str, item: Option<&T>, each: impl FnOnce(&mut Flat, &T)) {
        self.b(&format!("{name}.present"), item.is_some());
        if let Some(item) = item {
            let saved = self.prefix.clone();
            self.prefix = format!("{saved}{name}.");
            each(self, item);
            self.prefix = saved;
        }
    }
}

fn flat_vehicles(m: &pb::VehicleStates) -> Flat {
    let mut f = Flat {
        step: Some(m.step),
        ..Default::default()
    };
    f.f("t", m.t);
    f.u("step", m.step);
    f.list(
        "vehicles",
        &m.vehicles,
        |v| v.id.clone(),
        true,
        |f, v| {
            f.s("id", &v.id);
            f.u("lane", v.lane.into());
            f.u("target_lane", v.target_lane.into());
            f.f("x", v.x);
            f.f("y", v.y);
            f.f("heading", v.heading);
            f.f("speed", v.speed);
            f.f("lateral_speed", v.lateral_speed);
            f.f("yaw_rate", v.yaw_rate);
            f.f("accel", v.accel);
            f.f("steer", v.steer);
            f.f("q", v.q);
            f.b("lane_change_active", v.lane_change_active);
            f.f("lane_change_progress", v.lane_change_progress);
            f.f("icol", v.icol);
            f.f("peak_icol", v.peak_icol);
            f.s("plugin", &v.plugin);
            f.f("length", v.length);
            f.f("width", v.width);
        },
    );
    f
}

fn flat_decisions(m: &pb::DecisionTick) -> Flat {
    let mut f = Flat {
        step: Some(m.step),
        ..Default::default()
    };
    f.f("t", m.t);
    f.u("step", m.step);
    f.list(
        "decisions",
        &m.decisions,
        |d| d.vehicle.clone(),
        true,
        |f, d| {
            f.s("vehicle", &d.vehicle);
            f.s("plugin", &d.plugin);
            f.u("target_lane", d.target_lane.into());
            f.i("long_mode", d.long_mode.into());
            f.f("long_value", d.long_value);
            f.f("lane_change_duration", d.lane_change_duration);
            f.b("abort_lane_change", d.abort_lane_change);
            f.nested("observation", d.observation.as_ref(), |f, o| {
                f.u("lane", o.lane.into());
                f.u("target_lane", o.target_lane.into());
                f.b("lane_change_active", o.lane_change_active);
                f.b("returning", o.returning);
                f.f("x", o.x);
                f.f("y", o.y);
                f.f("heading", o.heading);
                f.f("speed", o.speed);
                f.f("accel", o.accel);
                f.f("q", o.q);
                f.f("desired_speed", o.desired_speed);
                f.f("visibility", o.visibility);
                for (name, list) in [("neighbors", &o.neighbors), ("merging", &o.merging)] {
                    f.list(name, list, |n| n.vehicle.clone(), false, flat_neighbor);
                }
            });
        },
    );
    f
}

fn flat_neighbor(f: &mut Flat, n: &pb::Neighbor) {
    f.i("slot", n.slot.into());
    f.s("vehicle", &n.vehicle);
    f.u("lane", n.lane.into());
    f.f("gap", n.gap);
    f.f("rel_x", n.rel_x);
    f.f("rel_y", n.rel_y);
    f.f("speed", n.speed);
    f.f("accel", n.accel);
    f.b("changing_left", n.changing_left);
    f.b("changing_right", n.changing_right);
}

fn flat_collision(m: &pb::CollisionPairs) -> Flat {
    let mut f = Flat {
        step: Some(m.step),
        ..Default::default()
    };
    f.f("t", m.t);
    f.u("step", m.step);
    f.f("max_icol", m.max_icol);
    f.list(
        "pairs",
        &m.pairs,
        |p| format!("{}-{}", p.a, p.b),
        false,
        |f, p| {
            f.s("a", &p.a);
            f.s("b", &p.b);
            f.f("icol", p.icol);
            f.f("d_col_v", p.d_col_v);
            f.f("d_col_u", p.d_col_u);
            f.b("contact", p.contact);
        },
    );
    f
}

fn flat_event(m: &pb::Event) -> Flat {
    let mut f = Flat {
        step: Some(m.step),
        vehicle: (!m.vehicle.is_empty()).then(|| m.vehicle.clone()),
        ..Default::default()
    };
    f.f("t", m.t);
    f.u("step", m.step);
    f.i("kind", m.kind.into());
    f.s("vehicle", &m.vehicle);
    f.s("other", &m.other);
    f.u("from_lane", m.from_lane.into());
    f.u("to_lane", m.to_lane.into());
    f.f("icol", m.icol);
    f.s("text", &m.text);
    f
}

/// Decode one of our topics' messages; None for a topic compared as bytes.
pub(super) fn flatten(topic: &str, data: &[u8]) -> Option<Result<Flat, String>> {
    let r = match topic {
        topic::VEHICLES => pb::VehicleStates::decode(data).map(|m| flat_vehicles(&m)),
        topic::DECISIONS => pb::DecisionTick::decode(data).map(|m| flat_decisions(&m)),
        topic::COLLISION => pb::CollisionPairs::decode(data).map(|m| flat_collision(&m)),
        topic::EVENTS => pb::Event::decode(data).map(|m| flat_event(&m)),
        _ => return None,
    };
    Some(r.map_err(|e| e.to_string()))
}

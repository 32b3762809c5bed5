//! Vehicles whose motion is an FMU's (`dynamics = { fmu = ... }`, docs/fmi.md). The engine is
//! the co-simulation master: the controllers command the vehicle as any other, and at each
//! physics step its FMU gets the commands as inputs, steps over the step and gives back the
//! vehicle's state. Each FMU file is opened once; each vehicle has an instance of its own,
//! made when the vehicle appears (at the start, or when traffic brings it) and initialized at
//! that time from the vehicle's starting state. The mapping from laneplay's roles to the FMU's
//! variables is checked against its model description when the run is built, with located
//! errors.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::SimError;
use crate::fmi::{Causality, FmiVersion, Fmu, Instance, VarType, Variability};
use crate::plugin::guard::{CallSite, Phase, Site};
use crate::plugin::watchdog::{CallSlot, HangHandler};
use crate::scenario::SourceSpan;
use crate::scenario::dynamics::{self, INITIAL_ROLES, INPUT_ROLES, RoleKind};
use crate::scenario::{DynamicsSpec, ParamValue};
use crate::world::Vehicle;

/// The units each role may declare (a variable without a unit is taken as laneplay's).
fn units_of(kind: RoleKind, role: &str) -> &'static [&'static str] {
    match (kind, role) {
        (_, "x" | "y") => &["m"],
        (_, "heading") | (RoleKind::Input, "steer") => &["rad"],
        (_, "speed" | "lateral_speed") => &["m/s", "m.s-1"],
        (_, "yaw_rate") => &["rad/s", "rad.s-1"],
        (_, "accel" | "applied_accel") => &["m/s2", "m/s^2", "m/s²", "m.s-2"],
        _ => &[],
    }
}

/// The outputs read into the vehicle's state, in this order.
const STATE_ROLES: [&str; 6] = ["x", "y", "heading", "speed", "lateral_speed", "yaw_rate"];

/// One FMU as the log names it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FmuInfo {
    /// The scenario's `fmu = ...` value.
    pub reference: String,
    pub file_name: String,
    pub model_name: String,
    /// FMI 2.0's guid, FMI 3.0's instantiation token.
    pub token: String,
    pub fmi_version: String,
    pub generation_tool: String,
    pub sha256: String,
}

/// A `dynamics` table resolved against its FMU: value references in role order.
struct Mapping {
    fmu: usize,
    /// The `dynamics` table it came from.
    span: SourceSpan,
    inputs: [u32; 2],
    state: [u32; 6],
    applied_accel: Option<u32>,
    initial: [u32; 4],
    parameters: Vec<(u32, ParamValue)>,
}

struct FmuVehicle {
    vehicle: u32,
    mapping: usize,
    instance: Instance,
    /// "FMU car.fmu of vehicle v1": what a crash report or the watchdog names.
    site: String,
    /// The watchdog's view of this instance's calls (`plugin::watchdog`), when it has a timeout.
    slot: Option<Arc<CallSlot>>,
}

/// The run's FMU vehicles.
#[derive(Default)]
pub(super) struct FmuDynamics {
    file: String,
    base_dir: PathBuf,
    opened: Vec<(PathBuf, Arc<Fmu>)>,
    pub(super) infos: Vec<FmuInfo>,
    mappings: Vec<Mapping>,
    /// Ascending by vehicle: vehicles are added in index order.
    vehicles: Vec<FmuVehicle>,
    /// Per `[[traffic.population]]` entry, its mapping (None: the built-in model).
    pub(super) population: Vec<Option<usize>>,
    /// Vehicles to start, with their mappings (`queue`).
    queued: Vec<(u32, usize)>,
    /// How long one FMU call may take (the plugins' `decide_timeout`); None: forever.
    timeout: Option<std::time::Duration>,
    /// What the watchdog calls when a call hangs: the run's log finisher.
    on_hang: Option<HangHandler>,
}

fn setup_error(file: &str, span: &SourceSpan, who: &str, message: String) -> SimError {
    SimError::FmuSetup {
        file: file.to_string(),
        line: span.line,
        column: span.column,
        vehicle: who.to_string(),
        message,
    }
}

impl FmuDynamics {
    pub(super) fn new(file: String, base_dir: PathBuf, timeout: Option<std::time::Duration>) -> FmuDynamics {
        FmuDynamics {
            file,
            base_dir,
            timeout,
            ..Default::default()
        }
    }

    /// The watchdog's handler for every instance, made and to be made.
    pub(super) fn set_on_hang(&mut self, handler: Option<HangHandler>) {
        for f in &self.vehicles {
            if let Some(slot) = &f.slot {
                slot.set_on_hang(handler.clone());
            }
        }
        self.on_hang = handler;
    }

    pub(super) fn is_empty(&self) -> bool {
        self.mappings.is_empty()
    }

    /// Opens (once) the FMU `spec` names and checks its mapping; the mapping's index.
    pub(super) fn prepare(&mut self, spec: &DynamicsSpec, who: &str) -> Result<usize, SimError> {
        let written = Path::new(&spec.fmu);
        let path = if written.is_absolute() {
            written.to_path_buf()
        } else {
            self.base_dir.join(written)
        };
        let fmu = match self.opened.iter().position(|(p, _)| *p == path) {
            Some(i) => i,
            None => {
                let opened =
                    Fmu::open(&path).map_err(|e| setup_error(&self.file, &spec.span, who, e.to_string()))?;
                let d = opened.description();
                self.infos.push(FmuInfo {
                    reference: spec.fmu.clone(),
                    file_name: path
                        .file_name()
                        .map_or_else(|| spec.fmu.clone(), |f| f.to_string_lossy().into_owned()),
                    model_name: d.model_name.clone(),
                    token: d.token.clone(),
                    fmi_version: d.fmi_version.clone(),
                    generation_tool: d.generation_tool.clone().unwrap_or_default(),
                    sha256: opened.sha256().to_string(),
                });
                self.opened.push((path.clone(), Arc::new(opened)));
                self.opened.len() - 1
            }
        };
        let mapping = self.check(fmu, spec, who)?;
        self.mappings.push(mapping);
        Ok(self.mappings.len() - 1)
    }

    /// The value reference of `role`'s variable, checked: it exists, has the causality the role
    /// needs, is a Float64, and declares laneplay's unit if it declares one. `Ok(None)`: an
    /// optional role the FMU does not have.
    fn role(
        &self,
        fmu: usize,
        spec: &DynamicsSpec,
        who: &str,
        kind: RoleKind,
        role: &str,
    ) -> Result<Option<u32>, SimError> {
        let f = &self.opened[fmu].1;
        let name = dynamics::variable(spec, kind, role);
        let fail = |message: String| {
            setup_error(
                &self.file,
                &spec.span,
                who,
                format!("dynamics FMU {}: {message}", spec.fmu),
            )
        };
        let Some(v) = f.description().variable(&name) else {
            if kind == RoleKind::Output && role == "applied_accel" && !dynamics::maps(spec, kind, role) {
                return Ok(None);
            }
            let how = if dynamics::maps(spec, kind, role) {
                "as the table maps it".to_string()
            } else {
                format!(
                    "laneplay's name for it; map it with `dynamics.{}.{role} = \"NAME\"`",
                    kind.table()
                )
            };
            return Err(fail(format!(
                "it has no variable `{name}` for `{}.{role}` ({how})",
                kind.table()
            )));
        };
        let at = format!("(modelDescription.xml line {})", v.line);
        let causality_ok = match kind {
            RoleKind::Input => v.causality == Causality::Input,
            RoleKind::Output => v.causality == Causality::Output,
            RoleKind::Initial => v.causality == Causality::Parameter,
        };
        if !causality_ok {
            let want = match kind {
                RoleKind::Input => "input",
                RoleKind::Output => "output",
                RoleKind::Initial => "parameter",
            };
            return Err(fail(format!(
                "`{name}` {at}, mapped to `{}.{role}`, has causality {}; it must be {want}",
                kind.table(),
                v.causality.name()
            )));
        }
        if kind == RoleKind::Initial && !matches!(v.variability, Variability::Fixed | Variability::Tunable) {
            return Err(fail(format!(
                "`{name}` {at}, the starting {role}, has variability {}; it must be fixed or tunable to be set before initialization",
                v.variability.name()
            )));
        }
        if v.is_array || v.kind != VarType::Float64 {
            let version = f.description().version;
            let want = if version == FmiVersion::V2 {
                "Real"
            } else {
                "Float64"
            };
            return Err(fail(format!(
                "`{name}` {at}, mapped to `{}.{role}`, is {}{}; it must be a scalar {want}",
                kind.table(),
                v.kind.name(version),
                if v.is_array { " array" } else { "" }
            )));
        }
        if let Some(unit) = &v.unit {
            let allowed = units_of(kind, role);
            if !allowed.contains(&unit.as_str()) {
                return Err(fail(format!(
                    "`{name}` {at}, mapped to `{}.{role}`, is in {unit}; laneplay gives and takes {}",
                    kind.table(),
                    allowed[0]
                )));
            }
        }
        Ok(Some(v.value_reference))
    }

    fn check(&self, fmu: usize, spec: &DynamicsSpec, who: &str) -> Result<Mapping, SimError> {
        let required = |kind: RoleKind, role: &str| -> Result<u32, SimError> {
            // `role` only returns None for the optional applied_accel.
            Ok(self.role(fmu, spec, who, kind, role)?.unwrap_or(u32::MAX))
        };
        let mut inputs = [0; 2];
        for (slot, role) in inputs.iter_mut().zip(INPUT_ROLES) {
            *slot = required(RoleKind::Input, role)?;
        }
        let mut state = [0; 6];
        for (slot, role) in state.iter_mut().zip(STATE_ROLES) {
            *slot = required(RoleKind::Output, role)?;
        }
        let applied_accel = self.role(fmu, spec, who, RoleKind::Output, "applied_accel")?;
        let mut initial = [0; 4];
        for (slot, role) in initial.iter_mut().zip(INITIAL_ROLES) {
            *slot = required(RoleKind::Initial, role)?;
        }
        let f = &self.opened[fmu].1;
        let mut parameters = Vec::new();
        for (name, value) in &spec.parameters {
            let fail = |message: String| {
                setup_error(
                    &self.file,
                    &spec.span,
                    who,
                    format!("dynamics FMU {}: parameter `{name}`: {message}", spec.fmu),
                )
            };
            let Some(v) = f.description().variable(name) else {
                return Err(fail("the FMU has no such variable".into()));
            };
            if !matches!(v.causality, Causality::Parameter)
                || !matches!(v.variability, Variability::Fixed | Variability::Tunable)
            {
                return Err(fail(format!(
                    "it is a {} {} variable (modelDescription.xml line {}); only fixed or tunable parameters are set from the scenario",
                    v.variability.name(),
                    v.causality.name(),
                    v.line
                )));
            }
            let version = f.description().version;
            let fits = matches!(
                (v.kind, value),
                (VarType::Float64, ParamValue::Real(_) | ParamValue::Integer(_))
                    | (VarType::Int32, ParamValue::Integer(_))
                    | (VarType::Boolean, ParamValue::Boolean(_))
            );
            if !fits || v.is_array {
                return Err(fail(format!(
                    "it is {} (modelDescription.xml line {}), and the scenario gives {value:?}",
                    v.kind.name(version),
                    v.line
                )));
            }
            if let (VarType::Int32, ParamValue::Integer(i)) = (v.kind, value)
                && i32::try_from(*i).is_err()
            {
                return Err(fail(format!("{i} does not fit its 32-bit integer")));
            }
            // A whole number for a Float64 is that number: converted once, here.
            let value = match (v.kind, *value) {
                (VarType::Float64, ParamValue::Integer(i)) => ParamValue::Real(i as f64),
                (_, other) => other,
            };
            parameters.push((v.value_reference, value));
        }
        Ok(Mapping {
            fmu,
            span: spec.span,
            inputs,
            state,
            applied_accel,
            initial,
            parameters,
        })
    }

    /// Vehicle `index` is to move by mapping `mapping`: its instance is made by the next
    /// `start_queued`, once the vehicle is where it starts (a traffic vehicle on a network is
    /// placed after it is made).
    pub(super) fn queue(&mut self, index: u32, mapping: usize) {
        self.queued.push((index, mapping));
    }

    /// Makes the queued vehicles' instances and initializes each at `t_s` from the vehicle's
    /// present state. `Err`: the vehicle, where its `dynamics` table is, and the FMU's own
    /// account of what failed.
    pub(super) fn start_queued(
        &mut self,
        vehicles: &mut [Vehicle],
        t_s: f64,
    ) -> Result<(), (u32, SourceSpan, Box<crate::fmi::FmiError>)> {
        for (index, mapping) in std::mem::take(&mut self.queued) {
            let v = &mut vehicles[index as usize];
            if let Err(e) = self.start(index, v, mapping, t_s) {
                return Err((index, self.mappings[mapping].span, Box::new(e)));
            }
        }
        Ok(())
    }

    /// The file the scenario's spans are in.
    pub(super) fn file(&self) -> &str {
        &self.file
    }

    fn start(
        &mut self,
        index: u32,
        v: &mut Vehicle,
        mapping: usize,
        t_s: f64,
    ) -> Result<(), crate::fmi::FmiError> {
        let m = &self.mappings[mapping];
        let fmu = &self.opened[m.fmu].1;
        let mut instance = fmu.instantiate(&v.id)?;
        for &(vr, value) in &m.parameters {
            match value {
                // Each matches its variable's type, and an Int32's value fits it (`check`).
                ParamValue::Real(x) => instance.set_f64(&[vr], &[x])?,
                ParamValue::Integer(i) => instance.set_i32(&[vr], &[i32::try_from(i).unwrap_or(i32::MAX)])?,
                ParamValue::Boolean(b) => instance.set_bool(&[vr], &[b])?,
            }
        }
        let s = &v.state;
        instance.set_f64(&m.initial, &[s.x_m, s.y_m, s.heading_rad, s.speed_mps])?;
        instance.initialize(t_s, None, None)?;
        v.fmu_dynamics = true;
        let file_name = fmu.path().file_name().map_or_else(
            || fmu.path().display().to_string(),
            |f| f.to_string_lossy().into_owned(),
        );
        let site = format!("FMU {file_name} of vehicle {}", v.id);
        let slot = self.timeout.map(|timeout| {
            let slot = CallSlot::register(&site, timeout);
            slot.set_on_hang(self.on_hang.clone());
            slot
        });
        // Vehicles are queued and started in index order, so the list stays ascending.
        self.vehicles.push(FmuVehicle {
            vehicle: index,
            mapping,
            instance,
            site,
            slot,
        });
        Ok(())
    }

    /// The vehicles the FMUs move, ascending.
    pub(super) fn vehicle_indices(&self) -> impl Iterator<Item = u32> + '_ {
        self.vehicles.iter().map(|f| f.vehicle)
    }

    /// Steps every FMU vehicle on the road from `t_s` over `dt_s` with the commands the
    /// controllers left in its state (`accel_mps2`, `steer_rad`), and writes back its state. The vehicles that left the road are dropped (their instances
    /// terminated and freed). On failure: the vehicle, and the FMU's account.
    pub(super) fn step(
        &mut self,
        vehicles: &mut [Vehicle],
        step: u64,
        t_s: f64,
        dt_s: f64,
        warnings: &mut Vec<(u32, String)>,
    ) -> Result<(), (u32, crate::fmi::FmiError)> {
        let mut k = 0;
        while k < self.vehicles.len() {
            let fv = &mut self.vehicles[k];
            let v = &mut vehicles[fv.vehicle as usize];
            if !v.active {
                self.vehicles.remove(k);
                continue;
            }
            let m = &self.mappings[fv.mapping];
            let (accel, steer) = (v.state.accel_mps2, v.state.steer_rad);
            let index = fv.vehicle;
            let fail = |e| (index, e);
            fv.instance.set_f64(&m.inputs, &[accel, steer]).map_err(fail)?;
            // A crash inside the step names the FMU, the vehicle and the step; a step past the
            // timeout is the watchdog's (as for a plugin's decide, `plugin::guard`, `watchdog`).
            let stepped = {
                let _site = CallSite::enter(Site::new(&fv.site, Phase::Step, step, t_s));
                if let Some(slot) = &fv.slot {
                    slot.enter(Phase::Step, step, t_s);
                }
                let r = fv.instance.do_step(t_s, dt_s);
                if let Some(slot) = &fv.slot {
                    slot.leave();
                }
                r
            };
            stepped.map_err(fail)?;
            let mut out = [0.0; 6];
            fv.instance.get_f64(&m.state, &mut out).map_err(fail)?;
            if let Some(bad) = out.iter().position(|x| !x.is_finite()) {
                return Err(fail(crate::fmi::FmiError::Ended {
                    fmu: fv.instance.fmu().to_string(),
                    instance: v.id.clone(),
                    message: format!(
                        "after the step from t = {t_s} s its output {} is {} (not a finite number)",
                        STATE_ROLES[bad], out[bad]
                    ),
                    log: fv.instance.take_log(),
                }));
            }
            let s = &mut v.state;
            let speed_before = s.speed_mps;
            (s.x_m, s.y_m, s.heading_rad) = (out[0], out[1], out[2]);
            (s.speed_mps, s.lateral_speed_mps, s.yaw_rate_radps) = (out[3].max(0.0), out[4], out[5]);
            s.accel_mps2 = match m.applied_accel {
                Some(vr) => {
                    let mut a = [0.0];
                    fv.instance.get_f64(&[vr], &mut a).map_err(fail)?;
                    a[0]
                }
                // The built-in model's rule: a vehicle at rest does not brake into reverse.
                None if speed_before <= 0.0 && accel < 0.0 => 0.0,
                None => accel,
            };
            s.steer_rad = steer;
            // Warnings and worse (a failing call's messages are in its error); what an FMU logs
            // as OK is its business.
            for message in fv.instance.take_log() {
                if message.status != crate::fmi::Status::Ok {
                    warnings.push((index, message.to_string()));
                }
            }
            k += 1;
        }
        Ok(())
    }
}

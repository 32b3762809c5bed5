//! The `/policy` trace: one JSON message per tick with, per vehicle, the three action
//! probabilities, the action taken and the longitudinal command, so a learned policy's
//! choices can be read next to the situation in the viewer. JSON rather than protobuf: the
//! record is flat, and the schema is a string with no build step. Built only when the host
//! wants traces; it allocates, the decision itself does not.

use serde::Serialize;

/// The trace topic.
pub const TOPIC: &str = "/policy";
/// The schema's name.
pub const SCHEMA_NAME: &str = "laneplay.onnx.PolicyTick";
/// JSON Schema of a [`PolicyTick`].
pub const SCHEMA: &str = r#"{"title":"laneplay.onnx.PolicyTick","type":"object","properties":{"t_s":{"type":"number"},"step":{"type":"integer"},"vehicles":{"type":"array","items":{"type":"object","properties":{"vehicle":{"type":"string"},"lane":{"type":"integer"},"p_keep":{"type":"number"},"p_left":{"type":"number"},"p_right":{"type":"number"},"action":{"type":"string","enum":["keep","left","right"]},"target_lane":{"type":"integer"},"long_mode":{"type":"string","enum":["accel","desired_speed"]},"long_value":{"type":"number"}}}}}}"#;

/// One tick of one instance.
#[derive(Debug, Serialize)]
pub struct PolicyTick<'a> {
    /// Simulation time (s).
    pub t_s: f64,
    /// Physics step.
    pub step: u64,
    /// One record per vehicle, in batch order.
    pub vehicles: &'a [PolicyRecord],
}

/// What the policy gave for one vehicle.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct PolicyRecord {
    /// The scenario's id of the vehicle.
    pub vehicle: String,
    /// Its lane.
    pub lane: u32,
    /// Probability of keeping the lane (1 when there is no lane model).
    pub p_keep: f32,
    /// Probability of a change to the left.
    pub p_left: f32,
    /// Probability of a change to the right.
    pub p_right: f32,
    /// The action the model chose: `keep`, `left` or `right` (before clamping to the road).
    pub action: &'static str,
    /// The lane asked for.
    pub target_lane: u32,
    /// `accel` or `desired_speed`.
    pub long_mode: &'static str,
    /// The longitudinal command (m/s² or m/s).
    pub long_value: f64,
}

/// The message bytes for one tick.
pub fn tick(t_s: f64, step: u64, vehicles: &[PolicyRecord]) -> Vec<u8> {
    serde_json::to_vec(&PolicyTick { t_s, step, vehicles }).unwrap_or_default()
}

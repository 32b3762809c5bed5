//! `#[repr(C)]` mirror of `include/laneplay_plugin.h`. The header is the contract; the test
//! `tests/layout.rs` compiles a C program against it and checks every size and offset here.
//! Discrete values are plain integers plus constants (never Rust enums: a C side may send a
//! value we do not know yet).

use std::ffi::{c_char, c_void};

pub const LP_ABI_MAJOR: u32 = 1;
pub const LP_ABI_MINOR: u32 = 3;

/// Sizes of the ABI 1.0 structs: the smallest struct_size (and stride) a reader accepts.
pub const LP_CREATE_INFO_V1_0_SIZE: usize = 56;
pub const LP_OBSERVATION_V1_0_SIZE: usize = 584;
pub const LP_DECISION_V1_0_SIZE: usize = 40;
pub const LP_BATCH_IN_V1_0_SIZE: usize = 40;
pub const LP_BATCH_OUT_V1_0_SIZE: usize = 24;
pub const LP_PLUGIN_V1_0_SIZE: usize = 64;

/// lp_batch_in.flags (1.1): the run is logged, so traces are wanted.
pub const LP_BATCH_TRACE_WANTED: u32 = 1;
/// Name of the exported entry symbol, NUL-terminated for `dlsym`.
pub const LP_ENTRY_SYMBOL_V1: &[u8] = b"laneplay_plugin_entry_v1\0";

pub type LpStatus = i32;
pub const LP_STATUS_OK: LpStatus = 0;
pub const LP_STATUS_ERROR: LpStatus = 1;
/// 1.2, decide only: the outputs are valid and the message is logged as a warning.
pub const LP_STATUS_WARNING: LpStatus = 2;

pub const LP_SLOT_LEFT_LEADER: usize = 0;
pub const LP_SLOT_LEFT_FOLLOWER: usize = 1;
pub const LP_SLOT_OWN_LEADER: usize = 2;
pub const LP_SLOT_OWN_FOLLOWER: usize = 3;
pub const LP_SLOT_RIGHT_LEADER: usize = 4;
pub const LP_SLOT_RIGHT_FOLLOWER: usize = 5;
pub const LP_NEIGHBOR_SLOTS: usize = 6;

pub const LP_NEIGHBOR_PRESENT: u32 = 1;
pub const LP_NEIGHBOR_CHANGING_LEFT: u32 = 2;
pub const LP_NEIGHBOR_CHANGING_RIGHT: u32 = 4;

pub const LP_MERGING_LEFT: usize = 0;
pub const LP_MERGING_RIGHT: usize = 1;
pub const LP_MERGING_SLOTS: usize = 2;

/// `lp_observation.road_flags` (1.3).
pub const LP_ROAD_LANE_LEFT: u32 = 1;
pub const LP_ROAD_LANE_RIGHT: u32 = 2;
/// `lp_observation.demanded_change` (1.3).
pub const LP_DEMAND_NONE: u32 = 0;
pub const LP_DEMAND_LEFT: u32 = 1;
pub const LP_DEMAND_RIGHT: u32 = 2;
pub const LP_OBS_LANE_CHANGE_ACTIVE: u32 = 1;
pub const LP_OBS_RETURNING: u32 = 2;

pub const LP_DECISION_ABORT_LANE_CHANGE: u32 = 1;

pub const LP_LONG_ACCEL: u32 = 0;
pub const LP_LONG_SPEED: u32 = 1;

#[repr(C)]
#[derive(Debug)]
pub struct LpErrorBuf {
    pub message: *mut c_char,
    pub capacity: u32,
    pub _pad: u32,
}

#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct LpCreateInfo {
    pub struct_size: u32,
    pub lane_count: u32,
    pub config_json: *const c_char,
    pub config_len: u64,
    pub seed: u64,
    pub decision_period_s: f64,
    pub lane_width_m: f64,
    pub physics_dt_s: f64,
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LpNeighbor {
    pub flags: u32,
    pub lane: u32,
    pub vehicle_id: u64,
    pub gap_m: f64,
    pub rel_x_m: f64,
    pub rel_y_m: f64,
    pub speed_mps: f64,
    pub accel_mps2: f64,
    pub length_m: f64,
    pub width_m: f64,
}

impl LpNeighbor {
    pub fn is_present(&self) -> bool {
        self.flags & LP_NEIGHBOR_PRESENT != 0
    }
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LpObservation {
    pub struct_size: u32,
    pub flags: u32,
    pub vehicle_id: u64,
    pub lane: u32,
    pub target_lane: u32,
    pub lane_count: u32,
    pub _pad: u32,
    pub t_s: f64,
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
    pub speed_mps: f64,
    pub lateral_speed_mps: f64,
    pub yaw_rate_radps: f64,
    pub accel_mps2: f64,
    pub length_m: f64,
    pub width_m: f64,
    pub disposition_q: f64,
    pub desired_speed_mps: f64,
    pub lane_width_m: f64,
    pub lane_center_y_m: f64,
    pub visibility_m: f64,
    pub neighbors: [LpNeighbor; LP_NEIGHBOR_SLOTS],
    /// 1.2: vehicles two lanes away heading for the lane beside the driver (`LP_MERGING_*`).
    pub merging: [LpNeighbor; LP_MERGING_SLOTS],
    /// 1.3: the road (the header's comments; docs/plugins.md, "Roads"). `LP_ROAD_*`.
    pub road_flags: u32,
    /// `LP_DEMAND_*`.
    pub demanded_change: u32,
    pub s_m: f64,
    pub t_m: f64,
    pub lane_end_m: f64,
    pub demanded_change_m: f64,
    pub left_lane_m: f64,
    pub right_lane_m: f64,
    pub curvature_1pm: f64,
    pub curvature_preview_1pm: f64,
    pub preview_m: f64,
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LpDecision {
    pub struct_size: u32,
    pub target_lane: u32,
    pub vehicle_id: u64,
    pub long_mode: u32,
    pub _pad: u32,
    pub long_value: f64,
    pub lane_change_duration_s: f64,
    /// 1.2: `LP_DECISION_*`.
    pub flags: u32,
    pub _pad2: u32,
}

#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct LpBatchIn {
    pub struct_size: u32,
    pub count: u32,
    pub step: u64,
    pub t_s: f64,
    pub observations: *const LpObservation,
    pub observation_stride: u32,
    pub _pad: u32,
    // 1.1
    pub flags: u32,
    pub _pad2: u32,
}

#[repr(C)]
#[derive(Debug)]
pub struct LpBatchOut {
    pub struct_size: u32,
    pub count: u32,
    pub decisions: *mut LpDecision,
    pub decision_stride: u32,
    pub _pad: u32,
    // 1.1
    pub host_ctx: *mut c_void,
    pub emit_trace: Option<LpEmitTraceFn>,
    pub vehicle_name: Option<LpVehicleNameFn>,
    // 1.2
    pub warn: Option<LpWarnFn>,
}

/// `lp_batch_out.warn`'s vehicle for a warning about the whole batch.
pub const LP_NO_VEHICLE: u64 = u64::MAX;
/// The smallest `lp_batch_out.struct_size` that has `warn`.
pub const LP_BATCH_OUT_V1_2_SIZE: usize = 56;

pub type LpEmitTraceFn = unsafe extern "C" fn(*mut c_void, *const u8, u64);
pub type LpWarnFn = unsafe extern "C" fn(*mut c_void, u64, *const c_char);
pub type LpVehicleNameFn = unsafe extern "C" fn(*mut c_void, u64) -> *const c_char;

pub type LpCreateFn =
    unsafe extern "C" fn(*const LpCreateInfo, *mut *mut c_void, *mut LpErrorBuf) -> LpStatus;
pub type LpDecideFn =
    unsafe extern "C" fn(*mut c_void, *const LpBatchIn, *mut LpBatchOut, *mut LpErrorBuf) -> LpStatus;
pub type LpDestroyFn = unsafe extern "C" fn(*mut c_void);

#[repr(C)]
#[derive(Debug)]
pub struct LpPluginV1 {
    pub struct_size: u32,
    pub abi_major: u32,
    pub abi_minor: u32,
    pub _pad: u32,
    pub plugin_id: *const c_char,
    pub plugin_version: *const c_char,
    pub description: *const c_char,
    pub create: Option<LpCreateFn>,
    pub decide: Option<LpDecideFn>,
    pub destroy: Option<LpDestroyFn>,
    // 1.1
    pub trace_topic: *const c_char,
    pub trace_schema_name: *const c_char,
    pub trace_schema_encoding: *const c_char,
    pub trace_message_encoding: *const c_char,
    pub trace_schema_data: *const u8,
    pub trace_schema_len: u64,
}

// SAFETY: the descriptor is immutable static data (its pointers are to static strings and
// functions), so sharing it between threads is sound.
unsafe impl Sync for LpPluginV1 {}

pub type LpEntryV1Fn = unsafe extern "C" fn() -> *const LpPluginV1;

/* Prints the layout of every struct and the value of every constant in laneplay_plugin.h, one
 * fact per line, for tests/layout.rs to compare against the Rust mirror (src/ffi.rs):
 *
 *   size   <struct> <bytes>
 *   field  <struct> <field> <offset> <size> <kind>
 *   const  <NAME> <value>
 *   string <NAME> <value>
 *   typedef <name> <kind>
 *
 * <kind> comes from _Generic, so a field that keeps its size but changes type (u32 -> i32,
 * u64 -> f64, const -> mutable pointer, another function signature) is caught too. Built as C11
 * for _Generic; the header itself is checked as C99 separately. */
#include <stdio.h>

#include "laneplay_plugin.h"

typedef lp_status (*create_fn)(const lp_create_info *, void **, lp_error_buf *);
typedef lp_status (*decide_fn)(void *, const lp_batch_in *, lp_batch_out *, lp_error_buf *);
typedef void (*destroy_fn)(void *);
typedef void (*emit_trace_fn)(void *, const uint8_t *, uint64_t);
typedef const char *(*vehicle_name_fn)(void *, uint64_t);
typedef void (*warn_fn)(void *, uint64_t, const char *);

#define KIND(x)                                                                                \
    _Generic((x),                                                                              \
        int32_t: "i32",                                                                        \
        uint32_t: "u32",                                                                       \
        uint64_t: "u64",                                                                       \
        double: "f64",                                                                         \
        char *: "*mut char",                                                                   \
        const char *: "*const char",                                                           \
        const lp_observation *: "*const lp_observation",                                      \
        lp_decision *: "*mut lp_decision",                                                     \
        create_fn: "create_fn",                                                                \
        decide_fn: "decide_fn",                                                                \
        destroy_fn: "destroy_fn",                                                              \
        emit_trace_fn: "emit_trace_fn",                                                        \
        vehicle_name_fn: "vehicle_name_fn",                                                    \
        warn_fn: "warn_fn",                                                                    \
        void *: "*mut void",                                                                   \
        const uint8_t *: "*const u8",                                                              \
        default: "unknown")

#define SIZE(T) printf("size %s %zu\n", #T, sizeof(T))
#define FIELD(T, f)                                                                            \
    printf("field %s %s %zu %zu %s\n", #T, #f, offsetof(T, f), sizeof(((T *)0)->f),             \
           KIND(((T *)0)->f))
#define ARRAY_FIELD(T, f, E)                                                                   \
    printf("field %s %s %zu %zu %s[%zu]\n", #T, #f, offsetof(T, f), sizeof(((T *)0)->f), #E,    \
           sizeof(((T *)0)->f) / sizeof(E))
#define CONST(N) printf("const %s %lld\n", #N, (long long)(N))
#define STRING(N) printf("string %s %s\n", #N, N)

int main(void) {
    printf("typedef lp_status %s\n", KIND((lp_status)0));

    SIZE(lp_error_buf);
    FIELD(lp_error_buf, message);
    FIELD(lp_error_buf, capacity);
    FIELD(lp_error_buf, _pad);

    SIZE(lp_create_info);
    FIELD(lp_create_info, struct_size);
    FIELD(lp_create_info, lane_count);
    FIELD(lp_create_info, config_json);
    FIELD(lp_create_info, config_len);
    FIELD(lp_create_info, seed);
    FIELD(lp_create_info, decision_period_s);
    FIELD(lp_create_info, lane_width_m);
    FIELD(lp_create_info, physics_dt_s);

    SIZE(lp_neighbor);
    FIELD(lp_neighbor, flags);
    FIELD(lp_neighbor, lane);
    FIELD(lp_neighbor, vehicle_id);
    FIELD(lp_neighbor, gap_m);
    FIELD(lp_neighbor, rel_x_m);
    FIELD(lp_neighbor, rel_y_m);
    FIELD(lp_neighbor, speed_mps);
    FIELD(lp_neighbor, accel_mps2);
    FIELD(lp_neighbor, length_m);
    FIELD(lp_neighbor, width_m);

    SIZE(lp_observation);
    FIELD(lp_observation, struct_size);
    FIELD(lp_observation, flags);
    FIELD(lp_observation, vehicle_id);
    FIELD(lp_observation, lane);
    FIELD(lp_observation, target_lane);
    FIELD(lp_observation, lane_count);
    FIELD(lp_observation, _pad);
    FIELD(lp_observation, t_s);
    FIELD(lp_observation, x_m);
    FIELD(lp_observation, y_m);
    FIELD(lp_observation, heading_rad);
    FIELD(lp_observation, speed_mps);
    FIELD(lp_observation, lateral_speed_mps);
    FIELD(lp_observation, yaw_rate_radps);
    FIELD(lp_observation, accel_mps2);
    FIELD(lp_observation, length_m);
    FIELD(lp_observation, width_m);
    FIELD(lp_observation, disposition_q);
    FIELD(lp_observation, desired_speed_mps);
    FIELD(lp_observation, lane_width_m);
    FIELD(lp_observation, lane_center_y_m);
    FIELD(lp_observation, visibility_m);
    ARRAY_FIELD(lp_observation, neighbors, lp_neighbor);
    ARRAY_FIELD(lp_observation, merging, lp_neighbor);
    FIELD(lp_observation, road_flags);
    FIELD(lp_observation, demanded_change);
    FIELD(lp_observation, s_m);
    FIELD(lp_observation, t_m);
    FIELD(lp_observation, lane_end_m);
    FIELD(lp_observation, demanded_change_m);
    FIELD(lp_observation, left_lane_m);
    FIELD(lp_observation, right_lane_m);
    FIELD(lp_observation, curvature_1pm);
    FIELD(lp_observation, curvature_preview_1pm);
    FIELD(lp_observation, preview_m);

    SIZE(lp_decision);
    FIELD(lp_decision, struct_size);
    FIELD(lp_decision, target_lane);
    FIELD(lp_decision, vehicle_id);
    FIELD(lp_decision, long_mode);
    FIELD(lp_decision, _pad);
    FIELD(lp_decision, long_value);
    FIELD(lp_decision, lane_change_duration_s);
    FIELD(lp_decision, flags);
    FIELD(lp_decision, _pad2);

    SIZE(lp_batch_in);
    FIELD(lp_batch_in, struct_size);
    FIELD(lp_batch_in, count);
    FIELD(lp_batch_in, step);
    FIELD(lp_batch_in, t_s);
    FIELD(lp_batch_in, observations);
    FIELD(lp_batch_in, observation_stride);
    FIELD(lp_batch_in, _pad);
    FIELD(lp_batch_in, flags);
    FIELD(lp_batch_in, _pad2);

    SIZE(lp_batch_out);
    FIELD(lp_batch_out, struct_size);
    FIELD(lp_batch_out, count);
    FIELD(lp_batch_out, decisions);
    FIELD(lp_batch_out, decision_stride);
    FIELD(lp_batch_out, _pad);
    FIELD(lp_batch_out, host_ctx);
    FIELD(lp_batch_out, emit_trace);
    FIELD(lp_batch_out, vehicle_name);
    FIELD(lp_batch_out, warn);

    SIZE(lp_plugin_v1);
    FIELD(lp_plugin_v1, struct_size);
    FIELD(lp_plugin_v1, abi_major);
    FIELD(lp_plugin_v1, abi_minor);
    FIELD(lp_plugin_v1, _pad);
    FIELD(lp_plugin_v1, plugin_id);
    FIELD(lp_plugin_v1, plugin_version);
    FIELD(lp_plugin_v1, description);
    FIELD(lp_plugin_v1, create);
    FIELD(lp_plugin_v1, decide);
    FIELD(lp_plugin_v1, destroy);
    FIELD(lp_plugin_v1, trace_topic);
    FIELD(lp_plugin_v1, trace_schema_name);
    FIELD(lp_plugin_v1, trace_schema_encoding);
    FIELD(lp_plugin_v1, trace_message_encoding);
    FIELD(lp_plugin_v1, trace_schema_data);
    FIELD(lp_plugin_v1, trace_schema_len);

    CONST(LP_ABI_MAJOR);
    CONST(LP_ABI_MINOR);
    CONST(LP_CREATE_INFO_V1_0_SIZE);
    CONST(LP_OBSERVATION_V1_0_SIZE);
    CONST(LP_DECISION_V1_0_SIZE);
    CONST(LP_BATCH_IN_V1_0_SIZE);
    CONST(LP_BATCH_OUT_V1_0_SIZE);
    CONST(LP_PLUGIN_V1_0_SIZE);
    CONST(LP_BATCH_TRACE_WANTED);
    CONST(LP_STATUS_OK);
    CONST(LP_STATUS_ERROR);
    CONST(LP_STATUS_WARNING);
    CONST(LP_BATCH_OUT_V1_2_SIZE);
    CONST(LP_NO_VEHICLE);
    CONST(LP_SLOT_LEFT_LEADER);
    CONST(LP_SLOT_LEFT_FOLLOWER);
    CONST(LP_SLOT_OWN_LEADER);
    CONST(LP_SLOT_OWN_FOLLOWER);
    CONST(LP_SLOT_RIGHT_LEADER);
    CONST(LP_SLOT_RIGHT_FOLLOWER);
    CONST(LP_NEIGHBOR_SLOTS);
    CONST(LP_NEIGHBOR_PRESENT);
    CONST(LP_NEIGHBOR_CHANGING_LEFT);
    CONST(LP_NEIGHBOR_CHANGING_RIGHT);
    CONST(LP_MERGING_LEFT);
    CONST(LP_MERGING_RIGHT);
    CONST(LP_MERGING_SLOTS);
    CONST(LP_ROAD_LANE_LEFT);
    CONST(LP_ROAD_LANE_RIGHT);
    CONST(LP_DEMAND_NONE);
    CONST(LP_DEMAND_LEFT);
    CONST(LP_DEMAND_RIGHT);
    CONST(LP_OBS_LANE_CHANGE_ACTIVE);
    CONST(LP_OBS_RETURNING);
    CONST(LP_DECISION_ABORT_LANE_CHANGE);
    CONST(LP_LONG_ACCEL);
    CONST(LP_LONG_SPEED);
    STRING(LP_ENTRY_SYMBOL_V1);
    return 0;
}

/*
 * laneplay_plugin.h -- the laneplay driver-decision plugin ABI, major version 1.
 *
 * This header is the contract. A plugin is a shared library that exports exactly one symbol,
 * `laneplay_plugin_entry_v1`, returning a pointer to a static descriptor. The engine (the host)
 * owns time, physics, perception and collisions; a plugin only turns observations into decisions.
 *
 * Read it top to bottom: types first, then the descriptor, then the rules.
 *
 * Rules that hold everywhere
 * --------------------------
 * - Units are SI (m, s, m/s, m/s^2, rad). World frame: x along the road in the direction of
 *   travel, y to the left, z up. Lanes are numbered from 1 = leftmost.
 * - Every struct that may grow starts with `struct_size` (its size in bytes as the writer knew
 *   it). Fields are only ever appended within a major version; a reader ignores bytes past the
 *   fields it knows and treats fields the writer did not have as zero. Padding is explicit.
 * - Discrete values are fixed-width integers plus #define constants, never C enums or bool.
 * - Memory: whoever allocates frees. The host owns every buffer it passes (observations,
 *   decisions, the error buffer) and they are valid only during the call. The plugin owns its
 *   instance and its static strings. No pointer is ever freed by the other side.
 * - Threads: `laneplay_plugin_entry_v1` may be called from any thread. The host never calls one
 *   instance from two threads at once, but may call different instances concurrently, from any
 *   thread (do not rely on thread identity or thread-local storage). A plugin must not keep
 *   mutable globals shared between instances.
 * - Determinism: a plugin must not read wall-clock time or global random generators. Use the
 *   `seed` from create and the simulation time `t_s` of each batch.
 * - A plugin must not touch process-global state (FP control word, locale, signal handlers) and
 *   must not let an exception or panic escape a call: report it as LP_STATUS_ERROR instead.
 * - The host loads plugins with RTLD_NOW | RTLD_LOCAL and never unloads them.
 * - The ABI is defined for 64-bit targets (LP64): the explicit padding assumes 8-byte pointers.
 */
#ifndef LANEPLAY_PLUGIN_H
#define LANEPLAY_PLUGIN_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* The layout below assumes 8-byte pointers; refuse to compile elsewhere rather than mislay. */
typedef char lp_requires_64_bit_pointers[(sizeof(void *) == 8) ? 1 : -1];

#define LP_ABI_MAJOR 1
#define LP_ABI_MINOR 3 /* 1.1 added traces: lp_batch_in.flags, lp_batch_out.emit_trace/vehicle_name, lp_plugin_v1.trace_*;
                        * 1.2 added lane-change cues (LP_NEIGHBOR_CHANGING_*, lp_observation.merging)
                        * and giving a change up (lp_decision.flags, LP_OBS_RETURNING);
                        * 1.3 added the road (lp_observation.road_flags .. preview_m, LP_ROAD_*, LP_DEMAND_*) */

#if defined(_WIN32)
#define LP_EXPORT __declspec(dllexport)
#else
#define LP_EXPORT __attribute__((visibility("default")))
#endif

/* Sizes of the ABI 1.0 structs: the smallest struct_size (and stride) a reader must accept.
 * A reader copies min(struct_size, what it knows) bytes and treats the rest as zero. */
#define LP_CREATE_INFO_V1_0_SIZE 56
#define LP_OBSERVATION_V1_0_SIZE 584
#define LP_DECISION_V1_0_SIZE 40
#define LP_BATCH_IN_V1_0_SIZE 40
#define LP_BATCH_OUT_V1_0_SIZE 24
#define LP_PLUGIN_V1_0_SIZE 64

/* ---- status codes (returned by create and decide) ---------------------------------------- */
typedef int32_t lp_status;
#define LP_STATUS_OK 0    /* success; outputs are valid */
#define LP_STATUS_ERROR 1 /* failure; the message is in the error buffer; the run stops */
#define LP_STATUS_WARNING 2 /* 1.2, decide only: success with a warning. The outputs are valid, the
                             * message in the error buffer is logged (plugin, step) and the run goes
                             * on. Return it only to a host whose lp_batch_out has `warn` (check
                             * struct_size): an older host stops the run on any status but OK. */

/* ---- the host-owned error buffer ---------------------------------------------------------- */
/* On failure the plugin writes a NUL-terminated UTF-8 message of at most `capacity` bytes
 * (including the NUL) into `message`. The host copies it out before its next call. On success
 * the plugin leaves it untouched. */
typedef struct lp_error_buf {
    char *message;
    uint32_t capacity;
    uint32_t _pad;
} lp_error_buf;

/* ---- create ------------------------------------------------------------------------------- */
/* One instance drives every vehicle that uses the same plugin with the same config. */
typedef struct lp_create_info {
    uint32_t struct_size;
    uint32_t lane_count;       /* lanes on the road, numbered 1..lane_count from the left */
    const char *config_json;   /* UTF-8 JSON object from the scenario, NUL-terminated; "{}" if none */
    uint64_t config_len;       /* bytes in config_json, excluding the NUL */
    uint64_t seed;             /* derived from the run seed and the instance; use it for any randomness */
    double decision_period_s;  /* time between two decide calls */
    double lane_width_m;
    double physics_dt_s;       /* the engine's integration step, for information */
} lp_create_info;

/* ---- observation: what one driver perceives at a decision tick ----------------------------- */
/* Neighbour slots: leader (ahead) and follower (behind) in the lane to the left, the own lane
 * and the lane to the right, nearest first, within the driver's visibility. */
#define LP_SLOT_LEFT_LEADER 0
#define LP_SLOT_LEFT_FOLLOWER 1
#define LP_SLOT_OWN_LEADER 2
#define LP_SLOT_OWN_FOLLOWER 3
#define LP_SLOT_RIGHT_LEADER 4
#define LP_SLOT_RIGHT_FOLLOWER 5
#define LP_NEIGHBOR_SLOTS 6

/* lp_neighbor.flags */
#define LP_NEIGHBOR_PRESENT 1u /* the slot holds a vehicle; when clear every other field is 0 */
/* 1.2: the driver perceives the vehicle changing to the lane on its left / right (its lateral
 * motion gives it away; how soon depends on the driver's disposition). A host that does not
 * perceive lane changes, or a 1.1 host, never sets them. */
#define LP_NEIGHBOR_CHANGING_LEFT 2u
#define LP_NEIGHBOR_CHANGING_RIGHT 4u

/* 1.2: lp_observation.merging slots: the nearest vehicle two lanes to the left that the driver
 * perceives changing right, and two lanes to the right changing left: each is heading for the
 * lane beside the driver, the lane the driver would change into. */
#define LP_MERGING_LEFT 0
#define LP_MERGING_RIGHT 1
#define LP_MERGING_SLOTS 2

/* A perceived neighbour. Values are what the driver perceives (the engine's perception model may
 * add noise and decides in which lane a vehicle that straddles a boundary is seen), not ground
 * truth. */
typedef struct lp_neighbor {
    uint32_t flags;
    uint32_t lane;           /* lane the driver perceives it in */
    uint64_t vehicle_id;     /* the host's id for that vehicle (see lp_observation.vehicle_id) */
    double gap_m;            /* bumper-to-bumper gap along x (>= 0 unless the two overlap) */
    double rel_x_m;          /* its centre minus the driver's centre, along x */
    double rel_y_m;          /* its centre minus the driver's centre, along y */
    double speed_mps;        /* its speed along x */
    double accel_mps2;       /* its acceleration along x */
    double length_m;
    double width_m;
} lp_neighbor;

/* lp_observation.flags */
#define LP_OBS_LANE_CHANGE_ACTIVE 1u /* a lane change is under way towards target_lane */
#define LP_OBS_RETURNING 2u          /* 1.2: with LANE_CHANGE_ACTIVE: the change was given up and the
                                      * vehicle is returning to `lane` (== target_lane) */

/* lp_observation.road_flags (1.3) */
#define LP_ROAD_LANE_LEFT 1u  /* a lane is driven to the left of the vehicle's lane here */
#define LP_ROAD_LANE_RIGHT 2u /* a lane is driven to the right of it here */

/* lp_observation.demanded_change (1.3): the lane change the road demands, because the vehicle's
 * lane ends (a lane drop, the end of an acceleration lane) while the lane beside it goes on, or
 * its route does (the exit it is routed through leaves from a lane on that side) */
#define LP_DEMAND_NONE 0u
#define LP_DEMAND_LEFT 1u
#define LP_DEMAND_RIGHT 2u

/* On a road network (a curved road, ramps, an OpenDRIVE file) the own state above and every
 * neighbour are given in the vehicle's lane frame: x along the road (s), y across it with lane
 * k's centre at -(k-1)*lane_width_m, headings relative to the road's; lanes are numbered from 1
 * at the left among the lanes driven where the vehicle is, and lane_count is how many are driven
 * there. On the straight highway the lane frame is the world frame. */
typedef struct lp_observation {
    uint32_t struct_size;
    uint32_t flags;
    uint64_t vehicle_id;        /* stable for the whole run; echo it in the decision */
    uint32_t lane;              /* lane containing the vehicle's centre */
    uint32_t target_lane;       /* lane being changed to, == lane when none is under way */
    uint32_t lane_count;
    uint32_t _pad;
    double t_s;                 /* simulation time */
    double x_m;                 /* ground truth own state */
    double y_m;
    double heading_rad;
    double speed_mps;           /* longitudinal speed in the body frame */
    double lateral_speed_mps;   /* lateral speed in the body frame */
    double yaw_rate_radps;
    double accel_mps2;
    double length_m;
    double width_m;
    double disposition_q;       /* 0 = cautious/attentive .. 1 = aggressive/inattentive */
    double desired_speed_mps;
    double lane_width_m;
    double lane_center_y_m;     /* centre line of `lane` */
    double visibility_m;        /* the perception range used for the neighbour slots */
    lp_neighbor neighbors[LP_NEIGHBOR_SLOTS];
    /* 1.2 */
    lp_neighbor merging[LP_MERGING_SLOTS]; /* LP_MERGING_*; zero from a 1.1 host */
    /* 1.3: the road (docs/plugins.md, "Roads"); zero from a 1.2 host (check struct_size). Distances
     * are along the lane graph, and INFINITY where nothing happens within the engine's look-ahead
     * (250 m). On the straight highway: s_m = x_m, t_m = y_m, no lane ends, curvature 0. */
    uint32_t road_flags;            /* LP_ROAD_* */
    uint32_t demanded_change;       /* LP_DEMAND_* */
    double s_m;                     /* along the vehicle's road (each road's s starts at 0) */
    double t_m;                     /* across it from the road's reference line, left positive */
    double lane_end_m;              /* how far ahead its lane ends for it (narrower than it, or no lane on) */
    double demanded_change_m;       /* within how far the demanded change must be made; INFINITY for none */
    double left_lane_m;             /* with LP_ROAD_LANE_LEFT: how far ahead the lane to the left ends;
                                     * without: how far ahead one opens */
    double right_lane_m;            /* the same to the right */
    double curvature_1pm;           /* of the lane's centre line here, 1/m, positive turning left */
    double curvature_preview_1pm;   /* of the lane's centre line preview_m ahead */
    double preview_m;               /* the preview distance: 2 s at the vehicle's speed, at least 30 m */
} lp_observation;

/* ---- decision: what one driver wants ------------------------------------------------------ */
/* lp_decision.long_mode */
#define LP_LONG_ACCEL 0u /* long_value is the commanded acceleration (m/s^2), held until the next tick */
#define LP_LONG_SPEED 1u /* long_value is a desired speed (m/s); the engine's PD controller tracks it
                          * and keeps a headway to the perceived leader (paper eq. 3) */

/* lp_decision.flags (1.2) */
#define LP_DECISION_ABORT_LANE_CHANGE 1u /* give up the lane change under way: the engine plans a
                                          * return to the origin lane from the current lateral
                                          * state. Honoured in the first 40 % of the change's
                                          * duration; later (or with no change under way) ignored.
                                          * target_lane alone cannot ask this: 1.0/1.1 plugins
                                          * write their current lane during a change and mean
                                          * "carry on" */

typedef struct lp_decision {
    uint32_t struct_size;
    uint32_t target_lane;          /* 1..lane_count; the current lane to keep it. A change starts only
                                    * when none is under way and runs to completion unless given up
                                    * (LP_DECISION_ABORT_LANE_CHANGE) */
    uint64_t vehicle_id;           /* must echo lp_observation.vehicle_id of the same index */
    uint32_t long_mode;
    uint32_t _pad;
    double long_value;
    double lane_change_duration_s; /* 0 = the engine's default for the driver's disposition */
    /* 1.2 */
    uint32_t flags;                /* LP_DECISION_*; zero (and ignored) from a 1.1 plugin */
    uint32_t _pad2;
} lp_decision;

/* ---- one decide call: every vehicle of the instance at this tick --------------------------- */
/* lp_batch_in.flags (1.1) */
#define LP_BATCH_TRACE_WANTED 1u /* the run is logged: emit traces. When clear, skip the work */

typedef struct lp_batch_in {
    uint32_t struct_size;
    uint32_t count;                     /* number of observations (may be 0) */
    uint64_t step;                      /* physics step index of this tick */
    double t_s;                         /* simulation time of this tick */
    const lp_observation *observations; /* count entries, observation_stride bytes apart */
    uint32_t observation_stride;        /* >= the size of the lp_observation the host knows */
    uint32_t _pad;
    /* 1.1 */
    uint32_t flags;                     /* LP_BATCH_* */
    uint32_t _pad2;
} lp_batch_in;

typedef struct lp_batch_out {
    uint32_t struct_size;
    uint32_t count;               /* == lp_batch_in.count; fill every entry */
    lp_decision *decisions;       /* zeroed by the host, with struct_size, vehicle_id and
                                   * target_lane (= the current lane) preset */
    uint32_t decision_stride;     /* bytes between entries */
    uint32_t _pad;
    /* 1.1: traces. emit_trace is NULL when the host does not record them (or is 1.0). */
    void *host_ctx;               /* pass it back to emit_trace */
    /* [during this decide call, on its thread] Record one trace message of `len` bytes in the
     * descriptor's trace_message_encoding. The host copies the bytes before returning and logs
     * them on the descriptor's trace_topic at this tick's time, in call order. */
    void (*emit_trace)(void *host_ctx, const uint8_t *data, uint64_t len);
    /* [during this decide call] The scenario's id of a vehicle (an observation's or a
     * neighbour's vehicle_id), NUL-terminated, valid until decide returns; NULL if unknown. For
     * traces a person reads. NULL function on a 1.0 host. */
    const char *(*vehicle_name)(void *host_ctx, uint64_t vehicle_id);
    /* 1.2: [during this decide call, on its thread] Warn without stopping the run: the host
     * logs `message` (NUL-terminated UTF-8, copied before returning) on /log with the plugin, the
     * step and the vehicle (an observation's vehicle_id, or LP_NO_VEHICLE for the batch). Read it
     * only when struct_size >= LP_BATCH_OUT_V1_2_SIZE; older hosts do not have it. */
    void (*warn)(void *host_ctx, uint64_t vehicle_id, const char *message);
} lp_batch_out;

#define LP_NO_VEHICLE UINT64_MAX
#define LP_BATCH_OUT_V1_2_SIZE 56

/* ---- the descriptor ----------------------------------------------------------------------- */
typedef struct lp_plugin_v1 {
    uint32_t struct_size;
    uint32_t abi_major;          /* LP_ABI_MAJOR the plugin was built with */
    uint32_t abi_minor;          /* LP_ABI_MINOR the plugin was built with */
    uint32_t _pad;
    const char *plugin_id;       /* NUL-terminated, static: e.g. "org.laneplay.idm" */
    const char *plugin_version;  /* NUL-terminated, static: e.g. "0.1.0" */
    const char *description;     /* NUL-terminated, static, one line; may be NULL */

    /* [any thread] Make an instance from a config. On success store an opaque pointer in
     * *out_instance and return LP_STATUS_OK. On failure write the error buffer (say what in the
     * config is wrong and what to do) and return LP_STATUS_ERROR. */
    lp_status (*create)(const lp_create_info *info, void **out_instance, lp_error_buf *err);

    /* [one thread at a time per instance] Decide for every observation in `in`, writing
     * out->decisions[i] for observation i. Called once per decision tick. */
    lp_status (*decide)(void *instance, const lp_batch_in *in, lp_batch_out *out,
                        lp_error_buf *err);

    /* [one thread at a time per instance] Free an instance. Never called twice. */
    void (*destroy)(void *instance);

    /* 1.1: an optional trace channel, so a model can log why it decided (the Stackelberg model
     * logs its payoff tables). trace_topic NULL = no traces. All static, NUL-terminated except
     * the schema data. */
    const char *trace_topic;            /* MCAP topic, e.g. "/game" */
    const char *trace_schema_name;      /* e.g. "laneplay.stackelberg.GameTick" */
    const char *trace_schema_encoding;  /* MCAP schema encoding: "protobuf" or "jsonschema" */
    const char *trace_message_encoding; /* MCAP message encoding: "protobuf" or "json" */
    const uint8_t *trace_schema_data;   /* protobuf: a serialized google.protobuf.FileDescriptorSet */
    uint64_t trace_schema_len;
} lp_plugin_v1;

/* The one exported symbol. Returns a pointer to a static descriptor that lives as long as the
 * library (the host never unloads it), or NULL to refuse to load. */
typedef const lp_plugin_v1 *(*lp_plugin_entry_v1_fn)(void);
typedef void (*lp_emit_trace_fn)(void *host_ctx, const uint8_t *data, uint64_t len);
typedef const char *(*lp_vehicle_name_fn)(void *host_ctx, uint64_t vehicle_id);
LP_EXPORT const lp_plugin_v1 *laneplay_plugin_entry_v1(void);

#define LP_ENTRY_SYMBOL_V1 "laneplay_plugin_entry_v1"

#ifdef __cplusplus
}
#endif
#endif /* LANEPLAY_PLUGIN_H */

/*
 * lane_keeper.c -- a laneplay plugin in plain C99: keep the current lane at a constant speed.
 *
 * Each driver asks for LP_LONG_SPEED at the config's "speed" (m/s) if given, else at its own
 * desired speed; the engine's speed controller tracks it and keeps a headway to the leader.
 * It never changes lanes.
 *
 * Build (only laneplay_plugin_entry_v1 is exported, thanks to -fvisibility=hidden + LP_EXPORT):
 *
 *   cc -std=c99 -Wall -Wextra -Werror -fPIC -shared -fvisibility=hidden \
 *      -I plugins/abi/include plugins/examples/lane_keeper.c -o liblane_keeper.so
 *
 * Config, e.g. {"speed": 25}: a tiny hand parse that finds the key "speed" and reads the number
 * after the colon with strtod. It does not validate the rest of the JSON (the engine already
 * parsed it) and would also match "speed" inside a string value; a real plugin with more keys
 * should use a JSON library. strtod follows the C locale, which the host never changes.
 */
#include <laneplay_plugin.h>

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* One instance per (plugin, config) in the scenario; no globals, so instances are independent
 * and may run on different threads. */
typedef struct lane_keeper {
    int has_speed;
    double speed_mps;
} lane_keeper;

/* snprintf truncates and NUL-terminates; our messages are ASCII, so no UTF-8 is split. */
static void set_error(lp_error_buf *err, const char *message) {
    if (err != NULL && err->message != NULL && err->capacity > 0) {
        snprintf(err->message, err->capacity, "%s", message);
    }
}

/* Finds "speed": <number> in the config. Returns 1 and sets *speed if the key is present, 0 if
 * absent, -1 if present without a usable number. The config is not necessarily NUL-terminated
 * at config_len in a hostile host, so the search is bounded by len. */
static int parse_speed(const char *json, size_t len, double *speed) {
    static const char key[] = "\"speed\"";
    const size_t key_len = sizeof key - 1;
    size_t i;
    for (i = 0; i + key_len <= len; i++) {
        if (memcmp(json + i, key, key_len) == 0) {
            char number[64];
            size_t j = i + key_len, n = 0;
            char *end;
            while (j < len && (json[j] == ' ' || json[j] == '\t' || json[j] == '\n' ||
                               json[j] == '\r')) {
                j++;
            }
            if (j >= len || json[j] != ':') {
                continue; /* "speed" was a value, not a key */
            }
            j++;
            while (j < len && (json[j] == ' ' || json[j] == '\t' || json[j] == '\n' ||
                               json[j] == '\r')) {
                j++;
            }
            /* copy the number out so strtod cannot run past config_len */
            while (j < len && n + 1 < sizeof number && json[j] != '\0' &&
                   strchr("+-.0123456789eE", json[j]) != NULL) {
                number[n++] = json[j++];
            }
            number[n] = '\0';
            *speed = strtod(number, &end);
            return (n > 0 && *end == '\0') ? 1 : -1;
        }
    }
    return 0;
}

static lp_status lk_create(const lp_create_info *info, void **out_instance, lp_error_buf *err) {
    lane_keeper *lk;
    double speed = 0.0;
    int found = 0;
    if (out_instance == NULL) {
        set_error(err, "lane_keeper: create called without out_instance");
        return LP_STATUS_ERROR;
    }
    *out_instance = NULL;
    if (info == NULL) {
        set_error(err, "lane_keeper: create called without create info");
        return LP_STATUS_ERROR;
    }
    if (info->config_json != NULL) {
        found = parse_speed(info->config_json, (size_t)info->config_len, &speed);
    }
    if (found < 0 || (found > 0 && !(isfinite(speed) && speed >= 0.0))) {
        set_error(err, "lane_keeper: config key \"speed\" must be a number >= 0 (m/s), "
                       "e.g. {\"speed\": 25}; leave it out to use each driver's desired speed");
        return LP_STATUS_ERROR;
    }
    lk = (lane_keeper *)malloc(sizeof *lk);
    if (lk == NULL) {
        set_error(err, "lane_keeper: out of memory");
        return LP_STATUS_ERROR;
    }
    lk->has_speed = found > 0;
    lk->speed_mps = speed;
    *out_instance = lk;
    return LP_STATUS_OK;
}

static lp_status lk_decide(void *instance, const lp_batch_in *in, lp_batch_out *out,
                           lp_error_buf *err) {
    const lane_keeper *lk = (const lane_keeper *)instance;
    uint32_t i;
    if (lk == NULL || in == NULL || out == NULL || out->count != in->count) {
        set_error(err, "lane_keeper: decide called with a null or mismatched batch");
        return LP_STATUS_ERROR;
    }
    if (in->count > 0 && (in->observations == NULL || out->decisions == NULL ||
                          in->observation_stride < sizeof(lp_observation) ||
                          out->decision_stride < sizeof(lp_decision))) {
        set_error(err, "lane_keeper: decide called with null arrays or strides too small");
        return LP_STATUS_ERROR;
    }
    for (i = 0; i < in->count; i++) {
        /* Step by the host's strides, not sizeof: a newer host may send bigger structs. */
        const lp_observation *obs =
            (const lp_observation *)((const char *)in->observations +
                                     (size_t)i * in->observation_stride);
        lp_decision *d = (lp_decision *)((char *)out->decisions + (size_t)i * out->decision_stride);
        if (d->struct_size == 0) {
            d->struct_size = (uint32_t)sizeof(lp_decision);
        }
        d->vehicle_id = obs->vehicle_id;
        d->target_lane = obs->lane;
        d->long_mode = LP_LONG_SPEED;
        d->long_value = lk->has_speed ? lk->speed_mps : obs->desired_speed_mps;
        d->lane_change_duration_s = 0.0;
    }
    return LP_STATUS_OK;
}

static void lk_destroy(void *instance) {
    free(instance);
}

static const lp_plugin_v1 descriptor = {
    .struct_size = sizeof(lp_plugin_v1),
    .abi_major = LP_ABI_MAJOR,
    .abi_minor = LP_ABI_MINOR,
    ._pad = 0,
    .plugin_id = "org.laneplay.examples.lane_keeper",
    .plugin_version = "0.1.0",
    .description = "keeps its lane at a constant speed (config \"speed\" or the desired speed)",
    .create = lk_create,
    .decide = lk_decide,
    .destroy = lk_destroy,
};

LP_EXPORT const lp_plugin_v1 *laneplay_plugin_entry_v1(void) {
    return &descriptor;
}

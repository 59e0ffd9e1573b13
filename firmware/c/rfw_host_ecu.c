/* rfw_host_ecu.c -- host entry points of the ECU core (ctypes): one call runs a whole event sequence in C.
 * Not part of the flight firmware. The caller allocates rfw_host_ecu_size() bytes for the rfw_ecu_t. */
#include <string.h>

#include "rfw_ecu.h"

/* event kinds of rfw_host_ecu_run */
enum { EV_FRAME = 0, EV_TIMER = 1, EV_RESET = 2, EV_STAGE = 3, EV_CLEAR = 4, EV_ACTIVATE = 5, EV_INIT = 6, EV_SNAPSHOT = 7 };
#define NO_IMAGE 0xFFFFFFFFu

#define SNAPSHOT_WORDS 24u

size_t rfw_host_ecu_size(void);
void rfw_host_ecu_init(rfw_ecu_t *ecu, const uint8_t *image, size_t image_len, const rfw_ecu_config_t *cfg);
void rfw_host_ecu_snapshot(const rfw_ecu_t *ecu, uint32_t out[SNAPSHOT_WORDS]);
size_t rfw_host_ecu_run(rfw_ecu_t *ecu, size_t n, const uint8_t *kind, const uint32_t *id, const uint8_t *len,
                        const uint8_t *data, const uint32_t *arg, const uint32_t *now, const uint8_t *images,
                        const rfw_ecu_config_t *cfgs, uint32_t *snapshots, int32_t *result, uint8_t *state,
                        int32_t *last_cycle, uint8_t *faults, size_t max_out, uint32_t *out_event, uint32_t *out_id,
                        uint8_t *out_len, uint8_t *out_data);

size_t rfw_host_ecu_size(void)
{
    return sizeof(rfw_ecu_t);
}

/* Boot with a flash holding `image` (image_len == RFW_IMAGE_SIZE), or an erased flash (image_len 0). */
void rfw_host_ecu_init(rfw_ecu_t *ecu, const uint8_t *image, size_t image_len, const rfw_ecu_config_t *cfg)
{
    rfw_flash_t flash;
    memset(&flash, 0, sizeof flash);
    flash.magic[0] = (uint8_t)(RFW_FLASH_MAGIC_LE & 0xFFu);
    flash.magic[1] = (uint8_t)((RFW_FLASH_MAGIC_LE >> 8) & 0xFFu);
    flash.magic[2] = (uint8_t)((RFW_FLASH_MAGIC_LE >> 16) & 0xFFu);
    flash.magic[3] = (uint8_t)(RFW_FLASH_MAGIC_LE >> 24);
    if (image_len == RFW_IMAGE_SIZE) {
        flash.has_image = 1u;
        memcpy(flash.image, image, RFW_IMAGE_SIZE);
    }
    rfw_ecu_init(ecu, &flash, cfg, NULL);
}

/* state, last_cycle, idle, has_image, crc, staged_len, flash_dirty, faults[7], stats[9], out_len */
void rfw_host_ecu_snapshot(const rfw_ecu_t *ecu, uint32_t out[SNAPSHOT_WORDS])
{
    unsigned k = 0u, f;
    out[k++] = ecu->state;
    out[k++] = (uint32_t)ecu->last_cycle;
    out[k++] = ecu->idle_cycles;
    out[k++] = ecu->flash.has_image;
    out[k++] = rfw_ecu_active_crc(ecu);
    out[k++] = ecu->staged_len;
    out[k++] = ecu->flash_dirty;
    for (f = 0u; f < RFW_FAULT_COUNT; f++) {
        out[k++] = ecu->faults[f];
    }
    out[k++] = ecu->stats.frames;
    out[k++] = ecu->stats.sets;
    out[k++] = ecu->stats.commands;
    out[k++] = ecu->stats.ignored;
    out[k++] = ecu->stats.heartbeats;
    out[k++] = ecu->stats.safe_stop_answers;
    out[k++] = ecu->stats.trip_announcements;
    out[k++] = ecu->stats.foreign_frames;
    out[k++] = ecu->stats.out_overflows;
    out[k++] = ecu->out_len;
}

static int32_t run_one(rfw_ecu_t *ecu, uint8_t kind, uint32_t id, uint8_t len, const uint8_t *data, uint32_t arg,
                       uint32_t now, const uint8_t *images, const rfw_ecu_config_t *cfgs, uint32_t *snapshots)
{
    switch (kind) {
    case EV_SNAPSHOT: /* rfw_host_ecu_snapshot into row `arg` of snapshots */
        rfw_host_ecu_snapshot(ecu, &snapshots[(size_t)arg * SNAPSHOT_WORDS]);
        return 0;
    case EV_INIT: /* a fresh ECU: flash image `arg` of images (NO_IMAGE: erased), configuration `id` of cfgs */
        rfw_host_ecu_init(ecu, arg == NO_IMAGE ? NULL : &images[(size_t)arg * RFW_IMAGE_SIZE],
                          arg == NO_IMAGE ? 0u : RFW_IMAGE_SIZE, &cfgs[id]);
        return 0;
    case EV_FRAME:
        rfw_ecu_on_frame(ecu, id, data, len, now);
        return 0;
    case EV_TIMER:
        return (int32_t)rfw_ecu_on_timer(ecu, now);
    case EV_RESET:
        rfw_ecu_reset(ecu);
        return 0;
    case EV_STAGE:
        return rfw_ecu_stage(ecu, data, len, arg);
    case EV_CLEAR:
        rfw_ecu_clear_staged(ecu);
        return 0;
    case EV_ACTIVATE:
        return rfw_ecu_activate_staged(ecu);
    default:
        return -2;
    }
}

/* Run n events (images: the flash images EV_INIT boots from, cfgs: its configurations; snapshots: the rows
 * EV_SNAPSHOT writes); per event its result
 * (timer: next due time; stage: 0/-1; activate: verify code), the state, last cycle and fault counters after it; the frames sent (event index, id, len, 8 data bytes), at most
 * max_out of them. Returns the number of frames sent (more than max_out: the rest were not stored). */
size_t rfw_host_ecu_run(rfw_ecu_t *ecu, size_t n, const uint8_t *kind, const uint32_t *id, const uint8_t *len,
                        const uint8_t *data, const uint32_t *arg, const uint32_t *now, const uint8_t *images,
                        const rfw_ecu_config_t *cfgs, uint32_t *snapshots, int32_t *result, uint8_t *state,
                        int32_t *last_cycle, uint8_t *faults, size_t max_out, uint32_t *out_event, uint32_t *out_id,
                        uint8_t *out_len, uint8_t *out_data)
{
    size_t e, sent = 0u;
    rfw_frame_t f;
    for (e = 0u; e < n; e++) {
        result[e] = run_one(ecu, kind[e], id[e], len[e], &data[8u * e], arg[e], now[e], images, cfgs, snapshots);
        while (rfw_ecu_take_frame(ecu, &f)) {
            if (sent < max_out) {
                out_event[sent] = (uint32_t)e;
                out_id[sent] = f.id;
                out_len[sent] = f.len;
                memcpy(&out_data[8u * sent], f.data, 8u);
            }
            sent++;
        }
        state[e] = ecu->state;
        last_cycle[e] = ecu->last_cycle;
        memcpy(&faults[RFW_FAULT_COUNT * e], ecu->faults, RFW_FAULT_COUNT);
    }
    return sent;
}

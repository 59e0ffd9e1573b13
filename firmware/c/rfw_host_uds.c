/* rfw_host_uds.c -- host-build entry points of the UDS server (ctypes, firmware/host_uds.py): an ECU and its
 * UDS server in one bench object, requests in and responses out, frames in and the DIAG_RESP frames out.
 * Not part of the flight firmware. */
#include <string.h>

#include "rfw_uds.h"

#define HOST_UDS_STATE_WORDS 32u

typedef struct {
    rfw_ecu_t ecu;
    rfw_uds_t uds;
} rfw_host_uds_bench_t;

size_t rfw_host_uds_bench_size(void);
void rfw_host_uds_bench_init(rfw_host_uds_bench_t *b, const uint8_t *image, const uint8_t *uds_flash,
                             const rfw_uds_config_t *cfg, uint32_t now_us);
int rfw_host_uds_handle(rfw_host_uds_bench_t *b, int functional, const uint8_t *req, size_t len, uint32_t now_us,
                        uint8_t *resp, size_t *resp_len);
void rfw_host_uds_poll_server(rfw_host_uds_bench_t *b, uint32_t now_us);
size_t rfw_host_uds_frame(rfw_host_uds_bench_t *b, uint32_t id, const uint8_t *data, uint8_t len, uint32_t now_us,
                          uint32_t *out_ids, uint8_t *out_data, uint8_t *out_lens, size_t max_out);
size_t rfw_host_uds_poll(rfw_host_uds_bench_t *b, uint32_t now_us, uint32_t *due_us, uint32_t *out_ids,
                         uint8_t *out_data, uint8_t *out_lens, size_t max_out);
void rfw_host_uds_state(const rfw_host_uds_bench_t *b, uint32_t out[HOST_UDS_STATE_WORDS]);
void rfw_host_uds_flash(const rfw_host_uds_bench_t *b, uint8_t out[RFW_FLASH_UDS_BYTES]);
uint64_t rfw_host_siphash24(const uint8_t *key, const uint8_t *msg, size_t len);
uint32_t rfw_host_security_key(uint32_t seed);

size_t rfw_host_uds_bench_size(void)
{
    return sizeof(rfw_host_uds_bench_t);
}

void rfw_host_uds_bench_init(rfw_host_uds_bench_t *b, const uint8_t *image, const uint8_t *uds_flash,
                             const rfw_uds_config_t *cfg, uint32_t now_us)
{
    rfw_flash_t flash;
    memset(b, 0, sizeof *b);
    memset(&flash, 0, sizeof flash);
    flash.magic[0] = (uint8_t)RFW_FLASH_MAGIC_LE;
    flash.magic[1] = (uint8_t)(RFW_FLASH_MAGIC_LE >> 8);
    flash.magic[2] = (uint8_t)(RFW_FLASH_MAGIC_LE >> 16);
    flash.magic[3] = (uint8_t)(RFW_FLASH_MAGIC_LE >> 24);
    if (image != NULL) {
        memcpy(flash.image, image, RFW_IMAGE_SIZE);
        flash.has_image = 1u;
    }
    if (uds_flash != NULL) {
        memcpy(flash.uds, uds_flash, RFW_FLASH_UDS_BYTES);
    }
    rfw_ecu_init(&b->ecu, &flash, NULL, &b->uds);
    rfw_uds_init(&b->uds, &b->ecu, cfg, now_us);
}

int rfw_host_uds_handle(rfw_host_uds_bench_t *b, int functional, const uint8_t *req, size_t len, uint32_t now_us,
                        uint8_t *resp, size_t *resp_len)
{
    return functional ? rfw_uds_handle_functional(&b->uds, &b->ecu, req, len, now_us, resp, resp_len)
                      : rfw_uds_handle(&b->uds, &b->ecu, req, len, now_us, resp, resp_len);
}

void rfw_host_uds_poll_server(rfw_host_uds_bench_t *b, uint32_t now_us)
{
    rfw_uds_poll_server(&b->uds, &b->ecu, now_us);
}

static size_t drain(rfw_host_uds_bench_t *b, uint32_t *out_ids, uint8_t *out_data, uint8_t *out_lens, size_t max_out)
{
    rfw_frame_t f;
    size_t n = 0u;
    while (n < max_out && rfw_ecu_take_frame(&b->ecu, &f)) {
        out_ids[n] = f.id;
        out_lens[n] = f.len;
        memcpy(&out_data[8u * n], f.data, 8u);
        n++;
    }
    return n;
}

size_t rfw_host_uds_frame(rfw_host_uds_bench_t *b, uint32_t id, const uint8_t *data, uint8_t len, uint32_t now_us,
                          uint32_t *out_ids, uint8_t *out_data, uint8_t *out_lens, size_t max_out)
{
    rfw_ecu_on_frame(&b->ecu, id, data, len, now_us);
    return drain(b, out_ids, out_data, out_lens, max_out);
}

size_t rfw_host_uds_poll(rfw_host_uds_bench_t *b, uint32_t now_us, uint32_t *due_us, uint32_t *out_ids,
                         uint8_t *out_data, uint8_t *out_lens, size_t max_out)
{
    *due_us = rfw_uds_poll(&b->uds, &b->ecu, now_us);
    return drain(b, out_ids, out_data, out_lens, max_out);
}

void rfw_host_uds_state(const rfw_host_uds_bench_t *b, uint32_t out[HOST_UDS_STATE_WORDS])
{
    const rfw_uds_t *u = &b->uds;
    const rfw_uds_counters_t *c = &u->counters;
    size_t k = 0u, f;
    memset(out, 0, HOST_UDS_STATE_WORDS * sizeof out[0]);
    out[k++] = u->session;
    out[k++] = u->verify_result;
    out[k++] = u->security.unlocked;
    out[k++] = u->security.failed_attempts;
    out[k++] = u->dl_active;
    out[k++] = u->dl_received;
    out[k++] = c->requests;
    out[k++] = c->negative;
    out[k++] = c->s3_timeouts;
    out[k++] = c->downloads_abandoned;
    out[k++] = c->activations;
    out[k++] = c->resets;
    out[k++] = c->session_changes;
    out[k++] = c->responses_dropped;
    out[k++] = u->tp.errors;
    out[k++] = rfw_ecu_state(&b->ecu);
    out[k++] = rfw_ecu_active_crc(&b->ecu);
    out[k++] = b->ecu.flash_dirty;
    for (f = 0u; f < RFW_FAULT_COUNT && k < HOST_UDS_STATE_WORDS; f++) {
        out[k++] = b->ecu.faults[f];
    }
}

void rfw_host_uds_flash(const rfw_host_uds_bench_t *b, uint8_t out[RFW_FLASH_UDS_BYTES])
{
    memcpy(out, b->ecu.flash.uds, RFW_FLASH_UDS_BYTES);
}

uint64_t rfw_host_siphash24(const uint8_t *key, const uint8_t *msg, size_t len)
{
    return rfw_siphash24(key, msg, len);
}

uint32_t rfw_host_security_key(uint32_t seed)
{
    return rfw_security_key(seed);
}

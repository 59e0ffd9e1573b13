/* rfw_uds.h -- the ECU's UDS (ISO 14229-1) server in C99, on ISO-TP (rfw_isotp.h).
 *
 * Mirrors firmware_model/uds_server.py (UdsServer) service for service, NRC for NRC, in the same check
 * order: the service table is generated from its SERVICES records (rfw_uds_spec.h: SID, sessions,
 * sub-function, functional, handler), the DIDs from uds_dids.DIDS, SecurityAccess from uds_security.py
 * (rfw_security.h). Same requests at the same times give the same responses
 * (tests/test_firmware_c_uds.py): rfw_uds_handle / rfw_uds_handle_functional / rfw_uds_poll_server are
 * UdsServer.handle / handle_functional / poll with time in microseconds.
 *
 * On the bus (the ECU core's hooks, rfw_ecu.h): rfw_uds_on_frame takes DIAG_REQ / DIAG_FUNC_REQ frames,
 * rfw_uds_poll runs the timers (N_Cr, N_Bs, STmin, S3, transfer-abandon, SecurityAccess delay); frames go
 * out through rfw_ecu_send on DIAG_RESP. A response produced while the previous one is still being sent
 * waits in a queue of one and follows it (as can-isotp's send queue does); one more while that one waits is
 * dropped and counted (can-isotp's queue has no bound; a tester waits for each answer). Consecutive frames
 * leave RFW_UDS_OUT_RESERVE places of the ECU's out-queue free for its own frames; the rest follow at the
 * next poll (rfw_uds_poll then returns 0).
 *
 * Persistent: the SecurityAccess bytes of rfw_security.h in ecu->flash.uds (ecu->flash_dirty is set when
 * they change). rfw_uds_init restores from them; rfw_uds_provision writes the DRBG key the bench provisions.
 * No heap, no float, no globals: everything lives in one rfw_uds_t the caller owns. */
#ifndef RFW_UDS_H
#define RFW_UDS_H

#include <stddef.h>
#include <stdint.h>

#include "rfw_ecu.h"
#include "rfw_isotp.h"
#include "rfw_security.h"
#include "rfw_uds_spec.h"

#define RFW_UDS_OUT_RESERVE 2u /* out-queue places consecutive frames leave to the ECU's own frames */

typedef struct {
    uint32_t s3_us;               /* S3server: a non-default session without requests falls back */
    uint32_t transfer_timeout_us; /* a download without activity is abandoned */
    uint32_t security_delay_us;   /* lock-out after max_attempts wrong keys */
    uint8_t max_attempts;         /* >= 1 */
    uint8_t seed_kind;            /* enum rfw_seed_kind: RFW_SEED_DRBG on the board */
    uint32_t xorshift_state;      /* RFW_SEED_XORSHIFT's initial state */
} rfw_uds_config_t;

/* UdsServer.counters (ServerCounters, without the per-NRC histogram), 32 bit wrapping */
typedef struct {
    uint32_t requests, negative, s3_timeouts, downloads_abandoned, activations, resets, session_changes;
    uint32_t responses_dropped; /* responses produced while one was being sent and another waited */
} rfw_uds_counters_t;

struct rfw_uds {
    rfw_uds_config_t cfg;
    uint8_t session;
    uint8_t verify_result; /* DID 0xF1A3 */
    /* the download in progress (UdsServer.download) */
    uint8_t dl_active, dl_exited, dl_last_counter, dl_has_blocks;
    uint16_t dl_received;
    uint32_t dl_last_activity_us;
    uint32_t last_request_us;
    rfw_uds_counters_t counters;
    rfw_security_t security;
    rfw_isotp_t tp;
    uint16_t queued_len; /* a response waiting for the one in transmission (0: none) */
    uint8_t queued[RFW_UDS_RESP_MAX];
};

void rfw_uds_config_default(rfw_uds_config_t *cfg);
/* Power-on: after rfw_ecu_init (restores SecurityAccess from ecu->flash.uds). cfg NULL = defaults. */
void rfw_uds_init(rfw_uds_t *uds, rfw_ecu_t *ecu, const rfw_uds_config_t *cfg, uint32_t now_us);
/* Write the DRBG key and counter into the flash (the bench's provisioning step); sets flash_dirty. */
void rfw_uds_provision(rfw_ecu_t *ecu, const uint8_t key[RFW_DRBG_KEY_BYTES], uint32_t counter);

/* One physical request -> 1 and the response in resp (RFW_UDS_RESP_MAX bytes of room), or 0 (none).
 * Only the first RFW_UDS_REQ_KEEP bytes of a longer request are read. */
int rfw_uds_handle(rfw_uds_t *uds, rfw_ecu_t *ecu, const uint8_t *req, size_t len, uint32_t now_us,
                   uint8_t *resp, size_t *resp_len);
/* One functional request (DIAG_FUNC_REQ), as UdsServer.handle_functional. */
int rfw_uds_handle_functional(rfw_uds_t *uds, rfw_ecu_t *ecu, const uint8_t *req, size_t len, uint32_t now_us,
                              uint8_t *resp, size_t *resp_len);
/* The server's timers (UdsServer.poll: S3, transfer-abandon) and the end of a SecurityAccess lock-out. */
void rfw_uds_poll_server(rfw_uds_t *uds, rfw_ecu_t *ecu, uint32_t now_us);

/* rfw_uds_on_frame and rfw_uds_poll: declared in rfw_ecu.h (the ECU core calls them). */

#endif /* RFW_UDS_H */

/* rfw_uds.c -- the UDS server: the service table of uds_server.SERVICES, its handlers, the DIDs, and the
 * ISO-TP hooks of the ECU core (what and why: rfw_uds.h). */
#include <string.h>

#include "rfw_uds.h"

typedef char rfw_uds_flash_fits[(RFW_SEC_FLASH_BYTES <= RFW_FLASH_UDS_BYTES) ? 1 : -1];

/* A handler: 0 and the response in resp / *rlen, or the NRC. req holds min(len, RFW_UDS_REQ_KEEP) bytes. */
typedef uint8_t (*uds_handler_t)(rfw_uds_t *u, rfw_ecu_t *ecu, const uint8_t *req, size_t len, uint32_t now,
                                 uint8_t *resp, size_t *rlen);

typedef struct {
    uint8_t sid;
    uint8_t sessions; /* bit s: served in session s */
    uint8_t subfunction;
    uint8_t functional;
    uds_handler_t handler;
} uds_service_t;

/* A DID reader writes the value and returns its length. */
typedef size_t (*did_reader_t)(const rfw_uds_t *u, const rfw_ecu_t *ecu, uint8_t *out);

typedef struct {
    uint16_t did;
    uint8_t length; /* 0: the rest of the response */
    did_reader_t read;
} uds_did_t;

/* --- helpers ----------------------------------------------------------------------------------------- */
static int expired(uint32_t start_us, uint32_t timeout_us, uint32_t now_us)
{
    return (uint32_t)(now_us - start_us) > timeout_us;
}

static uint32_t time_left(uint32_t start_us, uint32_t timeout_us, uint32_t now_us)
{
    uint32_t elapsed = now_us - start_us;
    return elapsed > timeout_us ? 0u : timeout_us - elapsed + 1u;
}

static void put_be16(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)(v >> 8);
    p[1] = (uint8_t)v;
}

static void put_be32(uint8_t *p, uint32_t v)
{
    put_be16(p, v >> 16);
    put_be16(p + 2, v);
}

static uint32_t get_be(const uint8_t *p, size_t n)
{
    uint32_t v = 0u;
    size_t k;
    for (k = 0u; k < n; k++) {
        v = (v << 8) | p[k];
    }
    return v;
}

static void abort_download(rfw_uds_t *u, rfw_ecu_t *ecu)
{
    u->dl_active = 0u;
    rfw_ecu_clear_staged(ecu);
}

static void enter_session(rfw_uds_t *u, rfw_ecu_t *ecu, uint8_t session)
{
    if (session == RFW_UDS_DEFAULT_SESSION && u->session == RFW_UDS_DEFAULT_SESSION) {
        return;
    }
    u->session = session;
    rfw_security_lock(&u->security);
    if (u->dl_active) {
        u->counters.downloads_abandoned++;
        abort_download(u, ecu);
    }
}

/* --- DIDs (uds_dids.DIDS) ------------------------------------------------------------------------------ */
static size_t did_active_session(const rfw_uds_t *u, const rfw_ecu_t *ecu, uint8_t *out)
{
    (void)ecu;
    out[0] = u->session;
    return 1u;
}

static size_t did_software_version(const rfw_uds_t *u, const rfw_ecu_t *ecu, uint8_t *out)
{
    (void)u;
    (void)ecu;
    memcpy(out, RFW_SOFTWARE_VERSION, sizeof RFW_SOFTWARE_VERSION - 1u);
    return sizeof RFW_SOFTWARE_VERSION - 1u;
}

static size_t did_active_genome_crc32(const rfw_uds_t *u, const rfw_ecu_t *ecu, uint8_t *out)
{
    (void)u;
    put_be32(out, rfw_ecu_active_crc(ecu));
    return 4u;
}

static size_t did_ecu_state(const rfw_uds_t *u, const rfw_ecu_t *ecu, uint8_t *out)
{
    (void)u;
    out[0] = rfw_ecu_state(ecu);
    return 1u;
}

static size_t did_fault_counters(const rfw_uds_t *u, const rfw_ecu_t *ecu, uint8_t *out)
{
    (void)u;
    memcpy(out, ecu->faults, RFW_FAULT_COUNT);
    return RFW_FAULT_COUNT;
}

static size_t did_last_verification_result(const rfw_uds_t *u, const rfw_ecu_t *ecu, uint8_t *out)
{
    (void)ecu;
    out[0] = u->verify_result;
    return 1u;
}

static size_t did_uds_history(const rfw_uds_t *u, const rfw_ecu_t *ecu, uint8_t *out)
{
    (void)ecu;
    put_be16(out, u->counters.resets > 0xFFFFu ? 0xFFFFu : u->counters.resets);
    put_be16(out + 2, u->counters.session_changes > 0xFFFFu ? 0xFFFFu : u->counters.session_changes);
    return 4u;
}

static const uds_did_t DIDS[RFW_UDS_N_DIDS] = RFW_UDS_DIDS_INIT;

/* --- services (UdsServer._session_control ... _routine_control) ---------------------------------------- */
static uint8_t uds_session_control(rfw_uds_t *u, rfw_ecu_t *ecu, const uint8_t *req, size_t len, uint32_t now,
                                   uint8_t *resp, size_t *rlen)
{
    uint8_t sub = req[1] & (uint8_t)~RFW_UDS_SUPPRESS_BIT;
    (void)now;
    if (len != 2u) {
        return RFW_NRC_INCORRECT_MESSAGE_LENGTH_OR_INVALID_FORMAT;
    }
    if (sub != RFW_UDS_DEFAULT_SESSION && sub != RFW_UDS_PROGRAMMING_SESSION && sub != RFW_UDS_EXTENDED_SESSION) {
        return RFW_NRC_SUB_FUNCTION_NOT_SUPPORTED;
    }
    if (sub != u->session) {
        u->counters.session_changes++;
    }
    enter_session(u, ecu, sub);
    resp[0] = RFW_SID_DIAGNOSTIC_SESSION_CONTROL + RFW_UDS_POSITIVE_OFFSET;
    resp[1] = sub;
    put_be16(resp + 2, RFW_UDS_P2_MS);
    put_be16(resp + 4, RFW_UDS_P2_STAR_10MS);
    *rlen = 6u;
    return 0u;
}

static uint8_t uds_ecu_reset(rfw_uds_t *u, rfw_ecu_t *ecu, const uint8_t *req, size_t len, uint32_t now,
                             uint8_t *resp, size_t *rlen)
{
    uint8_t sub = req[1] & (uint8_t)~RFW_UDS_SUPPRESS_BIT;
    (void)now;
    if (len != 2u) {
        return RFW_NRC_INCORRECT_MESSAGE_LENGTH_OR_INVALID_FORMAT;
    }
    if (sub != RFW_UDS_HARD_RESET) {
        return RFW_NRC_SUB_FUNCTION_NOT_SUPPORTED;
    }
    if (u->dl_active) {
        u->counters.downloads_abandoned++;
    }
    u->counters.resets++;
    u->dl_active = 0u;
    u->session = RFW_UDS_DEFAULT_SESSION;
    u->verify_result = 0u;
    rfw_security_lock(&u->security);
    rfw_ecu_reset(ecu); /* RAM (staging buffer included) cleared; flash, i.e. the active genome, kept */
    resp[0] = RFW_SID_ECU_RESET + RFW_UDS_POSITIVE_OFFSET;
    resp[1] = sub;
    *rlen = 2u;
    return 0u;
}

static uint8_t uds_tester_present(rfw_uds_t *u, rfw_ecu_t *ecu, const uint8_t *req, size_t len, uint32_t now,
                                  uint8_t *resp, size_t *rlen)
{
    uint8_t sub = req[1] & (uint8_t)~RFW_UDS_SUPPRESS_BIT;
    (void)u;
    (void)ecu;
    (void)now;
    if (len != 2u) {
        return RFW_NRC_INCORRECT_MESSAGE_LENGTH_OR_INVALID_FORMAT;
    }
    if (sub != 0u) {
        return RFW_NRC_SUB_FUNCTION_NOT_SUPPORTED;
    }
    resp[0] = RFW_SID_TESTER_PRESENT + RFW_UDS_POSITIVE_OFFSET;
    resp[1] = sub;
    *rlen = 2u;
    return 0u;
}

static uint8_t uds_security_access(rfw_uds_t *u, rfw_ecu_t *ecu, const uint8_t *req, size_t len, uint32_t now,
                                   uint8_t *resp, size_t *rlen)
{
    uint8_t sub = req[1] & (uint8_t)~RFW_UDS_SUPPRESS_BIT;
    uint8_t nrc;
    if (sub != RFW_UDS_REQUEST_SEED && sub != RFW_UDS_SEND_KEY) {
        return RFW_NRC_SUB_FUNCTION_NOT_SUPPORTED;
    }
    resp[0] = RFW_SID_SECURITY_ACCESS + RFW_UDS_POSITIVE_OFFSET;
    resp[1] = sub;
    *rlen = 2u;
    if (sub == RFW_UDS_REQUEST_SEED) {
        if (len != 2u) {
            return RFW_NRC_INCORRECT_MESSAGE_LENGTH_OR_INVALID_FORMAT;
        }
        nrc = rfw_security_request_seed(&u->security, ecu->flash.uds, &ecu->flash_dirty, now, resp + 2);
        *rlen = 2u + RFW_UDS_SEED_BYTES;
        return nrc;
    }
    if (len != 2u + RFW_UDS_SEED_BYTES) {
        return RFW_NRC_INCORRECT_MESSAGE_LENGTH_OR_INVALID_FORMAT;
    }
    return rfw_security_send_key(&u->security, ecu->flash.uds, &ecu->flash_dirty, req + 2, now);
}

static uint8_t uds_read_did(rfw_uds_t *u, rfw_ecu_t *ecu, const uint8_t *req, size_t len, uint32_t now,
                            uint8_t *resp, size_t *rlen)
{
    size_t i, k, n = 1u;
    (void)now;
    if (len < 3u || (len - 1u) % 2u != 0u || (len - 1u) / 2u > RFW_UDS_MAX_DIDS) {
        return RFW_NRC_INCORRECT_MESSAGE_LENGTH_OR_INVALID_FORMAT;
    }
    resp[0] = RFW_SID_READ_DATA_BY_IDENTIFIER + RFW_UDS_POSITIVE_OFFSET;
    for (i = 1u; i < len; i += 2u) {
        uint32_t did = get_be(req + i, 2u);
        for (k = 0u; k < RFW_UDS_N_DIDS; k++) {
            if (DIDS[k].did == did) {
                resp[n] = req[i];
                resp[n + 1u] = req[i + 1u];
                n += 2u + DIDS[k].read(u, ecu, resp + n + 2u);
                break;
            }
        }
    }
    if (n == 1u) {
        return RFW_NRC_REQUEST_OUT_OF_RANGE; /* no supported data identifier requested */
    }
    *rlen = n;
    return 0u;
}

static uint8_t uds_request_download(rfw_uds_t *u, rfw_ecu_t *ecu, const uint8_t *req, size_t len, uint32_t now,
                                    uint8_t *resp, size_t *rlen)
{
    size_t n_size, n_addr;
    if (!u->security.unlocked) {
        return RFW_NRC_SECURITY_ACCESS_DENIED;
    }
    if (len < 3u) {
        return RFW_NRC_INCORRECT_MESSAGE_LENGTH_OR_INVALID_FORMAT;
    }
    n_size = (size_t)(req[2] >> 4);
    n_addr = (size_t)(req[2] & 0x0Fu);
    if (n_size < 1u || n_size > 4u || n_addr < 1u || n_addr > 4u) {
        return RFW_NRC_REQUEST_OUT_OF_RANGE;
    }
    if (len != 3u + n_addr + n_size) {
        return RFW_NRC_INCORRECT_MESSAGE_LENGTH_OR_INVALID_FORMAT;
    }
    if (rfw_ecu_state(ecu) == RFW_STATE_RUNNING) {
        return RFW_NRC_CONDITIONS_NOT_CORRECT; /* the rover is running */
    }
    if (u->dl_active && !u->dl_exited) {
        return RFW_NRC_CONDITIONS_NOT_CORRECT; /* a download is already in progress */
    }
    if (req[1] != 0x00u || get_be(req + 3, n_addr) != RFW_UDS_DOWNLOAD_ADDRESS ||
        get_be(req + 3 + n_addr, n_size) != RFW_UDS_DOWNLOAD_SIZE) {
        return RFW_NRC_REQUEST_OUT_OF_RANGE; /* dataFormatIdentifier, address, size */
    }
    rfw_ecu_clear_staged(ecu);
    u->dl_active = 1u;
    u->dl_exited = 0u;
    u->dl_received = 0u;
    u->dl_last_counter = 0u;
    u->dl_has_blocks = 0u;
    u->dl_last_activity_us = now;
    resp[0] = RFW_SID_REQUEST_DOWNLOAD + RFW_UDS_POSITIVE_OFFSET;
    resp[1] = 0x20u; /* lengthFormatIdentifier: 2 bytes of maxNumberOfBlockLength */
    put_be16(resp + 2, RFW_UDS_MAX_BLOCK_LENGTH);
    *rlen = 4u;
    return 0u;
}

static uint8_t uds_transfer_data(rfw_uds_t *u, rfw_ecu_t *ecu, const uint8_t *req, size_t len, uint32_t now,
                                 uint8_t *resp, size_t *rlen)
{
    uint8_t counter;
    size_t n;
    if (!u->security.unlocked) {
        return RFW_NRC_SECURITY_ACCESS_DENIED;
    }
    if (len < 2u) {
        return RFW_NRC_INCORRECT_MESSAGE_LENGTH_OR_INVALID_FORMAT;
    }
    if (!u->dl_active || u->dl_exited) {
        return RFW_NRC_REQUEST_SEQUENCE_ERROR; /* TransferData without an active RequestDownload */
    }
    counter = req[1];
    u->dl_last_activity_us = now;
    resp[0] = RFW_SID_TRANSFER_DATA + RFW_UDS_POSITIVE_OFFSET;
    resp[1] = counter;
    *rlen = 2u;
    if (u->dl_has_blocks && counter == u->dl_last_counter) {
        return 0u; /* a repeated block is acknowledged, not written again */
    }
    if (counter != (uint8_t)(u->dl_last_counter + 1u)) {
        return RFW_NRC_WRONG_BLOCK_SEQUENCE_COUNTER;
    }
    n = len - 2u;
    if (n == 0u || len > RFW_UDS_MAX_BLOCK_LENGTH) {
        return RFW_NRC_INCORRECT_MESSAGE_LENGTH_OR_INVALID_FORMAT;
    }
    if (u->dl_received + n > RFW_UDS_DOWNLOAD_SIZE) {
        u->counters.downloads_abandoned++;
        abort_download(u, ecu);
        return RFW_NRC_TRANSFER_DATA_SUSPENDED; /* more data than RequestDownload announced */
    }
    if (rfw_ecu_stage(ecu, req + 2, n, u->dl_received) != 0) {
        abort_download(u, ecu);
        return RFW_NRC_GENERAL_PROGRAMMING_FAILURE;
    }
    u->dl_received = (uint16_t)(u->dl_received + n);
    u->dl_last_counter = counter;
    u->dl_has_blocks = 1u;
    return 0u;
}

static uint8_t uds_transfer_exit(rfw_uds_t *u, rfw_ecu_t *ecu, const uint8_t *req, size_t len, uint32_t now,
                                 uint8_t *resp, size_t *rlen)
{
    (void)ecu;
    (void)req;
    if (!u->security.unlocked) {
        return RFW_NRC_SECURITY_ACCESS_DENIED;
    }
    if (len != 1u) {
        return RFW_NRC_INCORRECT_MESSAGE_LENGTH_OR_INVALID_FORMAT;
    }
    if (!u->dl_active || u->dl_exited) {
        return RFW_NRC_REQUEST_SEQUENCE_ERROR; /* RequestTransferExit without an active download */
    }
    u->dl_last_activity_us = now;
    if (u->dl_received != RFW_UDS_DOWNLOAD_SIZE) {
        return RFW_NRC_REQUEST_SEQUENCE_ERROR; /* not all bytes transferred */
    }
    u->dl_exited = 1u;
    resp[0] = RFW_SID_REQUEST_TRANSFER_EXIT + RFW_UDS_POSITIVE_OFFSET;
    *rlen = 1u;
    return 0u;
}

static uint8_t uds_routine_control(rfw_uds_t *u, rfw_ecu_t *ecu, const uint8_t *req, size_t len, uint32_t now,
                                   uint8_t *resp, size_t *rlen)
{
    uint8_t sub = req[1] & (uint8_t)~RFW_UDS_SUPPRESS_BIT;
    int code;
    if (sub < 1u || sub > RFW_UDS_ROUTINE_SUB_MAX) {
        return RFW_NRC_SUB_FUNCTION_NOT_SUPPORTED;
    }
    if (len < 4u) {
        return RFW_NRC_INCORRECT_MESSAGE_LENGTH_OR_INVALID_FORMAT;
    }
    if (get_be(req + 2, 2u) != RFW_UDS_ROUTINE_ACTIVATE || u->session != RFW_UDS_PROGRAMMING_SESSION) {
        return RFW_NRC_REQUEST_OUT_OF_RANGE;
    }
    if (sub != RFW_UDS_ROUTINE_START) {
        return RFW_NRC_SUB_FUNCTION_NOT_SUPPORTED; /* routine 0xFF01 only supports start */
    }
    if (!u->security.unlocked) {
        return RFW_NRC_SECURITY_ACCESS_DENIED;
    }
    if (len != 4u) {
        return RFW_NRC_INCORRECT_MESSAGE_LENGTH_OR_INVALID_FORMAT; /* no option record */
    }
    if (rfw_ecu_state(ecu) == RFW_STATE_RUNNING) {
        return RFW_NRC_CONDITIONS_NOT_CORRECT;
    }
    if (!u->dl_active || !u->dl_exited) {
        return RFW_NRC_REQUEST_SEQUENCE_ERROR; /* no completed download to verify */
    }
    u->dl_last_activity_us = now;
    u->dl_active = 0u;
    code = rfw_ecu_activate_staged(ecu);
    if (code != RFW_VERIFY_OK) {
        u->verify_result = (uint8_t)code;
        rfw_ecu_clear_staged(ecu);
        return RFW_NRC_GENERAL_PROGRAMMING_FAILURE;
    }
    u->verify_result = 0u;
    u->counters.activations++;
    resp[0] = RFW_SID_ROUTINE_CONTROL + RFW_UDS_POSITIVE_OFFSET;
    resp[1] = sub;
    resp[2] = req[2];
    resp[3] = req[3];
    *rlen = 4u;
    return 0u;
}

static const uds_service_t SERVICES[RFW_UDS_N_SERVICES] = RFW_UDS_SERVICES_INIT;

static const uds_service_t *find_service(uint8_t sid)
{
    size_t k;
    for (k = 0u; k < RFW_UDS_N_SERVICES; k++) {
        if (SERVICES[k].sid == sid) {
            return &SERVICES[k];
        }
    }
    return NULL;
}

/* --- entry points ------------------------------------------------------------------------------------ */
void rfw_uds_config_default(rfw_uds_config_t *cfg)
{
    cfg->s3_us = RFW_UDS_S3_US;
    cfg->transfer_timeout_us = RFW_UDS_TRANSFER_TIMEOUT_US;
    cfg->security_delay_us = RFW_UDS_SECURITY_DELAY_US;
    cfg->max_attempts = RFW_UDS_SECURITY_MAX_ATTEMPTS;
    cfg->seed_kind = RFW_SEED_DRBG;
    cfg->xorshift_state = 0x2545F491u; /* uds_security.XorShift32's default */
}

void rfw_uds_init(rfw_uds_t *uds, rfw_ecu_t *ecu, const rfw_uds_config_t *cfg, uint32_t now_us)
{
    memset(uds, 0, sizeof *uds);
    if (cfg != NULL) {
        uds->cfg = *cfg;
    } else {
        rfw_uds_config_default(&uds->cfg);
    }
    uds->session = RFW_UDS_DEFAULT_SESSION;
    uds->last_request_us = now_us;
    rfw_security_init(&uds->security, uds->cfg.security_delay_us, uds->cfg.max_attempts, uds->cfg.seed_kind,
                      uds->cfg.xorshift_state, ecu->flash.uds, now_us);
    rfw_isotp_init(&uds->tp);
}

void rfw_uds_provision(rfw_ecu_t *ecu, const uint8_t key[RFW_DRBG_KEY_BYTES], uint32_t counter)
{
    uint8_t *f = ecu->flash.uds;
    memcpy(f + RFW_SEC_FLASH_KEY, key, RFW_DRBG_KEY_BYTES);
    f[RFW_SEC_FLASH_COUNTER] = (uint8_t)counter;
    f[RFW_SEC_FLASH_COUNTER + 1u] = (uint8_t)(counter >> 8);
    f[RFW_SEC_FLASH_COUNTER + 2u] = (uint8_t)(counter >> 16);
    f[RFW_SEC_FLASH_COUNTER + 3u] = (uint8_t)(counter >> 24);
    ecu->flash_dirty = 1u;
}

void rfw_uds_poll_server(rfw_uds_t *uds, rfw_ecu_t *ecu, uint32_t now_us)
{
    if (uds->session != RFW_UDS_DEFAULT_SESSION && expired(uds->last_request_us, uds->cfg.s3_us, now_us)) {
        uds->counters.s3_timeouts++;
        enter_session(uds, ecu, RFW_UDS_DEFAULT_SESSION);
    }
    if (uds->dl_active && expired(uds->dl_last_activity_us, uds->cfg.transfer_timeout_us, now_us)) {
        uds->counters.downloads_abandoned++;
        abort_download(uds, ecu);
    }
    if (rfw_security_poll(&uds->security, ecu->flash.uds, now_us)) {
        ecu->flash_dirty = 1u;
    }
}

int rfw_uds_handle(rfw_uds_t *uds, rfw_ecu_t *ecu, const uint8_t *req, size_t len, uint32_t now_us,
                   uint8_t *resp, size_t *resp_len)
{
    const uds_service_t *service;
    uint8_t nrc;
    size_t n = 0u;
    rfw_uds_poll_server(uds, ecu, now_us);
    *resp_len = 0u;
    if (len == 0u) {
        return 0;
    }
    uds->counters.requests++;
    uds->last_request_us = now_us;
    service = find_service(req[0]);
    if (service == NULL) {
        nrc = RFW_NRC_SERVICE_NOT_SUPPORTED;
    } else if (!(service->sessions & (1u << uds->session))) {
        nrc = RFW_NRC_SERVICE_NOT_SUPPORTED_IN_ACTIVE_SESSION;
    } else if (service->subfunction && len < 2u) {
        nrc = RFW_NRC_INCORRECT_MESSAGE_LENGTH_OR_INVALID_FORMAT;
    } else {
        nrc = service->handler(uds, ecu, req, len, now_us, resp, &n);
    }
    if (nrc != 0u) {
        uds->counters.negative++;
        resp[0] = RFW_UDS_NEGATIVE_RESPONSE;
        resp[1] = req[0];
        resp[2] = nrc;
        *resp_len = 3u;
        return 1;
    }
    if (service->subfunction && (req[1] & RFW_UDS_SUPPRESS_BIT)) {
        return 0;
    }
    *resp_len = n;
    return 1;
}

int rfw_uds_handle_functional(rfw_uds_t *uds, rfw_ecu_t *ecu, const uint8_t *req, size_t len, uint32_t now_us,
                              uint8_t *resp, size_t *resp_len)
{
    const uds_service_t *service = len > 0u ? find_service(req[0]) : NULL;
    *resp_len = 0u;
    if (service == NULL || !service->functional) {
        rfw_uds_poll_server(uds, ecu, now_us);
        return 0;
    }
    if (!rfw_uds_handle(uds, ecu, req, len, now_us, resp, resp_len)) {
        return 0;
    }
    if (resp[0] == RFW_UDS_NEGATIVE_RESPONSE) {
        static const uint8_t silent[RFW_UDS_N_FUNCTIONAL_SILENT] = RFW_UDS_FUNCTIONAL_SILENT_INIT;
        size_t k;
        for (k = 0u; k < RFW_UDS_N_FUNCTIONAL_SILENT; k++) {
            if (resp[2] == silent[k]) {
                *resp_len = 0u;
                return 0;
            }
        }
    }
    return 1;
}

/* --- on the bus: the ECU core's hooks ----------------------------------------------------------------- */
static void pump(rfw_uds_t *uds, rfw_ecu_t *ecu, uint32_t now_us)
{
    uint8_t frame[RFW_ISOTP_FRAME_LEN];
    while (rfw_ecu_out_room(ecu) > RFW_UDS_OUT_RESERVE) {
        if (uds->tp.tx.state == RFW_TX_IDLE && uds->queued_len != 0u) {
            (void)rfw_isotp_send(&uds->tp, uds->queued, uds->queued_len, now_us);
            uds->queued_len = 0u;
        }
        if (!rfw_isotp_next_frame(&uds->tp, now_us, frame)) {
            break;
        }
        (void)rfw_ecu_send(ecu, RFW_ID_DIAG_RESP, frame, RFW_ISOTP_FRAME_LEN);
    }
}

void rfw_uds_on_frame(rfw_uds_t *uds, rfw_ecu_t *ecu, uint32_t id, const uint8_t *data, uint8_t len,
                      uint32_t now_us)
{
    uint8_t fc[RFW_ISOTP_FRAME_LEN];
    uint8_t resp[RFW_UDS_RESP_MAX];
    size_t n = 0u;
    int which = (id & RFW_CAN_ID_MASK) == RFW_ID_DIAG_REQ ? RFW_ISOTP_PHYSICAL : RFW_ISOTP_FUNCTIONAL;
    unsigned got = rfw_isotp_on_frame(&uds->tp, which, data, len, now_us, fc);
    if (got & RFW_ISOTP_SEND_FC) {
        (void)rfw_ecu_send(ecu, RFW_ID_DIAG_RESP, fc, RFW_ISOTP_FRAME_LEN);
    }
    if (got & RFW_ISOTP_DELIVER) {
        const rfw_isotp_rx_t *rx = &uds->tp.rx[which];
        int answer = which == RFW_ISOTP_PHYSICAL
                         ? rfw_uds_handle(uds, ecu, rx->buf, rx->received, now_us, resp, &n)
                         : rfw_uds_handle_functional(uds, ecu, rx->buf, rx->received, now_us, resp, &n);
        if (answer && (uds->queued_len != 0u || rfw_isotp_send(&uds->tp, resp, n, now_us) != 0)) {
            if (uds->queued_len == 0u) {
                memcpy(uds->queued, resp, n);
                uds->queued_len = (uint16_t)n;
            } else {
                uds->counters.responses_dropped++;
            }
        }
    }
    pump(uds, ecu, now_us);
}

uint32_t rfw_uds_poll(rfw_uds_t *uds, rfw_ecu_t *ecu, uint32_t now_us)
{
    uint32_t due, t;
    rfw_isotp_poll_rx(&uds->tp, now_us);
    rfw_uds_poll_server(uds, ecu, now_us);
    pump(uds, ecu, now_us);
    due = uds->queued_len != 0u && uds->tp.tx.state == RFW_TX_IDLE ? 0u : rfw_isotp_due(&uds->tp, now_us);
    if (uds->session != RFW_UDS_DEFAULT_SESSION) {
        t = time_left(uds->last_request_us, uds->cfg.s3_us, now_us);
        due = t < due ? t : due;
    }
    if (uds->dl_active) {
        t = time_left(uds->dl_last_activity_us, uds->cfg.transfer_timeout_us, now_us);
        due = t < due ? t : due;
    }
    t = rfw_security_due(&uds->security, now_us);
    return t < due ? t : due;
}

/* rfw_ecu.c -- the ECU core: state machine, watchdog, slots, fault counters (firmware_model/ecu.py) and the
 * node's frame handling (hil/ecu_node.py): E2E Profile 1 (bus/e2e.py), sensor-set assembly
 * (bus/messages.py), motor command, heartbeat and trip announcement. See rfw_ecu.h. */
#include <string.h>

#include "rfw_ecu.h"

#define N_SENSOR_FRAMES 4u
#define BODY_INDEX 3u
#define NIBBLE_MASK 0x0Fu
#define COUNTER_INVALID 0x0Fu /* no valid Profile 1 alive counter */
#define GROUND_PER_FRAME 4u
#define CYCLE_HALF_RANGE (RFW_CYCLE_COUNTER_MOD / 2u)

enum e2e_status { E2E_OK, E2E_WRONG_CRC, E2E_SEQUENCE };

static const uint16_t sensor_data_ids[N_SENSOR_FRAMES] = {
    RFW_E2E_ID_SENS_GROUND_A, RFW_E2E_ID_SENS_GROUND_B, RFW_E2E_ID_SENS_GROUND_C, RFW_E2E_ID_SENS_BODY};

/* --- time (wrap-safe) --- */
static int time_reached(uint32_t now, uint32_t due)
{
    return (int32_t)(now - due) >= 0;
}

static uint32_t time_min(uint32_t a, uint32_t b)
{
    return (int32_t)(a - b) <= 0 ? a : b;
}

/* --- fault counters --- */
static void bump(rfw_ecu_t *ecu, unsigned fault, uint32_t n)
{
    uint32_t v = (uint32_t)ecu->faults[fault] + n;
    ecu->faults[fault] = (uint8_t)(v > RFW_FAULT_COUNTER_MAX || v < n ? RFW_FAULT_COUNTER_MAX : v);
}

/* --- E2E Profile 1, Data ID mode BOTH --- */
uint8_t rfw_e2e_crc(const uint8_t *data, uint8_t len, uint16_t data_id)
{
    /* CRC-8 SAE J1850 (poly 0x1D) over Data ID low, high and bytes 1..len-1; AUTOSAR's start value 0xFF and
     * final XORs cancel to start 0x00, no final XOR */
    uint8_t crc = 0u;
    uint8_t k;
    int b;
    for (k = 0u; k < len + 1u; k++) {
        uint8_t byte = k == 0u ? (uint8_t)(data_id & 0xFFu) : k == 1u ? (uint8_t)(data_id >> 8) : data[k - 1u];
        crc ^= byte;
        for (b = 0; b < 8; b++) {
            crc = (uint8_t)((crc & 0x80u) ? (uint8_t)(crc << 1) ^ 0x1Du : (uint8_t)(crc << 1));
        }
    }
    return crc;
}

static enum e2e_status e2e_check(rfw_e2e_rx_t *rx, const uint8_t *data, uint8_t len, uint8_t dlc, uint16_t did)
{
    uint8_t received, delta;
    if (len != dlc) {
        return E2E_WRONG_CRC; /* malformed: counted as a CRC fault */
    }
    received = data[1] & 0x0Fu;
    if (rfw_e2e_crc(data, len, did) != data[0]) {
        return E2E_WRONG_CRC;
    }
    if (received == COUNTER_INVALID) {
        return E2E_SEQUENCE;
    }
    if (!rx->has_last) {
        rx->has_last = 1u;
        rx->last = received;
        return E2E_OK;
    }
    delta = (uint8_t)((received + RFW_E2E_COUNTER_MOD - rx->last) % RFW_E2E_COUNTER_MOD);
    if (delta == 0u) {
        return E2E_SEQUENCE; /* repeated */
    }
    rx->last = received;
    return delta <= RFW_E2E_MAX_DELTA_COUNTER ? E2E_OK : E2E_SEQUENCE;
}

static uint8_t next_counter(uint8_t *c)
{
    uint8_t v = *c;
    *c = (uint8_t)((v + 1u) % RFW_E2E_COUNTER_MOD);
    return v;
}

/* --- out-queue --- */
int rfw_ecu_send(rfw_ecu_t *ecu, uint32_t id, const uint8_t *data, uint8_t len)
{
    rfw_frame_t *f;
    if (ecu->out_len >= RFW_ECU_OUT_QUEUE || len > 8u) {
        ecu->stats.out_overflows++;
        return -1;
    }
    f = &ecu->out[(ecu->out_head + ecu->out_len) % RFW_ECU_OUT_QUEUE];
    f->id = id;
    f->len = len;
    memset(f->data, 0, sizeof f->data);
    memcpy(f->data, data, len);
    ecu->out_len++;
    return 0;
}

int rfw_ecu_take_frame(rfw_ecu_t *ecu, rfw_frame_t *out)
{
    if (ecu->out_len == 0u) {
        return 0;
    }
    *out = ecu->out[ecu->out_head];
    ecu->out_head = (uint8_t)((ecu->out_head + 1u) % RFW_ECU_OUT_QUEUE);
    ecu->out_len--;
    return 1;
}

unsigned rfw_ecu_out_room(const rfw_ecu_t *ecu)
{
    return RFW_ECU_OUT_QUEUE - ecu->out_len;
}

static void send_protected(rfw_ecu_t *ecu, uint32_t id, uint8_t data[8], uint16_t did)
{
    data[0] = rfw_e2e_crc(data, 8u, did);
    (void)rfw_ecu_send(ecu, id, data, 8u);
}

static void send_status(rfw_ecu_t *ecu, uint8_t state, uint32_t last_cycle)
{
    uint8_t d[RFW_DLC_ECU_STATUS];
    uint32_t v[RFW_NSIG_ECU_STATUS];
    v[RFW_SIG_ECU_STATUS_E2E_CRC] = 0u;
    v[RFW_SIG_ECU_STATUS_E2E_COUNTER] = next_counter(&ecu->status_tx[0]);
    v[RFW_SIG_ECU_STATUS_STATE] = state;
    v[RFW_SIG_ECU_STATUS_GENOMECRC] = rfw_ecu_active_crc(ecu);
    v[RFW_SIG_ECU_STATUS_LASTCYCLE] = last_cycle;
    rfw_pack_ecu_status(d, v);
    send_protected(ecu, RFW_ID_ECU_STATUS, d, RFW_E2E_ID_ECU_STATUS);
}

static void send_faults(rfw_ecu_t *ecu)
{
    uint8_t d[RFW_DLC_ECU_FAULTS];
    uint32_t v[RFW_NSIG_ECU_FAULTS];
    uint32_t e2e = (uint32_t)ecu->faults[RFW_FAULT_E2E_CRC] + ecu->faults[RFW_FAULT_E2E_SEQUENCE];
    v[RFW_SIG_ECU_FAULTS_E2E_CRC] = 0u;
    v[RFW_SIG_ECU_FAULTS_E2E_COUNTER] = next_counter(&ecu->status_tx[1]);
    v[RFW_SIG_ECU_FAULTS_E2EERRORS] = e2e > RFW_FAULT_COUNTER_MAX ? RFW_FAULT_COUNTER_MAX : e2e;
    v[RFW_SIG_ECU_FAULTS_WATCHDOGTRIPS] = ecu->faults[RFW_FAULT_WATCHDOG_TRIPS];
    v[RFW_SIG_ECU_FAULTS_STALECYCLES] = ecu->faults[RFW_FAULT_STALE_CYCLES];
    rfw_pack_ecu_faults(d, v);
    send_protected(ecu, RFW_ID_ECU_FAULTS, d, RFW_E2E_ID_ECU_FAULTS);
}

static void send_motor(rfw_ecu_t *ecu, uint32_t cycle, const uint16_t motor[RFW_N_OUTPUTS])
{
    uint8_t d[RFW_DLC_MOTOR_CMD];
    uint32_t v[RFW_NSIG_MOTOR_CMD];
    v[RFW_SIG_MOTOR_CMD_E2E_CRC] = 0u;
    v[RFW_SIG_MOTOR_CMD_E2E_COUNTER] = next_counter(&ecu->motor_tx);
    v[RFW_SIG_MOTOR_CMD_CYCLE] = cycle;
    v[RFW_SIG_MOTOR_CMD_SPEED] = motor[0];
    v[RFW_SIG_MOTOR_CMD_STEER] = motor[1];
    rfw_pack_motor_cmd(d, v);
    send_protected(ecu, RFW_ID_MOTOR_CMD, d, RFW_E2E_ID_MOTOR_CMD);
}

/* --- lifecycle --- */
void rfw_ecu_config_default(rfw_ecu_config_t *cfg)
{
    cfg->cycle_period_us = RFW_CYCLE_PERIOD_US;
    cfg->status_period_us = RFW_CYCLE_US_ECU_STATUS;
    cfg->faults_period_us = RFW_CYCLE_US_ECU_FAULTS;
    cfg->watchdog_cycles = RFW_WATCHDOG_CYCLES;
}

static uint32_t read_u32le(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

/* The control loop's E2E state and the assembly: ECU RAM, started afresh by a reset or an activation. */
static void restart_control_comms(rfw_ecu_t *ecu)
{
    memset(ecu->sensor_rx, 0, sizeof ecu->sensor_rx);
    memset(ecu->pending, 0, sizeof ecu->pending);
    memset(ecu->pending_mask, 0, sizeof ecu->pending_mask);
    ecu->motor_tx = 0u;
    ecu->set_seq = 0u;
}

static void boot(rfw_ecu_t *ecu)
{
    int16_t genes[RFW_N_GENES];
    ecu->state = RFW_STATE_BOOT;
    if (ecu->flash.has_image) {
        if (rfw_image_check(ecu->flash.image, RFW_IMAGE_SIZE, genes) == RFW_VERIFY_OK) {
            rfw_genome_prepare(&ecu->genome, genes);
        } else {
            ecu->flash.has_image = 0u;
            ecu->flash_dirty = 1u;
        }
    }
    ecu->state = ecu->flash.has_image ? RFW_STATE_READY : RFW_STATE_WAIT_GENOME;
}

static void clear_ram(rfw_ecu_t *ecu)
{
    ecu->state = RFW_STATE_BOOT;
    ecu->last_cycle = -1;
    ecu->idle_cycles = 0u;
    memset(ecu->faults, 0, sizeof ecu->faults);
    memset(&ecu->genome, 0, sizeof ecu->genome);
    memset(ecu->staged, 0, sizeof ecu->staged);
    ecu->staged_len = 0u;
    restart_control_comms(ecu);
}

void rfw_ecu_init(rfw_ecu_t *ecu, const rfw_flash_t *flash, const rfw_ecu_config_t *cfg, rfw_uds_t *uds)
{
    memset(ecu, 0, sizeof *ecu);
    if (cfg != NULL) {
        ecu->cfg = *cfg;
    } else {
        rfw_ecu_config_default(&ecu->cfg);
    }
    if (ecu->cfg.watchdog_cycles == 0u) {
        ecu->cfg.watchdog_cycles = 1u;
    }
    if (flash != NULL && read_u32le(flash->magic) == RFW_FLASH_MAGIC_LE) {
        ecu->flash = *flash;
        ecu->flash.has_image = flash->has_image ? 1u : 0u;
    } else {
        ecu->flash.magic[0] = (uint8_t)(RFW_FLASH_MAGIC_LE & 0xFFu);
        ecu->flash.magic[1] = (uint8_t)((RFW_FLASH_MAGIC_LE >> 8) & 0xFFu);
        ecu->flash.magic[2] = (uint8_t)((RFW_FLASH_MAGIC_LE >> 16) & 0xFFu);
        ecu->flash.magic[3] = (uint8_t)(RFW_FLASH_MAGIC_LE >> 24);
    }
    ecu->uds = uds;
    clear_ram(ecu);
    boot(ecu);
}

void rfw_ecu_reset(rfw_ecu_t *ecu)
{
    clear_ram(ecu);
    boot(ecu);
}

uint8_t rfw_ecu_state(const rfw_ecu_t *ecu)
{
    return ecu->state;
}

int rfw_ecu_has_genome(const rfw_ecu_t *ecu)
{
    return ecu->flash.has_image != 0u;
}

uint32_t rfw_ecu_active_crc(const rfw_ecu_t *ecu)
{
    return ecu->flash.has_image ? read_u32le(&ecu->flash.image[RFW_IMAGE_CRC_OFFSET]) : 0u;
}

/* --- genome slots --- */
int rfw_ecu_stage(rfw_ecu_t *ecu, const uint8_t *data, size_t len, size_t offset)
{
    if (offset > ecu->staged_len || len > RFW_IMAGE_SIZE - offset) {
        return -1;
    }
    memcpy(&ecu->staged[offset], data, len);
    if (offset + len > ecu->staged_len) {
        ecu->staged_len = (uint8_t)(offset + len);
    }
    return 0;
}

void rfw_ecu_clear_staged(rfw_ecu_t *ecu)
{
    memset(ecu->staged, 0, sizeof ecu->staged);
    ecu->staged_len = 0u;
}

int rfw_ecu_activate_staged(rfw_ecu_t *ecu)
{
    int16_t genes[RFW_N_GENES];
    int code = rfw_image_check(ecu->staged, ecu->staged_len, genes);
    if (code != RFW_VERIFY_OK) {
        bump(ecu, RFW_FAULT_VERIFY_FAILURES, 1u);
        return code;
    }
    rfw_genome_prepare(&ecu->genome, genes);
    memcpy(ecu->flash.image, ecu->staged, RFW_IMAGE_SIZE);
    ecu->flash.has_image = 1u;
    ecu->flash_dirty = 1u;
    rfw_ecu_clear_staged(ecu);
    ecu->state = RFW_STATE_READY;
    ecu->last_cycle = -1;
    ecu->idle_cycles = 0u;
    restart_control_comms(ecu);
    return RFW_VERIFY_OK;
}

/* --- the cycle (Ecu.tick / Ecu.step) --- */
static void check_watchdog(rfw_ecu_t *ecu)
{
    if (ecu->state == RFW_STATE_RUNNING && ecu->idle_cycles >= ecu->cfg.watchdog_cycles) {
        ecu->state = RFW_STATE_SAFE_STOP;
        bump(ecu, RFW_FAULT_WATCHDOG_TRIPS, 1u);
    }
}

static void tick(rfw_ecu_t *ecu, uint32_t cycles)
{
    uint32_t idle = (uint32_t)ecu->idle_cycles + cycles;
    ecu->idle_cycles = (uint8_t)(idle > 0xFFu || idle < cycles ? 0xFFu : idle);
    check_watchdog(ecu);
}

/* One complete, E2E-valid set: 1 with motor words, 0 when discarded. */
static int step(rfw_ecu_t *ecu, uint32_t cycle, const rfw_sensor_words_t *w, uint16_t motor[RFW_N_OUTPUTS])
{
    if (ecu->last_cycle >= 0) {
        uint32_t ahead = (cycle - (uint32_t)ecu->last_cycle) % RFW_CYCLE_COUNTER_MOD;
        uint32_t missed;
        if (ahead == 0u || ahead >= CYCLE_HALF_RANGE) {
            bump(ecu, RFW_FAULT_STALE_CYCLES, 1u);
            return 0;
        }
        missed = ahead - 1u;
        if (missed != 0u) {
            bump(ecu, RFW_FAULT_MISSED_CYCLES, missed);
            if (missed > 0xFFu) {
                missed = 0xFFu;
            }
            if (missed > ecu->idle_cycles) { /* the larger of ticks and gap, never their sum */
                ecu->idle_cycles = (uint8_t)missed;
            }
            check_watchdog(ecu);
        }
    }
    if (ecu->state == RFW_STATE_WAIT_GENOME || ecu->state == RFW_STATE_BOOT) {
        bump(ecu, RFW_FAULT_NO_GENOME, 1u);
        return 0;
    }
    ecu->last_cycle = (int32_t)cycle;
    ecu->idle_cycles = 0u;
    if (ecu->state == RFW_STATE_SAFE_STOP) {
        motor[0] = RFW_MOTOR_SPEED_STOP;
        motor[1] = RFW_MOTOR_STEER_STRAIGHT;
        return 1;
    }
    ecu->state = RFW_STATE_RUNNING;
    rfw_control_step(&ecu->genome, w, motor);
    return 1;
}

/* --- the node --- */
static void watchdog_catch_up(rfw_ecu_t *ecu, uint32_t now)
{
    if (ecu->timer_started && time_reached(now, ecu->next_tick_us)) {
        uint32_t missed = (now - ecu->next_tick_us) / ecu->cfg.cycle_period_us + 1u;
        tick(ecu, missed);
        ecu->next_tick_us += missed * ecu->cfg.cycle_period_us;
    }
}

static int sensor_index(uint32_t aid)
{
    switch (aid) {
    case RFW_ID_SENS_GROUND_A:
        return 0;
    case RFW_ID_SENS_GROUND_B:
        return 1;
    case RFW_ID_SENS_GROUND_C:
        return 2;
    case RFW_ID_SENS_BODY:
        return 3;
    default:
        return -1;
    }
}

static void frame_of(const rfw_set_part_t *p, uint8_t data[8])
{
    data[0] = 0u;
    data[1] = 0u;
    memcpy(&data[2], p->payload, sizeof p->payload);
}

/* SensorAssembler.feed: 1 and the set when the frame completes one. */
static int assemble(rfw_ecu_t *ecu, uint32_t id, unsigned index, const uint8_t *data, uint8_t len, uint32_t *cycle,
                    rfw_sensor_words_t *w)
{
    uint8_t nibble;
    unsigned k, j;
    uint32_t seq;
    uint32_t v[RFW_NSIG_SENS_BODY];
    uint8_t frame[8];
    enum e2e_status status;
    if (id & (RFW_CAN_EFF_FLAG | RFW_CAN_RTR_FLAG | RFW_CAN_ERR_FLAG)) {
        return 0;
    }
    status = e2e_check(&ecu->sensor_rx[index], data, len, 8u, sensor_data_ids[index]);
    if (status != E2E_OK) {
        bump(ecu, status == E2E_WRONG_CRC ? RFW_FAULT_E2E_CRC : RFW_FAULT_E2E_SEQUENCE, 1u);
        return 0;
    }
    seq = ++ecu->set_seq;
    nibble = index == BODY_INDEX ? (uint8_t)(data[2] & NIBBLE_MASK) : (uint8_t)(data[1] >> 4);
    ecu->pending[nibble][index].seq = seq;
    memcpy(ecu->pending[nibble][index].payload, &data[2], 6u);
    ecu->pending_mask[nibble] = (uint8_t)(ecu->pending_mask[nibble] | (1u << index));
    if (ecu->pending_mask[nibble] != 0x0Fu) {
        return 0;
    }
    for (k = 0u; k < N_SENSOR_FRAMES; k++) {
        if (seq - ecu->pending[nibble][k].seq >= RFW_ASSEMBLY_WINDOW_FRAMES) {
            return 0;
        }
    }
    for (k = 0u; k < BODY_INDEX; k++) {
        frame_of(&ecu->pending[nibble][k], frame);
        rfw_unpack_sens_ground_a(frame, v); /* A, B and C share one layout (checked by the generator's test) */
        for (j = 0u; j < GROUND_PER_FRAME; j++) {
            w->ground[k * GROUND_PER_FRAME + j] = (uint16_t)v[RFW_SIG_SENS_GROUND_A_GROUND0 + j];
        }
    }
    frame_of(&ecu->pending[nibble][BODY_INDEX], frame);
    rfw_unpack_sens_body(frame, v);
    for (j = 0u; j < RFW_N_LATERAL; j++) {
        w->lateral[j] = (uint8_t)v[RFW_SIG_SENS_BODY_LATERAL0 + j];
    }
    w->speed = (uint16_t)v[RFW_SIG_SENS_BODY_SPEED];
    w->wheel = (uint16_t)v[RFW_SIG_SENS_BODY_WHEEL];
    *cycle = v[RFW_SIG_SENS_BODY_CYCLE];
    ecu->pending_mask[nibble] = 0u;
    ecu->stats.sets++;
    return 1;
}

static void announce_trip(rfw_ecu_t *ecu, int32_t last)
{
    send_status(ecu, RFW_STATE_SAFE_STOP, last > 0 ? (uint32_t)last : 0u);
    ecu->stats.trip_announcements++;
}

static void on_sensor_frame(rfw_ecu_t *ecu, uint32_t id, unsigned index, const uint8_t *data, uint8_t len,
                            uint32_t now)
{
    uint8_t was = ecu->state;
    int32_t last = ecu->last_cycle;
    uint32_t cycle = 0u;
    rfw_sensor_words_t w;
    uint16_t motor[RFW_N_OUTPUTS];
    int reply = 0;
    watchdog_catch_up(ecu, now); /* periods that ended before this frame, first */
    if (assemble(ecu, id, index, data, len, &cycle, &w) && step(ecu, cycle, &w, motor)) {
        if (ecu->timer_started) { /* a retriggered watchdog: its period restarts at an accepted set */
            ecu->next_tick_us = now + ecu->cfg.cycle_period_us;
        }
        if (ecu->state == RFW_STATE_SAFE_STOP) {
            ecu->stats.safe_stop_answers++;
        }
        reply = 1;
    }
    if (was == RFW_STATE_RUNNING && ecu->state == RFW_STATE_SAFE_STOP) {
        announce_trip(ecu, last); /* before the neutral answer it may cause */
    }
    if (reply) {
        send_motor(ecu, cycle, motor);
        ecu->stats.commands++;
    }
}

void rfw_ecu_on_frame(rfw_ecu_t *ecu, uint32_t id, const uint8_t *data, uint8_t len, uint32_t now_us)
{
    uint32_t aid = id & RFW_CAN_ID_MASK;
    int index = sensor_index(aid);
    int standard = (id & RFW_CAN_EFF_FLAG) == 0u;
    ecu->stats.frames++;
    if (index >= 0) {
        on_sensor_frame(ecu, id, (unsigned)index, data, len, now_us);
    } else if ((aid == RFW_ID_DIAG_REQ || aid == RFW_ID_DIAG_FUNC_REQ) && standard && ecu->uds != NULL) {
#ifdef RFW_ECU_WITH_UDS
        rfw_uds_on_frame(ecu->uds, ecu, id, data, len, now_us);
#endif
    } else if ((aid == RFW_ID_MOTOR_CMD || aid == RFW_ID_ECU_STATUS || aid == RFW_ID_ECU_FAULTS ||
                aid == RFW_ID_DIAG_RESP) &&
               standard) {
        ecu->stats.foreign_frames++; /* only this ECU sends these: another node forges them */
    } else {
        ecu->stats.ignored++;
    }
}

static uint32_t periods_due(uint32_t now, uint32_t due, uint32_t period)
{
    return (now - due) / period + 1u;
}

uint32_t rfw_ecu_on_timer(rfw_ecu_t *ecu, uint32_t now_us)
{
    uint8_t was;
    int32_t last;
    uint32_t next;
    if (!ecu->timer_started) { /* first pass: a heartbeat right away */
        ecu->timer_started = 1u;
        ecu->next_tick_us = now_us + ecu->cfg.cycle_period_us;
        ecu->next_status_us = now_us;
        ecu->next_faults_us = now_us;
    }
    was = ecu->state;
    last = ecu->last_cycle;
    watchdog_catch_up(ecu, now_us);
    if (was == RFW_STATE_RUNNING && ecu->state == RFW_STATE_SAFE_STOP) {
        announce_trip(ecu, last);
    }
    if (time_reached(now_us, ecu->next_status_us)) {
        int faults_due = time_reached(now_us, ecu->next_faults_us);
        send_status(ecu, ecu->state, ecu->last_cycle > 0 ? (uint32_t)ecu->last_cycle : 0u);
        if (faults_due) {
            send_faults(ecu);
        }
        ecu->stats.heartbeats++;
        ecu->next_status_us += periods_due(now_us, ecu->next_status_us, ecu->cfg.status_period_us) *
                               ecu->cfg.status_period_us;
        if (faults_due) {
            ecu->next_faults_us += periods_due(now_us, ecu->next_faults_us, ecu->cfg.faults_period_us) *
                                   ecu->cfg.faults_period_us;
        }
    }
    next = time_min(ecu->next_tick_us, ecu->next_status_us);
#ifdef RFW_ECU_WITH_UDS
    if (ecu->uds != NULL) {
        uint32_t wait = rfw_uds_poll(ecu->uds, ecu, now_us);
        if (wait != UINT32_MAX) {
            next = time_min(next, now_us + wait);
        }
    }
#endif
    return next;
}

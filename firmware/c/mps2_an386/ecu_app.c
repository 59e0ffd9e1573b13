/* ecu_app.c -- the board's application: the whole ECU (rfw_ecu.h, with the UDS server when built with
 * RFW_ECU_WITH_UDS) on the SLCAN link. Every received frame and every millisecond tick go to the ECU; the
 * frames it queues go out at once. Time: SysTick in microseconds (board_now_us).
 * Flash: rfw_flash_t read from RFW_PIL_FLASH_FILE over semihosting at boot (the host provisions the DRBG key
 * into it) and written back whenever the ECU marks it dirty, followed by a FLASH_SAVED frame (rfw_pil.h). */
#include <string.h>

#include "../rfw_ecu.h"
#include "board.h"
#include "rfw_pil.h"
#include "semihost.h"
#ifdef RFW_ECU_WITH_UDS
#include "../rfw_uds.h"
#endif

static rfw_ecu_t ecu;
#ifdef RFW_ECU_WITH_UDS
static rfw_uds_t uds;
#define RFW_APP_UDS (&uds)
#else
#define RFW_APP_UDS NULL
#endif

static rfw_flash_t flash_file; /* the boot read's buffer */

static void save_flash(void)
{
    rfw_can_frame_t c = {RFW_PIL_FLASH_SAVED_ID, 0u, 0u, 1u, {0u}};
    ecu.flash_dirty = 0u;
    c.data[0] = (uint8_t)(rfw_semihost_write_file(RFW_PIL_FLASH_FILE, &ecu.flash, sizeof ecu.flash) == 0 ? 0u : 1u);
    board_send_frame(&c);
}

static void drain(void)
{
    rfw_frame_t f;
    while (rfw_ecu_take_frame(&ecu, &f)) {
        rfw_can_frame_t c;
        c.id = f.id & RFW_CAN_ID_MASK;
        c.ext = (uint8_t)((f.id & RFW_CAN_EFF_FLAG) ? 1u : 0u);
        c.rtr = (uint8_t)((f.id & RFW_CAN_RTR_FLAG) ? 1u : 0u);
        c.dlc = f.len;
        memcpy(c.data, f.data, sizeof c.data);
        board_send_frame(&c);
    }
    if (ecu.flash_dirty) {
        save_flash();
    }
}

void board_app_init(uint32_t now_ms)
{
    const rfw_flash_t *boot_flash = NULL;
    (void)now_ms;
    if (rfw_semihost_read_file(RFW_PIL_FLASH_FILE, &flash_file, sizeof flash_file) == 0) {
        boot_flash = &flash_file;
    }
    rfw_ecu_init(&ecu, boot_flash, NULL, RFW_APP_UDS);
#ifdef RFW_ECU_WITH_UDS
    {
        rfw_uds_config_t cfg;
        rfw_uds_config_default(&cfg);
        rfw_uds_init(&uds, &ecu, &cfg, board_now_us());
    }
#endif
    drain();
}

static void put_u32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)((v >> 8) & 0xFFu);
    p[2] = (uint8_t)((v >> 16) & 0xFFu);
    p[3] = (uint8_t)(v >> 24);
}

/* the STATS frames of rfw_pil.h: the node counters, then the state and the fault counters */
static void send_stats(void)
{
    const rfw_ecu_stats_t *st = &ecu.stats;
    const uint32_t counters[10] = {st->frames,       st->sets,
                                   st->commands,     st->ignored,
                                   st->heartbeats,   st->safe_stop_answers,
                                   st->trip_announcements, st->foreign_frames,
                                   st->out_overflows, 0u};
    rfw_can_frame_t c = {0u, 0u, 0u, 8u, {0u}};
    unsigned k;
    for (k = 0u; k < RFW_PIL_STATS_FRAMES - 1u; k++) {
        c.id = RFW_PIL_STATS_ID + k;
        put_u32(&c.data[0], counters[2u * k]);
        put_u32(&c.data[4], counters[2u * k + 1u]);
        board_send_frame(&c);
    }
    c.id = RFW_PIL_STATS_ID + RFW_PIL_STATS_FRAMES - 1u;
    c.data[0] = ecu.state;
    memcpy(&c.data[1], ecu.faults, RFW_FAULT_COUNT);
    board_send_frame(&c);
}

void board_app_on_frame(const rfw_can_frame_t *f, uint32_t now_ms)
{
    uint32_t id = f->id | (f->ext ? RFW_CAN_EFF_FLAG : 0u) | (f->rtr ? RFW_CAN_RTR_FLAG : 0u);
    (void)now_ms;
    if (!f->ext && !f->rtr && f->id == RFW_PIL_STATS_REQ_ID) {
        send_stats();
        return;
    }
    rfw_ecu_on_frame(&ecu, id, f->data, f->dlc, board_now_us());
    drain();
}

void board_app_on_timer(uint32_t now_ms)
{
    (void)now_ms;
    (void)rfw_ecu_on_timer(&ecu, board_now_us());
    drain();
}

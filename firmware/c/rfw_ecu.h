/* rfw_ecu.h -- the ECU core in C99: state machine, watchdog, cycle-counter checks, genome slots
 * (verify-then-activate), fault counters, AUTOSAR E2E Profile 1, the sensor-set assembly and the
 * frames the ECU sends (motor command, heartbeat, trip announcement).
 *
 * Mirrors firmware_model/ecu.py (the Ecu) and the frame-level behaviour of hil/ecu_node.py (EcuNode):
 * the same frames in at the same times give the same frames out (tests/test_firmware_c_ecu.py).
 * No heap, no float, no globals: everything lives in one rfw_ecu_t the caller owns.
 *
 * Time: every entry point takes `now_us`, a free-running uint32 microsecond clock (SysTick on the
 * board, the bench's clock on the host). Comparisons are wrap-safe (differences as int32), so the
 * clock may wrap (every 71.6 min) as long as the ECU is called at least every 35 min.
 *
 * Frames out go to a small queue inside rfw_ecu_t, in send order; the caller drains it with
 * rfw_ecu_take_frame() after every call (the board writes them to SLCAN, the host binding returns them).
 *
 * CAN ids: bit 31 RFW_CAN_EFF_FLAG (29-bit id), bit 30 RFW_CAN_RTR_FLAG, bit 29 RFW_CAN_ERR_FLAG, as
 * SocketCAN's can_id; the id itself in the low 29 bits. Ids, lengths and layouts: rfw_frames.h
 * (generated from bus/rover.dbc).
 *
 * UDS seam (rfw_uds.c, branch i22-ecu-uds): rfw_ecu_t holds a pointer to the UDS/ISO-TP server state
 * (struct rfw_uds, defined in rfw_uds.h; NULL = no UDS server, diagnostic frames ignored as EcuNode(uds=False)
 * does). Standard-id frames on RFW_ID_DIAG_REQ (0x7E0, physical) and RFW_ID_DIAG_FUNC_REQ (0x7DF,
 * functional) go to rfw_uds_on_frame(); rfw_ecu_on_timer() calls rfw_uds_poll(). Both are called only when
 * the library is built with RFW_ECU_WITH_UDS defined (firmware/build.py does when rfw_uds.c exists).
 * The UDS server uses the rest of this API: rfw_ecu_state, rfw_ecu_stage, rfw_ecu_clear_staged,
 * rfw_ecu_activate_staged (-> enum rfw_verify code), rfw_ecu_reset, rfw_ecu_active_crc, ecu->faults[]
 * (DID 0xF1A2 bytes), rfw_ecu_send (DIAG_RESP frames into the out-queue), and ecu->flash.uds[] (its
 * persistent bytes: SecurityAccess attempt counter, delay, DRBG seed and counter), setting
 * ecu->flash_dirty when it changes them. */
#ifndef RFW_ECU_H
#define RFW_ECU_H

#include <stddef.h>
#include <stdint.h>

#include "rfw.h"
#include "rfw_frames.h"

#define RFW_CAN_EFF_FLAG 0x80000000u /* extended (29-bit) id */
#define RFW_CAN_RTR_FLAG 0x40000000u /* remote frame */
#define RFW_CAN_ERR_FLAG 0x20000000u /* error frame */
#define RFW_CAN_ID_MASK 0x1FFFFFFFu

#define RFW_ECU_OUT_QUEUE 16u          /* frames the out-queue holds (a full ISO-TP block fits) */
#define RFW_FLASH_MAGIC_LE 0x31485352u /* 'RSH1' read as uint32 little-endian: an initialised flash */
#define RFW_FLASH_UDS_BYTES 32u        /* persistent bytes owned by the UDS server (rfw_uds.c) */

/* ECU states (firmware_model.ecu.EcuState; the values go out in ECU_STATUS and DID 0xF1A1) */
enum rfw_ecu_state {
    RFW_STATE_BOOT = 0,
    RFW_STATE_WAIT_GENOME = 1,
    RFW_STATE_READY = 2,
    RFW_STATE_RUNNING = 3,
    RFW_STATE_SAFE_STOP = 4
};

/* Fault counters: saturating 8 bit, in DID 0xF1A2 byte order (firmware_model.ecu.FaultCounters) */
enum rfw_fault {
    RFW_FAULT_E2E_CRC = 0,
    RFW_FAULT_E2E_SEQUENCE = 1,
    RFW_FAULT_STALE_CYCLES = 2,
    RFW_FAULT_MISSED_CYCLES = 3,
    RFW_FAULT_WATCHDOG_TRIPS = 4,
    RFW_FAULT_VERIFY_FAILURES = 5,
    RFW_FAULT_NO_GENOME = 6,
    RFW_FAULT_COUNT = 7
};

/* One CAN frame (in or out). */
typedef struct {
    uint32_t id; /* with the RFW_CAN_*_FLAG bits */
    uint8_t len;
    uint8_t data[8];
} rfw_frame_t;

/* The flash image the board persists (byte arrays only: no padding, no endianness). Survives
 * rfw_ecu_reset(); rfw_ecu_init() boots from it. */
typedef struct {
    uint8_t magic[4];                  /* RFW_FLASH_MAGIC_LE; anything else = erased flash */
    uint8_t has_image;                 /* 1: image holds the active genome image */
    uint8_t reserved[3];
    uint8_t image[RFW_IMAGE_SIZE];     /* the active genome image */
    uint8_t uds[RFW_FLASH_UDS_BYTES];  /* owned by rfw_uds.c (0 = erased) */
} rfw_flash_t;

/* Timing configuration (defaults: rfw_ecu_config_default(), from the spec and the DBC cycle times). */
typedef struct {
    uint32_t cycle_period_us;  /* watchdog time base: one sensory-motor cycle */
    uint32_t status_period_us; /* ECU_STATUS heartbeat */
    uint32_t faults_period_us; /* ECU_FAULTS */
    uint8_t watchdog_cycles;   /* K: periods without a valid set while RUNNING -> SAFE_STOP (>= 1) */
} rfw_ecu_config_t;

/* E2E Profile 1 receiver state of one message (bus/e2e.py E2EReceiver). */
typedef struct {
    uint8_t has_last; /* 0 until the first valid frame */
    uint8_t last;     /* last valid alive counter */
} rfw_e2e_rx_t;

/* One part of a pending sensor set (bus/messages.py SensorAssembler): the frame's bytes 2..7 (bytes 0 and 1
 * hold CRC, alive counter and the slot's own cycle nibble) and its arrival number. */
typedef struct {
    uint32_t seq;       /* arrival number of the frame (set_seq when it was accepted) */
    uint8_t payload[6]; /* bytes 2..7 */
} rfw_set_part_t;

/* Counters of what the node did (hil/ecu_node.py EcuNode.stats; 32 bit, wrapping). */
typedef struct {
    uint32_t frames, sets, commands, ignored, heartbeats;
    uint32_t safe_stop_answers;  /* sets answered with the safe motor words in SAFE_STOP */
    uint32_t trip_announcements; /* ECU_STATUS frames sent at a watchdog trip */
    uint32_t foreign_frames;     /* frames with this ECU's own ids sent by someone else */
    uint32_t out_overflows;      /* frames dropped because the out-queue was full */
} rfw_ecu_stats_t;

struct rfw_uds; /* the UDS / ISO-TP server state, defined in rfw_uds.h (ecu-uds) */
typedef struct rfw_uds rfw_uds_t;

/* The whole ECU: the one state struct. */
typedef struct rfw_ecu {
    rfw_ecu_config_t cfg;
    rfw_flash_t flash;  /* RAM copy of the flash; the board writes it back when flash_dirty */
    uint8_t flash_dirty;
    /* --- ECU RAM (firmware_model.ecu.EcuRam): cleared by rfw_ecu_reset --- */
    uint8_t state;       /* enum rfw_ecu_state */
    int32_t last_cycle;  /* last accepted cycle counter, -1 = none */
    uint8_t idle_cycles; /* watchdog: cycles since the last valid set (saturates at 255) */
    uint8_t faults[RFW_FAULT_COUNT];
    rfw_genome_t genome; /* the active genome's genes, valid when flash.has_image */
    uint8_t staged[RFW_IMAGE_SIZE];
    uint8_t staged_len;
    /* control-loop E2E state (ECU RAM too: a reset or an activation starts it afresh) */
    rfw_e2e_rx_t sensor_rx[4]; /* SENS_GROUND_A, _B, _C, SENS_BODY */
    uint8_t motor_tx;          /* next MOTOR_CMD alive counter */
    uint32_t set_seq;          /* sensor frames accepted so far (assembly window) */
    rfw_set_part_t pending[16][4]; /* per cycle nibble: A, B, C, BODY */
    uint8_t pending_mask[16];      /* bit i: pending[n][i] holds a frame */
    /* --- node state (survives rfw_ecu_reset, as EcuNode's does) --- */
    uint8_t status_tx[2]; /* next ECU_STATUS / ECU_FAULTS alive counters */
    uint8_t timer_started;
    uint32_t next_tick_us, next_status_us, next_faults_us;
    rfw_ecu_stats_t stats;
    rfw_uds_t *uds; /* NULL = no UDS server */
    /* --- out-queue --- */
    rfw_frame_t out[RFW_ECU_OUT_QUEUE];
    uint8_t out_head, out_len;
} rfw_ecu_t;

/* --- lifecycle --- */
void rfw_ecu_config_default(rfw_ecu_config_t *cfg);
/* Init and boot from `flash` (NULL or a wrong magic = erased flash): BOOT -> READY with a valid image,
 * else WAIT_GENOME (an invalid image is erased, flash_dirty set). `cfg` NULL = defaults. `uds` may be NULL. */
void rfw_ecu_init(rfw_ecu_t *ecu, const rfw_flash_t *flash, const rfw_ecu_config_t *cfg, rfw_uds_t *uds);
/* Hard reset (Ecu.reset): ECU RAM and the control-loop E2E state cleared, flash kept, boot again. */
void rfw_ecu_reset(rfw_ecu_t *ecu);
uint8_t rfw_ecu_state(const rfw_ecu_t *ecu);
/* CRC32 of the active image (DID 0xF1A0), 0 when there is none (as ECU_STATUS carries it). */
uint32_t rfw_ecu_active_crc(const rfw_ecu_t *ecu);
int rfw_ecu_has_genome(const rfw_ecu_t *ecu);

/* --- genome slots (Ecu.stage / clear_staged / activate_staged) --- */
/* 0, or -1 when offset is past the written data or the block runs past RFW_IMAGE_SIZE. */
int rfw_ecu_stage(rfw_ecu_t *ecu, const uint8_t *data, size_t len, size_t offset);
void rfw_ecu_clear_staged(rfw_ecu_t *ecu);
/* Verify the staged image and make it active (flash_dirty, READY, E2E restarted); on failure the active slot
 * is untouched, verify_failures counts it and the staged bytes stay. Returns the enum rfw_verify code. */
int rfw_ecu_activate_staged(rfw_ecu_t *ecu);

/* --- the node --- */
/* One received frame (EcuNode.on_frame). */
void rfw_ecu_on_frame(rfw_ecu_t *ecu, uint32_t id, const uint8_t *data, uint8_t len, uint32_t now_us);
/* The watchdog / heartbeat timer (EcuNode.timer_step); returns the time it is next due. */
uint32_t rfw_ecu_on_timer(rfw_ecu_t *ecu, uint32_t now_us);
/* Pop the oldest frame to send into *out: 1, or 0 when the queue is empty. */
int rfw_ecu_take_frame(rfw_ecu_t *ecu, rfw_frame_t *out);
/* Queue a frame to send (used by the UDS server for DIAG_RESP): 0, or -1 when the queue is full. */
int rfw_ecu_send(rfw_ecu_t *ecu, uint32_t id, const uint8_t *data, uint8_t len);
/* Free places in the out-queue (an ISO-TP sender sends no more consecutive frames than fit). */
unsigned rfw_ecu_out_room(const rfw_ecu_t *ecu);

/* --- E2E Profile 1 (bus/e2e.py) --- */
uint8_t rfw_e2e_crc(const uint8_t *data, uint8_t len, uint16_t data_id); /* CRC-8 over data id + bytes 1.. */

/* --- the UDS server's hooks (rfw_uds.c defines them; called with RFW_ECU_WITH_UDS) --- */
void rfw_uds_on_frame(rfw_uds_t *uds, rfw_ecu_t *ecu, uint32_t id, const uint8_t *data, uint8_t len,
                      uint32_t now_us);
/* Timers of ISO-TP and UDS (N_Cr, S3, SecurityAccess delay); returns microseconds until it wants the next
 * poll (UINT32_MAX: nothing pending). */
uint32_t rfw_uds_poll(rfw_uds_t *uds, rfw_ecu_t *ecu, uint32_t now_us);

#endif /* RFW_ECU_H */

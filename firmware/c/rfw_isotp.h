/* rfw_isotp.h -- ISO-TP (ISO 15765-2) for the UDS server: 11-bit normal addressing, classic CAN.
 *
 * Mirrors the on-wire behaviour of the ECU's can-isotp stacks (bus/isotp_link.py, ISOTP_PARAMS): one
 * receiver for physical requests (DIAG_REQ 0x7E0) and one for functional ones (DIAG_FUNC_REQ 0x7DF), both
 * answering with flow control on DIAG_RESP (0x7E8), and one sender on DIAG_RESP. Frames sent are padded to
 * RFW_ISOTP_FRAME_LEN bytes with RFW_ISOTP_PADDING.
 *
 * Receiving (per receiver, as can-isotp's rx state machine): single frames (also the escaped `00 LL` form)
 * are delivered; a first frame starts a reception and is answered with FC CTS (BS = RFW_ISOTP_BLOCKSIZE,
 * STmin = RFW_ISOTP_STMIN), or FC overflow when longer than RFW_ISOTP_MAX_FRAME; consecutive frames must
 * come in sequence (a wrong one ends the reception) and within N_Cr of the previous FC/CF; the message is
 * delivered on the consecutive frame that completes it. A new SF or FF interrupts a reception; an invalid
 * frame (empty, unknown type, bad SF/FF/FC fields) ends it; a CF while idle is ignored.
 * A payload longer than RFW_UDS_REQ_KEEP keeps its first RFW_UDS_REQ_KEEP bytes and its true length:
 * every UDS request that long is refused from its length alone (rfw_uds.c), so nothing is lost.
 *
 * Sending: up to 7 bytes as a single frame; longer as a first frame, then wait for FC (N_Bs): CTS takes the
 * tester's BS and STmin (0x00-0x7F ms, 0xF1-0xF9 100-900 us) -- a CF goes out when more than STmin has
 * passed since the FC / the previous CF, and after BS frames the sender waits for the next FC; WAIT
 * (FS=1) is ignored (can-isotp's wftmax = 0: N_Bs keeps running); OVERFLOW (FS=2) or N_Bs expiry abandons
 * the message. An FC while idle is ignored.
 *
 * Errors are counted in `errors` (can-isotp reports them to its error handler). No heap, no float, no globals. */
#ifndef RFW_ISOTP_H
#define RFW_ISOTP_H

#include <stddef.h>
#include <stdint.h>

#include "rfw_uds_spec.h"

/* one receiver (physical or functional) */
typedef struct {
    uint8_t active;     /* a multi-frame reception is running */
    uint8_t next_sn;    /* sequence number of the next CF */
    uint8_t block_count; /* CFs received since the last FC */
    uint16_t total;     /* message length (first frame) */
    uint16_t received;  /* bytes received so far (may exceed what is kept) */
    uint32_t cf_timer_us; /* N_Cr started at this time */
    uint8_t buf[RFW_UDS_REQ_KEEP];
} rfw_isotp_rx_t;

/* RFW_TX_START: a message waits for its SF / FF */
enum rfw_isotp_tx_state { RFW_TX_IDLE = 0, RFW_TX_START = 1, RFW_TX_WAIT_FC = 2, RFW_TX_SEND_CF = 3 };

typedef struct {
    uint8_t state;       /* enum rfw_isotp_tx_state */
    uint8_t sn;          /* sequence number of the next CF */
    uint8_t bs;          /* tester's block size (0: no limit) */
    uint8_t block_count; /* CFs sent in this block */
    uint16_t len, sent;
    uint32_t fc_timer_us;    /* N_Bs started at this time */
    uint32_t stmin_timer_us; /* STmin started at this time */
    uint32_t stmin_us;
    uint8_t buf[RFW_UDS_RESP_MAX];
} rfw_isotp_tx_t;

typedef struct {
    rfw_isotp_rx_t rx[2]; /* RFW_ISOTP_PHYSICAL, RFW_ISOTP_FUNCTIONAL */
    rfw_isotp_tx_t tx;
    uint32_t errors; /* invalid / unexpected frames, timeouts, overflows */
} rfw_isotp_t;

#define RFW_ISOTP_PHYSICAL 0
#define RFW_ISOTP_FUNCTIONAL 1

/* what rfw_isotp_on_frame asks of its caller (flags) */
#define RFW_ISOTP_DELIVER 1u  /* rx[which] holds a complete message: `received` bytes, the first kept in buf */
#define RFW_ISOTP_SEND_FC 2u  /* send `fc` (8 bytes) on RFW_ID_DIAG_RESP */

void rfw_isotp_init(rfw_isotp_t *tp);
/* One frame received on receiver `which`; returns RFW_ISOTP_* flags (fc filled when SEND_FC). */
unsigned rfw_isotp_on_frame(rfw_isotp_t *tp, int which, const uint8_t *data, uint8_t len, uint32_t now_us,
                            uint8_t fc[RFW_ISOTP_FRAME_LEN]);
/* Run the receive timers (N_Cr). */
void rfw_isotp_poll_rx(rfw_isotp_t *tp, uint32_t now_us);
/* Start sending `len` (1..RFW_UDS_RESP_MAX) bytes; 0, or -1 while a message is still being sent. */
int rfw_isotp_send(rfw_isotp_t *tp, const uint8_t *payload, size_t len, uint32_t now_us);
/* The next frame of the message in transmission that is due at now_us (8 bytes): 1, else 0. */
int rfw_isotp_next_frame(rfw_isotp_t *tp, uint32_t now_us, uint8_t frame[RFW_ISOTP_FRAME_LEN]);
/* Microseconds until the layer needs a poll (0: a frame is due now; UINT32_MAX: nothing pending). */
uint32_t rfw_isotp_due(const rfw_isotp_t *tp, uint32_t now_us);

#endif /* RFW_ISOTP_H */

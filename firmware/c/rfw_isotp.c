/* rfw_isotp.c -- ISO-TP receivers and sender of the UDS server (what and why: rfw_isotp.h). */
#include <string.h>

#include "rfw_isotp.h"

#define PCI_SF 0u
#define PCI_FF 1u
#define PCI_CF 2u
#define PCI_FC 3u
#define FS_CTS 0u
#define FS_WAIT 1u
#define FS_OVERFLOW 2u
#define SF_MAX 7u /* payload bytes of a classic single frame */
#define FF_DATA 6u
#define CF_DATA 7u

/* can-isotp's timers: timed out once MORE than the timeout has passed */
static int timed_out(uint32_t start_us, uint32_t timeout_us, uint32_t now_us)
{
    return (uint32_t)(now_us - start_us) > timeout_us;
}

static uint32_t time_left(uint32_t start_us, uint32_t timeout_us, uint32_t now_us)
{
    uint32_t elapsed = now_us - start_us;
    return elapsed > timeout_us ? 0u : timeout_us - elapsed + 1u;
}

static void pad_frame(uint8_t frame[RFW_ISOTP_FRAME_LEN], size_t used)
{
    memset(frame + used, RFW_ISOTP_PADDING, RFW_ISOTP_FRAME_LEN - used);
}

static void make_fc(uint8_t fc[RFW_ISOTP_FRAME_LEN], uint8_t status)
{
    fc[0] = (uint8_t)((PCI_FC << 4) | status);
    fc[1] = RFW_ISOTP_BLOCKSIZE;
    fc[2] = RFW_ISOTP_STMIN;
    pad_frame(fc, 3u);
}

/* append to a receiver, keeping the first RFW_UDS_REQ_KEEP bytes */
static void rx_append(rfw_isotp_rx_t *rx, const uint8_t *data, size_t n)
{
    size_t k;
    for (k = 0u; k < n; k++) {
        if (rx->received < RFW_UDS_REQ_KEEP) {
            rx->buf[rx->received] = data[k];
        }
        rx->received++;
    }
}

void rfw_isotp_init(rfw_isotp_t *tp)
{
    memset(tp, 0, sizeof *tp);
}

void rfw_isotp_poll_rx(rfw_isotp_t *tp, uint32_t now_us)
{
    int k;
    for (k = 0; k < 2; k++) {
        if (tp->rx[k].active && timed_out(tp->rx[k].cf_timer_us, RFW_ISOTP_N_CR_US, now_us)) {
            tp->rx[k].active = 0u; /* N_Cr: reception abandoned */
            tp->errors++;
        }
    }
}

static void tx_stop(rfw_isotp_tx_t *tx)
{
    tx->state = RFW_TX_IDLE;
    tx->len = tx->sent = 0u;
}

/* a valid flow control frame for the sender (can-isotp's _process_tx) */
static void tx_flow_control(rfw_isotp_t *tp, uint8_t status, uint8_t bs, uint32_t stmin_us, uint32_t now_us)
{
    rfw_isotp_tx_t *tx = &tp->tx;
    if (status == FS_OVERFLOW) {
        tx_stop(tx);
        tp->errors++;
        return;
    }
    if (tx->state != RFW_TX_WAIT_FC && tx->state != RFW_TX_SEND_CF) {
        tp->errors++; /* unexpected flow control */
        return;
    }
    if (status == FS_WAIT) {
        tp->errors++; /* wait frames unsupported (wftmax 0): N_Bs keeps running */
        return;
    }
    if (tx->state == RFW_TX_WAIT_FC && timed_out(tx->fc_timer_us, RFW_ISOTP_N_BS_US, now_us)) {
        tx_stop(tx); /* N_Bs expired before this FC */
        tp->errors++;
        return;
    }
    tx->stmin_us = stmin_us;
    tx->bs = bs;
    if (tx->state == RFW_TX_WAIT_FC) {
        tx->block_count = 0u;
        tx->stmin_timer_us = now_us;
        tx->state = RFW_TX_SEND_CF;
    }
}

unsigned rfw_isotp_on_frame(rfw_isotp_t *tp, int which, const uint8_t *data, uint8_t len, uint32_t now_us,
                            uint8_t fc[RFW_ISOTP_FRAME_LEN])
{
    rfw_isotp_rx_t *rx = &tp->rx[which != RFW_ISOTP_PHYSICAL];
    uint8_t type, n;
    uint32_t length;
    size_t start;
    rfw_isotp_poll_rx(tp, now_us);
    if (len == 0u || len > RFW_ISOTP_FRAME_LEN || (data[0] >> 4) > PCI_FC) {
        goto invalid;
    }
    type = (uint8_t)(data[0] >> 4);
    if (type == PCI_SF) {
        n = data[0] & 0x0Fu;
        start = 1u;
        if (n == 0u) { /* escaped length */
            if (len < 2u || data[1] == 0u) {
                goto invalid;
            }
            n = data[1];
            start = 2u;
        }
        if (n > len - start) {
            goto invalid;
        }
        if (rx->active) {
            tp->errors++; /* reception interrupted by a single frame */
        }
        rx->active = 0u;
        rx->total = n;
        rx->received = 0u;
        rx_append(rx, data + start, n);
        return RFW_ISOTP_DELIVER;
    }
    if (type == PCI_FF) {
        if (len < 2u) {
            goto invalid;
        }
        length = ((uint32_t)(data[0] & 0x0Fu) << 8) | data[1];
        start = 2u;
        if (length == 0u) { /* escaped 32-bit length */
            if (len < 6u) {
                goto invalid;
            }
            length = ((uint32_t)data[2] << 24) | ((uint32_t)data[3] << 16) | ((uint32_t)data[4] << 8) | data[5];
            start = 6u;
        }
        if (rx->active) {
            tp->errors++; /* reception interrupted by a first frame */
        }
        rx->active = 0u;
        if (length > RFW_ISOTP_MAX_FRAME) {
            tp->errors++;
            make_fc(fc, FS_OVERFLOW);
            return RFW_ISOTP_SEND_FC;
        }
        rx->total = (uint16_t)length;
        rx->received = 0u;
        rx_append(rx, data + start, length < (uint32_t)(len - start) ? length : (uint32_t)(len - start));
        rx->active = 1u;
        rx->next_sn = 1u;
        rx->block_count = 0u;
        rx->cf_timer_us = now_us;
        make_fc(fc, FS_CTS);
        return RFW_ISOTP_SEND_FC;
    }
    if (type == PCI_CF) {
        size_t want;
        if (!rx->active) {
            tp->errors++; /* consecutive frame while idle: ignored */
            return 0u;
        }
        if ((data[0] & 0x0Fu) != rx->next_sn) {
            rx->active = 0u; /* wrong sequence number: reception abandoned */
            tp->errors++;
            return 0u;
        }
        rx->cf_timer_us = now_us;
        rx->next_sn = (uint8_t)((rx->next_sn + 1u) & 0x0Fu);
        want = (size_t)(rx->total - rx->received);
        rx_append(rx, data + 1, (size_t)(len - 1u) < want ? (size_t)(len - 1u) : want);
        if (rx->received >= rx->total) {
            rx->active = 0u;
            return RFW_ISOTP_DELIVER;
        }
#if RFW_ISOTP_BLOCKSIZE > 0
        if (++rx->block_count >= RFW_ISOTP_BLOCKSIZE) {
            rx->block_count = 0u;
            make_fc(fc, FS_CTS);
            return RFW_ISOTP_SEND_FC;
        }
#endif
        return 0u;
    }
    /* flow control */
    {
        uint8_t status = data[0] & 0x0Fu, st;
        uint32_t stmin_us;
        if (len < 3u || status > FS_OVERFLOW) {
            goto invalid;
        }
        st = data[2];
        if (st <= 0x7Fu) {
            stmin_us = (uint32_t)st * 1000u;
        } else if (st >= 0xF1u && st <= 0xF9u) {
            stmin_us = (uint32_t)(st - 0xF0u) * 100u;
        } else {
            goto invalid;
        }
        if (which == RFW_ISOTP_PHYSICAL) {
            tx_flow_control(tp, status, data[1], stmin_us, now_us);
        } else {
            tp->errors++; /* the functional stack never sends: an FC there is unexpected */
        }
        return 0u;
    }
invalid:
    rx->active = 0u; /* an invalid frame ends the reception */
    tp->errors++;
    return 0u;
}

int rfw_isotp_send(rfw_isotp_t *tp, const uint8_t *payload, size_t len, uint32_t now_us)
{
    rfw_isotp_tx_t *tx = &tp->tx;
    (void)now_us;
    if (tx->state != RFW_TX_IDLE || len == 0u || len > RFW_UDS_RESP_MAX) {
        return -1;
    }
    memcpy(tx->buf, payload, len);
    tx->len = (uint16_t)len;
    tx->sent = 0u;
    tx->state = RFW_TX_START;
    return 0;
}

int rfw_isotp_next_frame(rfw_isotp_t *tp, uint32_t now_us, uint8_t frame[RFW_ISOTP_FRAME_LEN])
{
    rfw_isotp_tx_t *tx = &tp->tx;
    size_t n;
    if (tx->state == RFW_TX_START) {
        if (tx->len <= SF_MAX) {
            frame[0] = (uint8_t)tx->len;
            memcpy(frame + 1, tx->buf, tx->len);
            pad_frame(frame, 1u + tx->len);
            tx_stop(tx);
            return 1;
        }
        frame[0] = (uint8_t)((PCI_FF << 4) | (tx->len >> 8));
        frame[1] = (uint8_t)tx->len;
        memcpy(frame + 2, tx->buf, FF_DATA);
        tx->sent = FF_DATA;
        tx->sn = 1u;
        tx->state = RFW_TX_WAIT_FC;
        tx->fc_timer_us = now_us;
        return 1;
    }
    if (tx->state == RFW_TX_WAIT_FC) {
        if (timed_out(tx->fc_timer_us, RFW_ISOTP_N_BS_US, now_us)) {
            tx_stop(tx); /* N_Bs: no flow control, message abandoned */
            tp->errors++;
        }
        return 0;
    }
    if (tx->state != RFW_TX_SEND_CF || (tx->stmin_us != 0u && !timed_out(tx->stmin_timer_us, tx->stmin_us, now_us))) {
        return 0;
    }
    n = (size_t)(tx->len - tx->sent);
    if (n > CF_DATA) {
        n = CF_DATA;
    }
    frame[0] = (uint8_t)((PCI_CF << 4) | tx->sn);
    memcpy(frame + 1, tx->buf + tx->sent, n);
    pad_frame(frame, 1u + n);
    tx->sn = (uint8_t)((tx->sn + 1u) & 0x0Fu);
    tx->sent = (uint16_t)(tx->sent + n);
    tx->stmin_timer_us = now_us;
    tx->block_count++;
    if (tx->sent >= tx->len) {
        tx_stop(tx);
    } else if (tx->bs != 0u && tx->block_count >= tx->bs) {
        tx->state = RFW_TX_WAIT_FC;
        tx->fc_timer_us = now_us;
    }
    return 1;
}

uint32_t rfw_isotp_due(const rfw_isotp_t *tp, uint32_t now_us)
{
    const rfw_isotp_tx_t *tx = &tp->tx;
    uint32_t due = UINT32_MAX, t;
    int k;
    for (k = 0; k < 2; k++) {
        if (tp->rx[k].active) {
            t = time_left(tp->rx[k].cf_timer_us, RFW_ISOTP_N_CR_US, now_us);
            due = t < due ? t : due;
        }
    }
    if (tx->state == RFW_TX_START) {
        return 0u;
    }
    if (tx->state == RFW_TX_WAIT_FC) {
        t = time_left(tx->fc_timer_us, RFW_ISOTP_N_BS_US, now_us);
        due = t < due ? t : due;
    } else if (tx->state == RFW_TX_SEND_CF) {
        t = tx->stmin_us == 0u ? 0u : time_left(tx->stmin_timer_us, tx->stmin_us, now_us);
        due = t < due ? t : due;
    }
    return due;
}

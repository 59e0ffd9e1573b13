/* rfw_slcan.c -- the SLCAN (LAWICEL) protocol engine (see rfw_slcan.h). */
#include "rfw_slcan.h"

static const char hex_digits[16] = {'0', '1', '2', '3', '4', '5', '6', '7',
                                    '8', '9', 'A', 'B', 'C', 'D', 'E', 'F'};

static int hex_value(char c)
{
    if (c >= '0' && c <= '9') {
        return c - '0';
    }
    if (c >= 'A' && c <= 'F') {
        return c - 'A' + 10;
    }
    if (c >= 'a' && c <= 'f') {
        return c - 'a' + 10;
    }
    return -1;
}

/* n hex digits at p -> *out; 0 on success, -1 on a non-hex character */
static int parse_hex(const char *p, unsigned n, uint32_t *out)
{
    uint32_t v = 0u;
    unsigned k;
    for (k = 0u; k < n; k++) {
        int d = hex_value(p[k]);
        if (d < 0) {
            return -1;
        }
        v = (v << 4) | (uint32_t)d;
    }
    *out = v;
    return 0;
}

void rfw_slcan_init(rfw_slcan_t *s)
{
    s->len = 0u;
    s->too_long = 0u;
    s->open = 0u;
    s->flags = 0u;
    s->bitrate = 6u;
}

void rfw_slcan_overrun(rfw_slcan_t *s)
{
    s->flags |= RFW_SLCAN_FLAG_OVERRUN;
}

/* a t/T/r/R line -> *f; 0 on success */
static int parse_frame(const char *line, unsigned len, rfw_can_frame_t *f)
{
    char kind = line[0];
    unsigned id_digits = (kind == 'T' || kind == 'R') ? 8u : 3u;
    uint32_t v;
    unsigned k;
    if (len < 1u + id_digits + 1u || parse_hex(&line[1], id_digits, &f->id) != 0) {
        return -1;
    }
    f->ext = id_digits == 8u ? 1u : 0u;
    f->rtr = (kind == 'r' || kind == 'R') ? 1u : 0u;
    if (f->id > (f->ext ? 0x1FFFFFFFu : 0x7FFu) || parse_hex(&line[1u + id_digits], 1u, &v) != 0 || v > 8u) {
        return -1;
    }
    f->dlc = (uint8_t)v;
    if (f->rtr) {
        return len == 2u + id_digits ? 0 : -1;
    }
    if (len != 2u + id_digits + 2u * f->dlc) {
        return -1;
    }
    for (k = 0u; k < f->dlc; k++) {
        if (parse_hex(&line[2u + id_digits + 2u * k], 2u, &v) != 0) {
            return -1;
        }
        f->data[k] = (uint8_t)v;
    }
    return 0;
}

static size_t put_version(char *reply, char tag, uint32_t a, int two)
{
    size_t n = 0u;
    reply[n++] = tag;
    if (two) {
        reply[n++] = hex_digits[(a >> 12) & 0xFu];
        reply[n++] = hex_digits[(a >> 8) & 0xFu];
    }
    reply[n++] = hex_digits[(a >> 4) & 0xFu];
    reply[n++] = hex_digits[a & 0xFu];
    reply[n++] = RFW_SLCAN_OK;
    return n;
}

/* the complete line in s->line: answer it */
static int run_line(rfw_slcan_t *s, rfw_can_frame_t *frame, char *reply, size_t *reply_len)
{
    const char *line = s->line;
    unsigned len = s->len;
    char c = len ? line[0] : '\0';
    *reply_len = 1u;
    reply[0] = RFW_SLCAN_ERROR;
    if (len == 0u) {
        reply[0] = RFW_SLCAN_OK;
    } else if ((c == 'O' || c == 'L') && len == 1u) {
        s->open = c == 'O' ? 1u : 2u; /* python-can sends O twice: opening an open channel is harmless */
        reply[0] = RFW_SLCAN_OK;
    } else if (c == 'C' && len == 1u) {
        s->open = 0u;
        reply[0] = RFW_SLCAN_OK;
    } else if (c == 'S' && len == 2u && line[1] >= '0' && line[1] <= '9' && s->open == 0u) {
        s->bitrate = (uint8_t)(line[1] - '0');
        reply[0] = RFW_SLCAN_OK;
    } else if (c == 'V' && len == 1u) {
        *reply_len = put_version(reply, 'V', (RFW_SLCAN_HW_VERSION << 8) | RFW_SLCAN_SW_VERSION, 1);
    } else if (c == 'v' && len == 1u) {
        *reply_len = put_version(reply, 'v', RFW_SLCAN_SW_VERSION, 0);
    } else if (c == 'N' && len == 1u) {
        *reply_len = put_version(reply, 'N', 0x0001u, 1);
    } else if (c == 'F' && len == 1u) {
        *reply_len = put_version(reply, 'F', s->flags, 0);
        s->flags = 0u;
    } else if (c == 't' || c == 'T' || c == 'r' || c == 'R') {
        if (s->open == 1u && parse_frame(line, len, frame) == 0) {
            *reply_len = 2u;
            reply[0] = frame->ext ? 'Z' : 'z';
            reply[1] = RFW_SLCAN_OK;
            return RFW_SLCAN_FRAME;
        }
    }
    return RFW_SLCAN_REPLY;
}

int rfw_slcan_feed(rfw_slcan_t *s, uint8_t byte, rfw_can_frame_t *frame, char reply[RFW_SLCAN_REPLY_MAX],
                   size_t *reply_len)
{
    int event;
    *reply_len = 0u;
    if (byte == (uint8_t)'\n') {
        return RFW_SLCAN_NONE;
    }
    if (byte != (uint8_t)RFW_SLCAN_OK) {
        if (s->len < RFW_SLCAN_LINE_MAX) {
            s->line[s->len++] = (char)byte;
        } else {
            s->too_long = 1u;
        }
        return RFW_SLCAN_NONE;
    }
    if (s->too_long) {
        *reply_len = 1u;
        reply[0] = RFW_SLCAN_ERROR;
        event = RFW_SLCAN_REPLY;
    } else {
        event = run_line(s, frame, reply, reply_len);
    }
    s->len = 0u;
    s->too_long = 0u;
    return event;
}

size_t rfw_slcan_format(const rfw_can_frame_t *f, char out[RFW_SLCAN_FRAME_MAX])
{
    unsigned id_digits = f->ext ? 8u : 3u;
    size_t n = 0u;
    unsigned k;
    if (f->dlc > 8u || f->id > (f->ext ? 0x1FFFFFFFu : 0x7FFu)) {
        return 0u;
    }
    out[n++] = f->rtr ? (f->ext ? 'R' : 'r') : (f->ext ? 'T' : 't');
    for (k = id_digits; k > 0u; k--) {
        out[n++] = hex_digits[(f->id >> (4u * (k - 1u))) & 0xFu];
    }
    out[n++] = hex_digits[f->dlc];
    if (!f->rtr) {
        for (k = 0u; k < f->dlc; k++) {
            out[n++] = hex_digits[f->data[k] >> 4];
            out[n++] = hex_digits[f->data[k] & 0xFu];
        }
    }
    out[n++] = RFW_SLCAN_OK;
    return n;
}

/* rfw_slcan.h -- the SLCAN (LAWICEL) protocol engine: bytes from the host in, frames and replies out.
 *
 * Portable C99 (no I/O, no globals): the board feeds it the UART's bytes one at a time, the host build
 * tests it. Commands (each ends in CR; python-can's slcan interface opens with C, S6, an empty line, O, O):
 *   O / L        open (L: listen only; frames the host sends are then refused)   -> CR
 *   C            close                                                           -> CR
 *   Sn (n 0..9)  bit rate (accepted only while closed, as LAWICEL says)          -> CR
 *   V / v / N    hardware+software version "Vhhss" / "vss" / serial number "Nxxxx" + CR
 *   F            status flags "Fxx" + CR (bit 3: data overrun, cleared by reading)
 *   tiiildd..    standard frame (3 hex id, dlc 0..8, 2*dlc hex)                  -> z CR
 *   Tiiiiiiiildd.. extended frame (8 hex id, 29 bits)                            -> Z CR
 *   riiil / Riiiiiiiil  remote frames                                            -> z CR / Z CR
 *   (empty line)                                                                 -> CR
 * Anything else, a malformed frame, a frame while closed, a line longer than RFW_SLCAN_LINE_MAX: BEL (0x07).
 * Frames to the host: rfw_slcan_format ("tiiildd..CR" / "Tiiiiiiiildd..CR", upper-case hex). */
#ifndef RFW_SLCAN_H
#define RFW_SLCAN_H

#include <stddef.h>
#include <stdint.h>

#define RFW_SLCAN_LINE_MAX 32u  /* longest command: T + 8 id + dlc + 16 data = 26 characters */
#define RFW_SLCAN_REPLY_MAX 8u  /* longest reply: "V1013" CR, "N0001" CR, "F00" CR */
#define RFW_SLCAN_FRAME_MAX 28u /* longest frame line: T + 8 + 1 + 16 + CR */
#define RFW_SLCAN_HW_VERSION 0x10u /* "V1013": hardware 1.0, software 1.3 (two decimal digit pairs) */
#define RFW_SLCAN_SW_VERSION 0x13u
#define RFW_SLCAN_OK '\r'
#define RFW_SLCAN_ERROR '\a'
#define RFW_SLCAN_FLAG_OVERRUN 0x08u /* F reply bit: bytes were lost before the engine saw them */

typedef struct {
    uint32_t id;     /* 11 or 29 bits */
    uint8_t ext;     /* 1: 29-bit id */
    uint8_t rtr;     /* 1: remote frame (no data) */
    uint8_t dlc;     /* 0..8 */
    uint8_t data[8];
} rfw_can_frame_t;

typedef struct {
    char line[RFW_SLCAN_LINE_MAX];
    uint8_t len;      /* characters in line */
    uint8_t too_long; /* the current line overflowed: it is answered BEL at its CR */
    uint8_t open;     /* 0 closed, 1 open, 2 listen only */
    uint8_t flags;    /* F status flags */
    uint8_t bitrate;  /* last S code */
} rfw_slcan_t;

enum rfw_slcan_event {
    RFW_SLCAN_NONE = 0,  /* byte taken, line not complete */
    RFW_SLCAN_REPLY = 1, /* a command done: reply[] holds its answer */
    RFW_SLCAN_FRAME = 2  /* a frame for the bus: *frame, and its acknowledgement in reply[] */
};

void rfw_slcan_init(rfw_slcan_t *s);
/* One byte from the host; reply gets *reply_len bytes to send back (0 unless an event). LF is ignored. */
int rfw_slcan_feed(rfw_slcan_t *s, uint8_t byte, rfw_can_frame_t *frame, char reply[RFW_SLCAN_REPLY_MAX],
                   size_t *reply_len);
/* Mark bytes lost before the engine (a UART overrun): reported in the F flags. */
void rfw_slcan_overrun(rfw_slcan_t *s);
/* A frame as the line the host reads; returns its length (0 for a frame that cannot be one: dlc > 8,
 * an id too wide). */
size_t rfw_slcan_format(const rfw_can_frame_t *f, char out[RFW_SLCAN_FRAME_MAX]);

#endif /* RFW_SLCAN_H */

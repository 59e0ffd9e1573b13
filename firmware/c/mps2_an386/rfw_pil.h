/* rfw_pil.h -- the control-step server's frames (control_app.c; host side: firmware/pil_protocol.py).
 *
 * The interim application of the board until the whole ECU runs on it: the host activates a genome and
 * sends each cycle's sensor words; the board answers with the C control step's motor words. 11-bit ids
 * outside the DBC's, on the host <-> board link only:
 *   GENOME + n (n = 0 .. 10): genes 4n .. 4n+3 as int16 little-endian (the last frame 3 genes, dlc 6);
 *                             after frame 10 the board prepares the genome and answers
 *   GENOME_ACK:               [genes received (43, or 0 when frames were missing), thr_counts LE16]
 *   WORDS + 0, 1, 2:          the 22 bytes of one cycle's words, 8 + 8 + 6: 12 ground counts and then
 *                             speed, wheel as 12-bit pairs (a, b) -> a & 0xFF, a >> 8 | (b & 0xF) << 4,
 *                             b >> 4; then the lateral bits (bit k = sensor k). WORDS + 2 runs the step
 *   MOTOR:                    [speed word LE16, steering word LE16, cycle sequence number mod 256]
 * The whole-ECU application (ecu_app.c) answers one board-service request on the link, never passed to
 * the ECU (the host bridge never forwards these ids from the bus):
 *   STATS_REQ:                any data -> STATS + 0 .. 4: the ECU node's counters (rfw_ecu_stats_t, two
 *                             uint32 LE a frame, in its field order), then STATS + 5: [state, faults[0..6]]
 * and sends one board-service frame of its own:
 *   FLASH_SAVED:              [write result: 0 written, 1 failed] after the ECU changed its flash and the board
 *                             wrote the flash image (rfw_flash_t, as it is in memory) to RFW_PIL_FLASH_FILE
 *                             over semihosting; the host then copies it into the flash file. At boot the
 *                             board reads the same file (missing or short: an erased flash).
 */
#ifndef RFW_PIL_H
#define RFW_PIL_H

#define RFW_PIL_GENOME_ID 0x620u
#define RFW_PIL_GENOME_FRAMES 11u
#define RFW_PIL_GENOME_ACK_ID 0x630u
#define RFW_PIL_WORDS_ID 0x600u
#define RFW_PIL_WORDS_FRAMES 3u
#define RFW_PIL_WORDS_BYTES 22u
#define RFW_PIL_MOTOR_ID 0x610u
#define RFW_PIL_STATS_REQ_ID 0x640u
#define RFW_PIL_STATS_ID 0x641u
#define RFW_PIL_STATS_FRAMES 6u
#define RFW_PIL_FLASH_SAVED_ID 0x650u
#define RFW_PIL_FLASH_FILE "rfw-flash.bin" /* in QEMU's working directory */

#endif

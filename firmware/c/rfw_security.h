/* rfw_security.h -- SecurityAccess 0x27 level 1 of the UDS server: key algorithm, seed sources, attempt
 * counter and lock-out delay, as firmware_model/uds_security.py (SecurityAccess) defines them.
 *
 * Seeds: the board has no TRNG, so the firmware's seed source is a DRBG -- a PRF in counter mode:
 * seed number c = low 32 bits of SipHash-2-4(key, c as 4 bytes little-endian), with a random 128-bit key
 * the bench provisions into the flash image and a 32-bit counter persisted in the flash (incremented, and
 * the flash marked dirty, for every seed, so a restart never replays a seed). The Python server uses the
 * same generator (uds_security.DrbgSeedSource, seed source `drbg:KEY[:COUNTER]`), so a differential test
 * compares equal seeds. A real MCU would seed it from (or replace it by) its TRNG. The xorshift32 source
 * (uds_security.XorShift32) is there for the tests that drive the Python server with it.
 *
 * Persistent bytes (RFW_SEC_FLASH_BYTES, inside the ECU's flash image, rfw_ecu.h flash.uds[]):
 *   0..15 DRBG key, 16..19 DRBG counter (uint32 LE), 20 wrong keys in a row, 21..23 reserved (0),
 *   24..27 lock-out left in microseconds (uint32 LE; written as the full delay when a lock-out starts and
 *   0 when it ends: a restart during a lock-out serves the whole delay again, never less).
 *
 * Time: now_us, a wrapping uint32 microsecond clock; differences are compared as int32 (wrap-safe).
 * No heap, no float, no globals. */
#ifndef RFW_SECURITY_H
#define RFW_SECURITY_H

#include <stddef.h>
#include <stdint.h>

#include "rfw_uds_spec.h"

#define RFW_SEC_FLASH_KEY 0u
#define RFW_SEC_FLASH_COUNTER 16u
#define RFW_SEC_FLASH_ATTEMPTS 20u
#define RFW_SEC_FLASH_DELAY_LEFT 24u
#define RFW_SEC_FLASH_BYTES 28u

enum rfw_seed_kind {
    RFW_SEED_DRBG = 0,    /* SipHash-2-4 counter-mode DRBG keyed from the flash (the firmware's source) */
    RFW_SEED_XORSHIFT = 1 /* Marsaglia xorshift32 in RAM (uds_security.XorShift32; tests only) */
};

typedef struct {
    /* configuration (rfw_security_init) */
    uint32_t delay_us;    /* lock-out after max_attempts wrong keys */
    uint8_t max_attempts; /* >= 1 */
    uint8_t seed_kind;    /* enum rfw_seed_kind */
    uint32_t xorshift;    /* xorshift32 state (RFW_SEED_XORSHIFT) */
    /* state */
    uint8_t unlocked;
    uint8_t seed_pending;
    uint8_t failed_attempts; /* wrong keys in a row (persistent) */
    uint8_t delay_active;    /* a lock-out is running until delay_until_us */
    uint32_t pending_seed;
    uint32_t delay_until_us;
} rfw_security_t;

uint64_t rfw_siphash24(const uint8_t key[RFW_DRBG_KEY_BYTES], const uint8_t *msg, size_t len);
/* key = rotl32(seed ^ RFW_UDS_KEY_XOR, RFW_UDS_KEY_ROTATE) + RFW_UDS_KEY_ADD (uds_security.compute_key) */
uint32_t rfw_security_key(uint32_t seed);
uint32_t rfw_xorshift32(uint32_t *state);
/* The next DRBG output for the key and counter in `flash` (RFW_SEC_FLASH_BYTES); increments the counter. */
uint32_t rfw_drbg_next(uint8_t *flash);

/* Configure and restore from `flash` at power-on (attempts and what was left of the delay, clamped). */
void rfw_security_init(rfw_security_t *s, uint32_t delay_us, uint8_t max_attempts, uint8_t seed_kind,
                       uint32_t xorshift_state, const uint8_t *flash, uint32_t now_us);
/* Relock (session change, S3, ECUReset): attempts and delay are kept. */
void rfw_security_lock(rfw_security_t *s);
/* End a lock-out that has run out (one more attempt after it); 1 when the flash changed. */
int rfw_security_poll(rfw_security_t *s, uint8_t *flash, uint32_t now_us);
/* Microseconds until the lock-out ends (UINT32_MAX: none). */
uint32_t rfw_security_due(const rfw_security_t *s, uint32_t now_us);
/* requestSeed: 0 and the seed (zero when unlocked), or an NRC. *flash_dirty set when the flash changed. */
uint8_t rfw_security_request_seed(rfw_security_t *s, uint8_t *flash, uint8_t *flash_dirty, uint32_t now_us,
                                  uint8_t seed[RFW_UDS_SEED_BYTES]);
/* sendKey: 0 (unlocked) or an NRC (0x24, 0x35, 0x36, 0x37). */
uint8_t rfw_security_send_key(rfw_security_t *s, uint8_t *flash, uint8_t *flash_dirty,
                              const uint8_t key[RFW_UDS_SEED_BYTES], uint32_t now_us);

#endif /* RFW_SECURITY_H */

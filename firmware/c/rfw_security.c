/* rfw_security.c -- SecurityAccess level 1: SipHash-2-4 DRBG seeds, key check, attempts, lock-out. */
#include "rfw_security.h"

static uint64_t rotl64(uint64_t x, unsigned n)
{
    return (x << n) | (x >> (64u - n));
}

static uint64_t load64le(const uint8_t *p)
{
    uint64_t v = 0u;
    unsigned k;
    for (k = 8u; k-- > 0u;) {
        v = (v << 8) | p[k];
    }
    return v;
}

static uint32_t load32le(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

static void store32le(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    p[2] = (uint8_t)(v >> 16);
    p[3] = (uint8_t)(v >> 24);
}

static void sip_rounds(uint64_t v[4], unsigned n)
{
    while (n-- > 0u) {
        v[0] += v[1];
        v[1] = rotl64(v[1], 13u) ^ v[0];
        v[0] = rotl64(v[0], 32u);
        v[2] += v[3];
        v[3] = rotl64(v[3], 16u) ^ v[2];
        v[0] += v[3];
        v[3] = rotl64(v[3], 21u) ^ v[0];
        v[2] += v[1];
        v[1] = rotl64(v[1], 17u) ^ v[2];
        v[2] = rotl64(v[2], 32u);
    }
}

uint64_t rfw_siphash24(const uint8_t key[RFW_DRBG_KEY_BYTES], const uint8_t *msg, size_t len)
{
    uint64_t k0 = load64le(key), k1 = load64le(key + 8);
    uint64_t v[4];
    uint64_t m;
    size_t off = 0u, tail = len % 8u, k;
    v[0] = k0 ^ 0x736F6D6570736575u;
    v[1] = k1 ^ 0x646F72616E646F6Du;
    v[2] = k0 ^ 0x6C7967656E657261u;
    v[3] = k1 ^ 0x7465646279746573u;
    for (; off + 8u <= len; off += 8u) {
        m = load64le(msg + off);
        v[3] ^= m;
        sip_rounds(v, 2u);
        v[0] ^= m;
    }
    m = (uint64_t)(len & 0xFFu) << 56;
    for (k = 0u; k < tail; k++) {
        m |= (uint64_t)msg[off + k] << (8u * k);
    }
    v[3] ^= m;
    sip_rounds(v, 2u);
    v[0] ^= m;
    v[2] ^= 0xFFu;
    sip_rounds(v, 4u);
    return v[0] ^ v[1] ^ v[2] ^ v[3];
}

uint32_t rfw_security_key(uint32_t seed)
{
    uint32_t x = seed ^ RFW_UDS_KEY_XOR;
    x = (x << RFW_UDS_KEY_ROTATE) | (x >> (32u - RFW_UDS_KEY_ROTATE));
    return x + RFW_UDS_KEY_ADD;
}

uint32_t rfw_xorshift32(uint32_t *state)
{
    uint32_t x = *state;
    x ^= x << 13;
    x ^= x >> 17;
    x ^= x << 5;
    *state = x;
    return x;
}

uint32_t rfw_drbg_next(uint8_t *flash)
{
    uint8_t msg[4];
    uint32_t counter = load32le(flash + RFW_SEC_FLASH_COUNTER);
    store32le(msg, counter);
    store32le(flash + RFW_SEC_FLASH_COUNTER, counter + 1u);
    return (uint32_t)rfw_siphash24(flash + RFW_SEC_FLASH_KEY, msg, sizeof msg);
}

void rfw_security_init(rfw_security_t *s, uint32_t delay_us, uint8_t max_attempts, uint8_t seed_kind,
                       uint32_t xorshift_state, const uint8_t *flash, uint32_t now_us)
{
    uint32_t left = load32le(flash + RFW_SEC_FLASH_DELAY_LEFT);
    s->delay_us = delay_us;
    s->max_attempts = max_attempts > 0u ? max_attempts : 1u;
    s->seed_kind = seed_kind;
    s->xorshift = xorshift_state != 0u ? xorshift_state : 1u;
    s->unlocked = 0u;
    s->seed_pending = 0u;
    s->pending_seed = 0u;
    s->failed_attempts = flash[RFW_SEC_FLASH_ATTEMPTS] < s->max_attempts ? flash[RFW_SEC_FLASH_ATTEMPTS]
                                                                         : s->max_attempts;
    if (left > delay_us) {
        left = delay_us;
    }
    s->delay_active = left > 0u;
    s->delay_until_us = now_us + left;
}

void rfw_security_lock(rfw_security_t *s)
{
    s->unlocked = 0u;
    s->seed_pending = 0u;
}

static int delay_running(const rfw_security_t *s, uint32_t now_us)
{
    return s->delay_active && (int32_t)(now_us - s->delay_until_us) < 0;
}

int rfw_security_poll(rfw_security_t *s, uint8_t *flash, uint32_t now_us)
{
    if (!s->delay_active || delay_running(s, now_us)) {
        return 0;
    }
    s->delay_active = 0u;
    s->failed_attempts = (uint8_t)(s->max_attempts - 1u); /* one more try after the delay */
    flash[RFW_SEC_FLASH_ATTEMPTS] = s->failed_attempts;
    store32le(flash + RFW_SEC_FLASH_DELAY_LEFT, 0u);
    return 1;
}

uint32_t rfw_security_due(const rfw_security_t *s, uint32_t now_us)
{
    if (!s->delay_active) {
        return UINT32_MAX;
    }
    return delay_running(s, now_us) ? s->delay_until_us - now_us : 0u;
}

uint8_t rfw_security_request_seed(rfw_security_t *s, uint8_t *flash, uint8_t *flash_dirty, uint32_t now_us,
                                  uint8_t seed[RFW_UDS_SEED_BYTES])
{
    uint32_t value = 0u;
    if (rfw_security_poll(s, flash, now_us)) {
        *flash_dirty = 1u;
    }
    if (delay_running(s, now_us)) {
        return RFW_NRC_REQUIRED_TIME_DELAY_NOT_EXPIRED;
    }
    if (!s->unlocked) {
        if (s->seed_kind == RFW_SEED_XORSHIFT) {
            value = rfw_xorshift32(&s->xorshift);
        } else {
            value = rfw_drbg_next(flash);
            *flash_dirty = 1u;
        }
        if (value == 0u) {
            value = 1u;
        }
        s->pending_seed = value;
        s->seed_pending = 1u;
    }
    seed[0] = (uint8_t)(value >> 24);
    seed[1] = (uint8_t)(value >> 16);
    seed[2] = (uint8_t)(value >> 8);
    seed[3] = (uint8_t)value;
    return 0u;
}

uint8_t rfw_security_send_key(rfw_security_t *s, uint8_t *flash, uint8_t *flash_dirty,
                              const uint8_t key[RFW_UDS_SEED_BYTES], uint32_t now_us)
{
    uint32_t got;
    if (rfw_security_poll(s, flash, now_us)) {
        *flash_dirty = 1u;
    }
    if (delay_running(s, now_us)) {
        return RFW_NRC_REQUIRED_TIME_DELAY_NOT_EXPIRED;
    }
    if (!s->seed_pending) {
        return RFW_NRC_REQUEST_SEQUENCE_ERROR;
    }
    s->seed_pending = 0u;
    got = ((uint32_t)key[0] << 24) | ((uint32_t)key[1] << 16) | ((uint32_t)key[2] << 8) | key[3];
    *flash_dirty = 1u;
    if (got == rfw_security_key(s->pending_seed)) {
        s->unlocked = 1u;
        s->failed_attempts = 0u;
        flash[RFW_SEC_FLASH_ATTEMPTS] = 0u;
        return 0u;
    }
    if (s->failed_attempts < 0xFFu) {
        s->failed_attempts++;
    }
    flash[RFW_SEC_FLASH_ATTEMPTS] = s->failed_attempts;
    if (s->failed_attempts >= s->max_attempts) {
        s->delay_active = 1u;
        s->delay_until_us = now_us + s->delay_us;
        store32le(flash + RFW_SEC_FLASH_DELAY_LEFT, s->delay_us);
        return RFW_NRC_EXCEED_NUMBER_OF_ATTEMPTS;
    }
    return RFW_NRC_INVALID_KEY;
}

/* semihost.c -- SYS_WRITE0 and SYS_EXIT_EXTENDED over the semihosting breakpoint. */
#include "semihost.h"

#define SYS_WRITE0 0x04
#define SYS_EXIT_EXTENDED 0x20
#define ADP_STOPPED_APPLICATION_EXIT 0x20026u

static uint32_t semihost_call(uint32_t op, const void *arg)
{
    register uint32_t r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

void rfw_semihost_write0(const char *s)
{
    (void)semihost_call(SYS_WRITE0, s);
}

void rfw_semihost_exit(int status)
{
    uint32_t block[2];
    block[0] = ADP_STOPPED_APPLICATION_EXIT;
    block[1] = (uint32_t)status;
    (void)semihost_call(SYS_EXIT_EXTENDED, block);
    for (;;) {
    }
}

void rfw_semihost_hex32(uint32_t v, char out[9])
{
    int k;
    for (k = 7; k >= 0; k--) {
        uint32_t d = v & 0xFu;
        out[k] = (char)(d < 10u ? '0' + (int)d : 'a' + (int)d - 10);
        v >>= 4;
    }
    out[8] = '\0';
}

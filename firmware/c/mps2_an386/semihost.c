/* semihost.c -- SYS_WRITE0, SYS_EXIT_EXTENDED and whole-file read / write over the semihosting breakpoint. */
#include "semihost.h"

#include <stddef.h>

#define SYS_OPEN 0x01
#define SYS_CLOSE 0x02
#define SYS_WRITE0 0x04
#define SYS_WRITE 0x05
#define SYS_READ 0x06
#define SYS_EXIT_EXTENDED 0x20
#define ADP_STOPPED_APPLICATION_EXIT 0x20026u
#define OPEN_MODE_RB 1u /* fopen "rb" */
#define OPEN_MODE_WB 5u /* fopen "wb" */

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

static int semihost_open(const char *name, uint32_t mode)
{
    uint32_t block[3];
    size_t len = 0u;
    while (name[len] != '\0') {
        len++;
    }
    block[0] = (uint32_t)(uintptr_t)name;
    block[1] = mode;
    block[2] = (uint32_t)len;
    return (int)semihost_call(SYS_OPEN, block);
}

static void semihost_close(int handle)
{
    uint32_t block[1];
    block[0] = (uint32_t)handle;
    (void)semihost_call(SYS_CLOSE, block);
}

/* SYS_READ / SYS_WRITE: the number of bytes NOT transferred */
static uint32_t semihost_transfer(uint32_t op, int handle, const void *buf, uint32_t len)
{
    uint32_t block[3];
    block[0] = (uint32_t)handle;
    block[1] = (uint32_t)(uintptr_t)buf;
    block[2] = len;
    return semihost_call(op, block);
}

int rfw_semihost_read_file(const char *name, void *buf, uint32_t len)
{
    uint32_t left;
    int h = semihost_open(name, OPEN_MODE_RB);
    if (h < 0) {
        return -1;
    }
    left = semihost_transfer(SYS_READ, h, buf, len);
    semihost_close(h);
    return left == 0u ? 0 : -1;
}

int rfw_semihost_write_file(const char *name, const void *buf, uint32_t len)
{
    uint32_t left;
    int h = semihost_open(name, OPEN_MODE_WB);
    if (h < 0) {
        return -1;
    }
    left = semihost_transfer(SYS_WRITE, h, buf, len);
    semihost_close(h);
    return left == 0u ? 0 : -1;
}

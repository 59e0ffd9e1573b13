/* semihost.h -- ARM semihosting (bkpt 0xAB) as QEMU's -semihosting implements it. */
#ifndef RFW_SEMIHOST_H
#define RFW_SEMIHOST_H

#include <stdint.h>

void rfw_semihost_write0(const char *s);
void rfw_semihost_exit(int status) __attribute__((noreturn));
/* The whole file `name` (relative to QEMU's working directory) into / from buf: 0, or -1 when it cannot be
 * opened or holds fewer than len bytes (read) / not all were written (write; the file is truncated first). */
int rfw_semihost_read_file(const char *name, void *buf, uint32_t len);
int rfw_semihost_write_file(const char *name, const void *buf, uint32_t len);
void rfw_semihost_hex32(uint32_t v, char out[9]); /* 8 hex digits and a NUL */

#endif

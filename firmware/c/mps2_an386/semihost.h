/* semihost.h -- ARM semihosting (bkpt 0xAB) as QEMU's -semihosting implements it. */
#ifndef RFW_SEMIHOST_H
#define RFW_SEMIHOST_H

#include <stdint.h>

void rfw_semihost_write0(const char *s);
void rfw_semihost_exit(int status) __attribute__((noreturn));
void rfw_semihost_hex32(uint32_t v, char out[9]); /* 8 hex digits and a NUL */

#endif

/* vectors_main.c -- the emulated-MCU test image: runs the control step on RFW_VEC_COUNT test vectors
 * of seed RFW_VEC_SEED (firmware_model/c_vectors.py defines the same stream) and prints their digest:
 *   rfw-digest seed=XXXXXXXX count=XXXXXXXX crc=XXXXXXXX
 * over semihosting, then exits 0. */
#include "../rfw_vectors.h"
#include "semihost.h"

#ifndef RFW_VEC_SEED
#define RFW_VEC_SEED 1u
#endif
#ifndef RFW_VEC_COUNT
#define RFW_VEC_COUNT 1000u
#endif

int main(void)
{
    char hex[9];
    uint32_t crc = rfw_vectors_digest(RFW_VEC_SEED, 0u, RFW_VEC_COUNT);
    rfw_semihost_write0("rfw-digest seed=");
    rfw_semihost_hex32(RFW_VEC_SEED, hex);
    rfw_semihost_write0(hex);
    rfw_semihost_write0(" count=");
    rfw_semihost_hex32(RFW_VEC_COUNT, hex);
    rfw_semihost_write0(hex);
    rfw_semihost_write0(" crc=");
    rfw_semihost_hex32(crc, hex);
    rfw_semihost_write0(hex);
    rfw_semihost_write0("\n");
    return 0;
}

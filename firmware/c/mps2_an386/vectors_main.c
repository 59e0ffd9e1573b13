/* vectors_main.c -- the emulated-MCU test image: runs the control step on RFW_VEC_COUNT test vectors
 * of seed RFW_VEC_SEED (firmware/vectors.py defines the same stream) and prints their digest:
 *   rfw-digest seed=XXXXXXXX count=XXXXXXXX crc=XXXXXXXX verify=XXXXXXXX
 * over semihosting, then exits 0. verify is the result of staging and activating vector 0's genome as
 * an image (packed here as firmware_model/genome.py packs it): 0 when the slots accept it. */
#include "../rfw_vectors.h"
#include "semihost.h"

#ifndef RFW_VEC_SEED
#define RFW_VEC_SEED 1u
#endif
#ifndef RFW_VEC_COUNT
#define RFW_VEC_COUNT 1000u
#endif

static void pack_image(const int16_t genes_q14[RFW_N_GENES], uint8_t image[RFW_IMAGE_SIZE])
{
    uint32_t magic = RFW_IMAGE_MAGIC_LE, crc;
    int k;
    for (k = 0; k < 4; k++) {
        image[k] = (uint8_t)(magic >> (8 * k));
    }
    image[4] = (uint8_t)RFW_IMAGE_VERSION;
    image[5] = 0u;
    image[6] = (uint8_t)RFW_N_GENES;
    image[7] = 0u;
    for (k = 0; k < RFW_N_GENES; k++) {
        uint16_t g = (uint16_t)genes_q14[k];
        image[RFW_IMAGE_GENES_OFFSET + 2 * k] = (uint8_t)(g & 0xFFu);
        image[RFW_IMAGE_GENES_OFFSET + 2 * k + 1] = (uint8_t)(g >> 8);
    }
    crc = rfw_crc32_update(0u, image, RFW_IMAGE_CRC_OFFSET);
    for (k = 0; k < 4; k++) {
        image[RFW_IMAGE_CRC_OFFSET + k] = (uint8_t)(crc >> (8 * k));
    }
}

static rfw_slots_t slots;

int main(void)
{
    char hex[9];
    rfw_sensor_words_t w;
    int16_t genes[RFW_N_GENES];
    uint8_t image[RFW_IMAGE_SIZE];
    uint32_t crc = rfw_vectors_digest(RFW_VEC_SEED, 0u, RFW_VEC_COUNT);
    int verify;
    rfw_vector(RFW_VEC_SEED, 0u, &w, genes);
    pack_image(genes, image);
    rfw_slots_init(&slots);
    verify = rfw_slots_stage(&slots, image, RFW_IMAGE_SIZE, 0u) == 0 ? rfw_slots_activate(&slots) : -1;
    rfw_semihost_write0("rfw-digest seed=");
    rfw_semihost_hex32(RFW_VEC_SEED, hex);
    rfw_semihost_write0(hex);
    rfw_semihost_write0(" count=");
    rfw_semihost_hex32(RFW_VEC_COUNT, hex);
    rfw_semihost_write0(hex);
    rfw_semihost_write0(" crc=");
    rfw_semihost_hex32(crc, hex);
    rfw_semihost_write0(hex);
    rfw_semihost_write0(" verify=");
    rfw_semihost_hex32((uint32_t)verify, hex);
    rfw_semihost_write0(hex);
    rfw_semihost_write0("\n");
    return 0;
}

/* rfw_image.c -- the genome image check (magic, version, gene count, CRC32, ranges) and the two slots. */
#include <string.h>

#include "rfw.h"

uint32_t rfw_crc32_update(uint32_t crc, const uint8_t *data, size_t len)
{
    /* IEEE 802.3 (zlib.crc32), reflected, bit by bit: no table in flash */
    size_t k;
    int b;
    crc = ~crc;
    for (k = 0; k < len; k++) {
        crc ^= data[k];
        for (b = 0; b < 8; b++) {
            crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
        }
    }
    return ~crc;
}

static uint16_t read_u16le(const uint8_t *p)
{
    return (uint16_t)(p[0] | (p[1] << 8));
}

static uint32_t read_u32le(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

int rfw_image_check(const uint8_t *image, size_t len, int16_t genes_q14[RFW_N_GENES])
{
    int16_t genes[RFW_N_GENES];
    int k;
    if (len != RFW_IMAGE_SIZE) {
        return RFW_VERIFY_LENGTH;
    }
    if (read_u32le(image) != RFW_IMAGE_MAGIC_LE) {
        return RFW_VERIFY_MAGIC;
    }
    if (read_u16le(image + 4) != RFW_IMAGE_VERSION || read_u16le(image + 6) != RFW_N_GENES) {
        return RFW_VERIFY_VERSION;
    }
    if (rfw_crc32_update(0u, image, RFW_IMAGE_CRC_OFFSET) != read_u32le(image + RFW_IMAGE_CRC_OFFSET)) {
        return RFW_VERIFY_CRC;
    }
    for (k = 0; k < RFW_N_GENES; k++) {
        int16_t g = (int16_t)read_u16le(image + RFW_IMAGE_GENES_OFFSET + 2 * k);
        int16_t lo = k == RFW_THRESHOLD_GENE ? RFW_THRESHOLD_MIN_Q14 : RFW_WEIGHT_MIN_Q14;
        int16_t hi = k == RFW_THRESHOLD_GENE ? RFW_THRESHOLD_MAX_Q14 : RFW_WEIGHT_MAX_Q14;
        if (g < lo || g > hi) {
            return RFW_VERIFY_GENE_RANGE;
        }
        genes[k] = g;
    }
    if (genes_q14 != NULL) {
        memcpy(genes_q14, genes, sizeof genes);
    }
    return RFW_VERIFY_OK;
}

void rfw_slots_init(rfw_slots_t *s)
{
    memset(s, 0, sizeof *s);
}

int rfw_slots_stage(rfw_slots_t *s, const uint8_t *data, size_t len, size_t offset)
{
    if (offset > s->staged_len || len > RFW_IMAGE_SIZE - offset) {
        return -1;
    }
    memcpy(&s->staged[offset], data, len);
    if (offset + len > s->staged_len) {
        s->staged_len = (uint8_t)(offset + len);
    }
    return 0;
}

int rfw_slots_activate(rfw_slots_t *s)
{
    int16_t genes[RFW_N_GENES];
    int code = rfw_image_check(s->staged, s->staged_len, genes);
    if (code != RFW_VERIFY_OK) {
        return code;
    }
    memcpy(s->active_image, s->staged, RFW_IMAGE_SIZE);
    rfw_genome_prepare(&s->genome, genes);
    s->has_active = 1u;
    s->staged_len = 0u;
    return RFW_VERIFY_OK;
}

/* rfw_vectors.c -- test vectors and digest shared by the host tests and the emulated-MCU test image. */
#include "rfw_vectors.h"

static uint32_t mix32(uint32_t x)
{
    x ^= x >> 16;
    x *= 0x7feb352du;
    x ^= x >> 15;
    x *= 0x846ca68bu;
    x ^= x >> 16;
    return x;
}

uint32_t rfw_vec_hash(uint32_t seed, uint32_t n, uint32_t k)
{
    return mix32(seed ^ mix32(n * RFW_VEC_WORDS_PER_VECTOR + k));
}

void rfw_vector(uint32_t seed, uint32_t n, rfw_sensor_words_t *w, int16_t genes_q14[RFW_N_GENES])
{
    uint32_t k, h, mode;
    int32_t thr;
    for (k = 0; k < RFW_N_GENES; k++) { /* 1 in 8 genes at an end of its range */
        h = rfw_vec_hash(seed, n, k);
        mode = h >> 29;
        if (k == RFW_THRESHOLD_GENE) {
            genes_q14[k] = (int16_t)(mode == 0u ? ((h & 1u) ? RFW_THRESHOLD_MAX_Q14 : 0) : (int32_t)(h % 16385u));
        } else {
            genes_q14[k] = (int16_t)(mode == 0u ? ((h & 1u) ? RFW_WEIGHT_MAX_Q14 : RFW_WEIGHT_MIN_Q14)
                                                : (int32_t)(h % 32769u) - 16384);
        }
    }
    thr = rfw_threshold_counts(genes_q14[RFW_THRESHOLD_GENE]);
    for (k = 0; k < RFW_N_GROUND; k++) { /* holes, the threshold boundary, full scale, uniform */
        int32_t c;
        h = rfw_vec_hash(seed, n, RFW_N_GENES + k);
        mode = h >> 29;
        if (mode == 0u) {
            c = 0;
        } else if (mode == 1u) {
            c = thr - 1 + (int32_t)(h % 3u);
            c = c < 0 ? 0 : (c > RFW_ADC_MAX ? RFW_ADC_MAX : c);
        } else if (mode == 2u) {
            c = RFW_ADC_MAX;
        } else {
            c = (int32_t)(h % 4096u);
        }
        w->ground[k] = (uint16_t)c;
    }
    for (k = 0; k < RFW_N_LATERAL; k++) {
        w->lateral[k] = (uint8_t)(rfw_vec_hash(seed, n, RFW_N_GENES + RFW_N_GROUND + k) & 1u);
    }
    h = rfw_vec_hash(seed, n, RFW_N_GENES + RFW_N_GROUND + RFW_N_LATERAL);
    w->speed = (uint16_t)((h >> 29) == 0u ? RFW_ADC_MAX : h % 4096u);
    h = rfw_vec_hash(seed, n, RFW_N_GENES + RFW_N_GROUND + RFW_N_LATERAL + 1u);
    w->wheel = (uint16_t)((h >> 29) == 0u ? RFW_ADC_MAX : h % 4096u);
}

uint32_t rfw_vectors_digest(uint32_t seed, uint32_t first, uint32_t count)
{
    uint32_t crc = 0u, n;
    for (n = first; n < first + count; n++) {
        rfw_sensor_words_t w;
        int16_t genes[RFW_N_GENES];
        rfw_genome_t g;
        uint16_t m[RFW_N_OUTPUTS];
        uint8_t b[2 * RFW_N_OUTPUTS];
        int j;
        rfw_vector(seed, n, &w, genes);
        rfw_genome_prepare(&g, genes);
        rfw_control_step(&g, &w, m);
        for (j = 0; j < RFW_N_OUTPUTS; j++) {
            b[2 * j] = (uint8_t)(m[j] & 0xFFu);
            b[2 * j + 1] = (uint8_t)(m[j] >> 8);
        }
        crc = rfw_crc32_update(crc, b, sizeof b);
    }
    return crc;
}

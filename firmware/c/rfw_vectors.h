/* rfw_vectors.h -- deterministic test vectors (counter-based hash) and their digest.
 * The same definition in Python: firmware/vectors.py. Not part of the flight firmware. */
#ifndef RFW_VECTORS_H
#define RFW_VECTORS_H

#include "rfw.h"

#define RFW_VEC_WORDS_PER_VECTOR 64u /* hash counter stride: 43 genes + 12 + 6 + 2 words used */

uint32_t rfw_vec_hash(uint32_t seed, uint32_t n, uint32_t k);
/* Vector n of the stream seeded by seed: sensor words and the 43 genes (always in range). */
void rfw_vector(uint32_t seed, uint32_t n, rfw_sensor_words_t *w, int16_t genes_q14[RFW_N_GENES]);
/* CRC32 over the motor words (2 x uint16 little-endian per vector) of vectors first .. first+count-1. */
uint32_t rfw_vectors_digest(uint32_t seed, uint32_t first, uint32_t count);

#endif /* RFW_VECTORS_H */

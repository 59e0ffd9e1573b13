/* rfw.h -- the rover controller firmware in C99: the control step and the genome slots.
 *
 * The control step as firmware_model/perceptron.py defines it, bit for bit: the 12 ground
 * counts thresholded by the co-evolved threshold gene, the 6 lateral bits, the 2 uint12
 * proprioceptive words as Q12 inputs, the 21 x 2 Q14 multiply-accumulate in int32 (Q26), the
 * saturated sigmoid LUT with Q14 interpolation, two uint16 Q15 motor words.
 * The genome image check and the two slots as firmware_model/genome.py and ecu.py define them.
 * No floating point, no heap, nothing of libc beyond <stdint.h> and <string.h>; no globals
 * (the caller owns every object, so the code is reentrant). Constants: rfw_spec.h (generated). */
#ifndef RFW_H
#define RFW_H

#include <stddef.h>
#include <stdint.h>

#include "rfw_spec.h"

/* One cycle's sensor words (preconditions: ground and speed/wheel words are uint12). */
typedef struct {
    uint16_t ground[RFW_N_GROUND]; /* ADC counts 0..4095, 0 = no return */
    uint8_t lateral[RFW_N_LATERAL]; /* bits: nonzero = obstacle */
    uint16_t speed;                 /* uint12 speed word */
    uint16_t wheel;                 /* uint12 wheel-position word */
} rfw_sensor_words_t;

/* The active genome in RAM: genes and the threshold as an ADC count (computed at activation). */
typedef struct {
    int16_t genes_q14[RFW_N_GENES];
    uint16_t thr_counts;
} rfw_genome_t;

/* The two genome slots: the active image ("flash") and the download buffer. */
typedef struct {
    uint8_t active_image[RFW_IMAGE_SIZE];
    uint8_t staged[RFW_IMAGE_SIZE];
    uint8_t has_active;  /* 1 when active_image holds a verified image */
    uint8_t staged_len;  /* bytes written to the staging buffer */
    rfw_genome_t genome; /* the active image's genes, valid when has_active */
} rfw_slots_t;

/* --- control step (rfw_control.c) --- */
uint16_t rfw_threshold_counts(int16_t threshold_q14);
void rfw_genome_prepare(rfw_genome_t *g, const int16_t genes_q14[RFW_N_GENES]);
uint16_t rfw_sigmoid_q26_to_q15(int32_t x_q26);
void rfw_inputs_q12(const rfw_sensor_words_t *w, uint16_t thr_counts, int32_t inputs_q12[RFW_N_INPUTS]);
/* sum_i w_i * in_i - bias * 1.0: one neuron's int32 Q26 accumulator */
int32_t rfw_neuron_acc_q26(const int16_t w_q14[RFW_GENES_PER_NEURON], const int32_t inputs_q12[RFW_N_INPUTS]);
void rfw_control_step(const rfw_genome_t *g, const rfw_sensor_words_t *w, uint16_t motor_q15[RFW_N_OUTPUTS]);

/* --- genome image and slots (rfw_image.c) --- */
uint32_t rfw_crc32_update(uint32_t crc, const uint8_t *data, size_t len); /* crc = 0 to start */
/* Verify an image (length, magic, version + gene count, CRC32, gene ranges, in the Python parser's
 * order); returns an enum rfw_verify code, and on RFW_VERIFY_OK the genes in genes_q14 (may be NULL). */
int rfw_image_check(const uint8_t *image, size_t len, int16_t genes_q14[RFW_N_GENES]);
void rfw_slots_init(rfw_slots_t *s);
/* TransferData block into the staging buffer at offset; returns 0, or -1 past the written data or the end. */
int rfw_slots_stage(rfw_slots_t *s, const uint8_t *data, size_t len, size_t offset);
/* Verify the staged image and make it active; on any error the active slot is untouched. Returns the code. */
int rfw_slots_activate(rfw_slots_t *s);

#endif /* RFW_H */

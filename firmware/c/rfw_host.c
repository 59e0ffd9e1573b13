/* rfw_host.c -- batch entry points for the host build (ctypes): loops on the C side so tests stay fast.
 * Not part of the flight firmware. Arrays are row-major, one row per case. */
#include <string.h>

#include "rfw_vectors.h"

void rfw_host_step_batch(size_t n, const uint16_t *ground, const uint8_t *lateral, const uint16_t *speed,
                         const uint16_t *wheel, const int16_t *genes_q14, uint16_t *motor_q15);
void rfw_host_sigmoid_batch(size_t n, const int32_t *x_q26, uint16_t *y_q15);
void rfw_host_vectors(uint32_t seed, uint32_t first, size_t n, uint16_t *ground, uint8_t *lateral, uint16_t *speed,
                      uint16_t *wheel, int16_t *genes_q14);
void rfw_host_image_check_batch(size_t n, size_t stride, const uint8_t *images, const size_t *lens, int32_t *codes);
void rfw_host_inputs_acc_batch(size_t n, const uint16_t *ground, const uint8_t *lateral, const uint16_t *speed,
                               const uint16_t *wheel, const int16_t *genes_q14, int32_t *inputs_q12, int32_t *acc_q26);

/* case r of the row-major inputs: its sensor words and its prepared genome */
static void load_row(size_t r, const uint16_t *ground, const uint8_t *lateral, const uint16_t *speed,
                     const uint16_t *wheel, const int16_t *genes_q14, rfw_sensor_words_t *w, rfw_genome_t *g)
{
    memcpy(w->ground, &ground[r * RFW_N_GROUND], sizeof w->ground);
    memcpy(w->lateral, &lateral[r * RFW_N_LATERAL], sizeof w->lateral);
    w->speed = speed[r];
    w->wheel = wheel[r];
    rfw_genome_prepare(g, &genes_q14[r * RFW_N_GENES]);
}

void rfw_host_step_batch(size_t n, const uint16_t *ground, const uint8_t *lateral, const uint16_t *speed,
                         const uint16_t *wheel, const int16_t *genes_q14, uint16_t *motor_q15)
{
    size_t r;
    for (r = 0; r < n; r++) {
        rfw_sensor_words_t w;
        rfw_genome_t g;
        load_row(r, ground, lateral, speed, wheel, genes_q14, &w, &g);
        rfw_control_step(&g, &w, &motor_q15[r * RFW_N_OUTPUTS]);
    }
}

void rfw_host_sigmoid_batch(size_t n, const int32_t *x_q26, uint16_t *y_q15)
{
    size_t r;
    for (r = 0; r < n; r++) {
        y_q15[r] = rfw_sigmoid_q26_to_q15(x_q26[r]);
    }
}

void rfw_host_vectors(uint32_t seed, uint32_t first, size_t n, uint16_t *ground, uint8_t *lateral, uint16_t *speed,
                      uint16_t *wheel, int16_t *genes_q14)
{
    size_t r;
    for (r = 0; r < n; r++) {
        rfw_sensor_words_t w;
        rfw_vector(seed, first + (uint32_t)r, &w, &genes_q14[r * RFW_N_GENES]);
        memcpy(&ground[r * RFW_N_GROUND], w.ground, sizeof w.ground);
        memcpy(&lateral[r * RFW_N_LATERAL], w.lateral, sizeof w.lateral);
        speed[r] = w.speed;
        wheel[r] = w.wheel;
    }
}

void rfw_host_image_check_batch(size_t n, size_t stride, const uint8_t *images, const size_t *lens, int32_t *codes)
{
    size_t r;
    for (r = 0; r < n; r++) {
        codes[r] = rfw_image_check(&images[r * stride], lens[r], NULL);
    }
}

void rfw_host_inputs_acc_batch(size_t n, const uint16_t *ground, const uint8_t *lateral, const uint16_t *speed,
                               const uint16_t *wheel, const int16_t *genes_q14, int32_t *inputs_q12, int32_t *acc_q26)
{
    size_t r;
    int j;
    for (r = 0; r < n; r++) {
        rfw_sensor_words_t w;
        rfw_genome_t g;
        load_row(r, ground, lateral, speed, wheel, genes_q14, &w, &g);
        rfw_inputs_q12(&w, g.thr_counts, &inputs_q12[r * RFW_N_INPUTS]);
        for (j = 0; j < RFW_N_OUTPUTS; j++) {
            acc_q26[r * RFW_N_OUTPUTS + (size_t)j] =
                rfw_neuron_acc_q26(&g.genes_q14[j * RFW_GENES_PER_NEURON], &inputs_q12[r * RFW_N_INPUTS]);
        }
    }
}

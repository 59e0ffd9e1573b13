/* rfw_control.c -- the control step: ground threshold, Q12 inputs, Q14 MAC in int32, LUT sigmoid. */
#include "rfw.h"

static const uint16_t sigmoid_lut_q15[RFW_LUT_SIZE] = RFW_SIGMOID_LUT_Q15_INIT;

uint16_t rfw_threshold_counts(int16_t threshold_q14)
{
    /* round(t * 4095) as shr_round(t * ADC_MAX, 14); t in [0, 16384] so the product is >= 0 */
    int32_t p = (int32_t)threshold_q14 * (int32_t)RFW_ADC_MAX;
    return (uint16_t)((p + (1 << (RFW_WEIGHT_FRAC_BITS - 1))) >> RFW_WEIGHT_FRAC_BITS);
}

void rfw_genome_prepare(rfw_genome_t *g, const int16_t genes_q14[RFW_N_GENES])
{
    int k;
    for (k = 0; k < RFW_N_GENES; k++) {
        g->genes_q14[k] = genes_q14[k];
    }
    g->thr_counts = rfw_threshold_counts(genes_q14[RFW_THRESHOLD_GENE]);
}

uint16_t rfw_sigmoid_q26_to_q15(int32_t x_q26)
{
    int32_t x = x_q26 < RFW_LUT_X_MIN_Q26 ? RFW_LUT_X_MIN_Q26 : (x_q26 > RFW_LUT_X_MAX_Q26 ? RFW_LUT_X_MAX_Q26 : x_q26);
    uint32_t u = (uint32_t)(x - RFW_LUT_X_MIN_Q26); /* 0 .. 2**30 */
    uint32_t i = u >> RFW_LUT_INDEX_SHIFT;
    int32_t frac_q14, lo, diff;
    if (i >= RFW_LUT_SIZE - 1u) { /* exactly x = +8: the last entry */
        return sigmoid_lut_q15[RFW_LUT_SIZE - 1u];
    }
    frac_q14 = (int32_t)((u & ((1u << RFW_LUT_INDEX_SHIFT) - 1u)) >> RFW_LUT_FRAC_SHIFT);
    lo = sigmoid_lut_q15[i];
    diff = (int32_t)sigmoid_lut_q15[i + 1u] - lo; /* >= 0: the table rises */
    return (uint16_t)(lo + ((diff * frac_q14 + (1 << (RFW_LUT_FRAC_BITS - 1))) >> RFW_LUT_FRAC_BITS));
}

void rfw_inputs_q12(const rfw_sensor_words_t *w, uint16_t thr_counts, int32_t inputs_q12[RFW_N_INPUTS])
{
    int k;
    for (k = 0; k < RFW_N_GROUND; k++) {
        uint16_t c = w->ground[k];
        inputs_q12[k] = (c == 0u || c >= thr_counts) ? RFW_INPUT_ONE : 0;
    }
    for (k = 0; k < RFW_N_LATERAL; k++) {
        inputs_q12[RFW_N_GROUND + k] = w->lateral[k] != 0u ? RFW_INPUT_ONE : 0;
    }
    inputs_q12[RFW_N_GROUND + RFW_N_LATERAL] = (int32_t)w->speed; /* uint12 word == Q12 value in [0, 1) */
    inputs_q12[RFW_N_GROUND + RFW_N_LATERAL + 1] = (int32_t)w->wheel;
}

int32_t rfw_neuron_acc_q26(const int16_t w_q14[RFW_GENES_PER_NEURON], const int32_t inputs_q12[RFW_N_INPUTS])
{
    int32_t acc_q26 = 0; /* |acc| <= 21 * 2**26 < 2**31: cannot overflow */
    int i;
    for (i = 0; i < RFW_N_INPUTS; i++) {
        acc_q26 += (int32_t)w_q14[i] * inputs_q12[i];
    }
    return acc_q26 - (int32_t)w_q14[RFW_N_INPUTS] * RFW_INPUT_ONE; /* bias: weight on the constant -1 input */
}

void rfw_control_step(const rfw_genome_t *g, const rfw_sensor_words_t *w, uint16_t motor_q15[RFW_N_OUTPUTS])
{
    int32_t in_q12[RFW_N_INPUTS];
    int j;
    rfw_inputs_q12(w, g->thr_counts, in_q12);
    for (j = 0; j < RFW_N_OUTPUTS; j++) {
        motor_q15[j] = rfw_sigmoid_q26_to_q15(rfw_neuron_acc_q26(&g->genes_q14[j * RFW_GENES_PER_NEURON], in_q12));
    }
}

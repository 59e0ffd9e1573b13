/* control_app.c -- the board's interim application: the C control step served over CAN (rfw_pil.h). */
#include "../rfw.h"
#include "board.h"
#include "rfw_pil.h"

static struct {
    int16_t genes[RFW_N_GENES];
    uint16_t genome_frames; /* bit n: GENOME + n received since the last activation */
    rfw_genome_t genome;
    uint8_t words[RFW_PIL_WORDS_BYTES];
    uint8_t words_frames; /* bit n: WORDS + n received for this cycle */
    uint8_t sequence;
} app;

void board_app_init(uint32_t now_ms)
{
    (void)now_ms;
    app.genome_frames = 0u;
    app.words_frames = 0u;
    app.sequence = 0u;
}

void board_app_on_timer(uint32_t now_ms)
{
    (void)now_ms;
}

static void genome_frame(const rfw_can_frame_t *f, unsigned n)
{
    unsigned k;
    for (k = 0u; 2u * k + 1u < f->dlc && 4u * n + k < RFW_N_GENES; k++) {
        app.genes[4u * n + k] = (int16_t)(uint16_t)(f->data[2u * k] | (uint16_t)(f->data[2u * k + 1u] << 8));
    }
    app.genome_frames |= (uint16_t)(1u << n);
    if (n == RFW_PIL_GENOME_FRAMES - 1u) {
        rfw_can_frame_t ack = {RFW_PIL_GENOME_ACK_ID, 0u, 0u, 3u, {0u}};
        if (app.genome_frames == (1u << RFW_PIL_GENOME_FRAMES) - 1u) {
            rfw_genome_prepare(&app.genome, app.genes);
            ack.data[0] = (uint8_t)RFW_N_GENES;
            ack.data[1] = (uint8_t)(app.genome.thr_counts & 0xFFu);
            ack.data[2] = (uint8_t)(app.genome.thr_counts >> 8);
        }
        app.genome_frames = 0u;
        board_send_frame(&ack);
    }
}

static uint16_t u12_at(const uint8_t *p, unsigned second)
{
    return second ? (uint16_t)((p[1] >> 4) | (p[2] << 4)) : (uint16_t)(p[0] | ((p[1] & 0xFu) << 8));
}

static void run_step(void)
{
    rfw_sensor_words_t w;
    uint16_t motor[RFW_N_OUTPUTS];
    rfw_can_frame_t out = {RFW_PIL_MOTOR_ID, 0u, 0u, 5u, {0u}};
    unsigned k;
    for (k = 0u; k < RFW_N_GROUND; k++) {
        w.ground[k] = u12_at(&app.words[3u * (k / 2u)], k & 1u);
    }
    w.speed = u12_at(&app.words[18], 0u);
    w.wheel = u12_at(&app.words[18], 1u);
    for (k = 0u; k < RFW_N_LATERAL; k++) {
        w.lateral[k] = (uint8_t)((app.words[21] >> k) & 1u);
    }
    rfw_control_step(&app.genome, &w, motor);
    out.data[0] = (uint8_t)(motor[0] & 0xFFu);
    out.data[1] = (uint8_t)(motor[0] >> 8);
    out.data[2] = (uint8_t)(motor[1] & 0xFFu);
    out.data[3] = (uint8_t)(motor[1] >> 8);
    out.data[4] = app.sequence++;
    board_send_frame(&out);
}

void board_app_on_frame(const rfw_can_frame_t *f, uint32_t now_ms)
{
    unsigned k;
    (void)now_ms;
    if (f->ext || f->rtr) {
        return;
    }
    if (f->id >= RFW_PIL_GENOME_ID && f->id < RFW_PIL_GENOME_ID + RFW_PIL_GENOME_FRAMES) {
        genome_frame(f, (unsigned)(f->id - RFW_PIL_GENOME_ID));
    } else if (f->id >= RFW_PIL_WORDS_ID && f->id < RFW_PIL_WORDS_ID + RFW_PIL_WORDS_FRAMES) {
        unsigned n = (unsigned)(f->id - RFW_PIL_WORDS_ID);
        for (k = 0u; k < f->dlc && 8u * n + k < RFW_PIL_WORDS_BYTES; k++) {
            app.words[8u * n + k] = f->data[k];
        }
        app.words_frames = (uint8_t)(app.words_frames | (1u << n));
        if (n == RFW_PIL_WORDS_FRAMES - 1u) {
            if (app.words_frames == (1u << RFW_PIL_WORDS_FRAMES) - 1u) {
                run_step();
            }
            app.words_frames = 0u;
        }
    }
}

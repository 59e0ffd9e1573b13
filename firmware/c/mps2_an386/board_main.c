/* board_main.c -- mps2-an386 board: UART0 RX interrupt + ring buffer, SysTick, the SLCAN engine, WFI.
 * The interrupt handlers only move bytes and count ticks; everything else runs in the main loop. */
#include "board.h"

#define UART0_BASE 0x40004000u
#define UART_DATA (*(volatile uint32_t *)(UART0_BASE + 0x00u))
#define UART_STATE (*(volatile uint32_t *)(UART0_BASE + 0x04u))
#define UART_CTRL (*(volatile uint32_t *)(UART0_BASE + 0x08u))
#define UART_INTCLEAR (*(volatile uint32_t *)(UART0_BASE + 0x0Cu))
#define UART_BAUDDIV (*(volatile uint32_t *)(UART0_BASE + 0x10u))
#define UART_STATE_TXFULL 0x1u
#define UART_STATE_RXFULL 0x2u
#define UART_STATE_RXOVR 0x8u
#define UART_CTRL_TXEN 0x1u
#define UART_CTRL_RXEN 0x2u
#define UART_CTRL_RXINT 0x8u
#define UART_INT_RX 0x2u

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define SYST_CSR_ENABLE_TICKINT_CPUCLK 0x7u
#define NVIC_ISER0 (*(volatile uint32_t *)0xE000E100u)
#define UART0_RX_IRQ 0u
#ifndef RFW_BOARD_SLEEP
#define RFW_BOARD_SLEEP 1
#endif

static struct {
    volatile uint8_t ring[RFW_BOARD_RX_RING];
    volatile uint32_t head; /* written by the RX interrupt */
    volatile uint32_t tail; /* written by the main loop */
    volatile uint32_t dropped; /* bytes lost: ring full or UART overrun */
    volatile uint32_t ticks;   /* SysTick count (ms) */
    rfw_slcan_t slcan;
} board;

void rfw_uart0_rx_handler(void);
void rfw_systick_handler(void);

void rfw_uart0_rx_handler(void)
{
    /* acknowledge first, then drain: a byte that lands after the last check raises the interrupt again
     * (clearing after the drain could swallow that byte's interrupt, and a full 1-byte UART takes no more) */
    UART_INTCLEAR = UART_INT_RX;
    while (UART_STATE & UART_STATE_RXFULL) {
        uint8_t b = (uint8_t)UART_DATA;
        uint32_t head = board.head;
        if (head - board.tail < RFW_BOARD_RX_RING) {
            board.ring[head & (RFW_BOARD_RX_RING - 1u)] = b;
            board.head = head + 1u;
        } else {
            board.dropped++;
        }
    }
    if (UART_STATE & UART_STATE_RXOVR) {
        UART_STATE = UART_STATE_RXOVR; /* write 1 to clear */
        board.dropped++;
    }
}

void rfw_systick_handler(void)
{
    board.ticks++;
}

uint32_t board_now_ms(void)
{
    return board.ticks;
}

uint32_t board_now_us(void)
{
    uint32_t ticks, count;
    do { /* the tick count and the down-counter of the same millisecond */
        ticks = board.ticks;
        count = SYST_CVR;
    } while (ticks != board.ticks);
    return ticks * (1000000u / RFW_BOARD_TICK_HZ) + (SYST_RVR - count) / (RFW_BOARD_CORE_HZ / 1000000u);
}

static void uart_put(const char *s, size_t n)
{
    size_t k;
    for (k = 0u; k < n; k++) {
        while (UART_STATE & UART_STATE_TXFULL) {
        }
        UART_DATA = (uint32_t)(uint8_t)s[k];
    }
}

void board_send_frame(const rfw_can_frame_t *f)
{
    char line[RFW_SLCAN_FRAME_MAX];
    uart_put(line, rfw_slcan_format(f, line));
}

int main(void)
{
    uint32_t seen_ticks = 0u, seen_dropped = 0u;
    rfw_slcan_init(&board.slcan);
    UART_BAUDDIV = RFW_BOARD_CORE_HZ / RFW_BOARD_UART_BAUD;
    UART_CTRL = UART_CTRL_TXEN | UART_CTRL_RXEN | UART_CTRL_RXINT;
    SYST_RVR = RFW_BOARD_CORE_HZ / RFW_BOARD_TICK_HZ - 1u;
    SYST_CVR = 0u;
    SYST_CSR = SYST_CSR_ENABLE_TICKINT_CPUCLK;
    board_app_init(board.ticks);
    NVIC_ISER0 = 1u << UART0_RX_IRQ;
    for (;;) {
        uint32_t ticks = board.ticks, dropped = board.dropped;
        if (dropped != seen_dropped) {
            seen_dropped = dropped;
            rfw_slcan_overrun(&board.slcan);
        }
        if (board.tail != board.head) {
            uint8_t b = board.ring[board.tail & (RFW_BOARD_RX_RING - 1u)];
            char reply[RFW_SLCAN_REPLY_MAX];
            size_t reply_len;
            rfw_can_frame_t frame;
            int event;
            board.tail++;
            event = rfw_slcan_feed(&board.slcan, b, &frame, reply, &reply_len);
            uart_put(reply, reply_len);
            if (event == RFW_SLCAN_FRAME) {
                board_app_on_frame(&frame, ticks);
            }
            continue;
        }
        if (ticks != seen_ticks) {
            seen_ticks = ticks;
            board_app_on_timer(ticks);
            continue;
        }
        /* sleep until an interrupt; interrupts masked so one arriving between the check and WFI still wakes */
        __asm__ volatile("cpsid i" ::: "memory");
        if (RFW_BOARD_SLEEP && board.tail == board.head && board.ticks == seen_ticks) {
            __asm__ volatile("wfi" ::: "memory");
        }
        __asm__ volatile("cpsie i" ::: "memory");
    }
}

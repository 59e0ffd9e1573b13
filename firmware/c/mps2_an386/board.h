/* board.h -- the mps2-an386 board as the ECU sees it: the SLCAN link over UART0 and the millisecond clock.
 *
 * UART0 (CMSDK APB UART at 0x40004000, QEMU's first -serial) receives by interrupt (IRQ 0) into a ring
 * buffer; the main loop sleeps (WFI) while the ring is empty. SysTick ticks every millisecond from the
 * 25 MHz core clock. An application (board_app_*) is what runs on it: the interim control-step server
 * (control_app.c) or the ECU. */
#ifndef RFW_BOARD_H
#define RFW_BOARD_H

#include <stdint.h>

#include "../rfw_slcan.h"

#define RFW_BOARD_CORE_HZ 25000000u /* mps2-an386 SYSCLK */
#define RFW_BOARD_TICK_HZ 1000u     /* SysTick: 1 ms */
#define RFW_BOARD_UART_BAUD 115200u /* nominal: QEMU's UART ignores the rate but wants BAUDDIV >= 16 */
#define RFW_BOARD_RX_RING 512u      /* a power of two */

/* provided by the board */
void board_send_frame(const rfw_can_frame_t *f); /* to the host as an SLCAN line (blocks while TX is full) */
uint32_t board_now_ms(void);                     /* milliseconds since boot (SysTick) */
uint32_t board_now_us(void);                     /* microseconds since boot (SysTick and its counter; wraps) */

/* provided by the application */
void board_app_init(uint32_t now_ms);
void board_app_on_frame(const rfw_can_frame_t *f, uint32_t now_ms);
void board_app_on_timer(uint32_t now_ms); /* once per millisecond tick the main loop sees */

#endif

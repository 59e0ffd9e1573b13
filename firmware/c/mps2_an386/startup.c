/* startup.c -- minimal Cortex-M4 startup for mps2-an386: vector table, .data copy, .bss clear, main.
 * SysTick and the UART0 RX interrupt (IRQ 0 on this board) go to weak handlers a board image overrides. */
#include <stdint.h>

#include "semihost.h"

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
int main(void);
void rfw_reset_handler(void);
void rfw_fault_handler(void);
void rfw_systick_handler(void) __attribute__((weak, alias("rfw_fault_handler")));
void rfw_uart0_rx_handler(void) __attribute__((weak, alias("rfw_fault_handler")));

void rfw_reset_handler(void)
{
    const uint32_t *src = &_sidata;
    uint32_t *dst;
    for (dst = &_sdata; dst < &_edata; dst++) {
        *dst = *src++;
    }
    for (dst = &_sbss; dst < &_ebss; dst++) {
        *dst = 0u;
    }
    rfw_semihost_exit(main());
}

void rfw_fault_handler(void)
{
    rfw_semihost_write0("rfw: fault\n");
    rfw_semihost_exit(3);
}

typedef void (*rfw_vector_t)(void);

#define RFW_VECTORS 17 /* 16 system exceptions + IRQ 0 (UART0 RX) */

/* initial stack pointer, reset, NMI, HardFault, MemManage, BusFault, UsageFault, 4 reserved, SVCall,
 * DebugMon, reserved, PendSV, SysTick, IRQ 0 */
__attribute__((section(".isr_vector"), used)) const rfw_vector_t rfw_vector_table[RFW_VECTORS] = {
    (rfw_vector_t)(uintptr_t)&_estack,
    rfw_reset_handler,
    rfw_fault_handler,
    rfw_fault_handler,
    rfw_fault_handler,
    rfw_fault_handler,
    rfw_fault_handler,
    0,
    0,
    0,
    0,
    rfw_fault_handler,
    rfw_fault_handler,
    0,
    rfw_fault_handler,
    rfw_systick_handler,
    rfw_uart0_rx_handler,
};

/* Vector table and reset handler of the graph port (main.c) on QEMU's mps2-an385: zero
 * .bss (QEMU loads code and data in place), then main. */
#include <stdint.h>

extern uint32_t _sbss, _ebss, _estack;
int main(void);
void uart1_rx_handler(void);

static void default_handler(void)
{
    for (;;) {
    }                              /* a fault stops the device: the host's watchdog sees it */
}

void Reset_Handler(void);

__attribute__((section(".isr_vector"), used)) void (*const vectors[16 + 4])(void) = {
    [0] = (void (*)(void))(&_estack),
    [1] = Reset_Handler,
    [2] = default_handler,         /* NMI */
    [3] = default_handler,         /* HardFault */
    [4] = default_handler,         /* MemManage */
    [5] = default_handler,         /* BusFault */
    [6] = default_handler,         /* UsageFault */
    [11] = default_handler,        /* SVCall */
    [14] = default_handler,        /* PendSV */
    [15] = default_handler,        /* SysTick: not used, the plant's doorbell is the timer */
    [16 + 2] = uart1_rx_handler,
};

void Reset_Handler(void)
{
    for (uint32_t *dst = &_sbss; dst < &_ebss;)
        *dst++ = 0;
    main();
    for (;;) {
    }
}

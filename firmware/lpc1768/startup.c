/* Vector table, reset handler (copy .data, zero .bss) and the 96 MHz clock set-up. */
#include <stdint.h>

#include "lpc1768.h"

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
int main(void);
void SysTick_Handler(void);
void EINT3_IRQHandler(void);

static void default_handler(void)
{
    for (;;) {
    }                              /* the hardware watchdog resets a core stuck here */
}

void Reset_Handler(void);

__attribute__((section(".isr_vector"), used)) void (*const vectors[16 + 35])(void) = {
    [0] = (void (*)(void))(&_estack),
    [1] = Reset_Handler,
    [2] = default_handler,         /* NMI */
    [3] = default_handler,         /* HardFault */
    [4] = default_handler,         /* MemManage */
    [5] = default_handler,         /* BusFault */
    [6] = default_handler,         /* UsageFault */
    /* [7]: the boot ROM's checksum, written by checksum.py */
    [11] = default_handler,        /* SVCall */
    [14] = default_handler,        /* PendSV */
    [15] = SysTick_Handler,
    [16 + IRQ_EINT3] = EINT3_IRQHandler,
};

static void clock_96mhz(void)
{
    /* 12 MHz crystal -> PLL0 (M = 12, N = 1: 288 MHz) -> CCLK / 3 = 96 MHz */
    SC_FLASHCFG = (4u << 12) | 0x03Au;          /* 5 CPU clocks per flash access */
    SC_SCS = 1u << 5;                            /* main oscillator on */
    while (!(SC_SCS & (1u << 6))) {
    }
    SC_CLKSRCSEL = 1u;
    SC_PLL0CFG = 12u - 1u;
    SC_PLL0FEED = 0xAAu;
    SC_PLL0FEED = 0x55u;
    SC_PLL0CON = 1u;
    SC_PLL0FEED = 0xAAu;
    SC_PLL0FEED = 0x55u;
    SC_CCLKCFG = 3u - 1u;
    while (!(SC_PLL0STAT & (1u << 26))) {
    }
    SC_PLL0CON = 3u;
    SC_PLL0FEED = 0xAAu;
    SC_PLL0FEED = 0x55u;
    while ((SC_PLL0STAT & (3u << 24)) != (3u << 24)) {
    }
}

void Reset_Handler(void)
{
    uint32_t *src = &_sidata, *dst = &_sdata;
    while (dst < &_edata)
        *dst++ = *src++;
    for (dst = &_sbss; dst < &_ebss;)
        *dst++ = 0;
    clock_96mhz();
    main();
    for (;;) {
    }
}

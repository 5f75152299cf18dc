/* twolink firmware, LPC1768 port (mbed LPC1768 board). The portable core (tl_device.c)
 * does the protocol, watchdog and e-stop; this file wires it to the pins:
 *
 *   UART0 P0.2 TXD / P0.3 RXD (mbed USBTX/USBRX: USB serial through the interface chip),
 *         921600 baud 8N1
 *   PWM1.1 P2.0 (p26) -> L298N ENA, IN1 P2.2 (p24), IN2 P2.3 (p23)      joint 1
 *   PWM1.2 P2.1 (p25) -> L298N ENB, IN3 P2.4 (p22), IN4 P2.5 (p21)      joint 2
 *   encoder 1 A P0.23 (p15), B P0.24 (p16); encoder 2 A P0.25 (p17), B P0.26 (p18)
 *   e-stop P0.16 (p14) to ground when pressed (pull-up; active low)
 *
 * Clocks: CCLK 96 MHz; TIMER0 1 MHz (the protocol's microseconds); SysTick 1 kHz calls
 * tl_device_tick; PWM 20 kHz. The watchdog timer resets a core that stops feeding it for
 * 100 ms. */
#include <stdbool.h>
#include <stdint.h>

#include "lpc1768.h"
#include "tl_device.h"

#define PWM_PERIOD_COUNTS 4800u           /* 96 MHz / 20 kHz */
#define ENC1_A 23u
#define ENC1_B 24u
#define ENC2_A 25u
#define ENC2_B 26u
#define ESTOP_PIN 16u

static tl_device device;
static volatile bool tick_due;
__attribute__((section(".noinit"))) static uint32_t power_up_ram[256];

static uint32_t now_us(void) { return T0_TC; }

static uint8_t encoder_ab(uint32_t pins, uint32_t a, uint32_t b)
{
    return (uint8_t)((((pins >> a) & 1u) << 1) | ((pins >> b) & 1u));
}

void EINT3_IRQHandler(void)
{
    IO0_INT_CLR = (1u << ENC1_A) | (1u << ENC1_B) | (1u << ENC2_A) | (1u << ENC2_B);
    uint32_t pins = FIO0PIN;
    tl_device_set_encoder(&device, 0, encoder_ab(pins, ENC1_A, ENC1_B));
    tl_device_set_encoder(&device, 1, encoder_ab(pins, ENC2_A, ENC2_B));
}

void SysTick_Handler(void) { tick_due = true; }

static uint32_t boot_id(void)
{
    /* FNV-1a over power-up SRAM noise and a reset counter kept in the RTC domain */
    uint32_t h = 2166136261u;
    RTC_GPREG0 = RTC_GPREG0 + 1u;
    for (unsigned i = 0; i < 256; ++i) {
        h = (h ^ power_up_ram[i]) * 16777619u;
    }
    return (h ^ RTC_GPREG0 ^ T0_TC) * 16777619u;
}

static void setup_pins(void)
{
    SC_PCONP |= PCONP_TIM0 | PCONP_UART0 | PCONP_PWM1 | PCONP_RTC | PCONP_GPIO;
    SC_PCLKSEL0 = (SC_PCLKSEL0 & ~((3u << 2) | (3u << 6) | (3u << 12))) |
                  (1u << 2) | (1u << 6) | (1u << 12);          /* TIMER0, UART0, PWM1 at CCLK */
    PINSEL0 = (PINSEL0 & ~(0xFu << 4)) | (0x5u << 4);          /* P0.2 TXD0, P0.3 RXD0 */
    PINSEL4 = (PINSEL4 & ~0xFu) | 0x5u;                        /* P2.0 PWM1.1, P2.1 PWM1.2 */
    FIO2DIR |= (0xFu << 2);                                    /* P2.2-P2.5 direction */
    FIO2CLR = (0xFu << 2);
    FIO0DIR &= ~((1u << ENC1_A) | (1u << ENC1_B) | (1u << ENC2_A) | (1u << ENC2_B) |
                 (1u << ESTOP_PIN));                          /* inputs, pull-ups (reset) */
}

static void setup_timers(void)
{
    T0_PR = 96u - 1u;                                          /* 1 MHz */
    T0_TCR = 2u;
    T0_TCR = 1u;
    PWM1_PR = 0;
    PWM1_MR0 = PWM_PERIOD_COUNTS;
    PWM1_MR1 = 0;
    PWM1_MR2 = 0;
    PWM1_MCR = 1u << 1;                                        /* reset on MR0 */
    PWM1_LER = 0x7u;
    PWM1_PCR = (1u << 9) | (1u << 10);                         /* PWM1.1, PWM1.2 out */
    PWM1_TCR = 2u;
    PWM1_TCR = 1u | (1u << 3);                                 /* counter + PWM mode */
    SYST_RVR = 96000u - 1u;                                    /* 1 kHz */
    SYST_CVR = 0;
    SYST_CSR = 7u;                                             /* core clock, IRQ, on */
}

static void setup_uart(void)
{
    /* 921600 baud from 96 MHz: DL = 6, fractional 1 + 1/12 (923 kbaud, +0.16 %) */
    U0_LCR = 0x83u;                                            /* 8N1, DLAB */
    U0_DLL = 6u;
    U0_DLM = 0u;
    U0_FDR = (12u << 4) | 1u;
    U0_LCR = 0x03u;
    U0_FCR = 0x07u;                                            /* FIFOs on and cleared */
}

static void setup_encoder_interrupts(void)
{
    uint32_t pins = (1u << ENC1_A) | (1u << ENC1_B) | (1u << ENC2_A) | (1u << ENC2_B);
    uint32_t now = FIO0PIN;
    tl_quadrature_init(&device.encoder[0], encoder_ab(now, ENC1_A, ENC1_B));
    tl_quadrature_init(&device.encoder[1], encoder_ab(now, ENC2_A, ENC2_B));
    IO0_INT_EN_R = pins;
    IO0_INT_EN_F = pins;
    NVIC_ISER0 = 1u << IRQ_EINT3;
}

static void setup_watchdog(void)
{
    WDT_CLKSEL = 0u;                                           /* IRC 4 MHz, /4 = 1 MHz */
    WDT_TC = 100000u;                                          /* 100 ms */
    WDT_MOD = 3u;                                              /* enable + reset */
    WDT_FEED = 0xAAu;
    WDT_FEED = 0x55u;
}

static void feed_watchdog(void)
{
    __asm volatile("cpsid i");
    WDT_FEED = 0xAAu;
    WDT_FEED = 0x55u;
    __asm volatile("cpsie i");
}

static void apply_outputs(void)
{
    tl_bridge b1 = tl_device_bridge(&device, 0), b2 = tl_device_bridge(&device, 1);
    PWM1_MR1 = (uint32_t)b1.duty * PWM_PERIOD_COUNTS / 255u;
    PWM1_MR2 = (uint32_t)b2.duty * PWM_PERIOD_COUNTS / 255u;
    PWM1_LER = 0x6u;                                           /* latch at the next period */
    uint32_t set = ((uint32_t)b1.in1 << 2) | ((uint32_t)b1.in2 << 3) |
                   ((uint32_t)b2.in1 << 4) | ((uint32_t)b2.in2 << 5);
    FIO2CLR = (0xFu << 2) & ~set;
    FIO2SET = set;
}

int main(void)
{
    setup_pins();
    setup_timers();
    setup_uart();
    tl_device_config config;
    tl_device_default_config(&config);
    tl_device_init(&device, &config, boot_id(), now_us());
    setup_encoder_interrupts();
    setup_watchdog();
    for (;;) {
        uint8_t received[16];                              /* the RX FIFO's depth */
        size_t n_received = 0;
        uint32_t lsr = U0_LSR;
        while ((lsr & LSR_RDR) && n_received < sizeof received) {
            if (lsr & LSR_ERRORS)
                device.rx_errors++;
            received[n_received++] = (uint8_t)U0_RBR;
            lsr = U0_LSR;
        }
        if (n_received > 0)
            tl_device_rx_bytes(&device, received, n_received, now_us());
        if (tick_due) {
            tick_due = false;
            tl_device_set_estop(&device, !((FIO0PIN >> ESTOP_PIN) & 1u));
            tl_device_tick(&device, now_us());
            feed_watchdog();
        }
        apply_outputs();
        if (U0_LSR & LSR_THRE) {                               /* refill the 16-byte FIFO */
            uint8_t chunk[16];
            uint16_t n = tl_device_take_tx(&device, chunk, sizeof chunk);
            for (uint16_t i = 0; i < n; ++i)
                U0_THR = chunk[i];
        }
    }
}

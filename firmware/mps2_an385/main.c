/* twolink firmware, port for QEMU's mps2-an385 (Cortex-M3): the firmware in the node
 * graph without a board (twolink up --hardware qemu). The portable core (tl_device.c)
 * is the LPC1768 port's; this file wires it to what the emulator has:
 *
 *   UART0 (CMSDK APB UART, 0x40004000): the host protocol, as the LPC1768's USB serial;
 *         QEMU puts it on a pty the driver bridge opens.
 *   UART1 (0x40005000): the plant channel, in place of the pins. Each 1 ms tick sends a
 *         BRIDGE frame (both L298N channels: duty, IN1, IN2), which the simulated plant
 *         (twolink_hardware.qemu_mcu) answers with a PINS frame (both encoders' counts and
 *         the e-stop input); the counts drive the core's quadrature decoder through the
 *         pin states a real encoder passes, so the decoder runs as on the board.
 *   SysTick at 1 kHz from the 25 MHz processor clock calls tl_device_tick; the
 *         microsecond clock is SysTick's tick count and its current value.
 *   Boot id and straps: two words that QEMU's loader writes at 0x20000000 before the
 *         core starts: power-up RAM noise (the runner picks it at random for each start)
 *         and the command watchdog in ms (0: the core's default, 50), as a board's
 *         jumpers would set it.
 *
 * Between interrupts the core sleeps (WFI): QEMU then takes no host CPU. Received bytes
 * are taken in the UART interrupts (the CMSDK UART holds one byte) into ring buffers the
 * main loop drains. */
#include <stdbool.h>
#include <stdint.h>

#include "tl_device.h"

#define REG(addr) (*(volatile uint32_t *)(addr))
#define UART0 0x40004000u
#define UART1 0x40005000u
#define UART_DATA(u) REG((u) + 0x00u)
#define UART_STATE(u) REG((u) + 0x04u)
#define UART_CTRL(u) REG((u) + 0x08u)
#define UART_INTCLEAR(u) REG((u) + 0x0Cu)
#define UART_BAUDDIV(u) REG((u) + 0x10u)
#define STATE_TX_FULL 1u
#define STATE_RX_FULL 2u
#define CTRL_TX_EN 1u
#define CTRL_RX_EN 2u
#define CTRL_TX_INT 4u
#define CTRL_RX_INT 8u
#define INT_TX 1u
#define INT_RX 2u
/* CMSDK Cortex-M3 interrupts: UART0 RX 0, TX 1; UART1 RX 2, TX 3 */
#define NVIC_ISER0 REG(0xE000E100u)
#define SYST_CSR REG(0xE000E010u)
#define SYST_RVR REG(0xE000E014u)
#define SYST_CVR REG(0xE000E018u)
#define CPU_HZ 25000000u
#define TICK_COUNTS (CPU_HZ / 1000u)

/* the plant channel's frames: SYNC, type, payload, XOR of type and payload */
#define PLANT_SYNC 0xA5u
#define PLANT_BRIDGE 'B'       /* duty1 in1 in2 duty2 in1 in2 */
#define PLANT_PINS 'E'         /* count1 (int32 LE) count2 (int32 LE) estop (0/1) */
#define PINS_PAYLOAD 9u

/* one encoder's pin states in count order (A in bit 1, B in bit 0) */
static const uint8_t GRAY[4] = {0u, 1u, 3u, 2u};

typedef struct {
    uint8_t data[2048];
    volatile uint16_t head;        /* written by the interrupt */
    uint16_t tail;                 /* read by the main loop */
} ring;

static tl_device device;
static ring host_rx, plant_rx;
static volatile uint32_t ticks;
static volatile bool tick_due;
__attribute__((section(".noinit"), used)) static volatile uint32_t power_up_words[2];

static void ring_put(ring *r, uint8_t byte)
{
    uint16_t next = (uint16_t)((r->head + 1u) % sizeof r->data);
    if (next != r->tail) {         /* full: the byte is lost, as a UART overrun */
        r->data[r->head] = byte;
        r->head = next;
    }
}

/* the bytes that can be read in one piece from the tail (up to the head or the end) */
static size_t ring_run(const ring *r, const uint8_t **start)
{
    uint16_t head = r->head;
    *start = r->data + r->tail;
    return head >= r->tail ? (size_t)(head - r->tail) : sizeof r->data - r->tail;
}

static void ring_skip(ring *r, size_t n)
{
    r->tail = (uint16_t)((r->tail + n) % sizeof r->data);
}

static bool ring_get(ring *r, uint8_t *byte)
{
    if (r->tail == r->head)
        return false;
    *byte = r->data[r->tail];
    r->tail = (uint16_t)((r->tail + 1u) % sizeof r->data);
    return true;
}

static void uart_rx_irq(uint32_t uart, ring *r)
{
    UART_INTCLEAR(uart) = INT_RX;
    while (UART_STATE(uart) & STATE_RX_FULL)
        ring_put(r, (uint8_t)UART_DATA(uart));
}

void uart0_rx_handler(void) { uart_rx_irq(UART0, &host_rx); }
void uart1_rx_handler(void) { uart_rx_irq(UART1, &plant_rx); }
void uart0_tx_handler(void) { UART_INTCLEAR(UART0) = INT_TX; }
void uart1_tx_handler(void) { UART_INTCLEAR(UART1) = INT_TX; }
void systick_handler(void) { ticks++; tick_due = true; }

static uint32_t now_us(void)
{
    uint32_t t, value;
    do {                            /* a tick between the two reads: read again */
        t = ticks;
        value = SYST_CVR;
    } while (t != ticks);
    return t * 1000u + (TICK_COUNTS - 1u - value) / (CPU_HZ / 1000000u);
}

static void uart_setup(uint32_t uart)
{
    UART_BAUDDIV(uart) = 16u;
    UART_CTRL(uart) = CTRL_TX_EN | CTRL_RX_EN | CTRL_RX_INT;
}

/* what fits into the UART now; with bytes left, its TX interrupt wakes the loop */
static void uart_send(uint32_t uart, const uint8_t *data, uint16_t *sent, uint16_t len)
{
    while (*sent < len && !(UART_STATE(uart) & STATE_TX_FULL))
        UART_DATA(uart) = data[(*sent)++];
    uint32_t ctrl = UART_CTRL(uart);
    UART_CTRL(uart) = *sent < len ? (ctrl | CTRL_TX_INT) : (ctrl & ~CTRL_TX_INT);
}

/* the counts of a PINS frame, walked through the pin states from the last ones */
static int32_t pin_count[2];

static void drive_encoder(int joint, int32_t target)
{
    int32_t n = pin_count[joint];
    /* at most 100,000 pin steps a frame (15 output revolutions; no arm moves that far in
     * a tick): a wild count must not hang the main loop; the rest follows next frame */
    for (unsigned k = 0; n != target && k < 100000u; ++k) {
        n += target > n ? 1 : -1;
        tl_device_set_encoder(&device, joint, GRAY[(uint32_t)n & 3u]);
    }
    pin_count[joint] = n;
}

static int32_t le32(const uint8_t *p)
{
    return (int32_t)((uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) |
                     ((uint32_t)p[3] << 24));
}

/* the plant channel's receiver: a PINS frame applied as it completes */
static uint8_t pins_frame[2 + PINS_PAYLOAD + 1];
static unsigned pins_len;

static void plant_rx_byte(uint8_t byte)
{
    if (pins_len == 0 && byte != PLANT_SYNC)
        return;
    pins_frame[pins_len++] = byte;
    if (pins_len == 2 && byte != PLANT_PINS) {
        pins_len = byte == PLANT_SYNC ? 1u : 0u;
        return;
    }
    if (pins_len < sizeof pins_frame)
        return;
    pins_len = 0;
    uint8_t check = 0;
    for (unsigned i = 1; i < sizeof pins_frame - 1u; ++i)
        check ^= pins_frame[i];
    if (check != pins_frame[sizeof pins_frame - 1u])
        return;
    drive_encoder(0, le32(&pins_frame[2]));
    drive_encoder(1, le32(&pins_frame[6]));
    tl_device_set_estop(&device, pins_frame[10] != 0u);
}

static uint8_t bridge_frame[2 + 6 + 1];
static uint16_t bridge_sent = sizeof bridge_frame;

static void send_bridge(void)
{
    tl_bridge b[2] = {tl_device_bridge(&device, 0), tl_device_bridge(&device, 1)};
    uint8_t payload[6] = {b[0].duty, b[0].in1, b[0].in2, b[1].duty, b[1].in1, b[1].in2};
    uint8_t check = PLANT_BRIDGE;
    bridge_frame[0] = PLANT_SYNC;
    bridge_frame[1] = PLANT_BRIDGE;
    for (unsigned i = 0; i < 6u; ++i) {
        bridge_frame[2 + i] = payload[i];
        check ^= payload[i];
    }
    bridge_frame[8] = check;
    bridge_sent = 0;
}

int main(void)
{
    uint32_t noise = power_up_words[0], watchdog_ms = power_up_words[1];
    uart_setup(UART0);
    uart_setup(UART1);
    NVIC_ISER0 = 0xFu;                                  /* UART0/1 RX and TX */
    SYST_RVR = TICK_COUNTS - 1u;
    SYST_CVR = 0u;
    SYST_CSR = 7u;                                      /* processor clock, IRQ, on */
    tl_device_config config;
    tl_device_default_config(&config);
    if (watchdog_ms > 0u && watchdog_ms <= 60000u)
        config.watchdog_ms = (uint16_t)watchdog_ms;
    tl_device_init(&device, &config, (noise ^ 2166136261u) * 16777619u, now_us());
    static uint8_t host_tx[64];
    uint16_t host_len = 0, host_sent = 0;
    for (;;) {
        uint8_t byte;
        const uint8_t *run;
        for (size_t n; (n = ring_run(&host_rx, &run)) > 0; ring_skip(&host_rx, n))
            tl_device_rx_bytes(&device, run, n, now_us());
        while (ring_get(&plant_rx, &byte))
            plant_rx_byte(byte);
        if (tick_due) {
            tick_due = false;
            tl_device_tick(&device, now_us());
            send_bridge();
        }
        if (host_sent == host_len) {
            host_len = tl_device_take_tx(&device, host_tx, sizeof host_tx);
            host_sent = 0;
        }
        uart_send(UART0, host_tx, &host_sent, host_len);
        uart_send(UART1, bridge_frame, &bridge_sent, sizeof bridge_frame);
        __asm volatile("cpsid i" ::: "memory");
        if (!tick_due && host_rx.tail == host_rx.head && plant_rx.tail == plant_rx.head &&
            (host_sent == host_len ? device.tx_len == 0u
                                   : (UART_STATE(UART0) & STATE_TX_FULL) != 0u) &&
            (bridge_sent == sizeof bridge_frame || (UART_STATE(UART1) & STATE_TX_FULL)))
            __asm volatile("wfi");                       /* a pending interrupt wakes it */
        __asm volatile("cpsie i" ::: "memory");
    }
}

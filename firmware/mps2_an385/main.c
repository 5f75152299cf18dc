/* twolink firmware, port for QEMU's mps2-an385 (Cortex-M3): the firmware in the node
 * graph without a board (twolink up --hardware qemu). The portable core (tl_device.c) is
 * the LPC1768 port's; this file wires it to what the emulator has, through a mailbox in
 * the board's 16 MB PSRAM at 0x21000000, which QEMU maps from a file that the plant's
 * process (twolink_hardware.qemu_mcu) maps too (layout below, and MAILBOX there):
 *
 *   The timer: the plant's process keeps the 1 ms tick on its real-time clock. At each
 *         tick it writes the tick's time, both encoders' counts and the e-stop input,
 *         and rings the doorbell: one byte on UART1 (CMSDK, 0x40005000). The firmware
 *         wakes on its receive interrupt, applies the counts through the pin states a
 *         real encoder passes (so the core's decoder runs as on the board), runs
 *         tl_device_tick at the tick's time, writes both L298N channels' duty and
 *         direction pins, which the plant drives until the next tick, and rings back.
 *   The host protocol, the LPC1768's USB serial: two byte rings in the mailbox, which
 *         the plant's process relays to and from the pty the driver bridge opens. The
 *         core reads what came at each tick and queues its frames there.
 *   Boot id and straps: two words that QEMU's loader writes at 0x20000000 before the
 *         core starts: power-up RAM noise (the runner picks it at random for each start)
 *         and the command watchdog in ms (0: the core's default, 50).
 *
 * Why not the UARTs and SysTick, as on a board: QEMU 7.2 wakes a core sleeping in WFI on
 * its SysTick irregularly (310-740 ticks a second instead of 1,000), and its UART models
 * pass one byte per system call (the CMSDK UART holds one byte: each was a round trip
 * between QEMU's threads), so 240 bytes a millisecond took a whole host core and the
 * device's watchdog tripped within a second in the graph. With the mailbox a tick costs
 * QEMU two one-byte transfers. Between ticks the core sleeps: QEMU then takes no CPU. */
#include <stdbool.h>
#include <stdint.h>
#include <string.h>

#include "tl_device.h"

#define REG(addr) (*(volatile uint32_t *)(addr))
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
#define CTRL_RX_INT 8u
#define INT_RX 2u
/* CMSDK Cortex-M3 interrupts: UART1 RX 2 */
#define NVIC_ISER0 REG(0xE000E100u)

/* The mailbox (twolink_hardware.qemu_mcu.MAILBOX: keep both alike). Indices of the rings
 * run free (uint32) and are masked; each side writes only its own fields. */
#define MAILBOX_MAGIC 0x31514C54u  /* "TLQ1", written last at boot */
#define H2D_SIZE 4096u
#define D2H_SIZE 8192u
typedef struct {
    uint32_t magic;
    uint32_t tick_seq;             /* plant: the tick's number, written after its inputs */
    uint32_t tick_time_us;         /* plant: the tick's time on the 1 ms grid */
    int32_t counts[2];             /* plant: both encoders, counted from power-up */
    uint32_t estop;                /* plant: the e-stop input (1: pressed) */
    uint32_t done_seq;             /* core: the tick it ran last, written after its outputs */
    uint8_t bridge[8];             /* core: duty, IN1, IN2 of both L298N channels */
    uint32_t h2d_head;             /* plant: host bytes written */
    uint32_t h2d_tail;             /* core: host bytes taken */
    uint32_t d2h_head;             /* core: device bytes written */
    uint32_t d2h_tail;             /* plant: device bytes taken */
    uint32_t size;                 /* core: sizeof(mailbox), beside the magic */
    uint32_t reserved[3];
    uint8_t h2d[H2D_SIZE];
    uint8_t d2h[D2H_SIZE];
} mailbox;
#define MAILBOX ((volatile mailbox *)0x21000000u)

#define BARRIER() __asm volatile("dmb" ::: "memory")

/* one encoder's pin states in count order (A in bit 1, B in bit 0) */
static const uint8_t GRAY[4] = {0u, 1u, 3u, 2u};

static tl_device device;
__attribute__((section(".noinit"), used)) static volatile uint32_t power_up_words[2];

/* the counts of a tick, walked through the pin states from the last ones */
static int32_t pin_count[2];

static void drive_encoder(int joint, int32_t target)
{
    int32_t n = pin_count[joint];
    /* at most 100,000 pin steps a tick (15 output revolutions; no arm moves that far in
     * a tick): a wild count must not hang the core; the rest follows next tick */
    for (unsigned k = 0; n != target && k < 100000u; ++k) {
        n += target > n ? 1 : -1;
        tl_device_set_encoder(&device, joint, GRAY[(uint32_t)n & 3u]);
    }
    pin_count[joint] = n;
}

/* the host's bytes since the last tick, into the core */
static void take_host_bytes(uint32_t now_us)
{
    volatile mailbox *m = MAILBOX;
    uint32_t head = m->h2d_head, tail = m->h2d_tail;
    BARRIER();
    while (tail != head) {
        uint32_t at = tail % H2D_SIZE;
        uint32_t run = head - tail < H2D_SIZE - at ? head - tail : H2D_SIZE - at;
        tl_device_rx_bytes(&device, (const uint8_t *)&m->h2d[at], run, now_us);
        tail += run;
    }
    BARRIER();
    m->h2d_tail = tail;
}

/* the core's queued frames, as far as the ring has room (the rest waits in the core) */
static void give_device_bytes(void)
{
    volatile mailbox *m = MAILBOX;
    uint32_t head = m->d2h_head, tail = m->d2h_tail;
    for (;;) {
        uint32_t at = head % D2H_SIZE, room = D2H_SIZE - (head - tail);
        uint32_t run = room < D2H_SIZE - at ? room : D2H_SIZE - at;
        if (run > 0xFFFFu)
            run = 0xFFFFu;
        uint16_t n = run ? tl_device_take_tx(&device, (uint8_t *)&m->d2h[at], (uint16_t)run) : 0u;
        if (n == 0u)
            break;
        head += n;
    }
    BARRIER();
    m->d2h_head = head;
}

static void run_tick(void)
{
    volatile mailbox *m = MAILBOX;
    uint32_t seq = m->tick_seq;
    BARRIER();
    uint32_t now_us = m->tick_time_us;
    take_host_bytes(now_us);
    drive_encoder(0, m->counts[0]);
    drive_encoder(1, m->counts[1]);
    tl_device_set_estop(&device, m->estop != 0u);
    tl_device_tick(&device, now_us);
    for (int j = 0; j < 2; ++j) {
        tl_bridge b = tl_device_bridge(&device, j);
        m->bridge[3 * j] = b.duty;
        m->bridge[3 * j + 1] = b.in1;
        m->bridge[3 * j + 2] = b.in2;
    }
    give_device_bytes();
    BARRIER();
    m->done_seq = seq;
    while (UART_STATE(UART1) & STATE_TX_FULL) {
    }
    UART_DATA(UART1) = 'A';                 /* ring back */
}

/* The doorbell's interrupt runs the tick (rung twice before it ran: one tick, at the
 * newest time); the main loop only sleeps, so no flag passes between them. */
void uart1_rx_handler(void)
{
    UART_INTCLEAR(UART1) = INT_RX;
    bool rung = false;
    while (UART_STATE(UART1) & STATE_RX_FULL) {
        (void)UART_DATA(UART1);
        rung = true;
    }
    if (rung)
        run_tick();
}

int main(void)
{
    uint32_t noise = power_up_words[0], watchdog_ms = power_up_words[1];
    volatile mailbox *m = MAILBOX;
    UART_BAUDDIV(UART1) = 16u;
    UART_CTRL(UART1) = CTRL_TX_EN | CTRL_RX_EN | CTRL_RX_INT;
    /* a read of DATA tells QEMU's character device that the UART takes bytes now: the
     * enable alone does not, and with no timer running nothing else makes QEMU look at
     * the doorbell's socket again (measured: the first doorbell was never delivered) */
    (void)UART_DATA(UART1);
    tl_device_config config;
    tl_device_default_config(&config);
    if (watchdog_ms > 0u && watchdog_ms <= 60000u)
        config.watchdog_ms = (uint16_t)watchdog_ms;
    tl_device_init(&device, &config, (noise ^ 2166136261u) * 16777619u, m->tick_time_us);
    m->h2d_tail = m->h2d_head;                           /* nothing came before power-up */
    m->d2h_head = m->d2h_tail;
    m->done_seq = m->tick_seq;
    m->size = sizeof(mailbox);
    BARRIER();
    m->magic = MAILBOX_MAGIC;
    UART_DATA(UART1) = 'B';                              /* booted: the plant may tick */
    NVIC_ISER0 = 1u << 2;                                /* UART1 RX: the ticks */
    for (;;)
        __asm volatile("wfi");                           /* the ticks run in the ISR */
}

/* The device loop's whole control tick on the Cortex-M3, counted in QEMU: tl_device_tick
 * with LOCATION device (measure, take the reference point, the law with feedforward, the
 * duty, STATE and TERMS framed and queued) and the host's frames of one tick received
 * (a keepalive CMD and, when one is due, a REF, byte by byte as the UART delivers them).
 *
 * usage (qemu -icount shift=0, see mps2_an385/run.sh): device_tick [TICKS [MODE [STEP_US]]]
 * MODE: pid_friction_feedforward (default) or pid_friction; STEP_US: the spacing of the
 * reference points (default 1000, one a tick; sparser, the ticks between interpolate)
 * prints "tick_instructions N" for each tick and "rx_instructions N" for each tick's
 * received bytes; SysTick runs on the 25 MHz processor clock: a count is 40 instructions. */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "tl_device.h"

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)

static tl_device dev;

/* as a board's UART hands them over: up to a 16-byte FIFO's worth at a time */
static void receive(const uint8_t *frame, size_t n, uint32_t now)
{
    for (size_t i = 0; i < n; i += 16)
        tl_device_rx_bytes(&dev, frame + i, n - i < 16 ? n - i : 16, now);
}

static size_t frame_of(uint8_t type, const uint8_t *payload, uint8_t *out)
{
    return tl_frame_encode(TL_PROTOCOL_VERSION, type, 1u, payload, out, TL_MAX_FRAME);
}

static void send(uint8_t type, const uint8_t *payload, uint32_t now)
{
    uint8_t frame[TL_MAX_FRAME];
    receive(frame, frame_of(type, payload, frame), now);
}

static void config(uint8_t section, uint8_t joint, const double *v, int n)
{
    tl_config c;
    memset(&c, 0, sizeof c);
    c.section = section;
    c.joint = joint;
    memcpy(c.values, v, (size_t)n * sizeof(double));
    uint8_t p[TL_CONFIG_SIZE];
    tl_pack_config(&c, p);
    send(TL_MSG_CONFIG, p, 0);
}

static size_t ref_frame(uint32_t t_us, uint8_t *out)
{
    double t = t_us * 1e-6;
    tl_ref r = {t_us, {-1.2 + 0.3 * sin(t), 0.4 * cos(t)}, {0.3 * cos(t), -0.4 * sin(t)},
                {-0.3 * sin(t), -0.4 * cos(t)}};
    uint8_t p[TL_REF_SIZE];
    tl_pack_ref(&r, p);
    return frame_of(TL_MSG_REF, p, out);
}

int main(int argc, char **argv)
{
    int ticks = argc > 1 ? atoi(argv[1]) : 200;
    uint32_t step_us = argc > 3 ? (uint32_t)atoi(argv[3]) : 1000u;
    tl_device_config cfg;
    tl_device_default_config(&cfg);
    tl_device_init(&dev, &cfg, 7u, 0);
    tl_hello hello = {tl_schema_hash()};
    uint8_t p[TL_MAX_PAYLOAD];
    tl_pack_hello(&hello, p);
    send(TL_MSG_HELLO, p, 0);
    /* the paper's arm: pid_friction_feedforward, hybrid compensator, Table 3-like gains */
    int feedforward = !(argc > 2 && strcmp(argv[2], "pid_friction") == 0);
    const double ctrl[6] = {feedforward ? TL_MODE_PID_FRICTION_FEEDFORWARD
                                        : TL_MODE_PID_FRICTION,
                            TL_SOURCE_HYBRID, 0.1, 0.0087, 12.0 / 255.0,
                            feedforward ? 12.0 : 0.0};
    const double model[9] = {0.0064, 0.0021, 0.0019, 0.0022, 0.51, 0.14, 0.083, 0.48, 0.01};
    const double gains[7] = {27.0, 1.7, 0.05, 12.0, -12.0, TL_ANTIWINDUP_BACK_CALCULATION,
                             0.02};
    const double curve[8] = {1.3, 1.16, 0.5, 0.05, 1.3, 1.16, 0.5, 0.05};
    const double encoder[5] = {6.283185307179586 / 6533.0, -1633.0, 0.0, 10.0, 0.001};
    config(TL_SECTION_CONTROL, 0, ctrl, 6);
    config(TL_SECTION_MODEL, 0, model, 9);
    for (uint8_t j = 0; j < 2; ++j) {
        config(TL_SECTION_GAINS, j, gains, 7);
        config(TL_SECTION_CURVE, j, curve, 8);
    }
    config(TL_SECTION_ENCODER, 0, encoder, 5);
    tl_location loc = {TL_LOCATION_DEVICE, 1000};
    tl_pack_location(&loc, p);
    send(TL_MSG_LOCATION, p, 0);
    send(TL_MSG_ENABLE, NULL, 0);
    uint8_t frame[TL_MAX_FRAME], drain[TL_TX_CAPACITY];
    for (uint32_t t = step_us; t <= 250000; t += step_us)    /* 0.25 s queued ahead */
        receive(frame, ref_frame(t, frame), 0);
    tl_device_take_tx(&dev, drain, sizeof drain);
    if (!(dev.status & TL_STATUS_DEVICE) || !dev.armed) {
        fprintf(stderr, "device_tick: the device loop did not start (status 0x%x)\n",
                dev.status);
        return 1;
    }
    tl_cmd keepalive = {0u, {0, 0}, 0u};
    uint8_t cmd_frame[TL_MAX_FRAME];
    tl_pack_cmd(&keepalive, p);
    size_t cmd_len = frame_of(TL_MSG_CMD, p, cmd_frame);
    SYST_RVR = 0x00FFFFFFu;
    SYST_CVR = 0u;
    SYST_CSR = 0x5u;
    for (int k = 1; k <= ticks; ++k) {
        uint32_t now = 1000u * (uint32_t)k;
        /* the encoders move a little every tick, as on a moving arm */
        tl_device_set_encoder(&dev, 0, (uint8_t)((k / 3) % 4 == 0 ? 0 : (k / 3) % 4 == 1 ? 1
                                                 : (k / 3) % 4 == 2 ? 3 : 2));
        size_t n = (250000u + now) % step_us == 0 ? ref_frame(250000u + now, frame) : 0;
        uint32_t before = SYST_CVR;
        receive(frame, n, now);
        receive(cmd_frame, cmd_len, now);
        uint32_t mid = SYST_CVR;
        tl_device_tick(&dev, now);
        uint32_t after = SYST_CVR;
        tl_device_take_tx(&dev, drain, sizeof drain);
        printf("rx_instructions %lu\n", (unsigned long)(((before - mid) & 0xFFFFFFu) * 40u));
        printf("tick_instructions %lu\n", (unsigned long)(((mid - after) & 0xFFFFFFu) * 40u));
    }
    if (dev.status & (TL_STATUS_WATCHDOG | TL_STATUS_UNDERRUN) || !dev.armed) {
        fprintf(stderr, "device_tick: the loop stopped (status 0x%x)\n", dev.status);
        return 1;
    }
    return 0;
}

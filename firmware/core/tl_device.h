/* The firmware's portable core: protocol handling, command watchdog, e-stop latch,
 * quadrature decoding, the PWM/direction mapping and, with LOCATION device, the control
 * loop itself (tl_control.h) on reference points the host streams ahead. A board port feeds it received
 * bytes, encoder pin levels, the e-stop input and the time, calls tl_device_tick from a
 * timer, sends what tl_device_take_tx returns and writes tl_device_bridge outputs to its
 * pins. The virtual MCU (twolink mcu-sim) loads this same code as a shared library. */
#ifndef TL_DEVICE_H
#define TL_DEVICE_H

#include <stdbool.h>
#include <stdint.h>

#include "tl_control.h"
#include "tl_protocol.h"

#define TL_TX_CAPACITY 1024u
/* reference points held ahead: 256 ms at 1 kHz, 2.56 s at 100 Hz (the device interpolates
 * between them; the host's lead is less) */
#define TL_REF_CAPACITY 256u
/* a reference segment's polynomial coefficients per joint (tl_device.c) */
#define TL_SEGMENT_COEFFICIENTS 15u
/* longest velocity window, in samples */
#define TL_VELOCITY_WINDOW_MAX 64u

/* quadrature decoder of one encoder: 4 counts per line, overflow-safe 32-bit count */
typedef struct {
    uint8_t last_ab;       /* A in bit 1, B in bit 0 */
    uint32_t count;        /* wraps modulo 2^32; read as int32 */
    uint32_t invalid;      /* transitions that skipped a state (both pins changed) */
} tl_quadrature;

void tl_quadrature_init(tl_quadrature *q, uint8_t ab);
void tl_quadrature_update(tl_quadrature *q, uint8_t ab);

/* one L298N channel: ENA duty 0..255, IN1/IN2 direction (both low: coast) */
typedef struct {
    uint8_t duty;
    uint8_t in1;
    uint8_t in2;
} tl_bridge;

tl_bridge tl_pwm_to_bridge(int16_t pwm);

typedef struct {
    uint16_t stream_rate_hz;
    uint16_t watchdog_ms;
    uint8_t protocol_version;       /* what this device claims (tests set a wrong one) */
    char firmware_id[TL_FIRMWARE_ID_SIZE];
} tl_device_config;

/* The loop on the device (LOCATION device): the law's configuration, the encoder's
 * scale and velocity window, and the reference points queued ahead. */
typedef struct {
    uint8_t sections;               /* CONFIG sections received, a bit each (tl_device.c) */
    tl_control_config law;
    tl_controller controller;
    double rad_per_count;
    int32_t home_counts[2];         /* counts of the home pose (counts are relative to it) */
    uint16_t window;                /* velocity window, samples */
    double period_s;                /* control period (the STATE stream's) */
    int32_t history[TL_VELOCITY_WINDOW_MAX + 1][2];   /* counts, oldest at history_head */
    uint16_t history_head;
    uint16_t history_len;
    tl_ref refs[TL_REF_CAPACITY];
    uint16_t ref_head;
    uint16_t ref_len;
    tl_ref current;                 /* the reference point in force */
    bool has_current;
    /* the quintic from current to the next point queued: position, velocity and
     * acceleration coefficients per joint */
    double segment[2][TL_SEGMENT_COEFFICIENTS];
    bool segment_ready;             /* segment is for the current and next points */
    uint16_t watchdog_ms;           /* no host frame for this long: 0 PWM, latched */
    uint32_t last_frame_us;
    uint32_t refs_dropped;          /* points refused: queue full or out of order */
} tl_device_loop;

typedef struct {
    tl_device_config config;
    uint8_t location;               /* TL_LOCATION_* */
    tl_device_loop loop;
    uint32_t boot_id;
    bool streaming;                 /* after a matching HELLO; the device never speaks first */
    bool armed;
    bool estop_input;
    uint16_t status;                /* TL_STATUS_* latches */
    int16_t pwm[2];                 /* applied */
    uint16_t last_cmd_sequence;
    uint32_t last_cmd_us;
    uint32_t next_state_us;
    uint16_t tx_sequence;
    uint16_t rx_errors;
    uint32_t frames_ok;
    tl_quadrature encoder[2];
    uint8_t rx_raw[TL_MAX_RAW];     /* the frame coming in, unstuffed as it arrives */
    tl_cobs_reader rx;
    bool rx_started;                /* a byte of this frame has come */
    uint8_t tx[TL_TX_CAPACITY];     /* queued frames: tx_len bytes from tx_head, no wrap */
    uint16_t tx_head;
    uint16_t tx_len;
} tl_device;

void tl_device_default_config(tl_device_config *config);
void tl_device_init(tl_device *d, const tl_device_config *config, uint32_t boot_id,
                    uint32_t now_us);
void tl_device_rx_byte(tl_device *d, uint8_t byte, uint32_t now_us);
/* the bytes the UART has brought (a FIFO's worth): as tl_device_rx_byte on each, cheaper */
void tl_device_rx_bytes(tl_device *d, const uint8_t *bytes, size_t n, uint32_t now_us);
void tl_device_set_encoder(tl_device *d, int joint, uint8_t ab);
void tl_device_set_estop(tl_device *d, bool pressed);
/* watchdog, e-stop, and STATE when due; call at least at the stream rate */
void tl_device_tick(tl_device *d, uint32_t now_us);
/* copies up to cap queued bytes out; returns how many */
uint16_t tl_device_take_tx(tl_device *d, uint8_t *out, uint16_t cap);
tl_bridge tl_device_bridge(const tl_device *d, int joint);
int32_t tl_device_count(const tl_device *d, int joint);
uint16_t tl_device_status(const tl_device *d);
int16_t tl_device_pwm(const tl_device *d, int joint);
uint32_t tl_device_frames_ok(const tl_device *d);
uint8_t tl_device_location(const tl_device *d);
/* the reference at now_us between the points a (in force) and b (next, later): the quintic
 * with a's and b's position, velocity and acceleration at its ends (joint_trajectory_
 * controller's segment); a itself at or before a's time */
void tl_ref_between(const tl_ref *a, const tl_ref *b, uint32_t now_us, tl_ref *out);
/* reference points queued ahead now (device loop) */
uint16_t tl_device_refs_queued(const tl_device *d);
size_t tl_device_size(void);

#endif

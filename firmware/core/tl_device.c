/* tl_device.h: the state machine. Boots disarmed and silent; HELLO with the right version
 * and schema starts the STATE stream; ENABLE arms unless a fault is latched; a CMD older
 * than watchdog_ms while armed zeroes the PWM and latches TL_STATUS_WATCHDOG; the e-stop
 * input zeroes it at once and latches TL_STATUS_ESTOP. CLEAR_FAULT clears the latches
 * (the e-stop only once its input is released); the outputs stay off until ENABLE. */
#include "tl_device.h"

#include <string.h>

/* transition table: index (last_ab << 2) | ab -> step (+1, -1, 0; 2 = invalid) */
static const int8_t QUAD_STEP[16] = {0, 1, -1, 2, -1, 0, 2, 1, 1, 2, 0, -1, 2, -1, 1, 0};

void tl_quadrature_init(tl_quadrature *q, uint8_t ab)
{
    q->last_ab = ab & 3u;
    q->count = 0;
    q->invalid = 0;
}

void tl_quadrature_update(tl_quadrature *q, uint8_t ab)
{
    ab &= 3u;
    int8_t step = QUAD_STEP[(q->last_ab << 2) | ab];
    if (step == 2)
        q->invalid++;
    else
        q->count += (uint32_t)(int32_t)step;   /* modulo 2^32: no signed overflow */
    q->last_ab = ab;
}

tl_bridge tl_pwm_to_bridge(int16_t pwm)
{
    tl_bridge b = {0, 0, 0};
    if (pwm > TL_PWM_MAX)
        pwm = TL_PWM_MAX;
    if (pwm < -TL_PWM_MAX)
        pwm = -TL_PWM_MAX;
    if (pwm > 0) {
        b.duty = (uint8_t)pwm; b.in1 = 1; b.in2 = 0;
    } else if (pwm < 0) {
        b.duty = (uint8_t)(-pwm); b.in1 = 0; b.in2 = 1;
    }
    return b;
}

void tl_device_default_config(tl_device_config *config)
{
    memset(config, 0, sizeof *config);
    config->stream_rate_hz = 1000;
    config->watchdog_ms = 50;
    config->protocol_version = TL_PROTOCOL_VERSION;
    strncpy(config->firmware_id, "twolink-fw-1.0", TL_FIRMWARE_ID_SIZE);
}

void tl_device_init(tl_device *d, const tl_device_config *config, uint32_t boot_id,
                    uint32_t now_us)
{
    memset(d, 0, sizeof *d);
    d->config = *config;
    d->boot_id = boot_id;
    d->status = TL_STATUS_DISARMED;
    d->last_cmd_us = now_us;
    d->next_state_us = now_us;
    tl_quadrature_init(&d->encoder[0], 0);
    tl_quadrature_init(&d->encoder[1], 0);
}

static void queue(tl_device *d, uint8_t type, const uint8_t *payload)
{
    uint8_t frame[TL_MAX_FRAME];
    size_t n = tl_frame_encode(d->config.protocol_version, type, d->tx_sequence++, payload,
                               frame, sizeof frame);
    if (n == 0 || d->tx_len + n > TL_TX_CAPACITY)
        return;                               /* host not reading: drop whole frames */
    for (size_t i = 0; i < n; ++i)
        d->tx[(d->tx_head + d->tx_len + i) % TL_TX_CAPACITY] = frame[i];
    d->tx_len = (uint16_t)(d->tx_len + n);
}

static void disarm(tl_device *d)
{
    d->armed = false;
    d->pwm[0] = d->pwm[1] = 0;
    d->status |= TL_STATUS_DISARMED;
}

static int16_t clamp_pwm(int16_t v)
{
    return v > TL_PWM_MAX ? TL_PWM_MAX : (v < -TL_PWM_MAX ? -TL_PWM_MAX : v);
}

static void handle(tl_device *d, const tl_header *h, const uint8_t *payload, uint32_t now_us)
{
    if (h->type == TL_MSG_HELLO) {
        tl_hello hello;
        tl_unpack_hello(payload, &hello);
        tl_hello_ack ack;
        ack.schema_hash = tl_schema_hash();
        ack.boot_id = d->boot_id;
        ack.stream_rate_hz = d->config.stream_rate_hz;
        ack.watchdog_ms = d->config.watchdog_ms;
        memcpy(ack.firmware_id, d->config.firmware_id, TL_FIRMWARE_ID_SIZE);
        uint8_t out[TL_HELLO_ACK_SIZE];
        tl_pack_hello_ack(&ack, out);
        /* always answer, with our own version and hash, so the host can name both */
        queue(d, TL_MSG_HELLO_ACK, out);
        d->streaming = h->version == d->config.protocol_version &&
                       hello.schema_hash == ack.schema_hash;
        d->next_state_us = now_us;
        return;
    }
    if (h->version != d->config.protocol_version || !d->streaming) {
        d->rx_errors++;                       /* no handshake: nothing else is obeyed */
        return;
    }
    switch (h->type) {
    case TL_MSG_CMD: {
        tl_cmd cmd;
        tl_unpack_cmd(payload, &cmd);
        d->last_cmd_sequence = h->sequence;
        d->last_cmd_us = now_us;
        if (d->armed) {
            d->pwm[0] = (cmd.enable & TL_ENABLE_JOINT1) ? clamp_pwm(cmd.pwm[0]) : 0;
            d->pwm[1] = (cmd.enable & TL_ENABLE_JOINT2) ? clamp_pwm(cmd.pwm[1]) : 0;
        }
        break;
    }
    case TL_MSG_ENABLE:
        if (!(d->status & (TL_STATUS_WATCHDOG | TL_STATUS_ESTOP)) && !d->estop_input) {
            d->armed = true;
            d->status &= (uint16_t)~TL_STATUS_DISARMED;
            d->last_cmd_us = now_us;          /* the watchdog counts from here */
        }
        break;
    case TL_MSG_DISABLE:
        disarm(d);
        break;
    case TL_MSG_CLEAR_FAULT:
        d->status &= (uint16_t)~TL_STATUS_WATCHDOG;
        if (!d->estop_input)
            d->status &= (uint16_t)~TL_STATUS_ESTOP;
        break;
    default:
        d->rx_errors++;                       /* a device-to-host type sent to us */
        break;
    }
}

void tl_device_rx_byte(tl_device *d, uint8_t byte, uint32_t now_us)
{
    if (byte != 0) {
        if (d->rx_len < sizeof d->rx)
            d->rx[d->rx_len++] = byte;
        else
            d->rx_overflow = true;
        return;
    }
    if (d->rx_overflow) {
        d->rx_errors++;
    } else if (d->rx_len > 0) {
        tl_header h;
        uint8_t payload[TL_MAX_PAYLOAD];
        if (tl_frame_decode(d->rx, d->rx_len, &h, payload) == 0) {
            d->frames_ok++;
            handle(d, &h, payload, now_us);
        } else {
            d->rx_errors++;
        }
    }
    d->rx_len = 0;
    d->rx_overflow = false;
}

void tl_device_set_encoder(tl_device *d, int joint, uint8_t ab)
{
    if (joint == 0 || joint == 1)
        tl_quadrature_update(&d->encoder[joint], ab);
}

void tl_device_set_estop(tl_device *d, bool pressed)
{
    d->estop_input = pressed;
    if (pressed) {
        d->status |= TL_STATUS_ESTOP;
        disarm(d);
    }
}

void tl_device_tick(tl_device *d, uint32_t now_us)
{
    if (d->estop_input) {
        d->status |= TL_STATUS_ESTOP;
        disarm(d);
    }
    /* unsigned difference: correct across the 32-bit microsecond wrap */
    if (d->armed && (uint32_t)(now_us - d->last_cmd_us) >= 1000u * d->config.watchdog_ms) {
        d->status |= TL_STATUS_WATCHDOG;
        disarm(d);
    }
    if (!d->streaming || d->config.stream_rate_hz == 0)
        return;
    if ((int32_t)(now_us - d->next_state_us) < 0)
        return;
    uint32_t period = 1000000u / d->config.stream_rate_hz;
    d->next_state_us += period;
    if ((int32_t)(now_us - d->next_state_us) >= 0)
        d->next_state_us = now_us + period;   /* late: skip, never burst */
    tl_state s;
    s.mcu_time_us = now_us;
    s.last_cmd_sequence = d->last_cmd_sequence;
    s.counts[0] = (int32_t)d->encoder[0].count;
    s.counts[1] = (int32_t)d->encoder[1].count;
    s.pwm[0] = d->pwm[0];
    s.pwm[1] = d->pwm[1];
    s.status = d->status;
    s.rx_errors = d->rx_errors;
    uint8_t out[TL_STATE_SIZE];
    tl_pack_state(&s, out);
    queue(d, TL_MSG_STATE, out);
}

uint16_t tl_device_take_tx(tl_device *d, uint8_t *out, uint16_t cap)
{
    uint16_t n = d->tx_len < cap ? d->tx_len : cap;
    for (uint16_t i = 0; i < n; ++i)
        out[i] = d->tx[(d->tx_head + i) % TL_TX_CAPACITY];
    d->tx_head = (uint16_t)((d->tx_head + n) % TL_TX_CAPACITY);
    d->tx_len = (uint16_t)(d->tx_len - n);
    return n;
}

tl_bridge tl_device_bridge(const tl_device *d, int joint)
{
    return tl_pwm_to_bridge(d->pwm[joint ? 1 : 0]);
}

int32_t tl_device_count(const tl_device *d, int joint)
{
    return (int32_t)d->encoder[joint ? 1 : 0].count;
}

uint16_t tl_device_status(const tl_device *d) { return d->status; }

int16_t tl_device_pwm(const tl_device *d, int joint) { return d->pwm[joint ? 1 : 0]; }

uint32_t tl_device_frames_ok(const tl_device *d) { return d->frames_ok; }

size_t tl_device_size(void) { return sizeof(tl_device); }

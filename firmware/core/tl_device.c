/* tl_device.h: the state machine. Boots disarmed and silent; HELLO with the right version
 * and schema starts the STATE stream; ENABLE arms unless a fault is latched; a CMD older
 * than watchdog_ms while armed zeroes the PWM and latches TL_STATUS_WATCHDOG; the e-stop
 * input zeroes it at once and latches TL_STATUS_ESTOP. CLEAR_FAULT clears the latches
 * (the e-stop only once its input is released); the outputs stay off until ENABLE.
 *
 * The device loop: CONFIG sets the law's rows (each acknowledged; taken at once, the
 * integrals kept, as a gain change on the host); LOCATION device (once every section is
 * set) disarms, clears the queue and makes the device close the loop. At every STATE
 * tick it then measures (counts + home counts, the windowed velocity of
 * twolink_core.model.encoder), takes the newest REF point due and, with the next one
 * queued, the quintic through both (tl_ref_between: points sparser than the tick are
 * followed smoothly, so a host can stream them seconds ahead), runs tl_controller_update
 * and, armed, drives its duty; TERMS reports the command and its parts. With no point due
 * (the host stalled past its lead) it holds the last point's position at zero velocity
 * (TL_STATUS_UNDERRUN) until points come again; no host frame at all for the LOCATION's
 * watchdog time trips the watchdog as in host mode. */
#include "tl_device.h"

#include <math.h>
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

/* CONFIG section bits */
#define SECTION_BIT_CONTROL 0x01u
#define SECTION_BIT_MODEL 0x02u
#define SECTION_BIT_GAINS(j) (0x04u << (j))
#define SECTION_BIT_CURVE(j) (0x10u << (j))
#define SECTION_BIT_ENCODER 0x40u
#define SECTION_BITS_ALL 0x7Fu

void tl_device_init(tl_device *d, const tl_device_config *config, uint32_t boot_id,
                    uint32_t now_us)
{
    memset(d, 0, sizeof *d);
    d->location = TL_LOCATION_HOST;
    d->config = *config;
    d->boot_id = boot_id;
    d->status = TL_STATUS_DISARMED;
    d->last_cmd_us = now_us;
    d->next_state_us = now_us;
    tl_quadrature_init(&d->encoder[0], 0);
    tl_quadrature_init(&d->encoder[1], 0);
}

/* frames are stuffed straight into the TX buffer; it is kept contiguous (moved to the
 * front when a frame would not fit behind what is queued) so the UART reads it in one
 * piece */
static void queue(tl_device *d, uint8_t type, const uint8_t *payload)
{
    size_t need = TL_COBS_MAX(TL_HEADER_SIZE + (size_t)tl_payload_size(type) + TL_CRC_SIZE) + 1u;
    if (d->tx_len + need > TL_TX_CAPACITY) {
        d->tx_sequence++;
        return;                               /* host not reading: drop whole frames */
    }
    if (d->tx_head + d->tx_len + need > TL_TX_CAPACITY) {
        memmove(d->tx, d->tx + d->tx_head, d->tx_len);
        d->tx_head = 0;
    }
    size_t n = tl_frame_encode(d->config.protocol_version, type, d->tx_sequence++, payload,
                               d->tx + d->tx_head + d->tx_len, need);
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

static void answer_config(tl_device *d, uint8_t section, uint8_t joint, uint8_t result)
{
    tl_config_ack ack = {section, joint, result};
    uint8_t out[TL_CONFIG_ACK_SIZE];
    tl_pack_config_ack(&ack, out);
    queue(d, TL_MSG_CONFIG_ACK, out);
}

static bool all_finite(const double *v, unsigned n)
{
    for (unsigned k = 0; k < n; ++k)
        if (!tl_isfinite(v[k]))
            return false;
    return true;
}

static void reset_history(tl_device_loop *l)
{
    l->history_head = 0;
    l->history_len = 0;
}

/* one CONFIG: a row of the law, or the encoder's scale and window */
static uint8_t apply_config(tl_device *d, const tl_config *c)
{
    tl_device_loop *l = &d->loop;
    tl_control_config law = l->law;
    unsigned n;
    uint8_t bit;
    double *row;
    if (c->joint > 1)
        return TL_CONFIG_UNKNOWN;
    switch (c->section) {
    case TL_SECTION_CONTROL: n = TL_CONTROL_FIELDS; row = law.ctrl; bit = SECTION_BIT_CONTROL;
        break;
    case TL_SECTION_MODEL: n = TL_PLANT_FIELDS; row = law.model; bit = SECTION_BIT_MODEL;
        break;
    case TL_SECTION_GAINS: n = TL_GAIN_FIELDS; row = law.gains[c->joint];
        bit = SECTION_BIT_GAINS(c->joint);
        break;
    case TL_SECTION_CURVE: n = TL_STRIBECK_FIELDS; row = law.comp[c->joint];
        bit = SECTION_BIT_CURVE(c->joint);
        break;
    case TL_SECTION_ENCODER: {
        const double *v = c->values;
        if (!all_finite(v, 5) || !(v[0] > 0.0) || !(v[3] >= 1.0) ||
            v[3] > TL_VELOCITY_WINDOW_MAX || !(v[4] > 0.0) ||
            fabs(v[1]) > 2147483647.0 || fabs(v[2]) > 2147483647.0)
            return TL_CONFIG_INVALID;
        l->rad_per_count = v[0];
        l->home_counts[0] = (int32_t)v[1];
        l->home_counts[1] = (int32_t)v[2];
        l->window = (uint16_t)v[3];
        l->period_s = v[4];
        reset_history(l);
        l->sections |= SECTION_BIT_ENCODER;
        return TL_CONFIG_OK;
    }
    default:
        return TL_CONFIG_UNKNOWN;
    }
    /* every value finite but a gains row's tracking time (inf: no back-calculation) */
    for (unsigned k = 0; k < n; ++k)
        if (!tl_isfinite(c->values[k]) &&
            !(c->section == TL_SECTION_GAINS && k == TL_G_TRACKING_TIME && c->values[k] > 0))
            return TL_CONFIG_INVALID;
    memcpy(row, c->values, n * sizeof(double));
    l->law = law;
    l->sections |= bit;
    tl_controller_set_config(&l->controller, &law);
    return TL_CONFIG_OK;
}

static uint8_t set_location(tl_device *d, const tl_location *loc, uint32_t now_us)
{
    tl_device_loop *l = &d->loop;
    if (loc->location == TL_LOCATION_HOST) {
        if (d->location != TL_LOCATION_HOST)
            disarm(d);                        /* a change of who drives: ENABLE again */
        d->location = TL_LOCATION_HOST;
        d->status &= (uint16_t)~(TL_STATUS_DEVICE | TL_STATUS_UNDERRUN);
        return TL_CONFIG_OK;
    }
    if (loc->location != TL_LOCATION_DEVICE)
        return TL_CONFIG_UNKNOWN;
    if ((l->sections & SECTION_BITS_ALL) != SECTION_BITS_ALL)
        return TL_CONFIG_INCOMPLETE;
    if (loc->watchdog_ms == 0)
        return TL_CONFIG_INVALID;
    disarm(d);
    d->location = TL_LOCATION_DEVICE;
    d->status |= TL_STATUS_DEVICE;
    l->watchdog_ms = loc->watchdog_ms;
    l->last_frame_us = now_us;
    l->ref_len = 0;
    l->has_current = false;
    l->segment_ready = false;
    reset_history(l);
    tl_controller_init(&l->controller, &l->law);
    return TL_CONFIG_OK;
}

static void queue_ref(tl_device *d, const tl_ref *ref)
{
    tl_device_loop *l = &d->loop;
    bool finite = all_finite(ref->q, 2) && all_finite(ref->qd, 2) && all_finite(ref->qdd, 2);
    const tl_ref *last = l->ref_len ? &l->refs[(l->ref_head + l->ref_len - 1) % TL_REF_CAPACITY]
                                    : (l->has_current ? &l->current : NULL);
    if (d->location != TL_LOCATION_DEVICE || !finite || l->ref_len >= TL_REF_CAPACITY ||
        (last != NULL && (int32_t)(ref->t_us - last->t_us) <= 0)) {
        l->refs_dropped++;
        return;
    }
    l->refs[(l->ref_head + l->ref_len) % TL_REF_CAPACITY] = *ref;
    if (l->ref_len++ == 0)
        l->segment_ready = false;          /* a new next point: a new segment */
}

/* the quintic of twolink_core.control.point_trajectory.segment_at from a to b, per joint
 * in powers of the time since a [s]: c[j][0..5] the position's coefficients, c[j][6..10]
 * the velocity's, c[j][11..14] the acceleration's. One division, once per segment (the
 * Cortex-M3 has no FPU: a soft double division costs as much as a dozen products). */
static void quintic_coefficients(const tl_ref *a, const tl_ref *b,
                                 double c[2][TL_SEGMENT_COEFFICIENTS])
{
    double s = (double)(int32_t)(b->t_us - a->t_us) * 1e-6;
    double inv = 1.0 / s;
    double inv2 = inv * inv, inv3 = inv2 * inv, s2 = s * s;
    for (int j = 0; j < 2; ++j) {
        double v0 = a->qd[j], a0 = a->qdd[j];
        double h = b->q[j] - a->q[j], v1 = b->qd[j], a1 = b->qdd[j];
        double *k = c[j];
        k[0] = a->q[j];
        k[1] = v0;
        k[2] = 0.5 * a0;
        k[3] = 0.5 * (20.0 * h - (8.0 * v1 + 12.0 * v0) * s - (3.0 * a0 - a1) * s2) * inv3;
        k[4] = 0.5 * (-30.0 * h + (14.0 * v1 + 16.0 * v0) * s + (3.0 * a0 - 2.0 * a1) * s2) *
               inv3 * inv;
        k[5] = 0.5 * (12.0 * h - 6.0 * (v1 + v0) * s - (a0 - a1) * s2) * inv3 * inv2;
        for (int n = 1; n <= 5; ++n)             /* velocity: n k[n] t^(n-1) */
            k[5 + n] = (double)n * k[n];
        for (int n = 2; n <= 5; ++n)             /* acceleration: n (n-1) k[n] t^(n-2) */
            k[9 + n] = (double)(n * (n - 1)) * k[n];
    }
}

/* position, velocity, acceleration of the quintic c at t [s] (Horner) */
static void quintic_at(double c[2][TL_SEGMENT_COEFFICIENTS], double t, tl_ref *out)
{
    for (int j = 0; j < 2; ++j) {
        const double *k = c[j];
        out->q[j] = k[0] + t * (k[1] + t * (k[2] + t * (k[3] + t * (k[4] + t * k[5]))));
        out->qd[j] = k[6] + t * (k[7] + t * (k[8] + t * (k[9] + t * k[10])));
        out->qdd[j] = k[11] + t * (k[12] + t * (k[13] + t * k[14]));
    }
}

void tl_ref_between(const tl_ref *a, const tl_ref *b, uint32_t now_us, tl_ref *out)
{
    double t = (double)(int32_t)(now_us - a->t_us) * 1e-6;
    *out = *a;
    out->t_us = now_us;
    if (!((int32_t)(b->t_us - a->t_us) > 0) || !(t > 0.0))
        return;
    double c[2][TL_SEGMENT_COEFFICIENTS];
    quintic_coefficients(a, b, c);
    quintic_at(c, t, out);
}

/* one control tick of the device loop at now_us: measure, reference, law, duty; its
 * TERMS in t */
static void control_tick(tl_device *d, uint32_t now_us, tl_terms *t)
{
    tl_device_loop *l = &d->loop;
    int32_t counts[2];
    double q[2], qd[2];
    for (int j = 0; j < 2; ++j)
        counts[j] = (int32_t)((uint32_t)d->encoder[j].count + (uint32_t)l->home_counts[j]);
    /* twolink_core.model.encoder.Encoder.measure_counts on a regular tick: the oldest sample
     * kept is window samples back (fewer while the window fills) */
    uint16_t slot = (uint16_t)((l->history_head + l->history_len) % (TL_VELOCITY_WINDOW_MAX + 1));
    l->history[slot][0] = counts[0];
    l->history[slot][1] = counts[1];
    if (l->history_len < l->window + 1u)
        l->history_len++;
    else
        l->history_head = (uint16_t)((l->history_head + 1) % (TL_VELOCITY_WINDOW_MAX + 1));
    const int32_t *oldest = l->history[l->history_head];
    double span = (double)(l->history_len - 1) * l->period_s;
    for (int j = 0; j < 2; ++j) {
        q[j] = (double)counts[j] * l->rad_per_count;
        qd[j] = span > 0.0 ? (double)(counts[j] - oldest[j]) * l->rad_per_count / span : 0.0;
    }
    /* the newest point due */
    while (l->ref_len > 0 && (int32_t)(now_us - l->refs[l->ref_head].t_us) >= 0) {
        l->current = l->refs[l->ref_head];
        l->ref_head = (uint16_t)((l->ref_head + 1) % TL_REF_CAPACITY);
        l->ref_len--;
        l->has_current = true;
        l->segment_ready = false;
    }
    memset(t, 0, sizeof *t);
    t->mcu_time_us = now_us;
    uint32_t period_us = 1000000u / d->config.stream_rate_hz;
    if (!l->has_current) {
        t->flags = TL_TERMS_NO_REFERENCE;
        d->status |= TL_STATUS_UNDERRUN;
        if (d->armed)
            d->pwm[0] = d->pwm[1] = 0;
    } else {
        tl_ref ref = l->current;
        t->ref_time_us = ref.t_us;
        if (l->ref_len > 0) {      /* on the way to the next point: the quintic to it */
            /* as tl_ref_between, its coefficients once per segment */
            double t = (double)(int32_t)(now_us - ref.t_us) * 1e-6;
            if (t > 0.0) {
                if (!l->segment_ready) {
                    quintic_coefficients(&l->current, &l->refs[l->ref_head], l->segment);
                    l->segment_ready = true;
                }
                quintic_at(l->segment, t, &ref);
            }
            d->status &= (uint16_t)~TL_STATUS_UNDERRUN;
        } else if ((int32_t)(now_us - ref.t_us) >= (int32_t)period_us) {
            /* the next point is overdue: hold the last position, at rest */
            ref.qd[0] = ref.qd[1] = ref.qdd[0] = ref.qdd[1] = 0.0;
            t->flags = TL_TERMS_UNDERRUN;
            d->status |= TL_STATUS_UNDERRUN;
        } else {
            d->status &= (uint16_t)~TL_STATUS_UNDERRUN;
        }
        if (d->armed) {
            const tl_control_output *o = tl_controller_update(&l->controller, ref.q, ref.qd,
                                                              ref.qdd, q, qd, l->period_s);
            for (int j = 0; j < 2; ++j) {
                d->pwm[j] = (int16_t)tl_pwm_duty(o->pwm_counts[j], TL_PWM_MAX);
                t->volts[j] = o->volts[j];
                t->p[j] = o->p[j];
                t->i[j] = o->i[j];
                t->d[j] = o->d[j];
                t->friction[j] = o->friction[j];
                t->feedforward[j] = o->feedforward[j];
                t->error[j] = o->error[j];
            }
        }
    }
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
    d->loop.last_frame_us = now_us;           /* the device loop's watchdog counts frames */
    switch (h->type) {
    case TL_MSG_CONFIG: {
        tl_config cfg;
        tl_unpack_config(payload, &cfg);
        answer_config(d, cfg.section, cfg.joint, apply_config(d, &cfg));
        break;
    }
    case TL_MSG_LOCATION: {
        tl_location loc;
        tl_unpack_location(payload, &loc);
        answer_config(d, TL_SECTION_LOCATION, loc.location, set_location(d, &loc, now_us));
        break;
    }
    case TL_MSG_REF: {
        tl_ref ref;
        tl_unpack_ref(payload, &ref);
        queue_ref(d, &ref);
        break;
    }
    case TL_MSG_CMD: {
        tl_cmd cmd;
        tl_unpack_cmd(payload, &cmd);
        d->last_cmd_sequence = h->sequence;
        d->last_cmd_us = now_us;
        if (d->armed && d->location == TL_LOCATION_HOST) {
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
            tl_controller_reset(&d->loop.controller);   /* a clean start: bumpless */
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

/* the delimiter: check and obey the frame. Not inlined into tl_device_rx_byte, so the
 * path of every other byte stays a leaf without handle()'s stack frame */
#if defined(__GNUC__)
__attribute__((noinline))
#endif
static void frame_received(tl_device *d, uint32_t now_us)
{
    tl_header h;
    if (tl_frame_check(d->rx_raw, tl_cobs_reader_end(&d->rx), &h) == 0) {
        d->frames_ok++;
        handle(d, &h, d->rx_raw + TL_HEADER_SIZE, now_us);
    } else {
        d->rx_errors++;
    }
}

/* the receiver's state is copied into locals for the run of bytes, so each byte costs a
 * few register operations (a byte at a time through the struct was about 22
 * instructions on the Cortex-M3) */
void tl_device_rx_bytes(tl_device *d, const uint8_t *bytes, size_t n, uint32_t now_us)
{
    tl_cobs_reader r = d->rx;
    bool started = d->rx_started;
    for (size_t i = 0; i < n; ++i) {
        uint8_t byte = bytes[i];
        if (byte != 0) {
            if (!started) {
                tl_cobs_reader_begin(&r, d->rx_raw, sizeof d->rx_raw);
                started = true;
            }
            tl_cobs_take(&r, byte);
        } else if (started) {                 /* else: delimiters between frames */
            started = false;
            d->rx = r;
            frame_received(d, now_us);
        }
    }
    d->rx = r;
    d->rx_started = started;
}

void tl_device_rx_byte(tl_device *d, uint8_t byte, uint32_t now_us)
{
    tl_device_rx_bytes(d, &byte, 1u, now_us);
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
    bool device_loop = d->location == TL_LOCATION_DEVICE;
    uint32_t since = device_loop ? (uint32_t)(now_us - d->loop.last_frame_us)
                                 : (uint32_t)(now_us - d->last_cmd_us);
    uint32_t limit = 1000u * (device_loop ? d->loop.watchdog_ms : d->config.watchdog_ms);
    if (d->armed && since >= limit) {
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
    tl_terms terms;
    if (device_loop)
        control_tick(d, now_us, &terms);     /* its duty is in this STATE, TERMS after */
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
    if (device_loop) {
        uint8_t packed[TL_TERMS_SIZE];
        tl_pack_terms(&terms, packed);
        queue(d, TL_MSG_TERMS, packed);
    }
}

uint16_t tl_device_take_tx(tl_device *d, uint8_t *out, uint16_t cap)
{
    uint16_t n = d->tx_len < cap ? d->tx_len : cap;
    memcpy(out, d->tx + d->tx_head, n);
    d->tx_len = (uint16_t)(d->tx_len - n);
    d->tx_head = d->tx_len ? (uint16_t)(d->tx_head + n) : 0u;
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

uint8_t tl_device_location(const tl_device *d) { return d->location; }

uint16_t tl_device_refs_queued(const tl_device *d) { return d->loop.ref_len; }

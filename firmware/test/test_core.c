/* Host unit tests of the firmware core (make -C firmware test; run by the test command). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "tl_device.h"
#include "tl_protocol.h"

static int failures;
#define CHECK(cond)                                                                  \
    do {                                                                             \
        if (!(cond)) {                                                               \
            fprintf(stderr, "%s:%d: CHECK(%s) failed\n", __FILE__, __LINE__, #cond); \
            failures++;                                                              \
        }                                                                            \
    } while (0)

static void test_crc_check_value(void)
{
    CHECK(tl_crc16((const uint8_t *)"123456789", 9) == 0x29B1u);   /* CCITT-FALSE check */
}

static void test_cobs_round_trip(void)
{
    uint8_t in[600], enc[620], dec[600];
    for (size_t len = 0; len < sizeof in; len += 37) {
        for (int pattern = 0; pattern < 3; ++pattern) {
            for (size_t i = 0; i < len; ++i)
                in[i] = pattern == 0 ? 0 : (pattern == 1 ? (uint8_t)(i + 1) : (uint8_t)(i * 7));
            size_t n = tl_cobs_encode(in, len, enc, sizeof enc);
            CHECK(n > 0);
            CHECK(memchr(enc, 0, n) == NULL);
            CHECK(tl_cobs_decode(enc, n, dec, sizeof dec) == len);
            CHECK(memcmp(in, dec, len) == 0);
        }
    }
}

static size_t frame_state(uint8_t *out, size_t cap)
{
    tl_state s = {123456u, 7u, {-1, 100000}, {-255, 255}, TL_STATUS_DISARMED, 3u};
    uint8_t p[TL_STATE_SIZE];
    tl_pack_state(&s, p);
    return tl_frame_encode(TL_PROTOCOL_VERSION, TL_MSG_STATE, 42u, p, out, cap);
}

static void test_frame_round_trip_and_every_bit_flip_rejected(void)
{
    uint8_t frame[TL_MAX_FRAME], payload[TL_MAX_PAYLOAD];
    tl_header h;
    size_t n = frame_state(frame, sizeof frame);
    CHECK(n > 0 && frame[n - 1] == 0);
    CHECK(tl_frame_decode(frame, n - 1, &h, payload) == 0);
    CHECK(h.type == TL_MSG_STATE && h.sequence == 42u && h.version == TL_PROTOCOL_VERSION);
    tl_state s;
    tl_unpack_state(payload, &s);
    CHECK(s.counts[0] == -1 && s.counts[1] == 100000 && s.pwm[0] == -255 && s.rx_errors == 3);
    for (size_t byte = 0; byte + 1 < n; ++byte)
        for (int bit = 0; bit < 8; ++bit) {
            uint8_t bad[TL_MAX_FRAME];
            memcpy(bad, frame, n);
            bad[byte] ^= (uint8_t)(1u << bit);
            CHECK(tl_frame_decode(bad, n - 1, &h, payload) != 0);
        }
}

static void test_quadrature_counts_both_ways_and_wraps(void)
{
    static const uint8_t GRAY[4] = {0, 1, 3, 2};
    tl_quadrature q;
    tl_quadrature_init(&q, 0);
    for (int i = 1; i <= 400; ++i)
        tl_quadrature_update(&q, GRAY[i % 4]);
    CHECK((int32_t)q.count == 400);
    for (int i = 399; i >= -10; --i)
        tl_quadrature_update(&q, GRAY[((i % 4) + 4) % 4]);
    CHECK((int32_t)q.count == -10);
    tl_quadrature_update(&q, (uint8_t)(q.last_ab ^ 3u));        /* both pins at once */
    CHECK(q.invalid == 1 && (int32_t)q.count == -10);
    tl_quadrature_init(&q, 0);
    q.count = 0x7FFFFFFFu;                                       /* int32 max, then +1 */
    tl_quadrature_update(&q, 1);
    CHECK((int32_t)q.count == INT32_MIN);       /* wraps; the host unwraps differences */
    tl_quadrature_update(&q, 0);
    CHECK((int32_t)q.count == INT32_MAX);
}

static void test_bridge_mapping(void)
{
    tl_bridge b = tl_pwm_to_bridge(-300);
    CHECK(b.duty == 255 && b.in1 == 0 && b.in2 == 1);
    b = tl_pwm_to_bridge(17);
    CHECK(b.duty == 17 && b.in1 == 1 && b.in2 == 0);
    b = tl_pwm_to_bridge(0);
    CHECK(b.duty == 0 && b.in1 == 0 && b.in2 == 0);
}

static void send(tl_device *d, uint8_t version, uint8_t type, const uint8_t *payload,
                 uint32_t now)
{
    uint8_t frame[TL_MAX_FRAME];
    size_t n = tl_frame_encode(version, type, 9u, payload, frame, sizeof frame);
    for (size_t i = 0; i < n; ++i)
        tl_device_rx_byte(d, frame[i], now);
}

static void hello(tl_device *d, uint8_t version, uint32_t hash, uint32_t now)
{
    tl_hello m = {hash};
    uint8_t p[TL_HELLO_SIZE];
    tl_pack_hello(&m, p);
    send(d, version, TL_MSG_HELLO, p, now);
}

static void cmd(tl_device *d, int16_t a, int16_t b, uint32_t now)
{
    tl_cmd c = {now, {a, b}, TL_ENABLE_JOINT1 | TL_ENABLE_JOINT2};
    uint8_t p[TL_CMD_SIZE];
    tl_pack_cmd(&c, p);
    send(d, TL_PROTOCOL_VERSION, TL_MSG_CMD, p, now);
}

static void test_device_silent_until_hello_then_streams(void)
{
    tl_device d;
    tl_device_config cfg;
    uint8_t out[TL_TX_CAPACITY];
    tl_device_default_config(&cfg);
    tl_device_init(&d, &cfg, 0xB007u, 0);
    for (uint32_t t = 0; t < 5000; t += 1000)
        tl_device_tick(&d, t);
    CHECK(tl_device_take_tx(&d, out, sizeof out) == 0);
    hello(&d, 1, tl_schema_hash(), 5000);                   /* a version-1 host: ACK only */
    tl_device_tick(&d, 5000);
    CHECK(tl_device_take_tx(&d, out, sizeof out) > 0 && !d.streaming);
    hello(&d, TL_PROTOCOL_VERSION, tl_schema_hash() ^ 1u, 6000);   /* wrong schema */
    CHECK(!d.streaming);
    hello(&d, TL_PROTOCOL_VERSION, tl_schema_hash(), 7000);
    CHECK(d.streaming);
    tl_device_take_tx(&d, out, sizeof out);
    for (uint32_t t = 7000; t < 17000; t += 1000)
        tl_device_tick(&d, t);
    CHECK(tl_device_take_tx(&d, out, sizeof out) > 0);
}

static void test_watchdog_latches_until_clear_fault_and_enable(void)
{
    tl_device d;
    tl_device_config cfg;
    tl_device_default_config(&cfg);
    tl_device_init(&d, &cfg, 1u, 0);
    hello(&d, TL_PROTOCOL_VERSION, tl_schema_hash(), 0);
    cmd(&d, 100, 100, 0);
    CHECK(d.pwm[0] == 0);                                   /* boots disarmed */
    send(&d, TL_PROTOCOL_VERSION, TL_MSG_ENABLE, NULL, 0);
    cmd(&d, 100, -100, 1000);
    CHECK(d.pwm[0] == 100 && d.pwm[1] == -100);
    tl_device_tick(&d, 50000);                              /* 49 ms: still armed */
    CHECK(d.armed);
    tl_device_tick(&d, 51000);                              /* 50 ms without CMD */
    CHECK(!d.armed && d.pwm[0] == 0 && (d.status & TL_STATUS_WATCHDOG));
    send(&d, TL_PROTOCOL_VERSION, TL_MSG_ENABLE, NULL, 52000);
    CHECK(!d.armed);                                        /* latched */
    send(&d, TL_PROTOCOL_VERSION, TL_MSG_CLEAR_FAULT, NULL, 52000);
    cmd(&d, 100, 100, 52000);
    CHECK(!d.armed && d.pwm[0] == 0);                       /* cleared, still disarmed */
    send(&d, TL_PROTOCOL_VERSION, TL_MSG_ENABLE, NULL, 52000);
    cmd(&d, 100, 100, 52500);
    CHECK(d.armed && d.pwm[0] == 100);
}

static void test_estop_latches(void)
{
    tl_device d;
    tl_device_config cfg;
    tl_device_default_config(&cfg);
    tl_device_init(&d, &cfg, 1u, 0);
    hello(&d, TL_PROTOCOL_VERSION, tl_schema_hash(), 0);
    send(&d, TL_PROTOCOL_VERSION, TL_MSG_ENABLE, NULL, 0);
    cmd(&d, 200, 200, 0);
    tl_device_set_estop(&d, true);
    CHECK(d.pwm[0] == 0 && (d.status & TL_STATUS_ESTOP));
    send(&d, TL_PROTOCOL_VERSION, TL_MSG_CLEAR_FAULT, NULL, 100);
    CHECK(d.status & TL_STATUS_ESTOP);                      /* input still pressed */
    tl_device_set_estop(&d, false);
    send(&d, TL_PROTOCOL_VERSION, TL_MSG_ENABLE, NULL, 100);
    CHECK(!d.armed);                                        /* latched until cleared */
    send(&d, TL_PROTOCOL_VERSION, TL_MSG_CLEAR_FAULT, NULL, 100);
    send(&d, TL_PROTOCOL_VERSION, TL_MSG_ENABLE, NULL, 100);
    CHECK(d.armed);
}

static void test_garbage_resynchronises(void)
{
    tl_device d;
    tl_device_config cfg;
    tl_device_default_config(&cfg);
    tl_device_init(&d, &cfg, 1u, 0);
    for (int i = 0; i < 300; ++i)
        tl_device_rx_byte(&d, (uint8_t)(i % 255 + 1), 0);  /* no delimiter, overflows */
    tl_device_rx_byte(&d, 0, 0);
    CHECK(d.rx_errors == 1);
    hello(&d, TL_PROTOCOL_VERSION, tl_schema_hash(), 0);
    CHECK(d.streaming);
}

/* frames are queued contiguously and the UART takes any number of bytes at a time: read
 * a little faster than STATE comes, every frame arrives whole and in order, as the queue
 * is moved to the front again and again; read slower, whole frames are dropped, never a
 * part of one */
static void test_tx_queue_keeps_whole_frames_in_order(void)
{
    for (int slow = 0; slow < 2; ++slow) {
        tl_device d;
        tl_device_config cfg;
        tl_device_default_config(&cfg);
        tl_device_init(&d, &cfg, 1u, 0);
        hello(&d, TL_PROTOCOL_VERSION, tl_schema_hash(), 0);
        static uint8_t got[200000];
        size_t n_got = 0;
        uint32_t ticks = 0;
        for (uint32_t t = 0; t < 3000000u; t += 1000u, ++ticks) {
            tl_device_tick(&d, t);
            n_got += tl_device_take_tx(&d, got + n_got, slow ? 23u : 37u);
        }
        n_got += tl_device_take_tx(&d, got + n_got, TL_TX_CAPACITY);
        int frames = 0, in_order = 1, bad = 0;
        uint16_t last = 0;
        size_t start = 0;
        for (size_t i = 0; i < n_got; ++i) {
            if (got[i] != 0)
                continue;
            tl_header h;
            uint8_t payload[TL_MAX_PAYLOAD];
            if (tl_frame_decode(got + start, i - start, &h, payload) == 0) {
                if (frames > 0 && (uint16_t)(h.sequence - last) != 1u && !slow)
                    in_order = 0;
                if (frames > 0 && (int16_t)(h.sequence - last) <= 0)
                    in_order = 0;
                last = h.sequence;
                frames++;
            } else {
                bad++;
            }
            start = i + 1;
        }
        CHECK(bad == 0 && in_order && start == n_got);
        CHECK(slow ? frames < (int)ticks : frames == (int)ticks + 1);   /* + the HELLO_ACK */
    }
}

/* a UART hands bytes over in runs of any length: a HELLO cut at every point, between
 * stray delimiters, is obeyed once; the same bytes one at a time too */
static void test_a_frame_cut_anywhere_is_received_once(void)
{
    uint8_t p[TL_HELLO_SIZE], frame[TL_MAX_FRAME + 2];
    tl_hello m = {tl_schema_hash()};
    tl_pack_hello(&m, p);
    frame[0] = 0;
    size_t n = 1 + tl_frame_encode(TL_PROTOCOL_VERSION, TL_MSG_HELLO, 1u, p, frame + 1,
                                   TL_MAX_FRAME);
    frame[n++] = 0;
    for (size_t cut = 0; cut <= n; ++cut) {
        tl_device d;
        tl_device_config cfg;
        tl_device_default_config(&cfg);
        tl_device_init(&d, &cfg, 1u, 0);
        tl_device_rx_bytes(&d, frame, cut, 0);
        tl_device_rx_bytes(&d, frame + cut, n - cut, 0);
        CHECK(d.frames_ok == 1 && d.rx_errors == 0 && d.streaming);
    }
    tl_device d;
    tl_device_config cfg;
    tl_device_default_config(&cfg);
    tl_device_init(&d, &cfg, 1u, 0);
    for (size_t i = 0; i < n; ++i)
        tl_device_rx_byte(&d, frame[i], 0);
    CHECK(d.frames_ok == 1 && d.rx_errors == 0 && d.streaming);
}

/* the CONFIG_ACK results and the last TERMS among the frames the device queued */
static int take_acks(tl_device *d, uint8_t *results, int cap, tl_terms *terms, int *n_terms)
{
    static uint8_t out[TL_TX_CAPACITY];
    uint16_t n = tl_device_take_tx(d, out, sizeof out);
    int acks = 0;
    size_t start = 0;
    *n_terms = 0;
    for (size_t i = 0; i < n; ++i) {
        if (out[i] != 0)
            continue;
        tl_header h;
        uint8_t payload[TL_MAX_PAYLOAD];
        if (tl_frame_decode(out + start, i - start, &h, payload) == 0) {
            if (h.type == TL_MSG_CONFIG_ACK && acks < cap) {
                tl_config_ack a;
                tl_unpack_config_ack(payload, &a);
                results[acks++] = a.result;
            } else if (h.type == TL_MSG_TERMS) {
                tl_unpack_terms(payload, terms);
                ++*n_terms;
            }
        }
        start = i + 1;
    }
    return acks;
}

static void config(tl_device *d, uint8_t section, uint8_t joint, const double *v, int n,
                   uint32_t now)
{
    tl_config c;
    memset(&c, 0, sizeof c);
    c.section = section;
    c.joint = joint;
    memcpy(c.values, v, (size_t)n * sizeof(double));
    uint8_t p[TL_CONFIG_SIZE];
    tl_pack_config(&c, p);
    send(d, TL_PROTOCOL_VERSION, TL_MSG_CONFIG, p, now);
}

static void location(tl_device *d, uint8_t where, uint16_t watchdog_ms, uint32_t now)
{
    tl_location m = {where, watchdog_ms};
    uint8_t p[TL_LOCATION_SIZE];
    tl_pack_location(&m, p);
    send(d, TL_PROTOCOL_VERSION, TL_MSG_LOCATION, p, now);
}

static void ref(tl_device *d, uint32_t t_us, double q1, double qd1, uint32_t now)
{
    tl_ref r = {t_us, {q1, 0.0}, {qd1, 0.0}, {0.0, 0.0}};
    uint8_t p[TL_REF_SIZE];
    tl_pack_ref(&r, p);
    send(d, TL_PROTOCOL_VERSION, TL_MSG_REF, p, now);
}

static void test_device_loop_configured_then_follows_holds_and_trips(void)
{
    tl_device d;
    tl_device_config cfg;
    uint8_t acks[16];
    tl_terms terms;
    int n_terms;
    tl_device_default_config(&cfg);
    tl_device_init(&d, &cfg, 1u, 0);
    hello(&d, TL_PROTOCOL_VERSION, tl_schema_hash(), 0);
    location(&d, TL_LOCATION_DEVICE, 200, 0);               /* nothing configured yet */
    CHECK(take_acks(&d, acks, 16, &terms, &n_terms) == 1 && acks[0] == TL_CONFIG_INCOMPLETE);
    /* a pure P law: 10 V/rad, 12 V over 255 counts */
    const double ctrl[6] = {TL_MODE_PID, TL_SOURCE_MEASURED, 0.1, 0.01, 12.0 / 255.0, 0.0};
    const double model[9] = {1, 1, 1, 1, 1, 1, 1, 1, 0.01};
    const double gains[7] = {10.0, 0.0, 0.0, 12.0, -12.0, TL_ANTIWINDUP_NONE, INFINITY};
    const double curve[8] = {0, 0, 0, 1, 0, 0, 0, 1};
    const double encoder[5] = {0.001, 0.0, 0.0, 10.0, 0.001};
    const double bad[7] = {NAN, 0, 0, 12, -12, 0, 1};
    config(&d, TL_SECTION_CONTROL, 0, ctrl, 6, 0);
    config(&d, TL_SECTION_MODEL, 0, model, 9, 0);
    for (uint8_t j = 0; j < 2; ++j) {
        config(&d, TL_SECTION_GAINS, j, gains, 7, 0);
        config(&d, TL_SECTION_CURVE, j, curve, 8, 0);
    }
    config(&d, TL_SECTION_ENCODER, 0, encoder, 5, 0);
    config(&d, TL_SECTION_GAINS, 0, bad, 7, 0);             /* not finite: refused */
    config(&d, 9, 0, ctrl, 6, 0);                           /* no such section */
    location(&d, TL_LOCATION_DEVICE, 200, 0);
    CHECK(take_acks(&d, acks, 16, &terms, &n_terms) == 10);
    for (int k = 0; k < 7; ++k)
        CHECK(acks[k] == TL_CONFIG_OK);
    CHECK(acks[7] == TL_CONFIG_INVALID && acks[8] == TL_CONFIG_UNKNOWN);
    CHECK(acks[9] == TL_CONFIG_OK && (d.status & TL_STATUS_DEVICE) && !d.armed);
    send(&d, TL_PROTOCOL_VERSION, TL_MSG_ENABLE, NULL, 0);
    cmd(&d, 100, 100, 0);
    CHECK(d.pwm[0] == 0);                                   /* CMD does not drive it */
    ref(&d, 1000, 0.1, 0.0, 500);
    ref(&d, 2000, 0.2, 0.0, 500);
    ref(&d, 1500, 0.3, 0.0, 500);                           /* out of order: dropped */
    CHECK(tl_device_refs_queued(&d) == 2 && d.loop.refs_dropped == 1);
    tl_device_tick(&d, 1000);                               /* 10 * 0.1 V = 21.25 counts */
    take_acks(&d, acks, 16, &terms, &n_terms);
    CHECK(d.pwm[0] == 21 && d.pwm[1] == 0 && n_terms == 1);
    CHECK(terms.ref_time_us == 1000 && terms.flags == 0 && terms.p[0] == 10.0 * 0.1);
    tl_device_tick(&d, 2000);
    CHECK(d.pwm[0] == 43 && !(d.status & TL_STATUS_UNDERRUN));
    tl_device_tick(&d, 3000);                               /* no point due: hold 0.2 */
    take_acks(&d, acks, 16, &terms, &n_terms);
    CHECK(d.pwm[0] == 43 && (d.status & TL_STATUS_UNDERRUN));
    CHECK(terms.flags == TL_TERMS_UNDERRUN && terms.ref_time_us == 2000);
    ref(&d, 4000, 0.2, 0.0, 3500);                          /* points again: resumes */
    tl_device_tick(&d, 4000);
    CHECK(!(d.status & TL_STATUS_UNDERRUN) && d.armed);
    tl_device_tick(&d, 3500 + 199000);                      /* 199 ms after the last frame */
    CHECK(d.armed);
    tl_device_tick(&d, 3500 + 200000);                      /* 200 ms: the watchdog */
    CHECK(!d.armed && d.pwm[0] == 0 && (d.status & TL_STATUS_WATCHDOG));
    location(&d, TL_LOCATION_HOST, 0, 203600);              /* back to host PWM */
    CHECK(!(d.status & TL_STATUS_DEVICE) && tl_device_location(&d) == TL_LOCATION_HOST);
    /* points 10 ms apart: the ticks between follow the quintic from one to the next */
    send(&d, TL_PROTOCOL_VERSION, TL_MSG_CLEAR_FAULT, NULL, 203600);
    location(&d, TL_LOCATION_DEVICE, 200, 203600);
    send(&d, TL_PROTOCOL_VERSION, TL_MSG_ENABLE, NULL, 203600);
    take_acks(&d, acks, 16, &terms, &n_terms);
    ref(&d, 210000, 0.0, 0.0, 203600);
    ref(&d, 220000, 1.0, 0.0, 203600);
    tl_device_tick(&d, 215000);           /* half way: 0.5 rad, 187.5 rad/s; 5 V, 106 */
    take_acks(&d, acks, 16, &terms, &n_terms);
    CHECK(d.armed && d.pwm[0] == 106 && terms.flags == 0 && terms.ref_time_us == 210000);
    CHECK(fabs(terms.p[0] - 5.0) < 1e-12);
    tl_device_tick(&d, 220000);           /* at the point: its own value */
    CHECK(d.pwm[0] == 213 && !(d.status & TL_STATUS_UNDERRUN));
}

static void test_reference_between_points_is_the_quintic_through_both(void)
{
    tl_ref a = {1000000u, {0.5, -1.0}, {2.0, 0.0}, {-3.0, 1.0}};
    tl_ref b = {1020000u, {0.6, -0.9}, {1.0, 0.5}, {4.0, 0.0}};
    tl_ref out;
    tl_ref_between(&a, &b, 1000000u, &out);                  /* at a: a exactly */
    CHECK(out.q[0] == 0.5 && out.qd[0] == 2.0 && out.qdd[0] == -3.0 && out.q[1] == -1.0);
    tl_ref_between(&a, &b, 1020000u, &out);                  /* at b: b within rounding */
    for (int j = 0; j < 2; ++j)
        CHECK(fabs(out.q[j] - b.q[j]) < 1e-12 && fabs(out.qd[j] - b.qd[j]) < 1e-9 &&
              fabs(out.qdd[j] - b.qdd[j]) < 1e-6);
    tl_ref wrap_a = a, wrap_b = b;                           /* across the clock's wrap */
    wrap_a.t_us = 0xFFFFFFFFu - 9999u;
    wrap_b.t_us = 10000u;
    tl_ref wrapped;
    tl_ref_between(&wrap_a, &wrap_b, 0u, &wrapped);
    tl_ref_between(&a, &b, 1010000u, &out);
    CHECK(wrapped.q[0] == out.q[0] && wrapped.qd[1] == out.qd[1]);
}

int main(void)
{
    test_crc_check_value();
    test_cobs_round_trip();
    test_frame_round_trip_and_every_bit_flip_rejected();
    test_quadrature_counts_both_ways_and_wraps();
    test_bridge_mapping();
    test_device_silent_until_hello_then_streams();
    test_watchdog_latches_until_clear_fault_and_enable();
    test_estop_latches();
    test_garbage_resynchronises();
    test_a_frame_cut_anywhere_is_received_once();
    test_tx_queue_keeps_whole_frames_in_order();
    test_device_loop_configured_then_follows_holds_and_trips();
    test_reference_between_points_is_the_quintic_through_both();
    if (failures) {
        fprintf(stderr, "%d check(s) failed\n", failures);
        return 1;
    }
    printf("firmware core: all checks passed\n");
    return 0;
}

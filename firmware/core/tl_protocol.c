/* Framing and layouts of tl_protocol.h. Portable C99, no allocation. */
#include "tl_protocol.h"

#include <string.h>

uint16_t tl_crc16(const uint8_t *data, size_t len)
{
    /* CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no final xor */
    uint16_t crc = 0xFFFFu;
    for (size_t i = 0; i < len; ++i) {
        crc ^= (uint16_t)((uint16_t)data[i] << 8);
        for (int bit = 0; bit < 8; ++bit)
            crc = (crc & 0x8000u) ? (uint16_t)((crc << 1) ^ 0x1021u) : (uint16_t)(crc << 1);
    }
    return crc;
}

uint32_t tl_schema_hash(void)
{
    /* FNV-1a, 32 bit, over TL_SCHEMA */
    const char *s = TL_SCHEMA;
    uint32_t h = 2166136261u;
    while (*s) {
        h ^= (uint8_t)*s++;
        h *= 16777619u;
    }
    return h;
}

size_t tl_cobs_encode(const uint8_t *in, size_t len, uint8_t *out, size_t out_cap)
{
    size_t code_at = 0, o = 1;
    uint8_t code = 1;
    if (out_cap < 1)
        return 0;
    for (size_t i = 0; i < len; ++i) {
        if (in[i] == 0) {
            out[code_at] = code;
            code_at = o++;
            code = 1;
            if (o > out_cap)
                return 0;
        } else {
            if (o >= out_cap)
                return 0;
            out[o++] = in[i];
            if (++code == 0xFF) {
                out[code_at] = code;
                code_at = o++;
                code = 1;
                if (o > out_cap)
                    return 0;
            }
        }
    }
    out[code_at] = code;
    return o;
}

size_t tl_cobs_decode(const uint8_t *in, size_t len, uint8_t *out, size_t out_cap)
{
    size_t i = 0, o = 0;
    while (i < len) {
        uint8_t code = in[i++];
        if (code == 0)
            return (size_t)-1;
        for (uint8_t k = 1; k < code; ++k) {
            if (i >= len || in[i] == 0 || o >= out_cap)
                return (size_t)-1;
            out[o++] = in[i++];
        }
        if (code != 0xFF && i < len) {
            if (o >= out_cap)
                return (size_t)-1;
            out[o++] = 0;
        }
    }
    return o;
}

int tl_payload_size(uint8_t type)
{
    switch (type) {
    case TL_MSG_HELLO: return TL_HELLO_SIZE;
    case TL_MSG_HELLO_ACK: return TL_HELLO_ACK_SIZE;
    case TL_MSG_CMD: return TL_CMD_SIZE;
    case TL_MSG_STATE: return TL_STATE_SIZE;
    case TL_MSG_ENABLE:
    case TL_MSG_DISABLE:
    case TL_MSG_CLEAR_FAULT: return 0;
    case TL_MSG_TERMS: return TL_TERMS_SIZE;
    case TL_MSG_CONFIG: return TL_CONFIG_SIZE;
    case TL_MSG_CONFIG_ACK: return TL_CONFIG_ACK_SIZE;
    case TL_MSG_LOCATION: return TL_LOCATION_SIZE;
    case TL_MSG_REF: return TL_REF_SIZE;
    default: return -1;
    }
}

size_t tl_frame_encode(uint8_t version, uint8_t type, uint16_t sequence,
                       const uint8_t *payload, uint8_t *out, size_t out_cap)
{
    uint8_t raw[TL_MAX_RAW];
    int size = tl_payload_size(type);
    if (size < 0)
        return 0;
    raw[0] = version;
    raw[1] = type;
    raw[2] = (uint8_t)(sequence & 0xFFu);
    raw[3] = (uint8_t)(sequence >> 8);
    if (size > 0)
        memcpy(raw + TL_HEADER_SIZE, payload, (size_t)size);
    size_t n = TL_HEADER_SIZE + (size_t)size;
    uint16_t crc = tl_crc16(raw, n);
    raw[n++] = (uint8_t)(crc & 0xFFu);
    raw[n++] = (uint8_t)(crc >> 8);
    size_t m = tl_cobs_encode(raw, n, out, out_cap);
    if (m == 0 || m >= out_cap)
        return 0;
    out[m++] = 0;
    return m;
}

int tl_frame_decode(const uint8_t *frame, size_t len, tl_header *header, uint8_t *payload)
{
    uint8_t raw[TL_MAX_RAW];
    size_t n = tl_cobs_decode(frame, len, raw, sizeof raw);
    if (n == (size_t)-1)
        return TL_ERR_COBS;
    if (n < TL_HEADER_SIZE + TL_CRC_SIZE)
        return TL_ERR_SHORT;
    uint16_t crc = (uint16_t)(raw[n - 2] | (raw[n - 1] << 8));
    if (tl_crc16(raw, n - 2) != crc)
        return TL_ERR_CRC;
    int size = tl_payload_size(raw[1]);
    if (size < 0)
        return TL_ERR_TYPE;
    if ((size_t)size != n - TL_HEADER_SIZE - TL_CRC_SIZE)
        return TL_ERR_SIZE;
    header->version = raw[0];
    header->type = raw[1];
    header->sequence = (uint16_t)(raw[2] | (raw[3] << 8));
    if (size > 0)
        memcpy(payload, raw + TL_HEADER_SIZE, (size_t)size);
    return 0;
}

static void put16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
static void put32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); p[2] = (uint8_t)(v >> 16);
    p[3] = (uint8_t)(v >> 24);
}
static uint16_t get16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }
static uint32_t get32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) |
           ((uint32_t)p[3] << 24);
}

/* doubles as their IEEE-754 bits, little-endian (the M3's and x86's own order) */
static void put64f(uint8_t *p, double v)
{
    uint64_t bits;
    memcpy(&bits, &v, sizeof bits);
    put32(p, (uint32_t)bits);
    put32(p + 4, (uint32_t)(bits >> 32));
}
static double get64f(const uint8_t *p)
{
    uint64_t bits = (uint64_t)get32(p) | ((uint64_t)get32(p + 4) << 32);
    double v;
    memcpy(&v, &bits, sizeof v);
    return v;
}
static void put_pairs(uint8_t *p, const double *const *pairs, int n)
{
    for (int k = 0; k < n; ++k) {
        put64f(p + 16 * k, pairs[k][0]);
        put64f(p + 16 * k + 8, pairs[k][1]);
    }
}
static void get_pairs(const uint8_t *p, double *const *pairs, int n)
{
    for (int k = 0; k < n; ++k) {
        pairs[k][0] = get64f(p + 16 * k);
        pairs[k][1] = get64f(p + 16 * k + 8);
    }
}

void tl_pack_hello(const tl_hello *m, uint8_t *out) { put32(out, m->schema_hash); }
void tl_unpack_hello(const uint8_t *in, tl_hello *m) { m->schema_hash = get32(in); }

void tl_pack_hello_ack(const tl_hello_ack *m, uint8_t *out)
{
    put32(out, m->schema_hash);
    put32(out + 4, m->boot_id);
    put16(out + 8, m->stream_rate_hz);
    put16(out + 10, m->watchdog_ms);
    memcpy(out + 12, m->firmware_id, TL_FIRMWARE_ID_SIZE);
}

void tl_unpack_hello_ack(const uint8_t *in, tl_hello_ack *m)
{
    m->schema_hash = get32(in);
    m->boot_id = get32(in + 4);
    m->stream_rate_hz = get16(in + 8);
    m->watchdog_ms = get16(in + 10);
    memcpy(m->firmware_id, in + 12, TL_FIRMWARE_ID_SIZE);
}

void tl_pack_cmd(const tl_cmd *m, uint8_t *out)
{
    put32(out, m->host_time_us);
    put16(out + 4, (uint16_t)m->pwm[0]);
    put16(out + 6, (uint16_t)m->pwm[1]);
    out[8] = m->enable;
}

void tl_unpack_cmd(const uint8_t *in, tl_cmd *m)
{
    m->host_time_us = get32(in);
    m->pwm[0] = (int16_t)get16(in + 4);
    m->pwm[1] = (int16_t)get16(in + 6);
    m->enable = in[8];
}

void tl_pack_state(const tl_state *m, uint8_t *out)
{
    put32(out, m->mcu_time_us);
    put16(out + 4, m->last_cmd_sequence);
    put32(out + 6, (uint32_t)m->counts[0]);
    put32(out + 10, (uint32_t)m->counts[1]);
    put16(out + 14, (uint16_t)m->pwm[0]);
    put16(out + 16, (uint16_t)m->pwm[1]);
    put16(out + 18, m->status);
    put16(out + 20, m->rx_errors);
}

void tl_unpack_state(const uint8_t *in, tl_state *m)
{
    m->mcu_time_us = get32(in);
    m->last_cmd_sequence = get16(in + 4);
    m->counts[0] = (int32_t)get32(in + 6);
    m->counts[1] = (int32_t)get32(in + 10);
    m->pwm[0] = (int16_t)get16(in + 14);
    m->pwm[1] = (int16_t)get16(in + 16);
    m->status = get16(in + 18);
    m->rx_errors = get16(in + 20);
}

void tl_pack_terms(const tl_terms *m, uint8_t *out)
{
    const double *pairs[7] = {m->volts, m->p, m->i, m->d, m->friction, m->feedforward,
                              m->error};
    put32(out, m->mcu_time_us);
    put32(out + 4, m->ref_time_us);
    put16(out + 8, m->flags);
    put_pairs(out + 10, pairs, 7);
}

void tl_unpack_terms(const uint8_t *in, tl_terms *m)
{
    double *pairs[7] = {m->volts, m->p, m->i, m->d, m->friction, m->feedforward, m->error};
    m->mcu_time_us = get32(in);
    m->ref_time_us = get32(in + 4);
    m->flags = get16(in + 8);
    get_pairs(in + 10, pairs, 7);
}

void tl_pack_config(const tl_config *m, uint8_t *out)
{
    out[0] = m->section;
    out[1] = m->joint;
    for (unsigned k = 0; k < TL_CONFIG_VALUES; ++k)
        put64f(out + 2 + 8 * k, m->values[k]);
}

void tl_unpack_config(const uint8_t *in, tl_config *m)
{
    m->section = in[0];
    m->joint = in[1];
    for (unsigned k = 0; k < TL_CONFIG_VALUES; ++k)
        m->values[k] = get64f(in + 2 + 8 * k);
}

void tl_pack_config_ack(const tl_config_ack *m, uint8_t *out)
{
    out[0] = m->section;
    out[1] = m->joint;
    out[2] = m->result;
}

void tl_unpack_config_ack(const uint8_t *in, tl_config_ack *m)
{
    m->section = in[0];
    m->joint = in[1];
    m->result = in[2];
}

void tl_pack_location(const tl_location *m, uint8_t *out)
{
    out[0] = m->location;
    put16(out + 1, m->watchdog_ms);
}

void tl_unpack_location(const uint8_t *in, tl_location *m)
{
    m->location = in[0];
    m->watchdog_ms = get16(in + 1);
}

void tl_pack_ref(const tl_ref *m, uint8_t *out)
{
    const double *pairs[3] = {m->q, m->qd, m->qdd};
    put32(out, m->t_us);
    put_pairs(out + 4, pairs, 3);
}

void tl_unpack_ref(const uint8_t *in, tl_ref *m)
{
    double *pairs[3] = {m->q, m->qd, m->qdd};
    m->t_us = get32(in);
    get_pairs(in + 4, pairs, 3);
}

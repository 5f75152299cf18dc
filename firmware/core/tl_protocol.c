/* Framing and layouts of tl_protocol.h. Portable C99, no allocation. */
#include "tl_protocol.h"

#include <string.h>

/* CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no final xor; a byte at a
 * time from this table (CRC_TABLE[i] = the CRC register after shifting byte i through
 * the polynomial; 512 bytes of flash): a bit-at-a-time loop cost the device loop's tick
 * about 9,000 instructions on the Cortex-M3 for its STATE and TERMS frames */
static const uint16_t CRC_TABLE[256] = {
    0x0000u, 0x1021u, 0x2042u, 0x3063u, 0x4084u, 0x50A5u, 0x60C6u, 0x70E7u,
    0x8108u, 0x9129u, 0xA14Au, 0xB16Bu, 0xC18Cu, 0xD1ADu, 0xE1CEu, 0xF1EFu,
    0x1231u, 0x0210u, 0x3273u, 0x2252u, 0x52B5u, 0x4294u, 0x72F7u, 0x62D6u,
    0x9339u, 0x8318u, 0xB37Bu, 0xA35Au, 0xD3BDu, 0xC39Cu, 0xF3FFu, 0xE3DEu,
    0x2462u, 0x3443u, 0x0420u, 0x1401u, 0x64E6u, 0x74C7u, 0x44A4u, 0x5485u,
    0xA56Au, 0xB54Bu, 0x8528u, 0x9509u, 0xE5EEu, 0xF5CFu, 0xC5ACu, 0xD58Du,
    0x3653u, 0x2672u, 0x1611u, 0x0630u, 0x76D7u, 0x66F6u, 0x5695u, 0x46B4u,
    0xB75Bu, 0xA77Au, 0x9719u, 0x8738u, 0xF7DFu, 0xE7FEu, 0xD79Du, 0xC7BCu,
    0x48C4u, 0x58E5u, 0x6886u, 0x78A7u, 0x0840u, 0x1861u, 0x2802u, 0x3823u,
    0xC9CCu, 0xD9EDu, 0xE98Eu, 0xF9AFu, 0x8948u, 0x9969u, 0xA90Au, 0xB92Bu,
    0x5AF5u, 0x4AD4u, 0x7AB7u, 0x6A96u, 0x1A71u, 0x0A50u, 0x3A33u, 0x2A12u,
    0xDBFDu, 0xCBDCu, 0xFBBFu, 0xEB9Eu, 0x9B79u, 0x8B58u, 0xBB3Bu, 0xAB1Au,
    0x6CA6u, 0x7C87u, 0x4CE4u, 0x5CC5u, 0x2C22u, 0x3C03u, 0x0C60u, 0x1C41u,
    0xEDAEu, 0xFD8Fu, 0xCDECu, 0xDDCDu, 0xAD2Au, 0xBD0Bu, 0x8D68u, 0x9D49u,
    0x7E97u, 0x6EB6u, 0x5ED5u, 0x4EF4u, 0x3E13u, 0x2E32u, 0x1E51u, 0x0E70u,
    0xFF9Fu, 0xEFBEu, 0xDFDDu, 0xCFFCu, 0xBF1Bu, 0xAF3Au, 0x9F59u, 0x8F78u,
    0x9188u, 0x81A9u, 0xB1CAu, 0xA1EBu, 0xD10Cu, 0xC12Du, 0xF14Eu, 0xE16Fu,
    0x1080u, 0x00A1u, 0x30C2u, 0x20E3u, 0x5004u, 0x4025u, 0x7046u, 0x6067u,
    0x83B9u, 0x9398u, 0xA3FBu, 0xB3DAu, 0xC33Du, 0xD31Cu, 0xE37Fu, 0xF35Eu,
    0x02B1u, 0x1290u, 0x22F3u, 0x32D2u, 0x4235u, 0x5214u, 0x6277u, 0x7256u,
    0xB5EAu, 0xA5CBu, 0x95A8u, 0x8589u, 0xF56Eu, 0xE54Fu, 0xD52Cu, 0xC50Du,
    0x34E2u, 0x24C3u, 0x14A0u, 0x0481u, 0x7466u, 0x6447u, 0x5424u, 0x4405u,
    0xA7DBu, 0xB7FAu, 0x8799u, 0x97B8u, 0xE75Fu, 0xF77Eu, 0xC71Du, 0xD73Cu,
    0x26D3u, 0x36F2u, 0x0691u, 0x16B0u, 0x6657u, 0x7676u, 0x4615u, 0x5634u,
    0xD94Cu, 0xC96Du, 0xF90Eu, 0xE92Fu, 0x99C8u, 0x89E9u, 0xB98Au, 0xA9ABu,
    0x5844u, 0x4865u, 0x7806u, 0x6827u, 0x18C0u, 0x08E1u, 0x3882u, 0x28A3u,
    0xCB7Du, 0xDB5Cu, 0xEB3Fu, 0xFB1Eu, 0x8BF9u, 0x9BD8u, 0xABBBu, 0xBB9Au,
    0x4A75u, 0x5A54u, 0x6A37u, 0x7A16u, 0x0AF1u, 0x1AD0u, 0x2AB3u, 0x3A92u,
    0xFD2Eu, 0xED0Fu, 0xDD6Cu, 0xCD4Du, 0xBDAAu, 0xAD8Bu, 0x9DE8u, 0x8DC9u,
    0x7C26u, 0x6C07u, 0x5C64u, 0x4C45u, 0x3CA2u, 0x2C83u, 0x1CE0u, 0x0CC1u,
    0xEF1Fu, 0xFF3Eu, 0xCF5Du, 0xDF7Cu, 0xAF9Bu, 0xBFBAu, 0x8FD9u, 0x9FF8u,
    0x6E17u, 0x7E36u, 0x4E55u, 0x5E74u, 0x2E93u, 0x3EB2u, 0x0ED1u, 0x1EF0u,
};

/* the CRC register after one more byte. The register is 32 bits wide: what is shifted
 * above bit 15 never reaches the table index (bits 8-15), so the low 16 bits are the
 * CRC's without a truncation per byte */
#define CRC_STEP(crc, byte) (((crc) << 8) ^ CRC_TABLE[(((crc) >> 8) ^ (byte)) & 0xFFu])

uint16_t tl_crc16(const uint8_t *data, size_t len)
{
    uint32_t crc = 0xFFFFu;
    for (size_t i = 0; i < len; ++i)
        crc = CRC_STEP(crc, data[i]);
    return (uint16_t)crc;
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
    if (out_cap < TL_COBS_MAX(len))
        return 0;
    tl_cobs_writer w;
    tl_cobs_writer_begin(&w, out);
    for (size_t i = 0; i < len; ++i)
        tl_cobs_put(&w, in[i]);
    return tl_cobs_writer_end(&w);
}

size_t tl_cobs_decode(const uint8_t *in, size_t len, uint8_t *out, size_t out_cap)
{
    tl_cobs_reader r;
    tl_cobs_reader_begin(&r, out, out_cap);
    for (size_t i = 0; i < len; ++i) {
        if (in[i] == 0)
            return (size_t)-1;
        tl_cobs_take(&r, in[i]);
    }
    return tl_cobs_reader_end(&r);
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

/* a frame never fills a COBS block, so its bytes go through tl_cobs_put_short */
typedef char tl_frames_fit_one_cobs_block[TL_MAX_RAW < 254u ? 1 : -1];

/* one pass: each byte into the CRC and stuffed as it comes (no raw copy) */
size_t tl_frame_encode(uint8_t version, uint8_t type, uint16_t sequence,
                       const uint8_t *payload, uint8_t *out, size_t out_cap)
{
    int size = tl_payload_size(type);
    if (size < 0)
        return 0;
    size_t n = TL_HEADER_SIZE + (size_t)size + TL_CRC_SIZE;
    if (out_cap < TL_COBS_MAX(n) + 1u)
        return 0;
    const uint8_t header[TL_HEADER_SIZE] = {version, type, (uint8_t)(sequence & 0xFFu),
                                            (uint8_t)(sequence >> 8)};
    tl_cobs_writer w;
    tl_cobs_writer_begin(&w, out);
    uint32_t crc = 0xFFFFu;
    for (size_t i = 0; i < TL_HEADER_SIZE; ++i) {
        crc = CRC_STEP(crc, header[i]);
        tl_cobs_put_short(&w, header[i]);
    }
    for (int i = 0; i < size; ++i) {
        crc = CRC_STEP(crc, payload[i]);
        tl_cobs_put_short(&w, payload[i]);
    }
    tl_cobs_put_short(&w, (uint8_t)(crc & 0xFFu));
    tl_cobs_put_short(&w, (uint8_t)((crc >> 8) & 0xFFu));
    size_t m = tl_cobs_writer_end(&w);
    out[m++] = 0;
    return m;
}

int tl_frame_check(const uint8_t *raw, size_t n, tl_header *header)
{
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
    return 0;
}

int tl_frame_decode(const uint8_t *frame, size_t len, tl_header *header, uint8_t *payload)
{
    uint8_t raw[TL_MAX_RAW];
    int err = tl_frame_check(raw, tl_cobs_decode(frame, len, raw, sizeof raw), header);
    if (err == 0 && tl_payload_size(header->type) > 0)
        memcpy(payload, raw + TL_HEADER_SIZE, (size_t)tl_payload_size(header->type));
    return err;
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

/* doubles as their IEEE-754 bits, little-endian (the M3's and x86's own order: there a
 * copy, elsewhere byte by byte) */
static void put64f(uint8_t *p, double v)
{
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
    memcpy(p, &v, sizeof v);
#else
    uint64_t bits;
    memcpy(&bits, &v, sizeof bits);
    put32(p, (uint32_t)bits);
    put32(p + 4, (uint32_t)(bits >> 32));
#endif
}
static double get64f(const uint8_t *p)
{
    double v;
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
    memcpy(&v, p, sizeof v);
#else
    uint64_t bits = (uint64_t)get32(p) | ((uint64_t)get32(p + 4) << 32);
    memcpy(&v, &bits, sizeof v);
#endif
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

/* twolink device protocol, version 3 (docs/protocol.md): the one C definition of the
 * framing (COBS, 0x00 delimiter, CRC-16/CCITT-FALSE) and the message layouts. The Python
 * codec (twolink_core.device.protocol) holds the same layouts; TL_SCHEMA is hashed on both
 * sides and compared in the handshake, and golden frames are tested byte for byte.
 * Version 2 adds the loop on the device: CONFIG rows of the control law, LOCATION (who
 * closes the loop), REF points streamed ahead, and TERMS, the device's command and its
 * parts at every control tick. Version 3 (the same layouts): the device interpolates
 * between the REF points it holds, so a host may send them sparser than the tick. */
#ifndef TL_PROTOCOL_H
#define TL_PROTOCOL_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define TL_PROTOCOL_VERSION 3u

/* message types */
#define TL_MSG_HELLO 0x01u
#define TL_MSG_HELLO_ACK 0x02u
#define TL_MSG_CMD 0x10u
#define TL_MSG_STATE 0x11u
#define TL_MSG_ENABLE 0x20u
#define TL_MSG_DISABLE 0x21u
#define TL_MSG_CLEAR_FAULT 0x22u
#define TL_MSG_TERMS 0x12u
#define TL_MSG_CONFIG 0x30u
#define TL_MSG_CONFIG_ACK 0x31u
#define TL_MSG_LOCATION 0x32u
#define TL_MSG_REF 0x33u

/* Layouts, little-endian, no padding: u32 u16 i32 i16 u8, c16 = 16 bytes of text, f64 =
 * an IEEE-754 double, f64*N = N of them. */
#define TL_SCHEMA                                                                    \
    "twolink-device/3;HELLO=01:u32;HELLO_ACK=02:u32,u32,u16,u16,c16;"                 \
    "CMD=10:u32,i16,i16,u8;STATE=11:u32,u16,i32,i32,i16,i16,u16,u16;"                 \
    "ENABLE=20:;DISABLE=21:;CLEAR_FAULT=22:;TERMS=12:u32,u32,u16,f64*14;"             \
    "CONFIG=30:u8,u8,f64*9;CONFIG_ACK=31:u8,u8,u8;LOCATION=32:u8,u16;REF=33:u32,f64*6"

#define TL_HEADER_SIZE 4u    /* version u8, type u8, sequence u16 */
#define TL_CRC_SIZE 2u
#define TL_HELLO_SIZE 4u
#define TL_HELLO_ACK_SIZE 28u
#define TL_CMD_SIZE 9u
#define TL_STATE_SIZE 22u
#define TL_TERMS_SIZE 122u
#define TL_CONFIG_SIZE 74u
#define TL_CONFIG_ACK_SIZE 3u
#define TL_LOCATION_SIZE 3u
#define TL_REF_SIZE 52u
#define TL_FIRMWARE_ID_SIZE 16u
#define TL_MAX_PAYLOAD 122u
#define TL_MAX_RAW (TL_HEADER_SIZE + TL_MAX_PAYLOAD + TL_CRC_SIZE)
/* COBS adds at most one byte per 254 plus the leading code byte; then the delimiter */
#define TL_MAX_FRAME (TL_MAX_RAW + TL_MAX_RAW / 254u + 2u)

/* STATE status bits */
#define TL_STATUS_WATCHDOG 0x0001u  /* no valid CMD for the watchdog time: latched */
#define TL_STATUS_ESTOP 0x0002u     /* e-stop input seen: latched */
#define TL_STATUS_DISARMED 0x0004u  /* outputs off until ENABLE */
#define TL_STATUS_DEVICE 0x0008u    /* the device closes the loop (LOCATION device) */
#define TL_STATUS_UNDERRUN 0x0010u  /* device loop: no reference point due: holding */

/* LOCATION: who closes the loop */
#define TL_LOCATION_HOST 0u         /* the host sends PWM (CMD), as in version 1 */
#define TL_LOCATION_DEVICE 1u       /* the device runs the law on REF points */

/* CONFIG sections (values: the kernel's rows, see tl_control.h) */
#define TL_SECTION_CONTROL 1u       /* control row */
#define TL_SECTION_MODEL 2u         /* the controller's model row (feedforward) */
#define TL_SECTION_GAINS 3u         /* one joint's gains row */
#define TL_SECTION_CURVE 4u         /* one joint's compensator curve row */
#define TL_SECTION_ENCODER 5u       /* rad_per_count, home counts 1 and 2, velocity window
                                       in samples, sample period s */
#define TL_SECTION_LOCATION 16u     /* CONFIG_ACK of a LOCATION */
#define TL_CONFIG_VALUES 9u

/* CONFIG_ACK results */
#define TL_CONFIG_OK 0u
#define TL_CONFIG_UNKNOWN 1u        /* no such section or joint */
#define TL_CONFIG_INVALID 2u        /* a value not finite or out of its range */
#define TL_CONFIG_INCOMPLETE 3u     /* LOCATION device before every section was set */

/* TERMS flags */
#define TL_TERMS_UNDERRUN 0x0001u   /* this tick held the last reference */
#define TL_TERMS_NO_REFERENCE 0x0002u /* no reference point yet: 0 output */

/* CMD enable flags */
#define TL_ENABLE_JOINT1 0x01u
#define TL_ENABLE_JOINT2 0x02u

#define TL_PWM_MAX 255

typedef struct {
    uint8_t version;
    uint8_t type;
    uint16_t sequence;
} tl_header;

typedef struct {
    uint32_t schema_hash;
} tl_hello;

typedef struct {
    uint32_t schema_hash;
    uint32_t boot_id;
    uint16_t stream_rate_hz;
    uint16_t watchdog_ms;
    char firmware_id[TL_FIRMWARE_ID_SIZE];
} tl_hello_ack;

typedef struct {
    uint32_t host_time_us;
    int16_t pwm[2];
    uint8_t enable;
} tl_cmd;

typedef struct {
    uint32_t mcu_time_us;
    uint32_t ref_time_us;           /* the reference point used (0 if none) */
    uint16_t flags;                 /* TL_TERMS_* */
    double volts[2], p[2], i[2], d[2], friction[2], feedforward[2], error[2];
} tl_terms;

typedef struct {
    uint8_t section;
    uint8_t joint;
    double values[TL_CONFIG_VALUES];
} tl_config;

typedef struct {
    uint8_t section;
    uint8_t joint;
    uint8_t result;
} tl_config_ack;

typedef struct {
    uint8_t location;
    uint16_t watchdog_ms;           /* device loop: no host frame for this long trips it */
} tl_location;

typedef struct {
    uint32_t t_us;                  /* device time at which the point applies */
    double q[2], qd[2], qdd[2];
} tl_ref;

typedef struct {
    uint32_t mcu_time_us;
    uint16_t last_cmd_sequence;
    int32_t counts[2];
    int16_t pwm[2];
    uint16_t status;
    uint16_t rx_errors;
} tl_state;

uint16_t tl_crc16(const uint8_t *data, size_t len);
uint32_t tl_schema_hash(void);

/* COBS, one byte at a time: the writer and the reader below are the only implementation
 * (the block functions, the frame codec and the device's receiver all use them), so a
 * frame's bytes are stuffed as they are produced and unstuffed as they arrive, with no
 * pass over a copy. Inline: they run for every byte on the Cortex-M3. */

/* the most bytes COBS makes of len bytes (no delimiter) */
#define TL_COBS_MAX(len) ((len) + (len) / 254u + 1u)

typedef struct {
    uint8_t *out;                   /* holds at least TL_COBS_MAX of what is put */
    size_t o;                       /* bytes written so far, the open block's code too */
    size_t code_at;                 /* where the open block's code byte goes */
    uint8_t code;                   /* 1 + the open block's data bytes */
} tl_cobs_writer;

static inline void tl_cobs_writer_begin(tl_cobs_writer *w, uint8_t *out)
{
    w->out = out;
    w->code_at = 0;
    w->o = 1;
    w->code = 1;
}

/* one byte, for a run that cannot fill a block (under 254 bytes since the last zero):
 * every frame (TL_MAX_RAW is less) */
static inline void tl_cobs_put_short(tl_cobs_writer *w, uint8_t byte)
{
    if (byte == 0) {
        w->out[w->code_at] = w->code;
        w->code_at = w->o++;
        w->code = 1;
        return;
    }
    w->out[w->o++] = byte;
    w->code++;
}

static inline void tl_cobs_put(tl_cobs_writer *w, uint8_t byte)
{
    tl_cobs_put_short(w, byte);
    if (w->code == 0xFF) {                  /* a full block: 254 data bytes, no zero */
        w->out[w->code_at] = w->code;
        w->code_at = w->o++;
        w->code = 1;
    }
}

/* closes the last block; returns the encoded length (no delimiter) */
static inline size_t tl_cobs_writer_end(tl_cobs_writer *w)
{
    w->out[w->code_at] = w->code;
    return w->o;
}

typedef struct {
    uint8_t *out;
    size_t cap;
    size_t o;                       /* decoded bytes so far */
    uint8_t left;                   /* data bytes left in this block; 0: a code is next */
    bool zero_due;                  /* the block before ended in an (implied) zero */
    bool bad;                       /* out of room */
} tl_cobs_reader;

static inline void tl_cobs_reader_begin(tl_cobs_reader *r, uint8_t *out, size_t cap)
{
    r->out = out;
    r->cap = cap;
    r->o = 0;
    r->left = 0;
    r->zero_due = false;
    r->bad = false;
}

/* one stuffed byte, never the 0x00 delimiter */
static inline void tl_cobs_take(tl_cobs_reader *r, uint8_t byte)
{
    if (r->left == 0) {                     /* a code byte opens a block */
        if (r->zero_due) {
            if (r->o < r->cap)
                r->out[r->o++] = 0;
            else
                r->bad = true;
        }
        r->zero_due = byte != 0xFF;
        r->left = (uint8_t)(byte - 1u);
        return;
    }
    if (r->o < r->cap)
        r->out[r->o++] = byte;
    else
        r->bad = true;
    r->left--;
}

/* the decoded length at the delimiter, or (size_t)-1 (a block cut short, or no room) */
static inline size_t tl_cobs_reader_end(const tl_cobs_reader *r)
{
    return r->bad || r->left != 0 ? (size_t)-1 : r->o;
}

/* COBS of a block: returns the encoded length (no delimiter) or 0 if out_cap is smaller
 * than TL_COBS_MAX(len). */
size_t tl_cobs_encode(const uint8_t *in, size_t len, uint8_t *out, size_t out_cap);
/* returns the decoded length, or (size_t)-1 if the input is not valid COBS */
size_t tl_cobs_decode(const uint8_t *in, size_t len, uint8_t *out, size_t out_cap);

/* payload size of a message type, or -1 if unknown */
int tl_payload_size(uint8_t type);

/* header + payload + CRC, COBS-encoded, 0x00 appended. Returns the frame length (0 if
 * the type is unknown or out_cap too small). The version byte is the caller's (a test
 * device can claim another). */
size_t tl_frame_encode(uint8_t version, uint8_t type, uint16_t sequence,
                       const uint8_t *payload, uint8_t *out, size_t out_cap);

/* One frame's bytes between delimiters (without the 0x00). Checks COBS, CRC and the
 * payload size of its type; returns 0 and fills header/payload, or a negative error. */
#define TL_ERR_COBS (-1)
#define TL_ERR_SHORT (-2)
#define TL_ERR_CRC (-3)
#define TL_ERR_TYPE (-4)
#define TL_ERR_SIZE (-5)
int tl_frame_decode(const uint8_t *frame, size_t len, tl_header *header, uint8_t *payload);

/* The checks of tl_frame_decode on a frame already unstuffed (n bytes, or (size_t)-1 for
 * bad COBS): 0 and the header, its payload at raw + TL_HEADER_SIZE; or a negative error */
int tl_frame_check(const uint8_t *raw, size_t n, tl_header *header);

/* little-endian packing of each layout */
void tl_pack_hello(const tl_hello *m, uint8_t *out);
void tl_unpack_hello(const uint8_t *in, tl_hello *m);
void tl_pack_hello_ack(const tl_hello_ack *m, uint8_t *out);
void tl_unpack_hello_ack(const uint8_t *in, tl_hello_ack *m);
void tl_pack_cmd(const tl_cmd *m, uint8_t *out);
void tl_unpack_cmd(const uint8_t *in, tl_cmd *m);
void tl_pack_state(const tl_state *m, uint8_t *out);
void tl_unpack_state(const uint8_t *in, tl_state *m);
void tl_pack_terms(const tl_terms *m, uint8_t *out);
void tl_unpack_terms(const uint8_t *in, tl_terms *m);
void tl_pack_config(const tl_config *m, uint8_t *out);
void tl_unpack_config(const uint8_t *in, tl_config *m);
void tl_pack_config_ack(const tl_config_ack *m, uint8_t *out);
void tl_unpack_config_ack(const uint8_t *in, tl_config_ack *m);
void tl_pack_location(const tl_location *m, uint8_t *out);
void tl_unpack_location(const uint8_t *in, tl_location *m);
void tl_pack_ref(const tl_ref *m, uint8_t *out);
void tl_unpack_ref(const uint8_t *in, tl_ref *m);

#endif

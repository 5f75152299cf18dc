/* twolink device protocol, version 1 (docs/protocol.md): the one C definition of the
 * framing (COBS, 0x00 delimiter, CRC-16/CCITT-FALSE) and the message layouts. The Python
 * codec (twolink_core.device_protocol) holds the same layouts; TL_SCHEMA is hashed on both
 * sides and compared in the handshake, and golden frames are tested byte for byte. */
#ifndef TL_PROTOCOL_H
#define TL_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

#define TL_PROTOCOL_VERSION 1u

/* message types */
#define TL_MSG_HELLO 0x01u
#define TL_MSG_HELLO_ACK 0x02u
#define TL_MSG_CMD 0x10u
#define TL_MSG_STATE 0x11u
#define TL_MSG_ENABLE 0x20u
#define TL_MSG_DISABLE 0x21u
#define TL_MSG_CLEAR_FAULT 0x22u

/* Layouts, little-endian, no padding: u32 u16 i32 i16 u8, c16 = 16 bytes of text. */
#define TL_SCHEMA                                                                    \
    "twolink-device/1;HELLO=01:u32;HELLO_ACK=02:u32,u32,u16,u16,c16;"                 \
    "CMD=10:u32,i16,i16,u8;STATE=11:u32,u16,i32,i32,i16,i16,u16,u16;"                 \
    "ENABLE=20:;DISABLE=21:;CLEAR_FAULT=22:"

#define TL_HEADER_SIZE 4u    /* version u8, type u8, sequence u16 */
#define TL_CRC_SIZE 2u
#define TL_HELLO_SIZE 4u
#define TL_HELLO_ACK_SIZE 28u
#define TL_CMD_SIZE 9u
#define TL_STATE_SIZE 22u
#define TL_FIRMWARE_ID_SIZE 16u
#define TL_MAX_PAYLOAD 28u
#define TL_MAX_RAW (TL_HEADER_SIZE + TL_MAX_PAYLOAD + TL_CRC_SIZE)
/* COBS adds at most one byte per 254 plus the leading code byte; then the delimiter */
#define TL_MAX_FRAME (TL_MAX_RAW + TL_MAX_RAW / 254u + 2u)

/* STATE status bits */
#define TL_STATUS_WATCHDOG 0x0001u  /* no valid CMD for the watchdog time: latched */
#define TL_STATUS_ESTOP 0x0002u     /* e-stop input seen: latched */
#define TL_STATUS_DISARMED 0x0004u  /* outputs off until ENABLE */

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
    uint16_t last_cmd_sequence;
    int32_t counts[2];
    int16_t pwm[2];
    uint16_t status;
    uint16_t rx_errors;
} tl_state;

uint16_t tl_crc16(const uint8_t *data, size_t len);
uint32_t tl_schema_hash(void);

/* COBS: returns the encoded length (no delimiter) or 0 if out_cap is too small. */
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

/* little-endian packing of each layout */
void tl_pack_hello(const tl_hello *m, uint8_t *out);
void tl_unpack_hello(const uint8_t *in, tl_hello *m);
void tl_pack_hello_ack(const tl_hello_ack *m, uint8_t *out);
void tl_unpack_hello_ack(const uint8_t *in, tl_hello_ack *m);
void tl_pack_cmd(const tl_cmd *m, uint8_t *out);
void tl_unpack_cmd(const uint8_t *in, tl_cmd *m);
void tl_pack_state(const tl_state *m, uint8_t *out);
void tl_unpack_state(const uint8_t *in, tl_state *m);

#endif

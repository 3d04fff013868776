/*
 * Bridge protocol v1 (docs/hardware.md): CRC, frame encoder, payload packing and the
 * byte-at-a-time receiver. Pure C11, no hardware, no allocation, no recursion: the same file
 * builds for the ATmega328P and for the host tests.
 */
#ifndef BRIDGE_PROTOCOL_H
#define BRIDGE_PROTOCOL_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define PROTO_VERSION 1u
#define PROTO_SYNC0 0xA5u
#define PROTO_SYNC1 0x5Au
#define PROTO_HEADER_LEN 6u  /* sync0 sync1 LEN TYPE SEQ(2) */
#define PROTO_CRC_LEN 2u
#define PROTO_MAX_PAYLOAD 48u
#define PROTO_MAX_FRAME (PROTO_HEADER_LEN + PROTO_MAX_PAYLOAD + PROTO_CRC_LEN) /* 56 */

/* Frame types and their fixed payload lengths. */
#define PROTO_HELLO 0x01u
#define PROTO_SCHEDULE 0x02u
#define PROTO_STOP 0x03u
#define PROTO_HELLO_ACK 0x81u
#define PROTO_STATUS 0x82u

#define PROTO_LEN_HELLO 6u
#define PROTO_LEN_SCHEDULE 31u
#define PROTO_LEN_STOP 0u
#define PROTO_LEN_HELLO_ACK 10u
#define PROTO_LEN_STATUS 20u

#define PROTO_MAX_EDGES 4u
#define PROTO_VALVE_CHARGING 0u
#define PROTO_VALVE_EXHAUST 1u

/* STATUS.faults bits. */
#define PROTO_FAULT_WATCHDOG 0x01u
#define PROTO_FAULT_OVER_PRESSURE 0x02u
#define PROTO_FAULT_STOPPED 0x04u
#define PROTO_FAULT_UNCONFIGURED 0x08u
#define PROTO_FAULT_LATE 0x10u
#define PROTO_FAULT_RX_ERROR 0x20u

#define PROTO_NO_WINDOW 0xFFFFFFFFul
#define PROTO_PRESSURE_LIMIT_OFF 0xFFFFu

/* Which side a receiver is on: it accepts only the types sent in its direction. */
typedef enum {
    PROTO_DIR_TO_BOARD, /* the board's receiver: HELLO, SCHEDULE, STOP */
    PROTO_DIR_TO_HOST   /* the host's receiver: HELLO_ACK, STATUS */
} proto_dir;

/* Why a receiver rejected a frame. */
typedef enum {
    PROTO_REJECT_LENGTH = 0,     /* LEN above 48 */
    PROTO_REJECT_TYPE,           /* TYPE unknown for the receiver's direction */
    PROTO_REJECT_PAYLOAD_LENGTH, /* LEN not the type's payload length */
    PROTO_REJECT_CRC,            /* CRC mismatch */
    PROTO_REJECT_COUNT
} proto_reject;

typedef struct {
    uint8_t type;
    uint16_t seq;
    uint8_t len;
    uint8_t payload[PROTO_MAX_PAYLOAD];
} proto_frame;

typedef struct {
    uint8_t protocol;
    uint8_t watchdog_periods;
    uint16_t period_us;
    uint16_t pressure_limit_counts;
} proto_hello;

typedef struct {
    uint16_t offset_us;
    uint8_t on;
} proto_edge;

typedef struct {
    uint32_t window;
    uint8_t initial;
    uint8_t n[2]; /* n0 (charging), n1 (exhaust): raw, may exceed 4 on the wire */
    proto_edge edge[2][PROTO_MAX_EDGES];
} proto_schedule;

typedef struct {
    uint8_t accepted;
    uint8_t protocol;
    uint8_t firmware_major;
    uint8_t firmware_minor;
    uint8_t adc_bits;
    uint8_t watchdog_periods;
    uint16_t period_us;
    uint16_t pressure_limit_counts;
} proto_hello_ack;

typedef struct {
    uint32_t tick;
    uint32_t board_time_us;
    uint16_t chamber_counts;
    uint16_t supply_counts;
    uint8_t coils;
    uint8_t faults;
    uint32_t last_window;
    uint16_t bad_frames;
} proto_status;

/* CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, not reflected, no final xor. */
uint16_t proto_crc16_update(uint16_t crc, uint8_t byte);
uint16_t proto_crc16(const uint8_t *data, size_t len);

/* The payload length of a type in a direction, or -1 if the type is not one of that
 * direction's. */
int proto_payload_len(proto_dir dir, uint8_t type);

/* Writes the whole frame (sync, header, payload, CRC) to out, which must hold
 * PROTO_MAX_FRAME bytes. Returns the frame's length, or 0 if len is above 48. */
size_t proto_encode(uint8_t *out, uint8_t type, uint16_t seq, const uint8_t *payload, uint8_t len);

/* Payload packing (little-endian), each to/from exactly its type's payload length. */
void proto_pack_hello(uint8_t *p, const proto_hello *h);
void proto_unpack_hello(const uint8_t *p, proto_hello *h);
void proto_pack_schedule(uint8_t *p, const proto_schedule *s);
void proto_unpack_schedule(const uint8_t *p, proto_schedule *s);
void proto_pack_hello_ack(uint8_t *p, const proto_hello_ack *a);
void proto_unpack_hello_ack(const uint8_t *p, proto_hello_ack *a);
void proto_pack_status(uint8_t *p, const proto_status *s);
void proto_unpack_status(const uint8_t *p, proto_status *s);

/*
 * The receiver. Bytes are pushed one at a time; proto_rx_poll then returns the frames they
 * complete, one per call, until it returns false. A rejected candidate frame is not dropped
 * whole: the receiver slides one byte, to the next 0xA5 after the candidate's first byte, and
 * scans the bytes it already holds again, since a real frame may begin inside the rejected
 * one. One pushed byte can therefore complete more than one frame, hence the poll loop.
 *
 * Invariant (checked by the tests): every byte pushed is, at any time, exactly one of: part of
 * a frame returned by poll, counted in skipped_bytes, or still held in buf.
 */
typedef struct {
    proto_dir dir;
    uint8_t n;                         /* bytes held, buf[0] is the candidate's first byte */
    uint8_t buf[PROTO_MAX_FRAME];
    uint16_t bad_frames;               /* frames rejected (u16, wraps like STATUS.bad_frames) */
    uint32_t skipped_bytes;            /* bytes dropped without being part of a valid frame */
    uint32_t frames;                   /* valid frames returned */
    uint32_t rejects[PROTO_REJECT_COUNT];
} proto_rx;

void proto_rx_init(proto_rx *rx, proto_dir dir);
/* Appends a byte. If the caller did not drain poll and the buffer is full, the oldest byte is
 * dropped (counted as skipped) so the buffer never overflows. */
void proto_rx_push(proto_rx *rx, uint8_t byte);
/* Scans the held bytes; returns true and fills *out with the next valid frame, if any. */
bool proto_rx_poll(proto_rx *rx, proto_frame *out);

#endif

/* Bridge protocol v1: see protocol.h and docs/hardware.md. */
#include "protocol.h"

#include <string.h>

uint16_t proto_crc16_update(uint16_t crc, uint8_t byte)
{
    /* Polynomial 0x1021 a byte at a time without a table (the AVR has 2 KiB of RAM, and a
     * flash table needs pgm_read): the byte's 8 shift steps folded into four xors, since
     * x^16 + x^12 + x^5 + 1 only has taps 12 and 5 bits apart. About 30 AVR cycles a byte
     * against ~100 for the bit loop, which matters: the CRC of a 39-byte SCHEDULE runs in the
     * main loop, and the loop's pass time is the coil edges' jitter. */
    crc = (uint16_t)((crc >> 8) | (uint16_t)(crc << 8));
    crc ^= byte;
    crc ^= (uint16_t)((crc & 0xFFu) >> 4);
    crc ^= (uint16_t)(crc << 12);
    crc ^= (uint16_t)((crc & 0xFFu) << 5);
    return crc;
}

uint16_t proto_crc16(const uint8_t *data, size_t len)
{
    uint16_t crc = 0xFFFFu;
    for (size_t i = 0; i < len; i++) {
        crc = proto_crc16_update(crc, data[i]);
    }
    return crc;
}

int proto_payload_len(proto_dir dir, uint8_t type)
{
    if (dir == PROTO_DIR_TO_BOARD) {
        switch (type) {
        case PROTO_HELLO: return (int)PROTO_LEN_HELLO;
        case PROTO_SCHEDULE: return (int)PROTO_LEN_SCHEDULE;
        case PROTO_STOP: return (int)PROTO_LEN_STOP;
        default: return -1;
        }
    }
    switch (type) {
    case PROTO_HELLO_ACK: return (int)PROTO_LEN_HELLO_ACK;
    case PROTO_STATUS: return (int)PROTO_LEN_STATUS;
    default: return -1;
    }
}

/* ---- little-endian helpers ---- */

static void put16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)(v >> 8);
}

static void put32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)((v >> 8) & 0xFFu);
    p[2] = (uint8_t)((v >> 16) & 0xFFu);
    p[3] = (uint8_t)(v >> 24);
}

static uint16_t get16(const uint8_t *p)
{
    return (uint16_t)((uint16_t)p[0] | (uint16_t)((uint16_t)p[1] << 8));
}

static uint32_t get32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

size_t proto_encode(uint8_t *out, uint8_t type, uint16_t seq, const uint8_t *payload, uint8_t len)
{
    if (len > PROTO_MAX_PAYLOAD) {
        return 0;
    }
    out[0] = PROTO_SYNC0;
    out[1] = PROTO_SYNC1;
    out[2] = len;
    out[3] = type;
    put16(&out[4], seq);
    if (len > 0u) {
        memcpy(&out[PROTO_HEADER_LEN], payload, len);
    }
    /* The CRC covers LEN, TYPE, SEQ and the payload: bytes 2 .. 6 + LEN. */
    uint16_t crc = proto_crc16(&out[2], (size_t)4u + len);
    put16(&out[PROTO_HEADER_LEN + len], crc);
    return (size_t)PROTO_HEADER_LEN + len + PROTO_CRC_LEN;
}

void proto_pack_hello(uint8_t *p, const proto_hello *h)
{
    p[0] = h->protocol;
    p[1] = h->watchdog_periods;
    put16(&p[2], h->period_us);
    put16(&p[4], h->pressure_limit_counts);
}

void proto_unpack_hello(const uint8_t *p, proto_hello *h)
{
    h->protocol = p[0];
    h->watchdog_periods = p[1];
    h->period_us = get16(&p[2]);
    h->pressure_limit_counts = get16(&p[4]);
}

void proto_pack_schedule(uint8_t *p, const proto_schedule *s)
{
    put32(&p[0], s->window);
    p[4] = s->initial;
    p[5] = s->n[0];
    p[6] = s->n[1];
    for (uint8_t v = 0; v < 2u; v++) {
        for (uint8_t i = 0; i < PROTO_MAX_EDGES; i++) {
            uint8_t *e = &p[7u + 12u * v + 3u * i];
            put16(e, s->edge[v][i].offset_us);
            e[2] = s->edge[v][i].on;
        }
    }
}

void proto_unpack_schedule(const uint8_t *p, proto_schedule *s)
{
    s->window = get32(&p[0]);
    s->initial = p[4];
    s->n[0] = p[5];
    s->n[1] = p[6];
    for (uint8_t v = 0; v < 2u; v++) {
        for (uint8_t i = 0; i < PROTO_MAX_EDGES; i++) {
            const uint8_t *e = &p[7u + 12u * v + 3u * i];
            s->edge[v][i].offset_us = get16(e);
            s->edge[v][i].on = e[2];
        }
    }
}

void proto_pack_hello_ack(uint8_t *p, const proto_hello_ack *a)
{
    p[0] = a->accepted;
    p[1] = a->protocol;
    p[2] = a->firmware_major;
    p[3] = a->firmware_minor;
    p[4] = a->adc_bits;
    p[5] = a->watchdog_periods;
    put16(&p[6], a->period_us);
    put16(&p[8], a->pressure_limit_counts);
}

void proto_unpack_hello_ack(const uint8_t *p, proto_hello_ack *a)
{
    a->accepted = p[0];
    a->protocol = p[1];
    a->firmware_major = p[2];
    a->firmware_minor = p[3];
    a->adc_bits = p[4];
    a->watchdog_periods = p[5];
    a->period_us = get16(&p[6]);
    a->pressure_limit_counts = get16(&p[8]);
}

void proto_pack_status(uint8_t *p, const proto_status *s)
{
    put32(&p[0], s->tick);
    put32(&p[4], s->board_time_us);
    put16(&p[8], s->chamber_counts);
    put16(&p[10], s->supply_counts);
    p[12] = s->coils;
    p[13] = s->faults;
    put32(&p[14], s->last_window);
    put16(&p[18], s->bad_frames);
}

void proto_unpack_status(const uint8_t *p, proto_status *s)
{
    s->tick = get32(&p[0]);
    s->board_time_us = get32(&p[4]);
    s->chamber_counts = get16(&p[8]);
    s->supply_counts = get16(&p[10]);
    s->coils = p[12];
    s->faults = p[13];
    s->last_window = get32(&p[14]);
    s->bad_frames = get16(&p[18]);
}

/* ---- receiver ---- */

void proto_rx_init(proto_rx *rx, proto_dir dir)
{
    memset(rx, 0, sizeof *rx);
    rx->dir = dir;
}

/* Drops the first k held bytes. */
static void rx_drop(proto_rx *rx, uint8_t k)
{
    if (k >= rx->n) {
        rx->n = 0;
        return;
    }
    memmove(rx->buf, &rx->buf[k], (size_t)(rx->n - k));
    rx->n = (uint8_t)(rx->n - k);
}

/* Slides one byte: drops buf[0] and every byte up to the next 0xA5 (which may be buf[1]),
 * counting them as skipped. */
static void rx_slide(proto_rx *rx)
{
    uint8_t k = 1;
    while (k < rx->n && rx->buf[k] != PROTO_SYNC0) {
        k++;
    }
    rx->skipped_bytes += k;
    rx_drop(rx, k);
}

void proto_rx_push(proto_rx *rx, uint8_t byte)
{
    if (rx->n >= PROTO_MAX_FRAME) {
        /* Only reachable if the caller skipped poll: a drained buffer holds an incomplete
         * candidate, which is shorter than the longest frame. */
        rx->skipped_bytes++;
        rx_drop(rx, 1);
    }
    rx->buf[rx->n++] = byte;
}

bool proto_rx_poll(proto_rx *rx, proto_frame *out)
{
    /* Every pass either returns or drops at least one held byte, and at most
     * PROTO_MAX_FRAME bytes are held: the bound is the number of passes that can happen. */
    for (uint8_t pass = 0; pass <= PROTO_MAX_FRAME; pass++) {
        if (rx->n == 0u) {
            return false;
        }
        if (rx->buf[0] != PROTO_SYNC0) {
            rx_slide(rx); /* noise before a sync byte */
            continue;
        }
        if (rx->n < 2u) {
            return false;
        }
        if (rx->buf[1] != PROTO_SYNC1) {
            rx_slide(rx); /* a lone 0xA5 is not a frame: skipped, not a bad frame */
            continue;
        }
        if (rx->n < 3u) {
            return false;
        }
        uint8_t len = rx->buf[2];
        proto_reject why = PROTO_REJECT_COUNT;
        if (len > PROTO_MAX_PAYLOAD) {
            why = PROTO_REJECT_LENGTH;
        } else if (rx->n < 4u) {
            return false;
        } else {
            /* Type and payload length are checked as soon as the header shows them, so a
             * corrupt header does not swallow up to 56 bytes before it is rejected. */
            int want = proto_payload_len(rx->dir, rx->buf[3]);
            if (want < 0) {
                why = PROTO_REJECT_TYPE;
            } else if (want != (int)len) {
                why = PROTO_REJECT_PAYLOAD_LENGTH;
            } else {
                uint8_t total = (uint8_t)(PROTO_HEADER_LEN + len + PROTO_CRC_LEN);
                if (rx->n < total) {
                    return false;
                }
                uint16_t crc = proto_crc16(&rx->buf[2], (size_t)4u + len);
                uint16_t got = get16(&rx->buf[PROTO_HEADER_LEN + len]);
                if (crc != got) {
                    why = PROTO_REJECT_CRC;
                } else {
                    out->type = rx->buf[3];
                    out->seq = get16(&rx->buf[4]);
                    out->len = len;
                    memset(out->payload, 0, sizeof out->payload);
                    if (len > 0u) {
                        memcpy(out->payload, &rx->buf[PROTO_HEADER_LEN], len);
                    }
                    rx->frames++;
                    rx_drop(rx, total);
                    return true;
                }
            }
        }
        rx->bad_frames++;
        rx->rejects[why]++;
        rx_slide(rx);
    }
    return false;
}

/*
 * Protocol tests: the CRC, the encoder, and the receiver, against test/vectors.txt (read at
 * run time; its path is argv[1]) and against hand-built streams for the resync rules.
 */
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "protocol.h"
#include "unit.h"

/* ---- helpers ---- */

static int hex_nibble(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/* Returns the byte count, or -1 on a malformed hex string. */
static int parse_hex(const char *s, uint8_t *out, size_t cap)
{
    size_t len = strlen(s);
    if (len % 2u != 0u || len / 2u > cap) {
        return -1;
    }
    for (size_t i = 0; i < len / 2u; i++) {
        int hi = hex_nibble(s[2u * i]);
        int lo = hex_nibble(s[2u * i + 1u]);
        if (hi < 0 || lo < 0) {
            return -1;
        }
        out[i] = (uint8_t)(hi * 16 + lo);
    }
    return (int)(len / 2u);
}

typedef struct {
    proto_frame f[16];
    size_t n;
    size_t frame_bytes;
} collected;

/* Feeds bytes one at a time, draining the receiver after each, as the firmware does. */
static void feed(proto_rx *rx, const uint8_t *p, size_t n, collected *c)
{
    for (size_t i = 0; i < n; i++) {
        proto_rx_push(rx, p[i]);
        proto_frame f;
        while (proto_rx_poll(rx, &f)) {
            if (c->n < sizeof c->f / sizeof c->f[0]) {
                c->f[c->n] = f;
            }
            c->n++;
            c->frame_bytes += (size_t)PROTO_HEADER_LEN + f.len + PROTO_CRC_LEN;
        }
    }
}

/* Every byte is accounted for: in a frame, skipped, or held. */
static void check_accounting(const proto_rx *rx, const collected *c, size_t fed)
{
    CHECK_EQ(c->frame_bytes + rx->skipped_bytes + rx->n, fed);
}

static void format_edges(const proto_edge *e, uint8_t n, char *out, size_t cap)
{
    if (n == 0u) {
        snprintf(out, cap, "-");
        return;
    }
    size_t used = 0;
    out[0] = '\0';
    for (uint8_t i = 0; i < n && i < PROTO_MAX_EDGES; i++) {
        int w = snprintf(out + used, cap - used, "%s%u:%u", i ? "," : "", (unsigned)e[i].offset_us,
                         (unsigned)e[i].on);
        if (w < 0 || (size_t)w >= cap - used) {
            return;
        }
        used += (size_t)w;
    }
}

/* ---- vectors ---- */

static unsigned n_frame_vectors, n_bad_vectors, n_stream_vectors;

/* One decoded field of a frame by its vectors.txt name. */
typedef struct {
    const char *name;
    unsigned long long value;
} field;

static size_t decoded_fields(const proto_frame *f, field *out, char *edges0, char *edges1,
                             size_t ecap)
{
    size_t n = 0;
    out[n++] = (field){"type", f->type};
    out[n++] = (field){"seq", f->seq};
    edges0[0] = edges1[0] = '\0';
    switch (f->type) {
    case PROTO_HELLO: {
        proto_hello h;
        proto_unpack_hello(f->payload, &h);
        out[n++] = (field){"protocol", h.protocol};
        out[n++] = (field){"watchdog_periods", h.watchdog_periods};
        out[n++] = (field){"period_us", h.period_us};
        out[n++] = (field){"pressure_limit_counts", h.pressure_limit_counts};
        break;
    }
    case PROTO_SCHEDULE: {
        proto_schedule s;
        proto_unpack_schedule(f->payload, &s);
        out[n++] = (field){"window", s.window};
        out[n++] = (field){"initial", s.initial};
        out[n++] = (field){"n0", s.n[0]};
        out[n++] = (field){"n1", s.n[1]};
        format_edges(s.edge[0], s.n[0], edges0, ecap);
        format_edges(s.edge[1], s.n[1], edges1, ecap);
        break;
    }
    case PROTO_HELLO_ACK: {
        proto_hello_ack a;
        proto_unpack_hello_ack(f->payload, &a);
        out[n++] = (field){"accepted", a.accepted};
        out[n++] = (field){"protocol", a.protocol};
        out[n++] = (field){"firmware_major", a.firmware_major};
        out[n++] = (field){"firmware_minor", a.firmware_minor};
        out[n++] = (field){"adc_bits", a.adc_bits};
        out[n++] = (field){"watchdog_periods", a.watchdog_periods};
        out[n++] = (field){"period_us", a.period_us};
        out[n++] = (field){"pressure_limit_counts", a.pressure_limit_counts};
        break;
    }
    case PROTO_STATUS: {
        proto_status s;
        proto_unpack_status(f->payload, &s);
        out[n++] = (field){"tick", s.tick};
        out[n++] = (field){"board_time_us", s.board_time_us};
        out[n++] = (field){"chamber_counts", s.chamber_counts};
        out[n++] = (field){"supply_counts", s.supply_counts};
        out[n++] = (field){"coils", s.coils};
        out[n++] = (field){"faults", s.faults};
        out[n++] = (field){"last_window", s.last_window};
        out[n++] = (field){"bad_frames", s.bad_frames};
        break;
    }
    default: break;
    }
    return n;
}

/* Re-encodes a decoded frame from its typed struct, not from its raw payload, so a packing
 * bug cannot cancel an unpacking bug. */
static size_t reencode(const proto_frame *f, uint8_t *out)
{
    uint8_t p[PROTO_MAX_PAYLOAD];
    memset(p, 0, sizeof p);
    switch (f->type) {
    case PROTO_HELLO: {
        proto_hello h;
        proto_unpack_hello(f->payload, &h);
        proto_pack_hello(p, &h);
        break;
    }
    case PROTO_SCHEDULE: {
        proto_schedule s;
        proto_unpack_schedule(f->payload, &s);
        proto_pack_schedule(p, &s);
        break;
    }
    case PROTO_HELLO_ACK: {
        proto_hello_ack a;
        proto_unpack_hello_ack(f->payload, &a);
        proto_pack_hello_ack(p, &a);
        break;
    }
    case PROTO_STATUS: {
        proto_status s;
        proto_unpack_status(f->payload, &s);
        proto_pack_status(p, &s);
        break;
    }
    default: break;
    }
    return proto_encode(out, f->type, f->seq, p, f->len);
}

static void vector_frame(const char *name, const uint8_t *bytes, int nbytes, char **kv, int nkv)
{
    n_frame_vectors++;
    CHECK(nbytes >= 8);
    if (nbytes < 8) {
        return;
    }
    proto_dir dir = bytes[3] < 0x80u ? PROTO_DIR_TO_BOARD : PROTO_DIR_TO_HOST;
    proto_dir other = dir == PROTO_DIR_TO_BOARD ? PROTO_DIR_TO_HOST : PROTO_DIR_TO_BOARD;

    proto_rx rx;
    collected c = {0};
    proto_rx_init(&rx, dir);
    feed(&rx, bytes, (size_t)nbytes, &c);
    CHECK_EQ(c.n, 1);
    CHECK_EQ(rx.bad_frames, 0);
    CHECK_EQ(rx.skipped_bytes, 0);
    CHECK_EQ(rx.n, 0);
    check_accounting(&rx, &c, (size_t)nbytes);
    if (c.n != 1u) {
        fprintf(stderr, "  vector %s: not decoded as one frame\n", name);
        return;
    }

    field fields[16];
    char edges0[64], edges1[64];
    size_t nf = decoded_fields(&c.f[0], fields, edges0, edges1, sizeof edges0);
    bool seen[16] = {false};
    for (int k = 0; k < nkv; k++) {
        char *eq = strchr(kv[k], '=');
        CHECK(eq != NULL);
        if (eq == NULL) {
            continue;
        }
        *eq = '\0';
        const char *key = kv[k];
        const char *val = eq + 1;
        if (strcmp(key, "edges0") == 0 || strcmp(key, "edges1") == 0) {
            const char *got = key[5] == '0' ? edges0 : edges1;
            CHECK(c.f[0].type == PROTO_SCHEDULE);
            if (strcmp(got, val) != 0) {
                fprintf(stderr, "  vector %s: %s = %s, decoded %s\n", name, key, val, got);
                CHECK(false);
            }
            continue;
        }
        bool found = false;
        for (size_t i = 0; i < nf; i++) {
            if (strcmp(fields[i].name, key) == 0) {
                found = true;
                seen[i] = true;
                unsigned long long want = strtoull(val, NULL, 10);
                if (fields[i].value != want) {
                    fprintf(stderr, "  vector %s: %s = %llu, decoded %llu\n", name, key, want,
                            fields[i].value);
                }
                CHECK_EQ(fields[i].value, want);
            }
        }
        if (!found) {
            fprintf(stderr, "  vector %s: field %s not in the decoded frame\n", name, key);
        }
        CHECK(found);
    }
    /* The vector names every field of its type: none of the decoder's is left unchecked. */
    for (size_t i = 0; i < nf; i++) {
        if (!seen[i]) {
            fprintf(stderr, "  vector %s: decoded field %s not in the vector\n", name,
                    fields[i].name);
        }
        CHECK(seen[i]);
    }

    uint8_t again[PROTO_MAX_FRAME];
    size_t n = reencode(&c.f[0], again);
    CHECK_EQ(n, (size_t)nbytes);
    CHECK(n == (size_t)nbytes && memcmp(again, bytes, n) == 0);

    /* The other direction's receiver does not take it: wrong type for it. */
    proto_rx_init(&rx, other);
    collected c2 = {0};
    feed(&rx, bytes, (size_t)nbytes, &c2);
    CHECK_EQ(c2.n, 0);
    CHECK_EQ(rx.rejects[PROTO_REJECT_TYPE], 1);
}

static void vector_bad(const char *name, const uint8_t *bytes, int nbytes, const char *reason)
{
    n_bad_vectors++;
    proto_reject want;
    if (strcmp(reason, "crc") == 0) {
        want = PROTO_REJECT_CRC;
    } else if (strcmp(reason, "length") == 0) {
        want = PROTO_REJECT_LENGTH;
    } else if (strcmp(reason, "payload_length") == 0) {
        want = PROTO_REJECT_PAYLOAD_LENGTH;
    } else if (strcmp(reason, "type") == 0) {
        want = PROTO_REJECT_TYPE;
    } else {
        fprintf(stderr, "  vector %s: unknown reason %s\n", name, reason);
        CHECK(false);
        return;
    }
    /* Rejected by both receivers; for the reason, the one of the direction its type claims. */
    for (int d = 0; d < 2; d++) {
        proto_dir dir = d == 0 ? PROTO_DIR_TO_BOARD : PROTO_DIR_TO_HOST;
        proto_rx rx;
        collected c = {0};
        proto_rx_init(&rx, dir);
        feed(&rx, bytes, (size_t)nbytes, &c);
        CHECK_EQ(c.n, 0);
        CHECK(rx.bad_frames >= 1u);
        check_accounting(&rx, &c, (size_t)nbytes);
        bool own = nbytes >= 4 && ((bytes[3] < 0x80u) == (dir == PROTO_DIR_TO_BOARD));
        if (own) {
            if (rx.rejects[want] != 1u) {
                fprintf(stderr, "  vector %s: not rejected for %s\n", name, reason);
            }
            CHECK_EQ(rx.rejects[want], 1);
        }
    }
}

static void vector_stream(const char *name, const uint8_t *bytes, int nbytes, const char *list)
{
    n_stream_vectors++;
    uint32_t want[16];
    size_t nwant = 0;
    const char *p = list;
    while (*p != '\0' && nwant < 16u) {
        char *end;
        want[nwant++] = (uint32_t)strtoul(p, &end, 10);
        p = *end == ',' ? end + 1 : end;
        if (end == p && *p != '\0') {
            break;
        }
    }
    proto_rx rx;
    collected c = {0};
    proto_rx_init(&rx, PROTO_DIR_TO_HOST);
    feed(&rx, bytes, (size_t)nbytes, &c);
    check_accounting(&rx, &c, (size_t)nbytes);
    if (c.n != nwant) {
        fprintf(stderr, "  vector %s: %zu frames, want %zu\n", name, c.n, nwant);
    }
    CHECK_EQ(c.n, nwant);
    for (size_t i = 0; i < c.n && i < nwant; i++) {
        CHECK_EQ(c.f[i].type, PROTO_STATUS);
        proto_status s;
        proto_unpack_status(c.f[i].payload, &s);
        CHECK_EQ(s.tick, want[i]);
    }
}

static void test_vectors(const char *path)
{
    FILE *fp = fopen(path, "r");
    CHECK(fp != NULL);
    if (fp == NULL) {
        fprintf(stderr, "cannot open %s\n", path);
        return;
    }
    char line[1024];
    while (fgets(line, sizeof line, fp) != NULL) {
        char *tok[40];
        int nt = 0;
        for (char *t = strtok(line, " \t\r\n"); t != NULL && nt < 40; t = strtok(NULL, " \t\r\n")) {
            tok[nt++] = t;
        }
        if (nt == 0 || tok[0][0] == '#') {
            continue;
        }
        CHECK(nt >= 3);
        if (nt < 3) {
            continue;
        }
        uint8_t bytes[512];
        int nb = parse_hex(tok[2], bytes, sizeof bytes);
        CHECK(nb > 0);
        if (nb <= 0) {
            continue;
        }
        if (strcmp(tok[0], "frame") == 0) {
            vector_frame(tok[1], bytes, nb, &tok[3], nt - 3);
        } else if (strcmp(tok[0], "bad") == 0) {
            CHECK(nt == 4 && strncmp(tok[3], "reason=", 7) == 0);
            if (nt == 4) {
                vector_bad(tok[1], bytes, nb, tok[3] + 7);
            }
        } else if (strcmp(tok[0], "stream") == 0) {
            CHECK(nt == 4 && strncmp(tok[3], "frames=", 7) == 0);
            if (nt == 4) {
                vector_stream(tok[1], bytes, nb, tok[3] + 7);
            }
        } else {
            fprintf(stderr, "unknown vector kind %s\n", tok[0]);
            CHECK(false);
        }
    }
    fclose(fp);
    /* A missing or emptied file must not pass quietly. */
    CHECK(n_frame_vectors > 0u);
    CHECK(n_bad_vectors > 0u);
    CHECK(n_stream_vectors > 0u);
    printf("vectors: %u frame, %u bad, %u stream\n", n_frame_vectors, n_bad_vectors,
           n_stream_vectors);
}

/* ---- CRC and encoder ---- */

static void test_crc_check_value(void)
{
    const uint8_t s[] = {'1', '2', '3', '4', '5', '6', '7', '8', '9'};
    CHECK_EQ(proto_crc16(s, sizeof s), 0x29B1u);
    CHECK_EQ(proto_crc16(s, 0), 0xFFFFu);
}

/* The bytewise CRC against the definition, bit by bit, over every single byte from every
 * register value's neighbourhood and over random-ish strings. */
static uint16_t crc_bitwise(uint16_t crc, const uint8_t *p, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        crc ^= (uint16_t)(p[i] << 8);
        for (int b = 0; b < 8; b++) {
            uint32_t w = (uint32_t)crc << 1;
            crc = (uint16_t)(((crc & 0x8000u) != 0u ? (w ^ 0x1021u) : w) & 0xFFFFu);
        }
    }
    return crc;
}

static void test_crc_matches_definition(void)
{
    unsigned mismatches = 0;
    for (uint32_t c = 0; c < 0x10000u; c += 7u) {
        for (uint32_t byte = 0; byte < 256u; byte++) {
            uint8_t b = (uint8_t)byte;
            if (proto_crc16_update((uint16_t)c, b) != crc_bitwise((uint16_t)c, &b, 1)) {
                mismatches++;
            }
        }
    }
    CHECK_EQ(mismatches, 0);
    uint8_t buf[PROTO_MAX_FRAME];
    uint32_t x = 12345;
    for (int round = 0; round < 1000; round++) {
        for (size_t i = 0; i < sizeof buf; i++) {
            x = x * 1103515245u + 12345u;
            buf[i] = (uint8_t)(x >> 16);
        }
        size_t n = (size_t)round % sizeof buf;
        CHECK_EQ(proto_crc16(buf, n), crc_bitwise(0xFFFFu, buf, n));
    }
}

static void test_encode_limits(void)
{
    uint8_t out[PROTO_MAX_FRAME];
    uint8_t p[PROTO_MAX_PAYLOAD + 1] = {0};
    CHECK_EQ(proto_encode(out, PROTO_STATUS, 1, p, PROTO_MAX_PAYLOAD + 1u), 0);
    CHECK_EQ(proto_encode(out, PROTO_STOP, 9, NULL, 0), 8);
    CHECK_EQ(proto_encode(out, 0x7E, 0, p, PROTO_MAX_PAYLOAD), PROTO_MAX_FRAME);
}

/* ---- receiver ---- */

static size_t stop_frame(uint8_t *out, uint16_t seq)
{
    return proto_encode(out, PROTO_STOP, seq, NULL, 0);
}

static size_t hello_frame(uint8_t *out, uint16_t seq)
{
    proto_hello h = {1, 2, 5000, 900};
    uint8_t p[PROTO_LEN_HELLO];
    proto_pack_hello(p, &h);
    return proto_encode(out, PROTO_HELLO, seq, p, PROTO_LEN_HELLO);
}

static void test_noise_and_lone_sync_are_skipped_not_bad(void)
{
    uint8_t s[64];
    size_t n = 0;
    s[n++] = 0x00;
    s[n++] = 0xA5; /* lone sync0 bytes: each slides onto the next 0xA5 */
    s[n++] = 0xA5; /* and the last one onto the frame's own */
    n += stop_frame(&s[n], 4);
    proto_rx rx;
    collected c = {0};
    proto_rx_init(&rx, PROTO_DIR_TO_BOARD);
    feed(&rx, s, n, &c);
    CHECK_EQ(c.n, 1);
    CHECK_EQ(c.f[0].type, PROTO_STOP);
    CHECK_EQ(c.f[0].seq, 4);
    CHECK_EQ(rx.skipped_bytes, 3);
    CHECK_EQ(rx.bad_frames, 0);
    check_accounting(&rx, &c, n);
}

static void test_bad_header_rejected_at_once(void)
{
    /* LEN 49 is rejected when LEN arrives, TYPE when TYPE arrives, not after 56 bytes. */
    proto_rx rx;
    proto_rx_init(&rx, PROTO_DIR_TO_BOARD);
    const uint8_t a[] = {0xA5, 0x5A, 49};
    collected c = {0};
    feed(&rx, a, sizeof a, &c);
    CHECK_EQ(rx.rejects[PROTO_REJECT_LENGTH], 1);
    CHECK_EQ(rx.n, 0);
    const uint8_t b[] = {0xA5, 0x5A, 0, 0x82}; /* a STATUS type sent to the board */
    feed(&rx, b, sizeof b, &c);
    CHECK_EQ(rx.rejects[PROTO_REJECT_TYPE], 1);
    const uint8_t d[] = {0xA5, 0x5A, 5, PROTO_HELLO};
    feed(&rx, d, sizeof d, &c);
    CHECK_EQ(rx.rejects[PROTO_REJECT_PAYLOAD_LENGTH], 1);
    CHECK_EQ(rx.bad_frames, 3);
    CHECK_EQ(c.n, 0);
    check_accounting(&rx, &c, sizeof a + sizeof b + sizeof d);
}

static void test_frames_inside_rejected_frame(void)
{
    /* A corrupt SCHEDULE header (39 bytes expected) whose body holds a STOP and a HELLO:
     * when its CRC fails, both are found in the bytes already held, and the bytes between
     * and after them are skipped. The 39th byte completes both frames at once. */
    uint8_t s[39];
    size_t n = 0;
    s[n++] = 0xA5;
    s[n++] = 0x5A;
    s[n++] = PROTO_LEN_SCHEDULE;
    s[n++] = PROTO_SCHEDULE;
    s[n++] = 0x11;
    n += stop_frame(&s[n], 21);
    s[n++] = 0x33;
    n += hello_frame(&s[n], 22);
    while (n < sizeof s) {
        s[n++] = 0x44;
    }
    proto_rx rx;
    collected c = {0};
    proto_rx_init(&rx, PROTO_DIR_TO_BOARD);
    feed(&rx, s, sizeof s - 1u, &c);
    CHECK_EQ(c.n, 0); /* held until the outer candidate completes */
    feed(&rx, &s[sizeof s - 1u], 1, &c);
    CHECK_EQ(c.n, 2);
    CHECK_EQ(c.f[0].type, PROTO_STOP);
    CHECK_EQ(c.f[0].seq, 21);
    CHECK_EQ(c.f[1].type, PROTO_HELLO);
    CHECK_EQ(c.f[1].seq, 22);
    CHECK_EQ(rx.rejects[PROTO_REJECT_CRC], 1);
    CHECK_EQ(rx.bad_frames, 1);
    /* the 5 header bytes before the STOP, the 0x33 before the HELLO, the filler after it */
    CHECK_EQ(rx.skipped_bytes, 5u + 1u + (sizeof s - 5u - 8u - 1u - 14u));
    check_accounting(&rx, &c, sizeof s);
}

static void test_partial_frame_inside_rejected_frame_completes_later(void)
{
    /* A real frame begins inside a rejected one and ends after it: it completes with the
     * bytes that follow. */
    uint8_t hello[PROTO_MAX_FRAME];
    size_t hn = hello_frame(hello, 5);
    uint8_t s[64];
    size_t n = 0;
    const uint8_t bogus[] = {0xA5, 0x5A, PROTO_LEN_HELLO, PROTO_HELLO, 0, 0, 1, 2, 3};
    memcpy(s, bogus, sizeof bogus);
    n = sizeof bogus;
    memcpy(&s[n], hello, hn);
    n += hn;
    proto_rx rx;
    collected c = {0};
    proto_rx_init(&rx, PROTO_DIR_TO_BOARD);
    feed(&rx, s, n, &c);
    CHECK_EQ(c.n, 1);
    CHECK_EQ(c.f[0].seq, 5);
    CHECK_EQ(rx.bad_frames, 1);
    CHECK_EQ(rx.skipped_bytes, sizeof bogus);
    check_accounting(&rx, &c, n);
}

static void test_push_without_poll_never_overflows(void)
{
    proto_rx rx;
    proto_rx_init(&rx, PROTO_DIR_TO_BOARD);
    /* A valid header that holds bytes, pushed far past the buffer without polling. */
    const uint8_t h[] = {0xA5, 0x5A, PROTO_LEN_SCHEDULE, PROTO_SCHEDULE};
    for (size_t i = 0; i < 200u; i++) {
        proto_rx_push(&rx, h[i % sizeof h]);
        CHECK(rx.n <= PROTO_MAX_FRAME);
    }
    collected c = {0};
    proto_frame f;
    while (proto_rx_poll(&rx, &f)) {
        c.n++;
        c.frame_bytes += (size_t)PROTO_HEADER_LEN + f.len + PROTO_CRC_LEN;
    }
    check_accounting(&rx, &c, 200);
}

int main(int argc, char **argv)
{
    if (argc < 2) {
        fprintf(stderr, "usage: %s test/vectors.txt\n", argv[0]);
        return 2;
    }
    RUN(test_crc_check_value);
    RUN(test_crc_matches_definition);
    RUN(test_encode_limits);
    test_vectors(argv[1]);
    RUN(test_noise_and_lone_sync_are_skipped_not_bad);
    RUN(test_bad_header_rejected_at_once);
    RUN(test_frames_inside_rejected_frame);
    RUN(test_partial_frame_inside_rejected_frame_completes_later);
    RUN(test_push_without_poll_never_overflows);
    return unit_report("test_protocol");
}

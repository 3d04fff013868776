/*
 * board_script: the firmware's board.c and protocol.c driven by a line-based script on stdin,
 * printing one line per observable event on stdout. The same script drives the Rust core
 * (frsba_bridge::board::BoardCore, shared/bridge/tests/firmware_differential.rs), which prints
 * the same lines, so the two implementations of docs/hardware.md's rules are compared
 * transcript against transcript.
 *
 * Script (one command a line; blank lines and lines starting with '#' are ignored; numbers
 * are decimal, or hex with 0x):
 *   hello <wd> <period_us> <limit> [<protocol>]   a HELLO frame (protocol 1 by default)
 *   schedule <window> <initial> <n0> <n1> [<off>:<on> ...]
 *                          a SCHEDULE frame with these raw fields; up to 8 edge slots, the
 *                          charging valve's 4 then the exhaust valve's 4, omitted ones 0:0
 *   stop                   a STOP frame
 *   frame <hex>            raw bytes into the board's receiver
 *   tick <chamber> <supply> <board_time_us>
 *                          the next tick: its window starts and its STATUS is sampled with
 *                          these readings (the firmware's board_tick_begin + _sample at once)
 *   at <offset_us>         time moves on to offset_us in the current window and the coils are
 *                          printed (time never goes back: an earlier offset is "now"; never
 *                          past the period either)
 *   coils                  the coils now and at the window's end if nothing else arrives
 *   counters               the board's and its receiver's counters
 * hello, schedule and stop are encoded with a running SEQ and fed to the receiver like frame's
 * bytes; frames arrive "now" in the current window, which a tick resets to 0.
 *
 * Output:
 *   ack accepted=A protocol=P firmware=M.m adc_bits=B watchdog_periods=W period_us=U limit=L
 *                          a HELLO_ACK (one per HELLO the receiver completes)
 *   rx at=T coils=C bad_frames=N       after every hello/schedule/stop/frame line
 *   status tick=.. time_us=.. chamber=.. supply=.. coils=C faults=0xFF last_window=W|none
 *          bad_frames=N    a tick's STATUS
 *   at T coils=C
 *   coils at=T now=C end=C
 *   counters accepted=.. late=.. far=.. malformed=.. refused=.. rx_frames=.. rx_skipped=..
 *            rx_length=.. rx_type=.. rx_payload_length=.. rx_crc=.. rx_held=..
 * Coils are the STATUS bits: 1 charging, 2 exhaust. rx_frames counts every frame with a good
 * CRC, a malformed SCHEDULE included.
 *
 * The one rule of the script: an accepted HELLO starts tick 0 at its receipt, and the next
 * command must be `tick` (tick 0's STATUS). On the board, tick 0's conversion ends ~210 us
 * after the HELLO; the Rust core's caller ticks at once. A frame or a coil query in between is
 * a script error (exit 2), so both sides are only ever compared where both are defined.
 */
#include <ctype.h>
#include <errno.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "board.h"
#include "protocol.h"

#define MAX_LINE 4096
#define MAX_TOKENS 16

static board_t board;
static proto_rx rx;
static uint16_t host_seq;
static uint32_t next_tick;   /* the tick number the next `tick` starts */
static uint16_t now_us;      /* the offset into the current window */
static bool await_tick0;     /* an accepted HELLO's tick 0 has not been sampled yet */
static unsigned line_no;

static void die(const char *what, const char *detail)
{
    fprintf(stderr, "board_script: line %u: %s%s%s\n", line_no, what, detail ? ": " : "",
            detail ? detail : "");
    exit(2);
}

static unsigned long parse_num(const char *s, unsigned long max)
{
    char *end = NULL;
    errno = 0;
    unsigned long v = strtoul(s, &end, 0);
    if (errno != 0 || end == s || *end != '\0' || s[0] == '-' || v > max) {
        die("bad number", s);
    }
    return v;
}

static void need_tick0_done(void)
{
    if (await_tick0) {
        die("an accepted HELLO must be followed by `tick`", NULL);
    }
}

/* Brings the edges due by now onto the coils, as the firmware's Timer1 does by itself. */
static void catch_up(void)
{
    (void)board_edges_due(&board, now_us);
}

static void on_frame(const proto_frame *f)
{
    need_tick0_done();
    catch_up();
    board_reply r;
    board_on_frame(&board, f, now_us, &r);
    if (r.send_ack) {
        printf("ack accepted=%u protocol=%u firmware=%u.%u adc_bits=%u watchdog_periods=%u "
               "period_us=%u limit=%u\n",
               (unsigned)r.ack.accepted, (unsigned)r.ack.protocol,
               (unsigned)r.ack.firmware_major, (unsigned)r.ack.firmware_minor,
               (unsigned)r.ack.adc_bits, (unsigned)r.ack.watchdog_periods,
               (unsigned)r.ack.period_us, (unsigned)r.ack.pressure_limit_counts);
    }
    if (r.restart_clock) {
        next_tick = 0;
        await_tick0 = true;
    }
}

/* Bytes into the receiver, every frame they complete to the board, then the line's summary. */
static void feed(const uint8_t *bytes, size_t n)
{
    need_tick0_done();
    uint16_t at = now_us;
    for (size_t i = 0; i < n; i++) {
        uint16_t bad_before = rx.bad_frames;
        proto_frame f;
        proto_rx_push(&rx, bytes[i]);
        while (proto_rx_poll(&rx, &f)) {
            on_frame(&f);
        }
        board_count_rx_rejects(&board, (uint16_t)(rx.bad_frames - bad_before));
    }
    printf("rx at=%u coils=%u bad_frames=%u\n", (unsigned)at, (unsigned)board.coils,
           (unsigned)board.bad_frames);
}

static void send(uint8_t type, const uint8_t *payload, uint8_t len)
{
    uint8_t buf[PROTO_MAX_FRAME];
    size_t n = proto_encode(buf, type, host_seq++, payload, len);
    feed(buf, n);
}

static void cmd_hello(char **tok, int n)
{
    if (n != 4 && n != 5) {
        die("usage: hello <wd> <period_us> <limit> [<protocol>]", NULL);
    }
    proto_hello h;
    h.watchdog_periods = (uint8_t)parse_num(tok[1], 0xFFu);
    h.period_us = (uint16_t)parse_num(tok[2], 0xFFFFu);
    h.pressure_limit_counts = (uint16_t)parse_num(tok[3], 0xFFFFu);
    h.protocol = n == 5 ? (uint8_t)parse_num(tok[4], 0xFFu) : (uint8_t)PROTO_VERSION;
    uint8_t p[PROTO_LEN_HELLO];
    proto_pack_hello(p, &h);
    send(PROTO_HELLO, p, PROTO_LEN_HELLO);
}

static void cmd_schedule(char **tok, int n)
{
    if (n < 5 || n > 13) {
        die("usage: schedule <window> <initial> <n0> <n1> [<off>:<on> x up to 8]", NULL);
    }
    proto_schedule s;
    memset(&s, 0, sizeof s);
    s.window = (uint32_t)parse_num(tok[1], 0xFFFFFFFFul);
    s.initial = (uint8_t)parse_num(tok[2], 0xFFu);
    s.n[0] = (uint8_t)parse_num(tok[3], 0xFFu);
    s.n[1] = (uint8_t)parse_num(tok[4], 0xFFu);
    for (int i = 5; i < n; i++) {
        char *colon = strchr(tok[i], ':');
        if (colon == NULL) {
            die("an edge slot is <off>:<on>", tok[i]);
        }
        *colon = '\0';
        int slot = i - 5;
        proto_edge *e = &s.edge[slot / 4][slot % 4];
        e->offset_us = (uint16_t)parse_num(tok[i], 0xFFFFu);
        e->on = (uint8_t)parse_num(colon + 1, 0xFFu);
    }
    uint8_t p[PROTO_LEN_SCHEDULE];
    proto_pack_schedule(p, &s);
    send(PROTO_SCHEDULE, p, PROTO_LEN_SCHEDULE);
}

static int hex_digit(char c)
{
    if (c >= '0' && c <= '9') {
        return c - '0';
    }
    c = (char)tolower((unsigned char)c);
    if (c >= 'a' && c <= 'f') {
        return c - 'a' + 10;
    }
    return -1;
}

static void cmd_frame(char **tok, int n)
{
    static uint8_t bytes[MAX_LINE / 2];
    size_t len = 0;
    /* The hex may be split over several tokens. */
    for (int t = 1; t < n; t++) {
        size_t k = strlen(tok[t]);
        if (k % 2u != 0u) {
            die("odd number of hex digits", tok[t]);
        }
        for (size_t i = 0; i < k; i += 2u) {
            int hi = hex_digit(tok[t][i]);
            int lo = hex_digit(tok[t][i + 1u]);
            if (hi < 0 || lo < 0) {
                die("not hex", tok[t]);
            }
            bytes[len++] = (uint8_t)(hi * 16 + lo);
        }
    }
    feed(bytes, len);
}

static void cmd_tick(char **tok, int n)
{
    if (n != 4) {
        die("usage: tick <chamber> <supply> <board_time_us>", NULL);
    }
    uint16_t chamber = (uint16_t)parse_num(tok[1], 0xFFFFu);
    uint16_t supply = (uint16_t)parse_num(tok[2], 0xFFFFu);
    uint32_t time_us = (uint32_t)parse_num(tok[3], 0xFFFFFFFFul);
    proto_status st;
    board_on_tick(&board, next_tick, chamber, supply, time_us, &st);
    next_tick = st.tick + 1u;
    now_us = 0;
    await_tick0 = false;
    char lw[16];
    if (st.last_window == PROTO_NO_WINDOW) {
        snprintf(lw, sizeof lw, "none");
    } else {
        snprintf(lw, sizeof lw, "%lu", (unsigned long)st.last_window);
    }
    printf("status tick=%lu time_us=%lu chamber=%u supply=%u coils=%u faults=0x%02x "
           "last_window=%s bad_frames=%u\n",
           (unsigned long)st.tick, (unsigned long)st.board_time_us, (unsigned)st.chamber_counts,
           (unsigned)st.supply_counts, (unsigned)st.coils, (unsigned)st.faults, lw,
           (unsigned)st.bad_frames);
}

static void cmd_at(char **tok, int n)
{
    if (n != 2) {
        die("usage: at <offset_us>", NULL);
    }
    need_tick0_done();
    unsigned long at = parse_num(tok[1], 0xFFFFFFFFul);
    unsigned long period = board_period_us(&board);
    if (at > period) {
        at = period;
    }
    if (at > now_us) {
        now_us = (uint16_t)at;
    }
    catch_up();
    printf("at %u coils=%u\n", (unsigned)now_us, (unsigned)board.coils);
}

static void cmd_coils(int n)
{
    if (n != 1) {
        die("usage: coils", NULL);
    }
    need_tick0_done();
    catch_up();
    board_t copy = board;
    (void)board_edges_due(&copy, 0xFFFFu);
    printf("coils at=%u now=%u end=%u\n", (unsigned)now_us, (unsigned)board.coils,
           (unsigned)copy.coils);
}

static void cmd_counters(int n)
{
    if (n != 1) {
        die("usage: counters", NULL);
    }
    printf("counters accepted=%lu late=%lu far=%lu malformed=%lu refused=%lu rx_frames=%lu "
           "rx_skipped=%lu rx_length=%lu rx_type=%lu rx_payload_length=%lu rx_crc=%lu "
           "rx_held=%u\n",
           (unsigned long)board.schedules_accepted, (unsigned long)board.rejected_late,
           (unsigned long)board.rejected_far, (unsigned long)board.rejected_malformed,
           (unsigned long)board.rejected_refused, (unsigned long)rx.frames,
           (unsigned long)rx.skipped_bytes, (unsigned long)rx.rejects[PROTO_REJECT_LENGTH],
           (unsigned long)rx.rejects[PROTO_REJECT_TYPE],
           (unsigned long)rx.rejects[PROTO_REJECT_PAYLOAD_LENGTH],
           (unsigned long)rx.rejects[PROTO_REJECT_CRC], (unsigned)rx.n);
}

int main(void)
{
    static char line[MAX_LINE];
    board_init(&board);
    proto_rx_init(&rx, PROTO_DIR_TO_BOARD);
    while (fgets(line, sizeof line, stdin) != NULL) {
        line_no++;
        if (strchr(line, '\n') == NULL && !feof(stdin)) {
            die("line too long", NULL);
        }
        const char *first = line + strspn(line, " \t\r\n");
        if (*first == '#' || *first == '\0') {
            continue;
        }
        char *tok[MAX_TOKENS];
        int n = 0;
        for (char *t = strtok(line, " \t\r\n"); t != NULL; t = strtok(NULL, " \t\r\n")) {
            if (n == MAX_TOKENS) {
                die("too many fields", NULL);
            }
            tok[n++] = t;
        }
        const char *c = tok[0];
        if (strcmp(c, "hello") == 0) {
            cmd_hello(tok, n);
        } else if (strcmp(c, "schedule") == 0) {
            cmd_schedule(tok, n);
        } else if (strcmp(c, "stop") == 0) {
            if (n != 1) {
                die("usage: stop", NULL);
            }
            send(PROTO_STOP, NULL, 0);
        } else if (strcmp(c, "frame") == 0) {
            cmd_frame(tok, n);
        } else if (strcmp(c, "tick") == 0) {
            cmd_tick(tok, n);
        } else if (strcmp(c, "at") == 0) {
            cmd_at(tok, n);
        } else if (strcmp(c, "coils") == 0) {
            cmd_coils(n);
        } else if (strcmp(c, "counters") == 0) {
            cmd_counters(n);
        } else {
            die("unknown command", c);
        }
    }
    return 0;
}

/*
 * Board logic tests: the rules of docs/hardware.md ("The board's rules" and the host → board
 * frames), each by its own scenario, on the same board.c the firmware runs.
 */
#include <stdbool.h>
#include <stdint.h>
#include <string.h>

#include "board.h"
#include "protocol.h"
#include "unit.h"

#define CHG BOARD_COIL_CHARGING
#define EXH BOARD_COIL_EXHAUST

/* ---- frame builders ---- */

static proto_frame frame_of(uint8_t type, const uint8_t *payload, uint8_t len)
{
    proto_frame f;
    memset(&f, 0, sizeof f);
    f.type = type;
    f.len = len;
    if (len > 0u) {
        memcpy(f.payload, payload, len);
    }
    return f;
}

static board_reply hello_full(board_t *b, uint8_t protocol, uint8_t wd, uint16_t period,
                              uint16_t limit)
{
    proto_hello h = {protocol, wd, period, limit};
    uint8_t p[PROTO_LEN_HELLO];
    proto_pack_hello(p, &h);
    proto_frame f = frame_of(PROTO_HELLO, p, PROTO_LEN_HELLO);
    board_reply r;
    board_on_frame(b, &f, 0, &r);
    return r;
}

static void hello(board_t *b, uint8_t wd, uint16_t period, uint16_t limit)
{
    board_reply r = hello_full(b, 1, wd, period, limit);
    CHECK(r.send_ack);
    CHECK_EQ(r.ack.accepted, 1);
    CHECK(r.restart_clock);
}

typedef struct {
    uint16_t offset_us;
    uint8_t on;
} edge;

static proto_schedule sched_of(uint32_t window, uint8_t initial, const edge *e0, uint8_t n0,
                               const edge *e1, uint8_t n1)
{
    proto_schedule s;
    memset(&s, 0, sizeof s);
    s.window = window;
    s.initial = initial;
    s.n[0] = n0;
    s.n[1] = n1;
    for (uint8_t i = 0; i < n0 && i < PROTO_MAX_EDGES; i++) {
        s.edge[0][i].offset_us = e0[i].offset_us;
        s.edge[0][i].on = e0[i].on;
    }
    for (uint8_t i = 0; i < n1 && i < PROTO_MAX_EDGES; i++) {
        s.edge[1][i].offset_us = e1[i].offset_us;
        s.edge[1][i].on = e1[i].on;
    }
    return s;
}

/* Sends a schedule at offset_us into the running window; returns whether it was accepted. */
static bool send_raw(board_t *b, const proto_schedule *s, uint16_t offset_us)
{
    uint8_t p[PROTO_LEN_SCHEDULE];
    proto_pack_schedule(p, s);
    proto_frame f = frame_of(PROTO_SCHEDULE, p, PROTO_LEN_SCHEDULE);
    uint32_t before = b->schedules_accepted;
    board_reply r;
    board_on_frame(b, &f, offset_us, &r);
    CHECK(!r.send_ack);
    CHECK(!r.restart_clock);
    return b->schedules_accepted == before + 1u;
}

/* A schedule holding `initial` for the whole window. */
static bool send_hold(board_t *b, uint32_t window, uint8_t initial, uint16_t offset_us)
{
    proto_schedule s = sched_of(window, initial, NULL, 0, NULL, 0);
    return send_raw(b, &s, offset_us);
}

static void stop(board_t *b)
{
    proto_frame f = frame_of(PROTO_STOP, NULL, 0);
    board_reply r;
    board_on_frame(b, &f, 0, &r);
    CHECK(!r.send_ack);
}

static proto_status tick(board_t *b, uint32_t t, uint16_t chamber)
{
    proto_status st;
    board_on_tick(b, t, chamber, 555, 1000u * t, &st);
    CHECK_EQ(st.tick, t);
    CHECK_EQ(st.chamber_counts, chamber);
    CHECK_EQ(st.supply_counts, 555);
    CHECK_EQ(st.coils, b->coils);
    return st;
}

/* ---- unconfigured ---- */

static void test_unconfigured(void)
{
    board_t b;
    board_init(&b);
    CHECK_EQ(board_period_us(&b), 5000);
    CHECK_EQ(b.coils, 0);
    for (uint32_t t = 0; t < 4u; t++) {
        proto_status st = tick(&b, t, 100);
        CHECK_EQ(st.coils, 0);
        CHECK_EQ(st.faults, PROTO_FAULT_UNCONFIGURED); /* and not WATCHDOG */
        CHECK_EQ(st.last_window, PROTO_NO_WINDOW);
        CHECK_EQ(st.bad_frames, 0);
    }
    /* A schedule before any HELLO is refused and counted, and opens nothing. */
    CHECK(!send_hold(&b, 4, CHG | EXH, 0));
    CHECK(!send_hold(&b, 3, CHG | EXH, 0));
    CHECK_EQ(b.coils, 0);
    proto_status st = tick(&b, 4, 100);
    CHECK_EQ(st.coils, 0);
    CHECK_EQ(st.faults, PROTO_FAULT_UNCONFIGURED | PROTO_FAULT_RX_ERROR);
    CHECK_EQ(st.bad_frames, 2);
    CHECK_EQ(b.rejected_refused, 2);
    /* A STOP before the HELLO latches too. */
    stop(&b);
    st = tick(&b, 5, 100);
    CHECK_EQ(st.faults, PROTO_FAULT_UNCONFIGURED | PROTO_FAULT_STOPPED);
    CHECK_EQ(st.coils, 0);
    CHECK_EQ(board_period_us(&b), 5000);
}

/* ---- HELLO ---- */

static void test_hello_accepted(void)
{
    board_t b;
    board_init(&b);
    tick(&b, 0, 0);
    tick(&b, 1, 0);
    board_reply r = hello_full(&b, 1, 3, 2500, 800);
    CHECK(r.send_ack);
    CHECK_EQ(r.ack.accepted, 1);
    CHECK_EQ(r.ack.protocol, 1);
    CHECK_EQ(r.ack.firmware_major, BOARD_FIRMWARE_MAJOR);
    CHECK_EQ(r.ack.firmware_minor, BOARD_FIRMWARE_MINOR);
    CHECK_EQ(r.ack.adc_bits, 10);
    CHECK_EQ(r.ack.watchdog_periods, 3);
    CHECK_EQ(r.ack.period_us, 2500);
    CHECK_EQ(r.ack.pressure_limit_counts, 800);
    CHECK(r.restart_clock);
    CHECK_EQ(r.period_us, 2500);
    CHECK_EQ(board_period_us(&b), 2500);
    CHECK_EQ(b.tick, 0);
    CHECK_EQ(b.coils, 0);
    /* Tick 0 is the HELLO's: no schedule yet, so the watchdog holds the coils off. */
    proto_status st = tick(&b, 0, 0);
    CHECK_EQ(st.faults, PROTO_FAULT_WATCHDOG);
    CHECK_EQ(st.last_window, PROTO_NO_WINDOW);
    CHECK_EQ(st.coils, 0);

    /* The field limits themselves are accepted. */
    board_init(&b);
    hello(&b, 1, 1000, 0);
    board_init(&b);
    hello(&b, 50, 20000, 0xFFFF);

    /* A HELLO while running restarts: coils off, tick 0, no window. */
    board_init(&b);
    hello(&b, 2, 5000, 900);
    CHECK(send_hold(&b, 0, CHG, 0));
    tick(&b, 1, 0);
    CHECK(send_hold(&b, 1, CHG, 10));
    CHECK_EQ(b.coils, CHG);
    hello(&b, 2, 5000, 900);
    CHECK_EQ(b.coils, 0);
    st = tick(&b, 0, 0);
    CHECK_EQ(st.tick, 0);
    CHECK_EQ(st.last_window, PROTO_NO_WINDOW);
    CHECK_EQ(st.coils, 0);
    /* ...and the old schedule does not come back at tick 1. */
    st = tick(&b, 1, 0);
    CHECK_EQ(st.coils, 0);
}

static void test_hello_refused_changes_nothing(void)
{
    struct {
        uint8_t protocol, wd;
        uint16_t period;
    } bad[] = {
        {0, 2, 5000}, {2, 2, 5000}, {0xFF, 2, 5000}, {1, 0, 5000},  {1, 51, 5000},
        {1, 255, 5000}, {1, 2, 999}, {1, 2, 20001}, {1, 2, 0},     {1, 2, 0xFFFF},
    };
    for (int state = 0; state < 3; state++) {
        for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
            board_t b;
            board_init(&b);
            if (state >= 1) {
                /* running, charging on, with a kept next window */
                hello(&b, 4, 4000, 700);
                CHECK(send_hold(&b, 0, CHG, 0));
                tick(&b, 1, 10);
                CHECK(send_hold(&b, 1, CHG, 0));
                CHECK(send_hold(&b, 2, EXH, 0));
                CHECK_EQ(b.coils, CHG);
            }
            if (state == 2) {
                stop(&b);
            }
            board_t before;
            memcpy(&before, &b, sizeof b);
            board_reply r = hello_full(&b, bad[i].protocol, bad[i].wd, bad[i].period, 100);
            CHECK(memcmp(&before, &b, sizeof b) == 0);
            CHECK(r.send_ack);
            CHECK(!r.restart_clock);
            CHECK_EQ(r.ack.accepted, 0);
            CHECK_EQ(r.ack.protocol, 1);
            CHECK_EQ(r.ack.adc_bits, 10);
            if (state == 0) {
                /* in force while unconfigured: the defaults */
                CHECK_EQ(r.ack.watchdog_periods, 2);
                CHECK_EQ(r.ack.period_us, 5000);
                CHECK_EQ(r.ack.pressure_limit_counts, 0xFFFF);
            } else {
                CHECK_EQ(r.ack.watchdog_periods, 4);
                CHECK_EQ(r.ack.period_us, 4000);
                CHECK_EQ(r.ack.pressure_limit_counts, 700);
            }
        }
    }
}

/* ---- watchdog ---- */

static void test_watchdog_exact_tick(void)
{
    for (uint8_t wd = 1; wd <= 50u; wd++) {
        board_t b;
        board_init(&b);
        hello(&b, wd, 5000, 0xFFFF);
        tick(&b, 0, 0);
        /* Window 1: charging on at the start, exhaust on at 1000, charging off at 2000:
         * the final state (exhaust only) differs from the initial one. */
        edge e0[] = {{2000, 0}};
        edge e1[] = {{1000, 1}};
        proto_schedule s = sched_of(1, CHG, e0, 1, e1, 1);
        CHECK(send_raw(&b, &s, 4000)); /* during window 0: kept for window 1 */
        proto_status st = tick(&b, 1, 0);
        CHECK_EQ(st.coils, CHG);
        CHECK_EQ(st.faults, 0);
        CHECK_EQ(st.last_window, 1);
        CHECK_EQ(board_edges_due(&b, 4999), EXH);
        /* Windows 2 .. wd: the last window's final state is held. */
        for (uint32_t t = 2; t < 1u + wd; t++) {
            st = tick(&b, t, 0);
            CHECK_EQ(st.coils, EXH);
            CHECK_EQ(st.faults, 0);
            CHECK_EQ(st.last_window, 1);
        }
        /* Tick last_window + watchdog_periods: both off, WATCHDOG. */
        st = tick(&b, 1u + wd, 0);
        CHECK_EQ(st.coils, 0);
        CHECK_EQ(st.faults, PROTO_FAULT_WATCHDOG);
        CHECK_EQ(st.last_window, 1);
        st = tick(&b, 2u + wd, 0);
        CHECK_EQ(st.coils, 0);
        CHECK_EQ(st.faults, PROTO_FAULT_WATCHDOG);
    }
}

static void test_watchdog_default_two_periods(void)
{
    /* The page's example: with watchdog_periods = 2 the coil keeps the last window's state
     * for one period and is off from the start of the second. */
    board_t b;
    board_init(&b);
    hello(&b, 2, 5000, 0xFFFF);
    CHECK(send_hold(&b, 0, CHG | EXH, 100));
    CHECK_EQ(b.coils, CHG | EXH);
    CHECK_EQ(tick(&b, 0, 0).faults, 0);
    CHECK_EQ(tick(&b, 1, 0).coils, CHG | EXH);
    CHECK_EQ(tick(&b, 2, 0).coils, 0);
}

static void test_watchdog_recovery(void)
{
    board_t b;
    board_init(&b);
    hello(&b, 1, 5000, 0xFFFF);
    CHECK(send_hold(&b, 0, CHG, 0));
    proto_status st = tick(&b, 1, 0);
    CHECK_EQ(st.faults, PROTO_FAULT_WATCHDOG);
    CHECK_EQ(st.coils, 0);
    /* A schedule for the next window while tripped does not open anything now... */
    CHECK(send_hold(&b, 2, EXH, 100));
    CHECK_EQ(b.coils, 0);
    CHECK(b.watchdog);
    /* ...it starts with its window. */
    st = tick(&b, 2, 0);
    CHECK_EQ(st.coils, EXH);
    CHECK_EQ(st.faults, 0);
    /* Tripped again, then a schedule for the running window releases at once. */
    st = tick(&b, 3, 0);
    CHECK_EQ(st.coils, 0);
    CHECK(send_hold(&b, 3, CHG, 2500));
    CHECK_EQ(b.coils, CHG);
    CHECK(!b.watchdog);
}

/* ---- schedules ---- */

static void test_current_window_applies_due_edges(void)
{
    board_t b;
    board_init(&b);
    hello(&b, 2, 5000, 0xFFFF);
    tick(&b, 1, 0);
    edge e0[] = {{1000, 1}, {2000, 0}, {3000, 1}};
    edge e1[] = {{2500, 1}, {4000, 0}};
    proto_schedule s = sched_of(1, 0, e0, 3, e1, 2);
    /* Arriving 2500 us into window 1: charging on then off, exhaust's 2500 edge due too. */
    CHECK(send_raw(&b, &s, 2500));
    CHECK_EQ(b.coils, EXH);
    uint16_t next;
    CHECK(board_next_edge(&b, &next));
    CHECK_EQ(next, 3000);
    CHECK_EQ(board_edges_due(&b, 2999), EXH);
    CHECK_EQ(board_edges_due(&b, 3000), CHG | EXH);
    CHECK(board_next_edge(&b, &next));
    CHECK_EQ(next, 4000);
    CHECK_EQ(board_edges_due(&b, 4001), CHG);
    CHECK(!board_next_edge(&b, &next));

    /* At offset 0 only the initial state and the edges at 0. */
    board_init(&b);
    hello(&b, 2, 5000, 0xFFFF);
    edge z0[] = {{0, 0}, {10, 1}};
    s = sched_of(0, CHG | EXH, z0, 2, NULL, 0);
    CHECK(send_raw(&b, &s, 0));
    CHECK_EQ(b.coils, EXH);
    CHECK_EQ(board_edges_due(&b, 10), CHG | EXH);

    /* A resent schedule for the running window replaces the first. */
    s = sched_of(0, 0, NULL, 0, NULL, 0);
    CHECK(send_raw(&b, &s, 20));
    CHECK_EQ(b.coils, 0);
}

static void test_next_window_kept(void)
{
    board_t b;
    board_init(&b);
    hello(&b, 2, 5000, 0xFFFF);
    CHECK(send_hold(&b, 0, CHG, 0));
    edge e1[] = {{0, 1}, {3000, 0}};
    proto_schedule s = sched_of(1, 0, NULL, 0, e1, 2);
    CHECK(send_raw(&b, &s, 4000));
    CHECK_EQ(b.coils, CHG); /* window 0 untouched */
    CHECK_EQ(b.last_window, 1);
    uint16_t next;
    CHECK(!board_next_edge(&b, &next));
    /* Window 1: initial (nothing), then the edge at offset 0 (exhaust on) at the tick. */
    proto_status st = tick(&b, 1, 0);
    CHECK_EQ(st.coils, EXH);
    CHECK(board_next_edge(&b, &next));
    CHECK_EQ(next, 3000);
    CHECK_EQ(board_edges_due(&b, 3000), 0);

    /* A second schedule for the next window replaces the kept one. */
    CHECK(send_hold(&b, 2, CHG, 4000));
    CHECK(send_hold(&b, 2, EXH, 4100));
    CHECK_EQ(tick(&b, 2, 0).coils, EXH);
}

static void test_remaining_edges_played_at_window_end(void)
{
    /* Edges the loop did not reach before the tick are applied when the window ends, so the
     * held state is the window's final one. */
    board_t b;
    board_init(&b);
    hello(&b, 3, 5000, 0xFFFF);
    edge e0[] = {{4990, 1}};
    edge e1[] = {{4000, 1}, {4999, 0}};
    proto_schedule s = sched_of(0, 0, e0, 1, e1, 2);
    CHECK(send_raw(&b, &s, 0));
    CHECK_EQ(b.coils, 0);
    CHECK_EQ(tick(&b, 1, 0).coils, CHG);
}

static void test_late_and_far_rejected(void)
{
    board_t b;
    board_init(&b);
    hello(&b, 2, 5000, 0xFFFF);
    tick(&b, 1, 0);
    tick(&b, 2, 0);
    tick(&b, 3, 0);
    CHECK(send_hold(&b, 3, CHG, 0));
    proto_status st = tick(&b, 4, 0);
    CHECK_EQ(st.coils, CHG);
    CHECK_EQ(st.faults, 0);
    CHECK_EQ(st.last_window, 3);

    /* At tick 4: late (3, 0, and 0xFFFFFFFF, the window before 0 modulo 2^32), far (6,
     * 1000, 0x80000003). */
    CHECK(!send_hold(&b, 3, CHG, 100));
    CHECK(!send_hold(&b, 0, CHG, 100));
    CHECK(!send_hold(&b, 0xFFFFFFFFu, CHG, 100));
    CHECK_EQ(b.rejected_late, 3);
    st = tick(&b, 4, 0); /* the same window again: only a status */
    CHECK_EQ(st.faults, PROTO_FAULT_LATE | PROTO_FAULT_RX_ERROR);
    CHECK_EQ(st.bad_frames, 3);
    CHECK(!send_hold(&b, 6, CHG, 100));
    CHECK(!send_hold(&b, 1000, CHG, 100));
    CHECK(!send_hold(&b, 0x80000003u, CHG, 100));
    CHECK_EQ(b.rejected_far, 3);
    st = tick(&b, 4, 0);
    CHECK_EQ(st.faults, PROTO_FAULT_RX_ERROR); /* far is not LATE */
    CHECK_EQ(st.bad_frames, 6);
    CHECK_EQ(st.last_window, 3);
    /* None of them fed the watchdog: it trips at 3 + 2. */
    st = tick(&b, 5, 0);
    CHECK_EQ(st.coils, 0);
    CHECK_EQ(st.faults, PROTO_FAULT_WATCHDOG);
    CHECK_EQ(st.last_window, 3);
    /* The far one for 6 was not kept either. */
    st = tick(&b, 6, 0);
    CHECK_EQ(st.coils, 0);
    CHECK_EQ(st.faults, PROTO_FAULT_WATCHDOG);
}

static void test_malformed_rejected(void)
{
    /* Each rule broken on its own, from a valid base schedule. */
    const uint16_t period = 5000;
    edge e0[] = {{100, 1}, {200, 0}};
    edge e1[] = {{300, 1}};
    proto_schedule base = sched_of(0, 0, e0, 2, e1, 1);
    CHECK_EQ(board_check_schedule(&base, period), BOARD_SCHED_OK);

    proto_schedule s = base;
    s.n[0] = 5;
    CHECK_EQ(board_check_schedule(&s, period), BOARD_SCHED_BAD_COUNT);
    s = base;
    s.n[1] = 200;
    CHECK_EQ(board_check_schedule(&s, period), BOARD_SCHED_BAD_COUNT);
    s = base;
    s.initial = 4;
    CHECK_EQ(board_check_schedule(&s, period), BOARD_SCHED_BAD_INITIAL);
    s = base;
    s.edge[0][1].offset_us = period;
    CHECK_EQ(board_check_schedule(&s, period), BOARD_SCHED_BAD_OFFSET);
    s = base;
    s.edge[1][0].offset_us = 0xFFFF;
    CHECK_EQ(board_check_schedule(&s, period), BOARD_SCHED_BAD_OFFSET);
    s = base;
    s.edge[0][1].offset_us = 99;
    CHECK_EQ(board_check_schedule(&s, period), BOARD_SCHED_BAD_ORDER);
    s = base;
    s.edge[1][0].on = 2;
    CHECK_EQ(board_check_schedule(&s, period), BOARD_SCHED_BAD_ON);
    s = base;
    s.edge[0][2].on = 1; /* beyond n0 */
    CHECK_EQ(board_check_schedule(&s, period), BOARD_SCHED_BAD_UNUSED);
    s = base;
    s.edge[1][3].offset_us = 7;
    CHECK_EQ(board_check_schedule(&s, period), BOARD_SCHED_BAD_UNUSED);
    /* Allowed: equal offsets, the last microsecond, four edges each. */
    s = base;
    s.edge[0][1].offset_us = 100;
    CHECK_EQ(board_check_schedule(&s, period), BOARD_SCHED_OK);
    edge four[] = {{0, 1}, {1, 0}, {4998, 1}, {4999, 0}};
    s = sched_of(0, 3, four, 4, four, 4);
    CHECK_EQ(board_check_schedule(&s, period), BOARD_SCHED_OK);
    /* The period in force is the bound. */
    CHECK_EQ(board_check_schedule(&s, 4999), BOARD_SCHED_BAD_OFFSET);

    /* Through the board: rejected, counted, not applied, not kept, no watchdog feed. */
    proto_schedule bads[6];
    size_t nb = 0;
    bads[nb] = base; bads[nb++].n[0] = 5;
    bads[nb] = base; bads[nb++].initial = 0x80;
    bads[nb] = base; bads[nb++].edge[0][0].offset_us = 5000;
    bads[nb] = base; bads[nb++].edge[0][1].offset_us = 50;
    bads[nb] = base; bads[nb++].edge[1][0].on = 3;
    bads[nb] = base; bads[nb++].edge[1][1].offset_us = 1;
    for (size_t i = 0; i < nb; i++) {
        for (uint32_t w = 0; w < 2u; w++) {
            board_t b;
            board_init(&b);
            hello(&b, 2, 5000, 0xFFFF);
            proto_schedule m = bads[i];
            m.initial |= (uint8_t)(CHG | EXH);
            m.window = w;
            CHECK(!send_raw(&b, &m, 4000));
            CHECK_EQ(b.rejected_malformed, 1);
            CHECK_EQ(b.coils, 0);
            CHECK_EQ(b.last_window, PROTO_NO_WINDOW);
            proto_status st = tick(&b, 1, 0);
            CHECK_EQ(st.coils, 0);
            CHECK_EQ(st.faults, PROTO_FAULT_WATCHDOG | PROTO_FAULT_RX_ERROR);
            CHECK_EQ(st.bad_frames, 1);
        }
    }
}

static void test_window_arithmetic_wraps(void)
{
    /* Ticks wrap at 2^32 (49.7 days at 1 kHz): window 0 is the one after 0xFFFFFFFF. */
    board_t b;
    board_init(&b);
    hello(&b, 2, 1000, 0xFFFF);
    board_tick_begin(&b, 0xFFFFFFFEu);
    CHECK(send_hold(&b, 0xFFFFFFFEu, CHG, 0));
    CHECK(send_hold(&b, 0xFFFFFFFFu, EXH, 0));
    CHECK_EQ(tick(&b, 0xFFFFFFFFu, 0).coils, EXH);
    CHECK(send_hold(&b, 0, CHG, 0));
    CHECK(!send_hold(&b, 0xFFFFFFFEu, CHG, 0)); /* late across the wrap */
    CHECK(!send_hold(&b, 1, CHG, 0));           /* far across the wrap */
    proto_status st = tick(&b, 0, 0);
    CHECK_EQ(st.coils, CHG);
    CHECK_EQ(st.last_window, 0);
    CHECK_EQ(tick(&b, 1, 0).coils, CHG);
    CHECK_EQ(tick(&b, 2, 0).coils, 0);
}

static void test_skipped_ticks_drop_the_kept_window(void)
{
    board_t b;
    board_init(&b);
    hello(&b, 5, 5000, 0xFFFF);
    CHECK(send_hold(&b, 0, 0, 0));
    CHECK(send_hold(&b, 1, CHG, 0));
    /* The loop reports tick 2 without tick 1: window 1's schedule is stale. */
    proto_status st = tick(&b, 2, 0);
    CHECK_EQ(st.coils, 0);
    CHECK(!b.next.valid);
    CHECK(!b.cur.valid);
}

static void test_same_tick_again_is_not_a_new_window(void)
{
    /* After a HELLO the board is in tick 0 already; the first tick reported for it must not
     * end window 0 and play its edges at once. */
    board_t b;
    board_init(&b);
    hello(&b, 2, 5000, 0xFFFF);
    edge e0[] = {{3000, 1}};
    proto_schedule s = sched_of(0, 0, e0, 1, NULL, 0);
    CHECK(send_raw(&b, &s, 50));
    proto_status st = tick(&b, 0, 0);
    CHECK_EQ(st.coils, 0);
    CHECK_EQ(board_edges_due(&b, 3000), CHG);
}

/* ---- over-pressure ---- */

static void test_over_pressure(void)
{
    board_t b;
    board_init(&b);
    hello(&b, 5, 5000, 900);
    CHECK(send_hold(&b, 0, CHG | EXH, 0));
    proto_status st = tick(&b, 0, 900); /* at the limit: not above */
    CHECK_EQ(st.coils, CHG | EXH);
    CHECK_EQ(st.faults, 0);
    CHECK(send_hold(&b, 1, CHG | EXH, 4000));
    st = tick(&b, 1, 901);
    CHECK_EQ(st.coils, 0);
    CHECK_EQ(st.faults, PROTO_FAULT_OVER_PRESSURE);
    /* Schedules are still accepted, and edges still advance, but nothing opens. */
    edge e0[] = {{100, 0}, {200, 1}};
    proto_schedule s = sched_of(1, EXH, e0, 2, NULL, 0);
    CHECK(send_raw(&b, &s, 150));
    CHECK_EQ(b.coils, 0);
    CHECK_EQ(board_edges_due(&b, 200), 0);
    CHECK_EQ(b.sched_coils, CHG | EXH);
    st = tick(&b, 2, 1023);
    CHECK_EQ(st.coils, 0);
    CHECK_EQ(st.faults, PROTO_FAULT_OVER_PRESSURE);
    /* Below the limit again, a window without a schedule holds the state the coils had,
     * closed, not the one the schedule asked for (valves closed; the Rust core agrees). */
    CHECK_EQ(board_coils_at_next_tick(&b), 0);
    st = tick(&b, 3, 899);
    CHECK_EQ(st.coils, 0);
    CHECK_EQ(st.faults, 0);
    CHECK_EQ(board_edges_due(&b, 4999), 0);
    st = tick(&b, 4, 899);
    CHECK_EQ(st.coils, 0);
    CHECK_EQ(st.faults, 0);
    /* The next schedule opens them again. */
    CHECK(send_hold(&b, 4, CHG | EXH, 100));
    CHECK_EQ(b.coils, CHG | EXH);
    CHECK(send_hold(&b, 5, EXH, 200));
    CHECK_EQ(board_coils_at_next_tick(&b), EXH);
    st = tick(&b, 5, 899);
    CHECK_EQ(st.coils, EXH);
    /* With the watchdog on top, both bits. */
    st = tick(&b, 10, 1000);
    CHECK_EQ(st.faults, PROTO_FAULT_OVER_PRESSURE | PROTO_FAULT_WATCHDOG);

    /* 0xFFFF: no limit. */
    board_init(&b);
    hello(&b, 2, 5000, 0xFFFF);
    CHECK(send_hold(&b, 0, CHG, 0));
    st = tick(&b, 0, 0xFFFF);
    CHECK_EQ(st.coils, CHG);
    CHECK_EQ(st.faults, 0);

    /* A HELLO lowering the limit applies it to the last reading at once: the first
     * schedule after it does not open above the new limit. */
    board_init(&b);
    hello(&b, 2, 5000, 0xFFFF);
    tick(&b, 0, 600);
    hello(&b, 2, 5000, 500);
    CHECK(send_hold(&b, 0, CHG, 0));
    CHECK_EQ(b.coils, 0);
    CHECK_EQ(tick(&b, 0, 400).coils, CHG);
}

/* ---- STOP ---- */

static void test_stop_latches_until_hello(void)
{
    board_t b;
    board_init(&b);
    hello(&b, 3, 5000, 0xFFFF);
    CHECK(send_hold(&b, 0, CHG | EXH, 0));
    CHECK(send_hold(&b, 1, CHG | EXH, 10));
    CHECK_EQ(b.coils, CHG | EXH);
    stop(&b);
    CHECK_EQ(b.coils, 0); /* at once, not at the next tick */
    proto_status st = tick(&b, 0, 0);
    CHECK_EQ(st.faults, PROTO_FAULT_STOPPED);
    /* The kept window 1 is gone, and every schedule is refused. */
    st = tick(&b, 1, 0);
    CHECK_EQ(st.coils, 0);
    CHECK(!send_hold(&b, 1, CHG, 0));
    CHECK(!send_hold(&b, 2, CHG, 0));
    CHECK_EQ(b.coils, 0);
    CHECK_EQ(b.rejected_refused, 2);
    st = tick(&b, 2, 0);
    CHECK_EQ(st.coils, 0);
    CHECK_EQ(st.faults, PROTO_FAULT_STOPPED | PROTO_FAULT_RX_ERROR);
    CHECK_EQ(st.bad_frames, 2);
    for (uint32_t t = 3; t < 20u; t++) {
        st = tick(&b, t, 0);
        CHECK_EQ(st.coils, 0);
        CHECK(st.faults & PROTO_FAULT_STOPPED);
    }
    /* A refused HELLO does not release it. */
    board_reply r = hello_full(&b, 2, 3, 5000, 0xFFFF);
    CHECK_EQ(r.ack.accepted, 0);
    CHECK(b.stopped);
    CHECK(!send_hold(&b, 20, CHG, 0));
    /* An accepted one does. */
    hello(&b, 3, 5000, 0xFFFF);
    CHECK(!b.stopped);
    CHECK(send_hold(&b, 0, CHG, 0));
    CHECK_EQ(b.coils, CHG);
    st = tick(&b, 0, 0);
    /* the schedule refused just before the HELLO is still reported: "since the last status" */
    CHECK_EQ(st.faults, PROTO_FAULT_RX_ERROR);
    CHECK_EQ(st.coils, CHG);
}

/* ---- faults since the last status ---- */

static void test_pending_faults_last_one_status(void)
{
    board_t b;
    board_init(&b);
    hello(&b, 2, 5000, 0xFFFF);
    CHECK(send_hold(&b, 0, 0, 0));
    board_count_rx_rejects(&b, 3);
    proto_status st = tick(&b, 0, 0);
    CHECK_EQ(st.faults, PROTO_FAULT_RX_ERROR);
    CHECK_EQ(st.bad_frames, 3);
    CHECK(send_hold(&b, 1, 0, 0));
    st = tick(&b, 1, 0);
    CHECK_EQ(st.faults, 0);
    CHECK_EQ(st.bad_frames, 3);
    /* bad_frames wraps as a u16 */
    board_count_rx_rejects(&b, 0xFFFF);
    CHECK_EQ(tick(&b, 1, 0).bad_frames, 2);
    /* A frame of the wrong length for its type handed to the board directly is counted,
     * not acted on. */
    uint8_t p[PROTO_LEN_SCHEDULE] = {0};
    proto_frame f = frame_of(PROTO_STOP, p, 1);
    board_reply r;
    board_on_frame(&b, &f, 0, &r);
    CHECK(!b.stopped);
    CHECK_EQ(tick(&b, 1, 0).bad_frames, 3);
}

int main(int argc, char **argv)
{
    (void)argc;
    (void)argv;
    RUN(test_unconfigured);
    RUN(test_hello_accepted);
    RUN(test_hello_refused_changes_nothing);
    RUN(test_watchdog_exact_tick);
    RUN(test_watchdog_default_two_periods);
    RUN(test_watchdog_recovery);
    RUN(test_current_window_applies_due_edges);
    RUN(test_next_window_kept);
    RUN(test_remaining_edges_played_at_window_end);
    RUN(test_late_and_far_rejected);
    RUN(test_malformed_rejected);
    RUN(test_window_arithmetic_wraps);
    RUN(test_skipped_ticks_drop_the_kept_window);
    RUN(test_same_tick_again_is_not_a_new_window);
    RUN(test_over_pressure);
    RUN(test_stop_latches_until_hello);
    RUN(test_pending_faults_last_one_status);
    return unit_report("test_board");
}

/* The bridge board's state machine: see board.h and docs/hardware.md. */
#include "board.h"

#include <string.h>

/* The one place the coils' state is decided: every rule that closes the valves wins over the
 * schedule. Called after anything that changes an input of it. */
static void update_coils(board_t *b)
{
    bool off = !b->configured || b->stopped || b->watchdog || b->over_pressure;
    b->coils = off ? 0u : (uint8_t)(b->sched_coils & (BOARD_COIL_CHARGING | BOARD_COIL_EXHAUST));
}

static bool over_limit(const board_t *b, uint16_t chamber)
{
    return b->pressure_limit_counts != PROTO_PRESSURE_LIMIT_OFF && chamber > b->pressure_limit_counts;
}

void board_init(board_t *b)
{
    memset(b, 0, sizeof *b);
    b->watchdog_periods = BOARD_DEFAULT_WATCHDOG_PERIODS;
    b->period_us = BOARD_UNCONFIGURED_PERIOD_US;
    b->pressure_limit_counts = PROTO_PRESSURE_LIMIT_OFF;
    b->last_window = PROTO_NO_WINDOW;
    update_coils(b);
}

uint16_t board_period_us(const board_t *b)
{
    return b->configured ? b->period_us : (uint16_t)BOARD_UNCONFIGURED_PERIOD_US;
}

board_sched_check board_check_schedule(const proto_schedule *s, uint16_t period_us)
{
    if (s->n[0] > PROTO_MAX_EDGES || s->n[1] > PROTO_MAX_EDGES) {
        return BOARD_SCHED_BAD_COUNT;
    }
    if (s->initial & (uint8_t)~(BOARD_COIL_CHARGING | BOARD_COIL_EXHAUST)) {
        return BOARD_SCHED_BAD_INITIAL;
    }
    for (uint8_t v = 0; v < 2u; v++) {
        for (uint8_t i = 0; i < PROTO_MAX_EDGES; i++) {
            const proto_edge *e = &s->edge[v][i];
            if (i >= s->n[v]) {
                if (e->offset_us != 0u || e->on != 0u) {
                    return BOARD_SCHED_BAD_UNUSED;
                }
                continue;
            }
            if (e->offset_us >= period_us) {
                return BOARD_SCHED_BAD_OFFSET;
            }
            if (i > 0u && e->offset_us < s->edge[v][i - 1u].offset_us) {
                return BOARD_SCHED_BAD_ORDER;
            }
            if (e->on > 1u) {
                return BOARD_SCHED_BAD_ON;
            }
        }
    }
    return BOARD_SCHED_OK;
}

uint8_t board_edges_due(board_t *b, uint16_t offset_us)
{
    if (b->cur.valid) {
        for (uint8_t v = 0; v < 2u; v++) {
            uint8_t bit = (uint8_t)(1u << v);
            /* Bounded by n[v] <= 4, checked when the schedule was accepted. */
            while (b->cur.next_edge[v] < b->cur.s.n[v] &&
                   b->cur.s.edge[v][b->cur.next_edge[v]].offset_us <= offset_us) {
                if (b->cur.s.edge[v][b->cur.next_edge[v]].on) {
                    b->sched_coils |= bit;
                } else {
                    b->sched_coils &= (uint8_t)~bit;
                }
                b->cur.next_edge[v]++;
            }
        }
    }
    update_coils(b);
    return b->coils;
}

bool board_next_edge(const board_t *b, uint16_t *offset_us)
{
    bool any = false;
    uint16_t best = 0xFFFFu;
    if (!b->cur.valid) {
        return false;
    }
    for (uint8_t v = 0; v < 2u; v++) {
        if (b->cur.next_edge[v] < b->cur.s.n[v]) {
            uint16_t o = b->cur.s.edge[v][b->cur.next_edge[v]].offset_us;
            if (!any || o < best) {
                best = o;
            }
            any = true;
        }
    }
    if (any) {
        *offset_us = best;
    }
    return any;
}

/* A schedule becomes the one in force for the running window: its initial state, then every
 * edge already due. It feeds the watchdog, which releases the coils at once. */
static void start_window(board_t *b, const proto_schedule *s, uint16_t offset_us)
{
    b->cur.valid = true;
    b->cur.s = *s;
    b->cur.next_edge[0] = 0;
    b->cur.next_edge[1] = 0;
    b->sched_coils = s->initial;
    b->fed = true;
    b->fed_window = s->window;
    b->watchdog = false;
    (void)board_edges_due(b, offset_us);
}

static void reject_schedule(board_t *b, uint32_t *counter, uint8_t extra_fault)
{
    (*counter)++;
    b->bad_frames++;
    b->pending_faults |= (uint8_t)(PROTO_FAULT_RX_ERROR | extra_fault);
}

static void on_schedule(board_t *b, const proto_frame *f, uint16_t offset_us)
{
    proto_schedule s;
    proto_unpack_schedule(f->payload, &s);

    if (!b->configured || b->stopped) {
        reject_schedule(b, &b->rejected_refused, 0u);
        return;
    }
    /* Windows compare modulo 2^32 so a board up for 49 days at 1 kHz keeps working: a
     * difference in the upper half is a window in the past. */
    uint32_t ahead = s.window - b->tick;
    if (ahead >= 0x80000000ul) {
        reject_schedule(b, &b->rejected_late, PROTO_FAULT_LATE);
        return;
    }
    if (ahead > 1u) {
        reject_schedule(b, &b->rejected_far, 0u);
        return;
    }
    if (board_check_schedule(&s, b->period_us) != BOARD_SCHED_OK) {
        reject_schedule(b, &b->rejected_malformed, 0u);
        return;
    }
    b->schedules_accepted++;
    b->last_window = s.window;
    if (ahead == 0u) {
        /* A second schedule for the running window replaces the first: commands are
         * idempotent per window, so a resent one plays the same edges. */
        start_window(b, &s, offset_us);
    } else {
        b->next.valid = true;
        b->next.s = s;
        b->next.next_edge[0] = 0;
        b->next.next_edge[1] = 0;
    }
}

static void on_hello(board_t *b, const proto_frame *f, board_reply *r)
{
    proto_hello h;
    proto_unpack_hello(f->payload, &h);
    bool ok = h.protocol == PROTO_VERSION && h.watchdog_periods >= BOARD_WATCHDOG_MIN &&
              h.watchdog_periods <= BOARD_WATCHDOG_MAX && h.period_us >= BOARD_PERIOD_MIN_US &&
              h.period_us <= BOARD_PERIOD_MAX_US;
    if (ok) {
        b->configured = true;
        b->stopped = false;
        b->watchdog_periods = h.watchdog_periods;
        b->period_us = h.period_us;
        b->pressure_limit_counts = h.pressure_limit_counts;
        /* Tick 0 starts now. No schedule yet, so the watchdog rule holds the coils off until
         * one is in force (the HELLO "closes both valves"). */
        b->tick = 0;
        b->fed = false;
        b->fed_window = 0;
        b->last_window = PROTO_NO_WINDOW;
        b->cur.valid = false;
        b->next.valid = false;
        b->sched_coils = 0;
        b->watchdog = true;
        /* The new limit applies to the last reading at once rather than at tick 0's
         * conversion: a HELLO lowering the limit never leaves a window open above it. */
        b->over_pressure = over_limit(b, b->last_chamber);
        update_coils(b);
        r->restart_clock = true;
        r->period_us = h.period_us;
    }
    r->send_ack = true;
    r->ack.accepted = ok ? 1u : 0u;
    r->ack.protocol = PROTO_VERSION;
    r->ack.firmware_major = BOARD_FIRMWARE_MAJOR;
    r->ack.firmware_minor = BOARD_FIRMWARE_MINOR;
    r->ack.adc_bits = BOARD_ADC_BITS;
    r->ack.watchdog_periods = b->watchdog_periods;
    r->ack.period_us = b->period_us;
    r->ack.pressure_limit_counts = b->pressure_limit_counts;
}

static void on_stop(board_t *b)
{
    b->stopped = true;
    b->cur.valid = false;
    b->next.valid = false;
    b->sched_coils = 0;
    update_coils(b);
}

void board_on_frame(board_t *b, const proto_frame *f, uint16_t offset_us, board_reply *r)
{
    memset(r, 0, sizeof *r);
    /* The receiver already checked each type's length; checked again so that a caller
     * handing over anything else cannot make the board act on it. */
    if (proto_payload_len(PROTO_DIR_TO_BOARD, f->type) != (int)f->len) {
        board_count_rx_rejects(b, 1u);
        return;
    }
    switch (f->type) {
    case PROTO_HELLO: on_hello(b, f, r); break;
    case PROTO_SCHEDULE: on_schedule(b, f, offset_us); break;
    case PROTO_STOP: on_stop(b); break;
    default: break;
    }
}

void board_count_rx_rejects(board_t *b, uint16_t n)
{
    if (n == 0u) {
        return;
    }
    b->bad_frames = (uint16_t)(b->bad_frames + n);
    b->pending_faults |= PROTO_FAULT_RX_ERROR;
}

void board_tick_begin(board_t *b, uint32_t tick)
{
    if (!b->configured) {
        /* Unconfigured ticks only count (STATUS.tick) every 5000 µs; coils stay off. */
        b->tick = tick;
        update_coils(b);
        return;
    }
    if (tick == b->tick) {
        /* This window is already running: an accepted HELLO starts tick 0 itself, so the
         * first tick after it may be reported again by the caller. Ending and restarting it
         * here would play the whole of a schedule accepted for it at once. */
        update_coils(b);
        return;
    }
    /* The ending window's edges that the loop did not reach in time are all due now: each
     * offset is below the period. Its final state is what the coils hold from here on: the
     * state the coils had, not the one the schedule asked for, so a window closed by a rule
     * (over-pressure) is held closed into a window without a schedule (valves closed). */
    (void)board_edges_due(b, 0xFFFFu);
    b->sched_coils = b->coils;
    b->cur.valid = false;
    b->tick = tick;

    if (b->next.valid) {
        b->next.valid = false;
        if (b->next.s.window == tick) {
            proto_schedule s = b->next.s;
            start_window(b, &s, 0u);
        }
        /* Otherwise ticks were skipped past it: it is stale, dropped. */
    }
    /* Watchdog: off when no schedule was in force for any of the windows
     * tick - watchdog_periods + 1 .. tick. fed_window <= tick, so the difference is the
     * number of windows since the last fed one. */
    b->watchdog = !b->fed || (uint32_t)(tick - b->fed_window) >= b->watchdog_periods;
    update_coils(b);
}

void board_tick_sample(board_t *b, uint16_t chamber_counts, uint16_t supply_counts,
                       uint32_t board_time_us, proto_status *st)
{
    b->last_chamber = chamber_counts;
    b->over_pressure = over_limit(b, chamber_counts);
    update_coils(b);

    uint8_t faults = b->pending_faults;
    if (!b->configured) {
        faults |= PROTO_FAULT_UNCONFIGURED;
    } else if (b->watchdog) {
        faults |= PROTO_FAULT_WATCHDOG;
    }
    if (b->over_pressure) {
        faults |= PROTO_FAULT_OVER_PRESSURE;
    }
    if (b->stopped) {
        faults |= PROTO_FAULT_STOPPED;
    }
    b->pending_faults = 0;

    st->tick = b->tick;
    st->board_time_us = board_time_us;
    st->chamber_counts = chamber_counts;
    st->supply_counts = supply_counts;
    st->coils = b->coils;
    st->faults = faults;
    st->last_window = b->last_window;
    st->bad_frames = b->bad_frames;
}

void board_on_tick(board_t *b, uint32_t tick, uint16_t chamber_counts, uint16_t supply_counts,
                   uint32_t board_time_us, proto_status *st)
{
    board_tick_begin(b, tick);
    board_tick_sample(b, chamber_counts, supply_counts, board_time_us, st);
}

/* A slot's coil state after its pending edges up to offset_us, from a starting state; the
 * slot is not changed. */
static uint8_t played(const board_slot *slot, uint8_t coils, uint16_t offset_us)
{
    if (!slot->valid) {
        return coils;
    }
    for (uint8_t v = 0; v < 2u; v++) {
        uint8_t bit = (uint8_t)(1u << v);
        for (uint8_t i = slot->next_edge[v]; i < slot->s.n[v] && i < PROTO_MAX_EDGES; i++) {
            const proto_edge *e = &slot->s.edge[v][i];
            if (e->offset_us > offset_us) {
                break;
            }
            coils = e->on ? (uint8_t)(coils | bit) : (uint8_t)(coils & (uint8_t)~bit);
        }
    }
    return coils;
}

static uint8_t gated(const board_t *b, uint8_t sched, bool watchdog)
{
    bool off = !b->configured || b->stopped || watchdog || b->over_pressure;
    return off ? 0u : (uint8_t)(sched & (BOARD_COIL_CHARGING | BOARD_COIL_EXHAUST));
}

/* These two run after every change on the AVR, so they work from the struct in place rather
 * than on a copy run through the real functions (a 120-byte copy and two simulated calls
 * were ~125 us); the host tests check them against exactly that copy-and-run, step by step
 * in a random walk (test_fuzz.c). */
bool board_next_event(const board_t *b, uint16_t *offset_us, uint8_t *coils_after)
{
    uint16_t off;
    if (!board_next_edge(b, &off)) {
        return false;
    }
    *offset_us = off;
    *coils_after = gated(b, played(&b->cur, b->sched_coils, off), b->watchdog);
    return true;
}

uint8_t board_coils_at_next_tick(const board_t *b)
{
    if (!b->configured) {
        return 0;
    }
    uint32_t t = b->tick + 1u;
    /* Held: the coils as the ending window leaves them, the rules in force included. */
    uint8_t sched = gated(b, played(&b->cur, b->sched_coils, 0xFFFFu), b->watchdog);
    bool fed = b->fed;
    uint32_t fed_window = b->fed_window;
    if (b->next.valid && b->next.s.window == t) {
        /* The kept schedule's start: its initial state, then its edges at offset 0. */
        board_slot start = b->next;
        start.valid = true;
        start.next_edge[0] = 0;
        start.next_edge[1] = 0;
        sched = played(&start, b->next.s.initial, 0u);
        fed = true;
        fed_window = t;
    }
    bool watchdog = !fed || (uint32_t)(t - fed_window) >= b->watchdog_periods;
    return gated(b, sched, watchdog);
}

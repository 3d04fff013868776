/*
 * The bridge board's rules (docs/hardware.md, "The board's rules" and the host → board
 * frames) as pure functions over one struct: no hardware access, so the host tests run the
 * same code the ATmega328P runs. The HAL only tells it when a tick begins, what the ADC read,
 * how far into the window it is, and writes board_t.coils to the pins.
 *
 * A tick is split in two calls because the ADC takes ~210 µs to convert both channels:
 *   board_tick_begin  at the timer's compare match: ends the previous window (its remaining
 *                     edges), starts the new one (the kept next-window schedule, the edges at
 *                     offset 0) and runs the watchdog, so window starts are timed by the
 *                     timer, not by the ADC;
 *   board_tick_sample when the tick's conversions are done: over-pressure on the new reading,
 *                     and the tick's STATUS.
 * Until a tick's reading is in, the previous reading's over-pressure verdict holds, which
 * errs on the side of closed valves. board_on_tick does both at once (the tests' view).
 */
#ifndef BRIDGE_BOARD_H
#define BRIDGE_BOARD_H

#include <stdbool.h>
#include <stdint.h>

#include "protocol.h"

#define BOARD_FIRMWARE_MAJOR 1u
#define BOARD_FIRMWARE_MINOR 0u
#define BOARD_ADC_BITS 10u

/* Before the first HELLO: STATUS every 5000 µs; these are also the values a refused HELLO's
 * HELLO_ACK reports as "in force" while unconfigured. */
#define BOARD_UNCONFIGURED_PERIOD_US 5000u
#define BOARD_DEFAULT_WATCHDOG_PERIODS 2u

#define BOARD_WATCHDOG_MIN 1u
#define BOARD_WATCHDOG_MAX 50u
#define BOARD_PERIOD_MIN_US 1000u
#define BOARD_PERIOD_MAX_US 20000u

#define BOARD_COIL_CHARGING 0x01u
#define BOARD_COIL_EXHAUST 0x02u

/* A schedule the board holds: the current window's (being played) or the next window's. */
typedef struct {
    bool valid;
    proto_schedule s;
    uint8_t next_edge[2]; /* per valve, the first edge not yet applied */
} board_slot;

typedef struct {
    bool configured;          /* a HELLO was accepted since power-up */
    bool stopped;             /* a STOP is in force */
    bool watchdog;            /* coils off for lack of schedules */
    bool over_pressure;       /* coils off: the last chamber reading is above the limit */

    uint8_t watchdog_periods; /* in force */
    uint16_t period_us;
    uint16_t pressure_limit_counts;

    uint32_t tick;            /* the tick whose window is running */
    bool fed;                 /* a schedule has been in force since the HELLO */
    uint32_t fed_window;      /* the last window a schedule was in force for (<= tick) */
    uint32_t last_window;     /* STATUS.last_window: latest window accepted, or none */

    board_slot cur;           /* window == tick when valid */
    board_slot next;          /* window == tick + 1 when valid */

    uint8_t sched_coils;      /* what the schedule asks for now; past its window, the
                               * coils' state at its end (what a window without a schedule
                               * holds: closed if a rule had closed them) */
    uint8_t coils;            /* what the coils are: sched_coils unless a rule holds them off */

    uint16_t last_chamber;    /* last chamber reading, for a new HELLO's limit */
    uint8_t pending_faults;   /* LATE / RX_ERROR since the last STATUS */
    uint16_t bad_frames;      /* STATUS.bad_frames: receiver rejects + rejected schedules */

    /* Not on the wire; for tests and debugging. */
    uint32_t schedules_accepted;
    uint32_t rejected_late;
    uint32_t rejected_far;
    uint32_t rejected_malformed;
    uint32_t rejected_refused; /* while unconfigured or stopped */
} board_t;

/* What a frame asks the HAL to do. */
typedef struct {
    bool send_ack;            /* send ack as a HELLO_ACK */
    proto_hello_ack ack;
    bool restart_clock;       /* restart the tick timer at period_us, now being tick 0 */
    uint16_t period_us;
} board_reply;

void board_init(board_t *b);

/* The tick period in force: 5000 µs until a HELLO is accepted. */
uint16_t board_period_us(const board_t *b);

/* A frame from the board's receiver (already CRC-checked, right length for its type).
 * offset_us: how far into the current tick's window it is now (for a current-window
 * schedule's due edges). */
void board_on_frame(board_t *b, const proto_frame *f, uint16_t offset_us, board_reply *r);

/* The receiver rejected n frames: counted in bad_frames, RX_ERROR in the next STATUS. */
void board_count_rx_rejects(board_t *b, uint16_t n);

/* Tick `tick` begins. Ticks are expected in order; a skipped one drops a schedule kept for
 * it. The tick that is already running (tick 0 right after an accepted HELLO, which starts it)
 * is not begun again. */
void board_tick_begin(board_t *b, uint32_t tick);
void board_tick_sample(board_t *b, uint16_t chamber_counts, uint16_t supply_counts,
                       uint32_t board_time_us, proto_status *st);
void board_on_tick(board_t *b, uint32_t tick, uint16_t chamber_counts, uint16_t supply_counts,
                   uint32_t board_time_us, proto_status *st);

/* Applies the current window's edges due at offset_us (offset <= offset_us); returns coils. */
uint8_t board_edges_due(board_t *b, uint16_t offset_us);

/* The offset of the current window's next pending edge, if there is one. */
bool board_next_edge(const board_t *b, uint16_t *offset_us);

/* Look-ahead for the HAL, which times coil changes with Timer1's compare channels instead of
 * the main loop (whose pass, up to ~300 us while a frame's CRC runs, would be the jitter).
 * Both work on a copy and leave the board untouched:
 *   board_next_event: the running window's next edge time and the coils just after it;
 *   board_coils_at_next_tick: the coils at the start of tick + 1 if nothing else arrives
 *                             (the kept schedule, its edges at 0, the watchdog). */
bool board_next_event(const board_t *b, uint16_t *offset_us, uint8_t *coils_after);
uint8_t board_coils_at_next_tick(const board_t *b);

/* Why a schedule was rejected (BOARD_SCHED_OK if it was not), for board_check_schedule. */
typedef enum {
    BOARD_SCHED_OK = 0,
    BOARD_SCHED_BAD_COUNT,   /* n0 or n1 above 4 */
    BOARD_SCHED_BAD_INITIAL, /* bits other than 0 and 1 */
    BOARD_SCHED_BAD_OFFSET,  /* offset_us not below period_us */
    BOARD_SCHED_BAD_ORDER,   /* offsets decreasing */
    BOARD_SCHED_BAD_ON,      /* on not 0 or 1 */
    BOARD_SCHED_BAD_UNUSED   /* an unused edge slot not zero */
} board_sched_check;

/* The schedule's structural rules against a period (the window is not checked here). */
board_sched_check board_check_schedule(const proto_schedule *s, uint16_t period_us);

#endif

/*
 * Bridge board firmware, ATmega328P (Arduino Uno, 16 MHz): docs/hardware.md, protocol v1.
 *
 * Everything the board decides is in board.c; this loop only moves events between it and the
 * hardware, so the board struct is touched only here and needs no locking. One pass of the
 * loop, in priority order:
 *   1. a new tick begun -> board_tick_begin (window start, watchdog);
 *   2. the tick's conversions done -> board_tick_sample (over-pressure), STATUS;
 *   3. an edge due in the running window -> board_edges_due;
 *   4. up to RX_BYTES_PER_PASS received bytes -> receiver -> board_on_frame, replies.
 * Ticks are checked again before every frame is handled, so a frame never acts on a window
 * that has already ended.
 *
 * Timing: a pass takes ~12 us idle but up to ~300 us when a frame completes (its CRC is
 * ~50 cycles a byte) or a STATUS is encoded, too coarse for coil edges. So after every change
 * apply() arms the board's own prediction of the next change on Timer1 (hal_arm): the next
 * edge on compare B, the next window's start state on the tick's compare A. The interrupts
 * write the pins at the right count; the loop then catches the board up (steps 1 and 3) and
 * re-arms. The loop applies an edge itself only when it could not be armed in time (closer
 * than a pass to the previous change). The interrupts otherwise only count ticks, run the ADC
 * pair and move UART bytes.
 */
#include <stdbool.h>
#include <stdint.h>

#include "board.h"
#include "hal.h"
#include "protocol.h"

/* A few bytes a pass keeps edges timely while a 39-byte SCHEDULE streams in (a byte every
 * 40 us at 250000 baud, so the ring still drains faster than it fills). */
#define RX_BYTES_PER_PASS 4u

static board_t board;
static proto_rx rx;
static uint16_t tx_seq;

static void send_frame(uint8_t type, const uint8_t *payload, uint8_t len)
{
    uint8_t buf[PROTO_MAX_FRAME];
    uint8_t n = (uint8_t)proto_encode(buf, type, tx_seq, payload, len);
    /* SEQ counts frames sent, including one dropped for a full TX ring: the host then sees
     * the gap, which is what SEQ is for. */
    tx_seq++;
    (void)hal_uart_write(buf, n);
}

/* Arms the board's prediction of the next coil changes on Timer1; returns false if the
 * window it was made for has just ended (the caller retries once the board caught up). */
static bool arm(void)
{
    uint16_t edge_off = 0;
    uint8_t edge_coils = 0;
    bool edge = board_next_event(&board, &edge_off, &edge_coils);
    uint8_t tick_coils = board_coils_at_next_tick(&board);
    return hal_arm(board.tick, tick_coils, edge, edge_off, edge_coils);
}

static bool arm_pending;

/* After any change of the board: the coils as it has them, at once, then the prediction of
 * the next changes, so edges and window starts are timed by the hardware, not by this loop. */
static void apply(void)
{
    /* Catch up first on edges already due, the one compare B may just have played
     * included: otherwise the write below would put that edge back for a pass. */
    uint32_t t;
    uint16_t off;
    hal_now(&t, &off);
    if (t == board.tick) {
        (void)board_edges_due(&board, off);
    }
    hal_coils_now(board.coils);
    arm_pending = !arm();
}

/* Brings the board up to the running tick; returns the offset into its window. */
static uint16_t sync_tick(void)
{
    uint32_t t;
    uint16_t off;
    hal_now(&t, &off);
    if (t != board.tick) {
        board_tick_begin(&board, t);
        apply();
    }
    return off;
}

static void handle_frame(const proto_frame *f)
{
    board_reply r;
    uint16_t off = sync_tick();
    board_on_frame(&board, f, off, &r);
    apply();
    if (r.send_ack) {
        uint8_t p[PROTO_LEN_HELLO_ACK];
        proto_pack_hello_ack(p, &r.ack);
        send_frame(PROTO_HELLO_ACK, p, PROTO_LEN_HELLO_ACK);
    }
    if (r.restart_clock) {
        /* The board took "now" as tick 0; the timer and the ADC follow, and what was armed
         * for the old clock is re-armed for the new one. */
        hal_clock_restart(r.period_us);
        apply();
    }
}

int main(void)
{
    hal_init(BOARD_UNCONFIGURED_PERIOD_US);
    board_init(&board);
    proto_rx_init(&rx, PROTO_DIR_TO_BOARD);
    apply();
    hal_wdt_start();

    for (;;) {
        hal_wdt_service();

        uint16_t off = sync_tick();
        if (arm_pending) {
            arm_pending = !arm();
        }

        hal_sample s;
        if (hal_sample_take(&s) && s.tick == board.tick) {
            /* A pair tagged with an older tick (the loop fell behind, or a HELLO restarted
             * the clock mid-conversion) is not this tick's reading: dropped. */
            proto_status st;
            uint8_t p[PROTO_LEN_STATUS];
            board_tick_sample(&board, s.chamber, s.supply, s.time_us, &st);
            apply();
            proto_pack_status(p, &st);
            send_frame(PROTO_STATUS, p, PROTO_LEN_STATUS);
        }

        uint16_t edge;
        if (board_next_edge(&board, &edge) && off >= edge) {
            (void)board_edges_due(&board, off);
            apply();
        }

        for (uint8_t i = 0; i < RX_BYTES_PER_PASS; i++) {
            uint8_t c;
            if (!hal_uart_getc(&c)) {
                break;
            }
            uint16_t bad_before = rx.bad_frames;
            proto_frame f;
            proto_rx_push(&rx, c);
            /* One byte can complete several frames (a real one found inside a rejected
             * one); the receiver's own pass bound keeps this loop finite. */
            while (proto_rx_poll(&rx, &f)) {
                handle_frame(&f);
            }
            board_count_rx_rejects(&board, (uint16_t)(rx.bad_frames - bad_before));
        }
    }
}

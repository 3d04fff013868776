/*
 * Randomized tests (fixed seeds, so a failure repeats): random bytes into both receivers,
 * real frames hidden in noise, and random frames and ticks into the board with the safety
 * rules checked after every step. Run under ASan/UBSan by the Makefile when available.
 */
#include <stdbool.h>
#include <stdint.h>
#include <string.h>

#include "board.h"
#include "protocol.h"
#include "unit.h"

static uint64_t rng_state;

static uint32_t rnd(void)
{
    /* xorshift64*: deterministic across hosts, unlike rand(). */
    rng_state ^= rng_state >> 12;
    rng_state ^= rng_state << 25;
    rng_state ^= rng_state >> 27;
    return (uint32_t)((rng_state * UINT64_C(2685821657736338717)) >> 32);
}

static uint32_t rnd_below(uint32_t n)
{
    return rnd() % n;
}

/* Noise biased towards the bytes that make the receiver work: sync bytes and the lengths and
 * types of real frames, so bogus headers are frequent. */
static uint8_t noise_byte(void)
{
    static const uint8_t hot[] = {0xA5, 0x5A, 0x00, 0x06, 0x1F, 0x14, 0x0A,
                                  0x01, 0x02, 0x03, 0x81, 0x82, 0x30, 0x31};
    if (rnd_below(3) == 0u) {
        return hot[rnd_below(sizeof hot)];
    }
    return (uint8_t)rnd();
}

static void test_random_bytes(void)
{
    for (int d = 0; d < 2; d++) {
        proto_rx rx;
        proto_rx_init(&rx, d == 0 ? PROTO_DIR_TO_BOARD : PROTO_DIR_TO_HOST);
        rng_state = (uint64_t)(UINT64_C(0x9E3779B97F4A7C15) + (uint64_t)d);
        size_t fed = 0, frame_bytes = 0;
        uint32_t bad_before = 0;
        for (uint32_t i = 0; i < 2000000u; i++) {
            proto_rx_push(&rx, noise_byte());
            fed++;
            proto_frame f;
            /* Bounded: the receiver holds at most one frame's worth. */
            for (int k = 0; k < 64 && proto_rx_poll(&rx, &f); k++) {
                CHECK(f.len <= PROTO_MAX_PAYLOAD);
                CHECK(proto_payload_len(rx.dir, f.type) == (int)f.len);
                frame_bytes += (size_t)PROTO_HEADER_LEN + f.len + PROTO_CRC_LEN;
            }
            CHECK(rx.n < PROTO_MAX_FRAME);
            if (frame_bytes + rx.skipped_bytes + rx.n != fed) {
                CHECK_EQ(frame_bytes + rx.skipped_bytes + rx.n, fed);
                break;
            }
        }
        uint32_t rejects = 0;
        for (int r = 0; r < PROTO_REJECT_COUNT; r++) {
            rejects += rx.rejects[r];
        }
        CHECK_EQ((uint16_t)rejects, rx.bad_frames);
        CHECK(rx.bad_frames != bad_before);
        printf("random bytes (%s): %zu bytes, %u frames, %u rejected, %u skipped\n",
               d == 0 ? "to board" : "to host", fed, (unsigned)rx.frames, (unsigned)rejects,
               (unsigned)rx.skipped_bytes);
    }
}

static size_t random_frame(uint8_t *out, proto_dir dir, uint16_t seq)
{
    static const uint8_t to_board[] = {PROTO_HELLO, PROTO_SCHEDULE, PROTO_STOP};
    static const uint8_t to_host[] = {PROTO_HELLO_ACK, PROTO_STATUS};
    uint8_t type = dir == PROTO_DIR_TO_BOARD ? to_board[rnd_below(3)] : to_host[rnd_below(2)];
    uint8_t p[PROTO_MAX_PAYLOAD];
    for (size_t i = 0; i < sizeof p; i++) {
        p[i] = noise_byte();
    }
    return proto_encode(out, type, seq, p, (uint8_t)proto_payload_len(dir, type));
}

static void test_frames_hidden_in_noise(void)
{
    /* Every real frame is found, in order, whatever noise precedes it (a bogus header in the
     * noise may hold it back until the header's own length has passed, never lose it). The
     * seeds are fixed; a bogus header passing its CRC by chance would show up as an extra
     * frame, which is allowed (it is noise that happens to be a valid frame), so the real ones
     * are looked for as a subsequence by their SEQ. */
    for (int d = 0; d < 2; d++) {
        proto_dir dir = d == 0 ? PROTO_DIR_TO_BOARD : PROTO_DIR_TO_HOST;
        proto_rx rx;
        proto_rx_init(&rx, dir);
        rng_state = (uint64_t)(UINT64_C(0xD1B54A32D192ED03) + (uint64_t)d);
        uint16_t expect = 0, extra = 0;
        uint32_t sent = 0;
        for (uint32_t round = 0; round < 20000u; round++) {
            uint8_t buf[PROTO_MAX_FRAME * 3];
            size_t n = 0;
            size_t noise = rnd_below(PROTO_MAX_FRAME * 2);
            for (size_t i = 0; i < noise; i++) {
                buf[n++] = noise_byte();
            }
            /* Real frames carry SEQ >= 0x8000 so noise frames (random SEQ) rarely mimic one
             * in sequence. */
            n += random_frame(&buf[n], dir, (uint16_t)(0x8000u + (sent & 0x7FFFu)));
            sent++;
            for (size_t i = 0; i < n; i++) {
                proto_rx_push(&rx, buf[i]);
                proto_frame f;
                for (int k = 0; k < 64 && proto_rx_poll(&rx, &f); k++) {
                    if (f.seq == (uint16_t)(0x8000u + (expect & 0x7FFFu))) {
                        expect++;
                    } else {
                        extra++;
                    }
                }
            }
        }
        /* Flush: enough non-sync bytes to end any bogus header holding the last frame. */
        for (size_t i = 0; i < PROTO_MAX_FRAME; i++) {
            proto_rx_push(&rx, 0x00);
            proto_frame f;
            for (int k = 0; k < 64 && proto_rx_poll(&rx, &f); k++) {
                if (f.seq == (uint16_t)(0x8000u + (expect & 0x7FFFu))) {
                    expect++;
                } else {
                    extra++;
                }
            }
        }
        CHECK_EQ(expect, (uint16_t)sent);
        printf("frames in noise (%s): %u sent, %u found, %u noise frames\n",
               d == 0 ? "to board" : "to host", (unsigned)sent, (unsigned)expect,
               (unsigned)extra);
    }
}

/* ---- board ---- */

static void test_board_random_safety(void)
{
    /* Random HELLO / SCHEDULE / STOP / ticks / edge checks. After every step the coils obey
     * the rules, checked against a model kept here from what the test itself sent:
     *   - never a bit other than the two coils;
     *   - off while unconfigured, stopped, or the last reading above the limit;
     *   - off when no schedule the board accepted was for any of the last watchdog_periods
     *     windows (the model's own record of accepted windows). */
    rng_state = UINT64_C(0x243F6A8885A308D3);
    board_t b;
    board_init(&b);
    bool m_conf = false, m_stopped = false, m_fed = false, m_over = false;
    uint8_t m_wd = 2;
    uint16_t m_period = 5000, m_limit = 0xFFFF, m_last = 0;
    uint32_t m_tick = 0, m_fed_window = 0;
    bool m_next = false;
    uint32_t m_next_window = 0;
    uint32_t opens = 0;

    uint32_t predicted_edges = 0, predicted_ticks = 0;
    for (uint32_t step = 0; step < 400000u; step++) {
        /* The look-ahead the firmware arms on Timer1 equals what the board then does. */
        {
            board_t copy = b;
            uint16_t off, off2;
            uint8_t after;
            bool has = board_next_event(&b, &off, &after);
            CHECK_EQ(has, board_next_edge(&copy, &off2));
            if (has) {
                CHECK_EQ(off, off2);
                CHECK_EQ(after, board_edges_due(&copy, off));
                predicted_edges++;
            }
            copy = b;
            uint8_t at_tick = board_coils_at_next_tick(&b);
            board_tick_begin(&copy, b.tick + 1u);
            CHECK_EQ(at_tick, copy.coils);
            if (at_tick != 0u) {
                predicted_ticks++;
            }
        }
        uint32_t what = rnd_below(100);
        if (what < 2u) {
            proto_hello h = {rnd_below(8) ? 1u : (uint8_t)rnd(), (uint8_t)rnd_below(60),
                             (uint16_t)(rnd_below(8) ? 1000u + rnd_below(19001) : rnd()),
                             (uint16_t)(rnd_below(2) ? 0xFFFFu : rnd_below(1024))};
            uint8_t p[PROTO_LEN_HELLO];
            proto_pack_hello(p, &h);
            proto_frame f = {PROTO_HELLO, 0, PROTO_LEN_HELLO, {0}};
            memcpy(f.payload, p, sizeof p);
            board_reply r;
            board_on_frame(&b, &f, 0, &r);
            bool ok = h.protocol == 1u && h.watchdog_periods >= 1u && h.watchdog_periods <= 50u &&
                      h.period_us >= 1000u && h.period_us <= 20000u;
            CHECK_EQ(r.ack.accepted, ok);
            if (ok) {
                m_conf = true;
                m_stopped = false;
                m_fed = false;
                m_next = false;
                m_wd = h.watchdog_periods;
                m_period = h.period_us;
                m_limit = h.pressure_limit_counts;
                m_tick = 0;
                m_over = m_limit != 0xFFFFu && m_last > m_limit;
            }
        } else if (what < 3u) {
            proto_frame f = {PROTO_STOP, 0, 0, {0}};
            board_reply r;
            board_on_frame(&b, &f, 0, &r);
            m_stopped = true;
            m_next = false;
        } else if (what < 50u) {
            proto_schedule s;
            memset(&s, 0, sizeof s);
            uint32_t pick = rnd_below(10);
            s.window = pick < 5u ? m_tick : pick < 8u ? m_tick + 1u : m_tick + rnd();
            s.initial = (uint8_t)(rnd_below(10) ? rnd_below(4) : rnd());
            for (int v = 0; v < 2; v++) {
                s.n[v] = (uint8_t)(rnd_below(10) ? rnd_below(5) : rnd_below(8));
                uint16_t o = 0;
                for (uint8_t i = 0; i < s.n[v] && i < PROTO_MAX_EDGES; i++) {
                    o = (uint16_t)(o + rnd_below(m_period / 3u + 1u));
                    s.edge[v][i].offset_us = o;
                    s.edge[v][i].on = (uint8_t)(rnd_below(20) ? rnd_below(2) : 2u);
                }
            }
            uint8_t p[PROTO_LEN_SCHEDULE];
            proto_pack_schedule(p, &s);
            proto_frame f = {PROTO_SCHEDULE, 0, PROTO_LEN_SCHEDULE, {0}};
            memcpy(f.payload, p, sizeof p);
            uint32_t before = b.schedules_accepted;
            board_reply r;
            board_on_frame(&b, &f, (uint16_t)rnd_below(m_period), &r);
            bool accepted = b.schedules_accepted != before;
            uint32_t ahead = s.window - m_tick;
            bool ok = m_conf && !m_stopped && ahead <= 1u &&
                      board_check_schedule(&s, m_period) == BOARD_SCHED_OK;
            CHECK_EQ(accepted, ok);
            if (accepted && ahead == 0u) {
                m_fed = true;
                m_fed_window = m_tick;
            } else if (accepted) {
                m_next = true;
                m_next_window = s.window;
            }
        } else if (what < 80u) {
            uint16_t off = (uint16_t)rnd_below(m_period);
            (void)board_edges_due(&b, off);
        } else {
            uint32_t t = m_tick + (rnd_below(50) ? 1u : 1u + rnd_below(3));
            uint16_t chamber = (uint16_t)(rnd_below(4) ? rnd_below(700) : rnd_below(1024));
            proto_status st;
            board_on_tick(&b, t, chamber, 0, 0, &st);
            m_tick = t;
            m_last = chamber;
            m_over = m_limit != 0xFFFFu && chamber > m_limit;
            if (m_next && m_next_window == t) {
                m_fed = true;
                m_fed_window = t;
            }
            m_next = false;
            CHECK_EQ(st.tick, t);
            CHECK_EQ((st.faults & PROTO_FAULT_UNCONFIGURED) != 0u, !m_conf);
            CHECK_EQ((st.faults & PROTO_FAULT_STOPPED) != 0u, m_stopped);
            CHECK_EQ((st.faults & PROTO_FAULT_OVER_PRESSURE) != 0u, m_over);
        }
        bool m_starved = !m_fed || (uint32_t)(m_tick - m_fed_window) >= m_wd;
        bool must_be_off = !m_conf || m_stopped || m_over || m_starved;
        CHECK((b.coils & ~3u) == 0u);
        if (must_be_off && b.coils != 0u) {
            fprintf(stderr, "step %u: coils %u open (conf %d stopped %d over %d starved %d)\n",
                    (unsigned)step, (unsigned)b.coils, m_conf, m_stopped, m_over, m_starved);
            CHECK(false);
            break;
        }
        if (b.coils != 0u) {
            opens++;
        }
    }
    /* The walk must reach the open states, or it checked nothing. */
    CHECK(opens > 1000u);
    CHECK(predicted_edges > 1000u);
    CHECK(predicted_ticks > 1000u);
    printf("board random walk: 400000 steps, coils open in %u, %u edge and %u open-tick "
           "predictions checked\n", (unsigned)opens, (unsigned)predicted_edges,
           (unsigned)predicted_ticks);
}

int main(int argc, char **argv)
{
    (void)argc;
    (void)argv;
    RUN(test_random_bytes);
    RUN(test_frames_hidden_in_noise);
    RUN(test_board_random_safety);
    return unit_report("test_fuzz");
}

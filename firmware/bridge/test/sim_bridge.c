/*
 * The AVR build, run in simavr (libsimavr), checked from the outside as a host would see it:
 * the harness talks to the simulated USART0 with the same protocol code, drives the ADC
 * inputs, and watches the coil pins (PD7, PB0) and Timer1's compare match, all on the
 * simulator's cycle clock (16 MHz, 62.5 ns).
 *
 * What it checks: boot with coils off and UNCONFIGURED STATUS every 5000 us; HELLO ->
 * HELLO_ACK and STATUS at the new period; scheduled edges on the pins at their offsets from
 * the tick (the jitter is printed); the watchdog closing both coils at last_window + 2;
 * over-pressure; a corrupt frame counted; STOP closing at once and refusing schedules; and a
 * dead tick timer ending in an AVR watchdog reset with the coils off and the board
 * unconfigured again.
 *
 * Usage: sim_bridge build/bridge.elf
 */
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <avr_adc.h>
#include <avr_ioport.h>
#include <avr_timer.h>
#include <avr_uart.h>
#include <sim_avr.h>
#include <sim_elf.h>

#include "protocol.h"

#define F_CPU_HZ 16000000u
#define CYC_PER_US 16u
/* 8N1 at 250000 baud is 40 us a byte; simavr's UART takes in one every ~44 us (it counts 11
 * bits), so the harness sends at that pace rather than fill its input FIFO. */
#define BYTE_CYCLES (44u * CYC_PER_US)
#define TIMSK1_ADDR 0x6F                       /* ATmega328P data-space address */

static avr_t *avr;
static unsigned checks, failures;

#define EXPECT(cond, ...)                                                                    \
    do {                                                                                     \
        checks++;                                                                            \
        if (!(cond)) {                                                                       \
            failures++;                                                                      \
            printf("  FAIL %s:%d: %s: ", __FILE__, __LINE__, #cond);                         \
            printf(__VA_ARGS__);                                                             \
            printf("\n");                                                                    \
        }                                                                                    \
    } while (0)

/* ---- what the board sends ---- */

typedef struct {
    uint64_t cycle; /* when its last byte left the UART */
    proto_frame f;
} rx_item;

#define MAX_RX 8192
static rx_item rxq[MAX_RX];
static size_t rx_count, rx_read;
static proto_rx host_rx;

static void uart_out(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    proto_frame f;
    proto_rx_push(&host_rx, (uint8_t)value);
    while (proto_rx_poll(&host_rx, &f)) {
        if (rx_count < MAX_RX) {
            rxq[rx_count].cycle = avr->cycle;
            rxq[rx_count].f = f;
            rx_count++;
        }
    }
}

/* ---- coil pins and ticks ---- */

typedef struct {
    uint64_t cycle;
    int coil; /* 0 charging (PD7), 1 exhaust (PB0) */
    int value;
} pin_event;

#define MAX_PIN 8192
static pin_event pins[MAX_PIN];
static size_t pin_count;
static int coil_now[2];

static void pin_changed(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    int coil = (int)(intptr_t)param;
    if ((int)(value & 1u) == coil_now[coil]) {
        return;
    }
    coil_now[coil] = (int)(value & 1u);
    if (pin_count < MAX_PIN) {
        pins[pin_count].cycle = avr->cycle;
        pins[pin_count].coil = coil;
        pins[pin_count].value = coil_now[coil];
        pin_count++;
    }
}

#define MAX_TICKS 8192
static uint64_t tick_cycles[MAX_TICKS]; /* compare-match cycles, in order */
static size_t tick_count;

static void timer_compare(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)value;
    (void)param;
    if (tick_count < MAX_TICKS) {
        tick_cycles[tick_count++] = avr->cycle;
    }
}

/* ---- what the host sends, paced at the line's byte rate ---- */

static uint8_t txq[4096];
static size_t tx_len, tx_pos;
static uint64_t tx_next;
static uint16_t host_seq;
static avr_irq_t *uart_in;

static void send_frame(uint8_t type, const uint8_t *payload, uint8_t len)
{
    uint8_t buf[PROTO_MAX_FRAME];
    size_t n = proto_encode(buf, type, host_seq++, payload, len);
    if (tx_len + n <= sizeof txq) {
        memcpy(&txq[tx_len], buf, n);
        tx_len += n;
    }
}

static void send_hello(uint8_t wd, uint16_t period, uint16_t limit)
{
    proto_hello h = {1, wd, period, limit};
    uint8_t p[PROTO_LEN_HELLO];
    proto_pack_hello(p, &h);
    send_frame(PROTO_HELLO, p, PROTO_LEN_HELLO);
}

static void send_schedule(const proto_schedule *s)
{
    uint8_t p[PROTO_LEN_SCHEDULE];
    proto_pack_schedule(p, s);
    send_frame(PROTO_SCHEDULE, p, PROTO_LEN_SCHEDULE);
}

/* ---- running ---- */

static bool crashed;

static void run_until(uint64_t cycle)
{
    while (avr->cycle < cycle) {
        if (tx_pos < tx_len && avr->cycle >= tx_next) {
            avr_raise_irq(uart_in, txq[tx_pos++]);
            tx_next = avr->cycle + BYTE_CYCLES;
            if (tx_pos == tx_len) {
                tx_pos = tx_len = 0;
            }
        }
        int state = avr_run(avr);
        if (state == cpu_Done || state == cpu_Crashed) {
            crashed = true;
            return;
        }
    }
}

static void run_us(uint64_t us)
{
    run_until(avr->cycle + us * CYC_PER_US);
}

static bool tx_idle(void)
{
    return tx_pos == tx_len;
}

/* Runs until the board sends a frame of this type (skipping others); NULL on timeout. */
static const rx_item *wait_frame(uint8_t type, uint64_t timeout_us)
{
    uint64_t end = avr->cycle + timeout_us * CYC_PER_US;
    for (;;) {
        while (rx_read < rx_count) {
            const rx_item *it = &rxq[rx_read++];
            if (it->f.type == type) {
                return it;
            }
        }
        if (avr->cycle >= end || crashed) {
            return NULL;
        }
        run_until(avr->cycle + 8u * CYC_PER_US);
    }
}

static bool wait_status(proto_status *st, uint64_t timeout_us)
{
    const rx_item *it = wait_frame(PROTO_STATUS, timeout_us);
    if (it == NULL) {
        return false;
    }
    proto_unpack_status(it->f.payload, st);
    if (getenv("SIM_TRACE") != NULL) {
        printf("    [%.3f ms] STATUS tick %u faults 0x%02x coils %u last_window %u bad %u (ticks seen %zu)\n",
               (double)it->cycle / 16000.0, st->tick, st->faults, st->coils, st->last_window,
               st->bad_frames, tick_count);
    }
    return true;
}

static void set_adc_mv(int channel, uint32_t mv)
{
    avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, channel), mv);
}

/* The first change of a coil to value at or after a cycle, or -1. */
static int64_t last_pin_cycle(int coil, int value, uint64_t after)
{
    for (size_t i = 0; i < pin_count; i++) {
        if (pins[i].coil == coil && pins[i].value == value && pins[i].cycle >= after) {
            return (int64_t)pins[i].cycle;
        }
    }
    return -1;
}

int main(int argc, char **argv)
{
    if (argc < 2) {
        fprintf(stderr, "usage: %s bridge.elf\n", argv[0]);
        return 2;
    }
    elf_firmware_t fw;
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(argv[1], &fw) != 0) {
        fprintf(stderr, "cannot read %s\n", argv[1]);
        return 2;
    }
    strcpy(fw.mmcu, "atmega328p");
    fw.frequency = F_CPU_HZ;
    fw.vcc = fw.avcc = fw.aref = 5000;
    avr = avr_make_mcu_by_name(fw.mmcu);
    if (avr == NULL) {
        fprintf(stderr, "simavr has no atmega328p\n");
        return 2;
    }
    avr_init(avr);
    avr_load_firmware(avr, &fw);
    avr->log = getenv("SIM_LOG") ? atoi(getenv("SIM_LOG")) : 0;

    /* The UART: raw bytes to our receiver, not simavr's line printer. */
    uint32_t flags = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(uint32_t)AVR_UART_FLAG_STDIO;
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                            uart_out, NULL);
    uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    proto_rx_init(&host_rx, PROTO_DIR_TO_HOST);

    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), IOPORT_IRQ_PIN7),
                            pin_changed, (void *)(intptr_t)0);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), IOPORT_IRQ_PIN0),
                            pin_changed, (void *)(intptr_t)1);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_TIMER_GETIRQ('1'), TIMER_IRQ_OUT_COMP + 0),
                            timer_compare, NULL);

    /* 1.0 V chamber (204 counts), 3.0 V supply (614 counts). */
    set_adc_mv(0, 1000);
    set_adc_mv(1, 3000);

    /* ---- 1. boot: coils off, UNCONFIGURED STATUS every 5000 us ---- */
    printf("boot\n");
    proto_status st, prev;
    EXPECT(wait_status(&st, 20000), "no STATUS within 20 ms of reset");
    int unconf = 0;
    for (int i = 0; i < 6; i++) {
        prev = st;
        if (!wait_status(&st, 7000)) {
            EXPECT(false, "STATUS %d missing", i);
            break;
        }
        EXPECT(st.faults == PROTO_FAULT_UNCONFIGURED, "faults %u", st.faults);
        EXPECT(st.coils == 0, "coils %u", st.coils);
        EXPECT(st.tick == prev.tick + 1u, "tick %u after %u", st.tick, prev.tick);
        EXPECT(st.board_time_us - prev.board_time_us == 5000u, "dt %u us",
               st.board_time_us - prev.board_time_us);
        EXPECT(st.last_window == PROTO_NO_WINDOW, "last_window %u", st.last_window);
        unconf++;
    }
    /* The tick marker (OC1A) on the simulator's clock: the ticks themselves 5000 us apart,
     * to the simulator's resolution (it updates timers at instruction boundaries). Setting
     * the timer up at boot raises the same event a few times, 0.5 us apart: not ticks. */
    EXPECT(tick_count >= 6, "%zu tick compare matches", tick_count);
    if (tick_count >= 6) {
        double lo = 1e9, hi = 0;
        for (size_t i = tick_count - 5u; i < tick_count; i++) {
            double d = (double)(tick_cycles[i] - tick_cycles[i - 1u]) / CYC_PER_US;
            lo = d < lo ? d : lo;
            hi = d > hi ? d : hi;
        }
        printf("  %d UNCONFIGURED STATUS frames, board_time_us 5000 apart; ticks %.3f .. %.3f us "
               "apart on the simulator clock\n", unconf, lo, hi);
        EXPECT(lo > 4999.5 && hi < 5000.5, "ticks %.3f .. %.3f us apart", lo, hi);
    }
    EXPECT(st.chamber_counts >= 203 && st.chamber_counts <= 205, "chamber %u for 1.0 V",
           st.chamber_counts);
    EXPECT(st.supply_counts >= 612 && st.supply_counts <= 615, "supply %u for 3.0 V",
           st.supply_counts);
    printf("  ADC: chamber %u counts at 1.0 V, supply %u at 3.0 V\n", st.chamber_counts,
           st.supply_counts);
    EXPECT(pin_count == 0 && coil_now[0] == 0 && coil_now[1] == 0, "a coil moved while unconfigured");

    /* ---- 2. HELLO: a refused one changes nothing, then an accepted one ---- */
    printf("hello\n");
    {
        proto_hello h = {2, 2, 5000, 900}; /* protocol 2: not spoken */
        uint8_t p[PROTO_LEN_HELLO];
        proto_pack_hello(p, &h);
        send_frame(PROTO_HELLO, p, PROTO_LEN_HELLO);
        const rx_item *it = wait_frame(PROTO_HELLO_ACK, 10000);
        EXPECT(it != NULL, "no HELLO_ACK for a refused HELLO");
        if (it != NULL) {
            proto_hello_ack ack;
            proto_unpack_hello_ack(it->f.payload, &ack);
            EXPECT(ack.accepted == 0 && ack.watchdog_periods == 2 && ack.period_us == 5000 &&
                       ack.pressure_limit_counts == 0xFFFF,
                   "refused ack %u %u %u %u", ack.accepted, ack.watchdog_periods, ack.period_us,
                   ack.pressure_limit_counts);
        }
        prev = st;
        EXPECT(wait_status(&st, 10000) && (st.faults & PROTO_FAULT_UNCONFIGURED) &&
                   st.tick > prev.tick,
               "after a refused HELLO: tick %u faults %u", st.tick, st.faults);
    }
    send_hello(2, 5000, 900);
    const rx_item *ack_it = wait_frame(PROTO_HELLO_ACK, 10000);
    EXPECT(ack_it != NULL, "no HELLO_ACK");
    if (ack_it != NULL) {
        proto_hello_ack ack;
        proto_unpack_hello_ack(ack_it->f.payload, &ack);
        EXPECT(ack.accepted == 1 && ack.protocol == 1 && ack.adc_bits == 10 &&
                   ack.watchdog_periods == 2 && ack.period_us == 5000 &&
                   ack.pressure_limit_counts == 900,
               "ack %u %u %u %u %u %u", ack.accepted, ack.protocol, ack.adc_bits,
               ack.watchdog_periods, ack.period_us, ack.pressure_limit_counts);
    }
    EXPECT(wait_status(&st, 10000), "no STATUS after HELLO");
    EXPECT(st.tick == 0 && st.faults == PROTO_FAULT_WATCHDOG && st.coils == 0,
           "tick %u faults %u coils %u", st.tick, st.faults, st.coils);
    size_t tick0_index = tick_count; /* compare matches from here are ticks 1, 2, ... */

    /* ---- 3. schedules: edges at their offsets ---- */
    printf("schedules\n");
    /* Each window: charging on at the start (initial), off at 1500; exhaust on at 2500, off
     * at 4000. Sent for the next window right after each STATUS, as a host would. */
    int64_t worst = 0, worst_neg = 0, worst_k[4] = {0, 0, 0, 0};
    int measured = 0;
    uint32_t last_sched_window = 0;
    for (int w = 0; w < 12; w++) {
        proto_schedule s;
        memset(&s, 0, sizeof s);
        s.window = st.tick + 1u;
        s.initial = 1;
        s.n[0] = 1;
        s.edge[0][0] = (proto_edge){1500, 0};
        s.n[1] = 2;
        s.edge[1][0] = (proto_edge){2500, 1};
        s.edge[1][1] = (proto_edge){4000, 0};
        if (w == 11) {
            /* The last one holds both open: the watchdog has something to close. */
            s.initial = 3;
            s.n[0] = s.n[1] = 0;
            memset(s.edge, 0, sizeof s.edge);
        }
        send_schedule(&s);
        last_sched_window = s.window;
        if (!wait_status(&st, 10000)) {
            EXPECT(false, "STATUS missing at window %d", w);
            break;
        }
        EXPECT(st.tick == s.window, "tick %u, schedule for %u", st.tick, s.window);
        if (w >= 1 && w < 11) {
            /* The window that just ended (st.tick - 1) is measured: its tick start is the
             * compare match for it, then each edge is compared with start + offset. */
            size_t idx = tick0_index + (st.tick - 1u) - 1u;
            if (idx < tick_count) {
                uint64_t start = tick_cycles[idx];
                const struct {
                    int coil, value;
                    uint32_t off;
                } want[] = {{0, 1, 0}, {0, 0, 1500}, {1, 1, 2500}, {1, 0, 4000}};
                /* Exactly the four scheduled changes in the window: no glitch, no extra. */
                size_t changes = 0;
                uint64_t end = start + 5000u * CYC_PER_US;
                for (size_t i = 0; i < pin_count; i++) {
                    if (pins[i].cycle >= start && pins[i].cycle < end) {
                        changes++;
                    }
                }
                EXPECT(changes == 4, "window %u: %zu coil changes, want 4", st.tick - 1u, changes);
                for (size_t k = 0; k < 4; k++) {
                    int64_t c = last_pin_cycle(want[k].coil, want[k].value,
                                               start > 16u * 100u ? start - 16u * 100u : 0u);
                    int64_t lag = c - (int64_t)(start + want[k].off * CYC_PER_US);
                    EXPECT(c >= 0 && lag >= 0 && lag < 25 * (int64_t)CYC_PER_US,
                           "window %u edge %zu lag %.2f us", st.tick - 1u, k,
                           (double)lag / CYC_PER_US);
                    if (lag > worst) worst = lag;
                    if (lag > worst_k[k]) worst_k[k] = lag;
                    if (lag < worst_neg) worst_neg = lag;
                    measured++;
                }
            }
        }
        EXPECT(st.faults == 0 || w == 0, "faults %u at window %u", st.faults, st.tick);
    }
    printf("  %d edges measured: lag after tick + offset %.2f .. %.2f us\n", measured,
           (double)worst_neg / CYC_PER_US, (double)worst / CYC_PER_US);
    printf("  worst lag by edge: window start %.2f, @1500 %.2f, @2500 %.2f, @4000 %.2f us\n",
           (double)worst_k[0] / CYC_PER_US, (double)worst_k[1] / CYC_PER_US,
           (double)worst_k[2] / CYC_PER_US, (double)worst_k[3] / CYC_PER_US);

    /* ---- 4. watchdog: last window held for one period, off at last_window + 2 ---- */
    printf("watchdog\n");
    EXPECT(coil_now[0] == 1 && coil_now[1] == 1, "coils %d %d in the last window", coil_now[0],
           coil_now[1]);
    EXPECT(wait_status(&st, 10000) && st.tick == last_sched_window + 1u && st.coils == 3 &&
               st.faults == 0,
           "tick %u coils %u faults %u (want held)", st.tick, st.coils, st.faults);
    EXPECT(wait_status(&st, 10000) && st.tick == last_sched_window + 2u && st.coils == 0 &&
               st.faults == PROTO_FAULT_WATCHDOG,
           "tick %u coils %u faults %u (want watchdog)", st.tick, st.coils, st.faults);
    {
        size_t idx = tick0_index + last_sched_window + 2u - 1u;
        int64_t off0 = last_pin_cycle(0, 0, 0), off1 = last_pin_cycle(1, 0, 0);
        /* the last falling edges are the watchdog's */
        for (size_t i = 0; i < pin_count; i++) {
            if (pins[i].value == 0) {
                if (pins[i].coil == 0) off0 = (int64_t)pins[i].cycle;
                else off1 = (int64_t)pins[i].cycle;
            }
        }
        if (idx < tick_count) {
            double l0 = (double)(off0 - (int64_t)tick_cycles[idx]) / CYC_PER_US;
            double l1 = (double)(off1 - (int64_t)tick_cycles[idx]) / CYC_PER_US;
            printf("  coils closed %.2f / %.2f us after tick last_window + 2\n", l0, l1);
            EXPECT(l0 >= 0 && l0 < 25 && l1 >= 0 && l1 < 25, "closing lag %.2f %.2f", l0, l1);
        }
    }

    /* ---- 5. over-pressure ---- */
    printf("over-pressure\n");
    set_adc_mv(0, 4500); /* 921 counts > 900 */
    for (int w = 0; w < 3; w++) {
        proto_schedule s;
        memset(&s, 0, sizeof s);
        s.window = st.tick + 1u;
        s.initial = 3;
        send_schedule(&s);
        EXPECT(wait_status(&st, 10000), "STATUS missing");
    }
    EXPECT(st.coils == 0 && (st.faults & PROTO_FAULT_OVER_PRESSURE) && st.chamber_counts > 900,
           "coils %u faults %u chamber %u", st.coils, st.faults, st.chamber_counts);
    EXPECT(coil_now[0] == 0 && coil_now[1] == 0, "pins open under over-pressure");
    set_adc_mv(0, 1000);
    for (int w = 0; w < 2; w++) {
        proto_schedule s;
        memset(&s, 0, sizeof s);
        s.window = st.tick + 1u;
        s.initial = 3;
        send_schedule(&s);
        EXPECT(wait_status(&st, 10000), "STATUS missing");
    }
    EXPECT(st.coils == 3 && st.faults == 0, "coils %u faults %u after the pressure fell",
           st.coils, st.faults);

    /* ---- 6. a corrupt frame is counted ---- */
    printf("corrupt frame\n");
    uint16_t bad_before = st.bad_frames;
    {
        proto_schedule s;
        memset(&s, 0, sizeof s);
        s.window = st.tick + 1u;
        s.initial = 3;
        uint8_t p[PROTO_LEN_SCHEDULE];
        proto_pack_schedule(p, &s);
        uint8_t buf[PROTO_MAX_FRAME];
        size_t n = proto_encode(buf, PROTO_SCHEDULE, host_seq++, p, PROTO_LEN_SCHEDULE);
        buf[n - 1u] ^= 0x01; /* bad CRC */
        memcpy(&txq[tx_len], buf, n);
        tx_len += n;
        /* and a good one right behind it */
        send_schedule(&s);
    }
    EXPECT(wait_status(&st, 10000), "STATUS missing");
    if (st.bad_frames == bad_before) {
        EXPECT(wait_status(&st, 10000), "STATUS missing");
    }
    EXPECT(st.bad_frames == (uint16_t)(bad_before + 1u) && (st.faults & PROTO_FAULT_RX_ERROR),
           "bad_frames %u (was %u) faults %u", st.bad_frames, bad_before, st.faults);

    /* ---- 7. STOP: off at once, schedules refused until HELLO ---- */
    printf("stop\n");
    {
        proto_schedule s;
        memset(&s, 0, sizeof s);
        s.window = st.tick + 1u;
        s.initial = 3;
        send_schedule(&s);
        EXPECT(wait_status(&st, 10000) && st.coils == 3, "coils %u before STOP", st.coils);
        run_us(1000);
        send_frame(PROTO_STOP, NULL, 0);
        while (!tx_idle()) {
            run_us(10);
        }
        uint64_t sent = avr->cycle;
        run_us(2000);
        int64_t c0 = -1, c1 = -1;
        for (size_t i = 0; i < pin_count; i++) {
            if (pins[i].cycle >= sent - BYTE_CYCLES && pins[i].value == 0) {
                if (pins[i].coil == 0 && c0 < 0) c0 = (int64_t)pins[i].cycle;
                if (pins[i].coil == 1 && c1 < 0) c1 = (int64_t)pins[i].cycle;
            }
        }
        EXPECT(c0 >= 0 && c1 >= 0, "coils did not close after STOP");
        printf("  coils closed %.2f / %.2f us after STOP's last byte was handed to the UART\n",
               (double)(c0 - (int64_t)sent) / CYC_PER_US, (double)(c1 - (int64_t)sent) / CYC_PER_US);
        s.window = st.tick + 1u;
        send_schedule(&s);
        EXPECT(wait_status(&st, 10000), "STATUS missing");
        EXPECT(wait_status(&st, 10000) && st.coils == 0 && (st.faults & PROTO_FAULT_STOPPED),
               "coils %u faults %u while stopped", st.coils, st.faults);
        EXPECT(coil_now[0] == 0 && coil_now[1] == 0, "pins open while stopped");
    }

    /* ---- 8. a dead tick timer: the AVR watchdog resets the chip ---- */
    printf("hardware watchdog\n");
    send_hello(2, 5000, 900);
    EXPECT(wait_frame(PROTO_HELLO_ACK, 10000) != NULL, "no HELLO_ACK");
    EXPECT(wait_status(&st, 10000), "STATUS missing");
    {
        proto_schedule s;
        memset(&s, 0, sizeof s);
        s.window = st.tick + 1u;
        s.initial = 3;
        send_schedule(&s);
        EXPECT(wait_status(&st, 10000) && st.coils == 3, "coils %u", st.coils);
        /* Timer1's compare interrupt disabled behind the firmware's back: no more ticks, so
         * the board watchdog cannot run; the loop stops kicking the AVR watchdog. */
        avr->data[TIMSK1_ADDR] = 0;
        uint64_t killed = avr->cycle;
        uint64_t end = killed + 200000u * CYC_PER_US;
        int64_t closed = -1;
        while (avr->cycle < end && !crashed) {
            run_us(50);
            if (closed < 0 && coil_now[0] == 0 && coil_now[1] == 0) {
                closed = (int64_t)(avr->cycle - killed);
            }
        }
        EXPECT(closed >= 0, "coils still open 200 ms after the timer died");
        if (closed >= 0) {
            printf("  coils closed by the watchdog reset %.1f ms after the timer died\n",
                   (double)closed / CYC_PER_US / 1000.0);
            EXPECT(closed < 100000 * (int64_t)CYC_PER_US, "%.1f ms", (double)closed / 16000.0);
        }
        EXPECT(wait_status(&st, 20000) && (st.faults & PROTO_FAULT_UNCONFIGURED) && st.coils == 0,
               "after the reset: faults %u coils %u", st.faults, st.coils);
    }

    printf("simavr: %u checks, %u failed%s\n", checks, failures, crashed ? " (simulator stopped)" : "");
    return failures == 0 && !crashed ? EXIT_SUCCESS : EXIT_FAILURE;
}

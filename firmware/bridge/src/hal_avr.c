/* ATmega328P hardware layer of the bridge board: see hal.h. */
#include "hal.h"

#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/wdt.h>
#include <util/atomic.h>

#define COIL_CHG_PORT PORTD
#define COIL_CHG_DDR DDRD
#define COIL_CHG_BIT PD7
#define COIL_EXH_PORT PORTB
#define COIL_EXH_DDR DDRB
#define COIL_EXH_BIT PB0
#define TICK_MARK_DDR DDRB /* D9 = PB1 = OC1A */
#define TICK_MARK_BIT PB1

/* Timer1 at F_CPU / 8: 2 counts per microsecond at 16 MHz. */
#define COUNTS_PER_US (F_CPU / 8000000UL)
#if COUNTS_PER_US != 2
#error "the tick timer assumes a 16 MHz clock (prescaler 8 -> 0.5 us counts)"
#endif

#define BAUD 250000UL
/* U2X: UBRR = F_CPU / (8 * BAUD) - 1 = 7, exact at 16 MHz (0 % error). */
#define UBRR_VALUE ((F_CPU / (8UL * BAUD)) - 1UL)
#if (F_CPU % (8UL * BAUD)) != 0
#error "250000 baud is not exact at this F_CPU"
#endif

/*
 * Coils off before anything else. .init1 runs right after the reset vector, before
 * __zero_reg__ and the stack are set up (.init2) and before .data/.bss are initialised, so it
 * is written with sbi/cbi only, which need neither. The pins are inputs at reset already; this
 * makes them driven-low outputs from the first microseconds (the driver board still needs
 * gate pull-downs for the time the bootloader runs with the pins floating).
 */
void coils_off_at_reset(void) __attribute__((naked, used, section(".init1")));
void coils_off_at_reset(void)
{
    __asm__ __volatile__(
        "cbi %[pd], %[bd]\n\t"
        "sbi %[dd], %[bd]\n\t"
        "cbi %[pb], %[bb]\n\t"
        "sbi %[db], %[bb]\n\t"
        :
        : [pd] "I"(_SFR_IO_ADDR(PORTD)), [dd] "I"(_SFR_IO_ADDR(DDRD)), [bd] "I"(PD7),
          [pb] "I"(_SFR_IO_ADDR(PORTB)), [db] "I"(_SFR_IO_ADDR(DDRB)), [bb] "I"(PB0));
}

/*
 * After a watchdog reset the WDT stays enabled (WDRF forces WDE) with its shortest timeout,
 * so it must be switched off before the C start-up code runs long, or the chip would reset
 * in a loop. main enables it again at 60 ms once everything is set up.
 */
/* MCUSR as found at reset (power-on, external, brown-out, watchdog), kept in .noinit for a
 * debugger or simulator to read: the flags must be cleared for the WDT to turn off. */
uint8_t hal_reset_cause __attribute__((section(".noinit")));
void wdt_off_at_reset(void) __attribute__((naked, used, section(".init3")));
void wdt_off_at_reset(void)
{
    hal_reset_cause = MCUSR;
    MCUSR = 0;
    wdt_disable();
}

/* ---- tick clock ---- */

static volatile uint32_t tick_now;     /* ticks since the last restart */
static volatile uint32_t us_base;      /* microsecond clock at the current tick's start */
static volatile uint16_t period_cur;   /* period in force, microseconds */
static volatile uint8_t isr_ticks;     /* free-running count of tick interrupts, for the WDT */
static uint8_t isr_ticks_seen;

/* ---- ADC chain: chamber (ADC0) then supply (ADC1), one tick's pair at a time ---- */

#define ADMUX_BASE _BV(REFS0) /* AVcc reference, right-adjusted */
enum { ADC_IDLE = 0, ADC_CHAMBER, ADC_SUPPLY };
static volatile uint8_t adc_state;
static volatile bool adc_again;        /* a new tick's pair waits for the running conversion */
static uint32_t adc_tick, adc_time, again_tick, again_time;
static uint16_t adc_chamber;
static volatile bool sample_ready;
static hal_sample sample;

/* Interrupts off. */
static void adc_start_pair(uint32_t tick, uint32_t time_us)
{
    if (adc_state != ADC_IDLE) {
        /* Cannot abort a conversion on the AVR: start over when it ends. */
        adc_again = true;
        again_tick = tick;
        again_time = time_us;
        return;
    }
    adc_tick = tick;
    adc_time = time_us;
    ADMUX = ADMUX_BASE | 0u;
    ADCSRA |= _BV(ADSC);
    adc_state = ADC_CHAMBER;
}

ISR(ADC_vect)
{
    uint16_t v = ADC;
    if (adc_again) {
        adc_again = false;
        adc_state = ADC_IDLE;
        adc_start_pair(again_tick, again_time);
        return;
    }
    if (adc_state == ADC_CHAMBER) {
        adc_chamber = v;
        ADMUX = ADMUX_BASE | 1u;
        ADCSRA |= _BV(ADSC);
        adc_state = ADC_SUPPLY;
        return;
    }
    sample.tick = adc_tick;
    sample.time_us = adc_time;
    sample.chamber = adc_chamber;
    sample.supply = v;
    sample_ready = true;
    adc_state = ADC_IDLE;
}

/* ---- hardware-timed coil changes (hal_coils_now, hal_arm) ---- */

static volatile bool tick_armed;
static volatile uint32_t armed_tick;
static volatile uint8_t armed_tick_coils;
static volatile uint8_t armed_edge_coils;

/* An edge closer than this to the counter is left to the loop: arming it could miss the
 * match and fire a window later. 4 counts = 2 us, well above the arming code's own time. */
#define ARM_MARGIN_COUNTS 4u

ISR(TIMER1_COMPB_vect)
{
    hal_set_coils(armed_edge_coils);
    TIMSK1 &= (uint8_t)~_BV(OCIE1B); /* one edge per arming */
}

ISR(TIMER1_COMPA_vect)
{
    us_base += period_cur;
    tick_now++;
    /* A new window: an edge armed for the old one must not fire in it. */
    TIMSK1 &= (uint8_t)~_BV(OCIE1B);
    if (tick_armed && armed_tick == tick_now) {
        hal_set_coils(armed_tick_coils);
    }
    tick_armed = false;
    isr_ticks++;
    adc_start_pair(tick_now, us_base);
}

static void timer_set(uint16_t period_us)
{
    period_cur = period_us;
    OCR1A = (uint16_t)(period_us * COUNTS_PER_US - 1u);
    TCNT1 = 0;
    TIFR1 = _BV(OCF1A); /* a match pending from the old period must not count */
}

void hal_coils_now(uint8_t coils)
{
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        TIMSK1 &= (uint8_t)~_BV(OCIE1B);
        tick_armed = false;
        hal_set_coils(coils);
    }
}

bool hal_arm(uint32_t tick, uint8_t tick_coils, bool has_edge, uint16_t edge_offset_us,
             uint8_t edge_coils)
{
    bool armed = false;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        /* The prediction is for the window of `tick`: if that window has ended (the tick
         * interrupt ran, or its match is pending), arming it would play it in the next. */
        if (tick_now != tick || (TIFR1 & _BV(OCF1A))) {
            break; /* leaves the ATOMIC_BLOCK's loop, restoring interrupts */
        }
        armed = true;
        tick_armed = true;
        armed_tick = tick + 1u;
        armed_tick_coils = tick_coils;
        uint16_t target = (uint16_t)(edge_offset_us * COUNTS_PER_US);
        if (has_edge && target >= TCNT1 + ARM_MARGIN_COUNTS) {
            armed_edge_coils = edge_coils;
            OCR1B = target;
            TIFR1 = _BV(OCF1B); /* a stale match flag would fire at once */
            TIMSK1 |= _BV(OCIE1B);
        }
    }
    return armed;
}

void hal_clock_restart(uint16_t period_us)
{
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        TIMSK1 &= (uint8_t)~_BV(OCIE1B);
        tick_armed = false;
        /* Carry the elapsed part of the interrupted tick into the microsecond clock. */
        uint32_t base = us_base;
        uint16_t c = TCNT1;
        if (TIFR1 & _BV(OCF1A)) {
            base += period_cur;
            c = TCNT1;
        }
        us_base = base + c / COUNTS_PER_US;
        timer_set(period_us);
        tick_now = 0;
        /* A finished pair of the old clock not yet taken could carry tick 0's number. */
        sample_ready = false;
        adc_start_pair(0, us_base);
    }
}

void hal_now(uint32_t *tick, uint16_t *offset_us)
{
    uint32_t t;
    uint16_t c;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        t = tick_now;
        c = TCNT1;
        if (TIFR1 & _BV(OCF1A)) {
            /* The match happened and its interrupt waits: the new tick has begun, and the
             * counter (read again, after the wrap) is into its window. */
            t++;
            c = TCNT1;
        }
    }
    *tick = t;
    *offset_us = (uint16_t)(c / COUNTS_PER_US);
}

bool hal_sample_take(hal_sample *s)
{
    bool got = false;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        if (sample_ready) {
            *s = sample;
            sample_ready = false;
            got = true;
        }
    }
    return got;
}

/* ---- coils ---- */

void hal_set_coils(uint8_t coils)
{
    if (coils & 0x01u) {
        COIL_CHG_PORT |= _BV(COIL_CHG_BIT);
    } else {
        COIL_CHG_PORT &= (uint8_t)~_BV(COIL_CHG_BIT);
    }
    if (coils & 0x02u) {
        COIL_EXH_PORT |= _BV(COIL_EXH_BIT);
    } else {
        COIL_EXH_PORT &= (uint8_t)~_BV(COIL_EXH_BIT);
    }
}

/* ---- USART0, interrupt-driven rings ---- */

#define RX_RING 128u /* powers of two: the index wraps with a mask */
#define TX_RING 128u
static volatile uint8_t rx_buf[RX_RING];
static volatile uint8_t rx_head, rx_tail; /* head written by the ISR, tail by the loop */
static volatile uint8_t tx_buf[TX_RING];
static volatile uint8_t tx_head, tx_tail; /* head written by the loop, tail by the ISR */
static volatile uint16_t rx_overruns;
static uint16_t tx_drops;

ISR(USART_RX_vect)
{
    uint8_t c = UDR0; /* a framing error still yields the byte: the CRC rejects its frame */
    uint8_t next = (uint8_t)((rx_head + 1u) & (RX_RING - 1u));
    if (next == rx_tail) {
        rx_overruns++;
        return;
    }
    rx_buf[rx_head] = c;
    rx_head = next;
}

ISR(USART_UDRE_vect)
{
    if (tx_tail == tx_head) {
        UCSR0B &= (uint8_t)~_BV(UDRIE0);
        return;
    }
    UDR0 = tx_buf[tx_tail];
    tx_tail = (uint8_t)((tx_tail + 1u) & (TX_RING - 1u));
}

bool hal_uart_getc(uint8_t *c)
{
    if (rx_tail == rx_head) {
        return false;
    }
    *c = rx_buf[rx_tail];
    rx_tail = (uint8_t)((rx_tail + 1u) & (RX_RING - 1u));
    return true;
}

bool hal_uart_write(const uint8_t *p, uint8_t n)
{
    uint8_t head = tx_head;
    uint8_t used = (uint8_t)((uint8_t)(head - tx_tail) & (TX_RING - 1u));
    if ((uint16_t)used + n > TX_RING - 1u) {
        tx_drops++;
        return false;
    }
    for (uint8_t i = 0; i < n; i++) {
        tx_buf[head] = p[i];
        head = (uint8_t)((head + 1u) & (TX_RING - 1u));
    }
    tx_head = head; /* publish the whole frame at once */
    UCSR0B |= _BV(UDRIE0);
    return true;
}

uint16_t hal_rx_overruns(void)
{
    uint16_t v;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { v = rx_overruns; }
    return v;
}

uint16_t hal_tx_drops(void)
{
    return tx_drops;
}

/* ---- watchdog ---- */

void hal_wdt_start(void)
{
    isr_ticks_seen = isr_ticks;
    wdt_enable(WDTO_60MS);
}

void hal_wdt_service(void)
{
    uint8_t t = isr_ticks;
    if (t != isr_ticks_seen) {
        isr_ticks_seen = t;
        wdt_reset();
    }
}

/* ---- init ---- */

void hal_init(uint16_t period_us)
{
    cli();
    hal_set_coils(0);
    COIL_CHG_DDR |= _BV(COIL_CHG_BIT);
    COIL_EXH_DDR |= _BV(COIL_EXH_BIT);

    /* ADC: AVcc reference, prescaler 128 (125 kHz, inside the 50-200 kHz of full 10-bit
     * resolution): 104 us a conversion, ~210 us for the pair. Digital inputs of A0/A1 off. */
    DIDR0 = _BV(ADC0D) | _BV(ADC1D);
    ADMUX = ADMUX_BASE;
    ADCSRA = _BV(ADEN) | _BV(ADIE) | _BV(ADPS2) | _BV(ADPS1) | _BV(ADPS0);

    /* USART0: 250000 8N1, U2X. U2X before UBRR0: the order does not matter to the chip,
     * but simavr derives its baud rate when UBRR0L is written and would run at 125000. */
    UCSR0A = _BV(U2X0);
    UBRR0H = (uint8_t)(UBRR_VALUE >> 8);
    UBRR0L = (uint8_t)(UBRR_VALUE & 0xFFu);
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);

    /* Timer1: CTC on OCR1A (mode 4), prescaler 8. OC1A (D9) toggles in hardware at every
     * compare match: a jitter-free tick marker to put a scope (or the simavr test) on next
     * to the coil pins. */
    TICK_MARK_DDR |= _BV(TICK_MARK_BIT);
    TCCR1A = _BV(COM1A0);
    TCCR1B = _BV(WGM12) | _BV(CS11);
    us_base = 0;
    tick_now = 0;
    timer_set(period_us);
    TIMSK1 = _BV(OCIE1A);
    adc_start_pair(0, 0);
    sei();
}

/*
 * The ATmega328P side of the bridge: pins, Timer1, ADC, USART0, watchdog. main.c drives the
 * board logic (board.c) through this interface; everything here is in hal_avr.c.
 *
 * Pins (Arduino Uno): D7 = PD7 charging valve coil, D8 = PB0 exhaust valve coil, both active
 * high; A0 = ADC0 chamber pressure, A1 = ADC1 supply pressure; D0/D1 = USART0 (the Uno's
 * USB serial bridge); D9 = OC1A, toggled by Timer1 at every tick (a probe point, no load).
 */
#ifndef BRIDGE_HAL_H
#define BRIDGE_HAL_H

#include <stdbool.h>
#include <stdint.h>

/* Sets up coils (off), Timer1 ticking at period_us, ADC, USART0 at 250000 baud, and enables
 * interrupts. The first tick (tick 0, conversion started) is at the call. */
void hal_init(uint16_t period_us);

/* bit 0: charging coil (D7), bit 1: exhaust coil (D8). */
void hal_set_coils(uint8_t coils);

/*
 * Hardware-timed coil changes, in two steps so the coils change at once and the prediction is
 * worked out after:
 *   hal_coils_now: disarms whatever was armed and sets the coils, in one critical section, so
 *                  nothing armed before can fire after them (a STOP is not undone by an
 *                  edge armed before it);
 *   hal_arm:       for the window of tick `tick` only (if the clock has moved on, nothing is
 *                  armed: the loop catches up and calls again): at the compare match starting
 *                  tick + 1 the coils become tick_coils; if has_edge, at edge_offset_us into
 *                  this window (compare B) they become edge_coils, unless that is too close or
 *                  past, and then the loop applies it itself.
 */
void hal_coils_now(uint8_t coils);
/* Returns false if nothing was armed because the window of `tick` has ended: call again
 * once the board has caught up. */
bool hal_arm(uint32_t tick, uint8_t tick_coils, bool has_edge, uint16_t edge_offset_us,
             uint8_t edge_coils);

/* Restarts the tick clock: now is tick 0 of a new period, and tick 0's conversions start.
 * The microsecond clock keeps running across the restart. Disarms what hal_arm armed. */
void hal_clock_restart(uint16_t period_us);

/* The tick that is running and how far into its window it is, read consistently: if the
 * compare match has happened but its interrupt has not run yet, it is the new tick. */
void hal_now(uint32_t *tick, uint16_t *offset_us);

/* A tick's finished conversions, once: the tick they belong to, chamber (A0) and supply (A1)
 * counts, and the microsecond clock when the chamber conversion started. */
typedef struct {
    uint32_t tick;
    uint32_t time_us;
    uint16_t chamber;
    uint16_t supply;
} hal_sample;
bool hal_sample_take(hal_sample *s);

/* One received byte, if any. */
bool hal_uart_getc(uint8_t *c);

/* Queues n bytes for sending, all or none: a frame that does not fit is dropped whole rather
 * than blocking the loop (the host sees the SEQ gap). Returns whether it was queued. */
bool hal_uart_write(const uint8_t *p, uint8_t n);

/* Enables the AVR watchdog (~60 ms). */
void hal_wdt_start(void);

/* Resets the AVR watchdog, but only if the tick interrupt has run since the last reset: a
 * main loop that spins while the timer is dead (no ticks, so no board watchdog, no STATUS)
 * must not keep the chip alive. */
void hal_wdt_service(void);

/* Diagnostics: bytes lost to a full RX ring, frames dropped for a full TX ring. */
uint16_t hal_rx_overruns(void);
uint16_t hal_tx_drops(void);

#endif

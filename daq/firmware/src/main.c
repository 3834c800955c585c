/* ATmega328P hardware layer: Timer1 PWM on OC1A (D9), UART0 rings, idle sleep, watchdog.
 * All behaviour lives in node.c/servo_logic.c; this file only moves bytes and pulses. */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <avr/wdt.h>
#include <util/atomic.h>

#include "config.h"
#include "node.h"
#include "servo_logic.h"

#define RX_RING 64u /* powers of two */
#define TX_RING 128u

static volatile uint8_t rx_buf[RX_RING];
static volatile uint8_t rx_head, rx_tail;
static volatile uint16_t rx_overflows;
static volatile uint8_t tx_buf[TX_RING];
static volatile uint8_t tx_head, tx_tail;
static volatile uint8_t frame_flag;

/* MCUSR survives in .noinit; the watchdog must be stopped early after a watchdog reset. */
uint8_t mcusr_saved __attribute__((section(".noinit")));
void save_reset_cause(void) __attribute__((naked, used, section(".init3")));
void save_reset_cause(void)
{
    mcusr_saved = MCUSR;
    MCUSR = 0;
    wdt_disable();
}

ISR(USART_RX_vect)
{
    uint8_t c = UDR0;
    uint8_t next = (uint8_t)((rx_head + 1u) & (RX_RING - 1u));
    if (next == rx_tail) {
        if (rx_overflows != 0xFFFFu) {
            rx_overflows++;
        }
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

ISR(TIMER1_OVF_vect) { frame_flag = 1; }

/* One-shot: connects OC1A right after a compare match, so the first pulse is whole. */
ISR(TIMER1_COMPA_vect)
{
    TCCR1A |= _BV(COM1A1);
    TIMSK1 &= (uint8_t)~_BV(OCIE1A);
}

/* Queue a whole frame or drop it: never busy-wait on the UART. */
static bool uart_sink(const uint8_t *buf, uint16_t len)
{
    uint8_t used = (uint8_t)((tx_head - tx_tail) & (TX_RING - 1u));
    if (len > (uint16_t)(TX_RING - 1u - used)) {
        return false;
    }
    uint8_t head = tx_head;
    for (uint16_t i = 0; i < len; i++) {
        tx_buf[head] = buf[i];
        head = (uint8_t)((head + 1u) & (TX_RING - 1u));
    }
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        tx_head = head;
        UCSR0B |= _BV(UDRIE0);
    }
    return true;
}

static void uart_init(void)
{
    uint16_t ubrr = uart_ubrr(F_CPU, UART_BAUD, true);
    UCSR0A = _BV(U2X0); /* before UBRR: simavr derives its byte time when UBRR is written */
    UBRR0H = (uint8_t)(ubrr >> 8);
    UBRR0L = (uint8_t)ubrr;
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00); /* 8N1 */
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
}

static void timer1_init(void)
{
    DDRB |= _BV(DDB1);
    PORTB &= (uint8_t)~_BV(PORTB1);
    ICR1 = 39999; /* TOP: not double-buffered, so set before the clock starts */
    OCR1A = servo_us_to_ocr(1500);
    TCCR1A = _BV(WGM11); /* COM1A1 only once the first pulse is set up */
    TIMSK1 = _BV(TOIE1);
    TCCR1B = _BV(WGM13) | _BV(WGM12) | _BV(CS11); /* mode 14, clk/8 = 0.5 µs ticks */
}

int main(void)
{
    uint8_t output_stage = 0; /* 0: no pulse yet, 1: first OCR1A written, 2: output enabled */
    node_init(uart_sink, mcusr_saved);
    uart_init();
    timer1_init();
    wdt_enable(WDTO_250MS);
    set_sleep_mode(SLEEP_MODE_IDLE);
    sei();
    for (;;) {
        while (rx_tail != rx_head) {
            uint8_t c = rx_buf[rx_tail];
            rx_tail = (uint8_t)((rx_tail + 1u) & (RX_RING - 1u));
            node_rx_byte(c);
        }
        if (frame_flag) {
            frame_flag = 0;
            uint16_t overflows;
            ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { overflows = rx_overflows; }
            node_set_rx_overflows(overflows);
            uint16_t pulse_us = node_frame();
            if (pulse_us != 0) {
                OCR1A = servo_us_to_ocr(pulse_us);
                if (output_stage == 1) {
                    TIFR1 = _BV(OCF1A); /* forget stale matches */
                    TIMSK1 |= _BV(OCIE1A);
                    output_stage = 2;
                } else if (output_stage == 0) {
                    output_stage = 1;
                }
            }
            wdt_reset();
#ifdef SERVO_WDT_SELFTEST
            /* Test builds only (build/servo_wdt.elf): this target hangs the loop, so the
             * watchdog must reset the MCU. The production image never contains it. */
            if (servo_target_us(node_servo()) == SERVO_WDT_SELFTEST) {
                for (;;) {
                }
            }
#endif
        }
        cli();
        if (rx_tail == rx_head && !frame_flag) {
            sleep_enable();
            sei();
            sleep_cpu();
            sleep_disable();
        }
        sei();
    }
}

/* Batch harness: run the production ELF for a simulated duration, faster than real time.
 *
 * Usage: sim_batch ELF DURATION_MS [--static-end ADDR] [T_MS:HEX ...]
 * Each T_MS:HEX injects the bytes HEX on UART0 from simulated time T_MS, one byte per 175 µs
 * (the line time at 57 142.9 baud) or slower if simavr's UART model takes longer per byte.
 * Prints, times in simulated µs since reset:
 *   FIX timer1 applied|skipped
 *   RX t_us byte              every byte injected
 *   UART0 cycles_per_byte N   the UART model's byte time
 *   TX t_us byte              every byte the firmware sends
 *   PULSE t_rise_us width_us  every complete high pulse on OC1A (PB1, D9)
 *   END cycles state stack_bytes
 * stack_bytes is the stack high-water mark, from SRAM painted above ADDR (0 without it).
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "avr_ioport.h"
#include "avr_uart.h"
#include "harness.h"
#include "sim_time.h"

#define PAINT 0xA5
#define BYTE_CYCLES 2800u /* 175 µs at 16 MHz */

typedef struct {
    avr_cycle_count_t when;
    uint8_t byte;
} injection_t;

static injection_t *injections;
static size_t n_injections, next_injection;
static avr_irq_t *uart_in;
static avr_cycle_count_t rise_cycle;
static int pin_high;

static double cycles_to_us(avr_cycle_count_t cycles) { return (double)cycles / 16.0; }

static avr_uart_t *find_uart0(avr_t *avr)
{
    for (avr_io_t *io = avr->io_port; io != NULL; io = io->next) {
        if (io->kind != NULL && strcmp(io->kind, "uart") == 0 && ((avr_uart_t *)io)->name == '0') {
            return (avr_uart_t *)io;
        }
    }
    return NULL;
}

/* One byte per call, never faster than the UART model takes them (its fifo would overflow). */
static avr_cycle_count_t inject(avr_t *avr, avr_cycle_count_t when, void *param)
{
    (void)when;
    avr_uart_t *uart = param;
    uint8_t byte = injections[next_injection].byte;
    printf("RX %.3f %u\n", cycles_to_us(avr->cycle), byte);
    avr_raise_irq(uart_in, byte);
    next_injection++;
    if (next_injection >= n_injections) {
        return 0;
    }
    avr_cycle_count_t pace = uart != NULL && uart->cycles_per_byte > BYTE_CYCLES ? uart->cycles_per_byte
                                                                                 : BYTE_CYCLES;
    avr_cycle_count_t next = injections[next_injection].when;
    return next > avr->cycle + pace ? next : avr->cycle + pace;
}

static void on_tx(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    avr_t *avr = param;
    printf("TX %.3f %u\n", cycles_to_us(avr->cycle), value & 0xFFu);
}

static void on_pin(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    avr_t *avr = param;
    if (value && !pin_high) {
        rise_cycle = avr->cycle;
    } else if (!value && pin_high) {
        printf("PULSE %.3f %.3f\n", cycles_to_us(rise_cycle), cycles_to_us(avr->cycle - rise_cycle));
    }
    pin_high = value != 0;
}

static volatile int mcu_was_reset;

static void on_reset(avr_io_t *io)
{
    (void)io;
    mcu_was_reset = 1;
}

static avr_io_t reset_watch = {.kind = "harness-reset-watch", .reset = on_reset};

static void no_sleep(avr_t *avr, avr_cycle_count_t how_long)
{
    (void)avr;
    (void)how_long;
}

static int hexval(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

static void add_injection(const char *arg)
{
    char *colon = strchr(arg, ':');
    if (colon == NULL) {
        fprintf(stderr, "sim_batch: injection '%s' is not T_MS:HEX\n", arg);
        exit(2);
    }
    double t_ms = strtod(arg, NULL);
    const char *hex = colon + 1;
    size_t n = strlen(hex);
    if (n % 2 != 0) {
        fprintf(stderr, "sim_batch: odd number of hex digits in '%s'\n", arg);
        exit(2);
    }
    avr_cycle_count_t when = (avr_cycle_count_t)(t_ms * 16000.0);
    if (n_injections > 0 && injections[n_injections - 1].when + BYTE_CYCLES > when) {
        when = injections[n_injections - 1].when + BYTE_CYCLES; /* never faster than the line */
    }
    injections = realloc(injections, (n_injections + n / 2) * sizeof(*injections));
    for (size_t i = 0; i < n; i += 2) {
        int hi = hexval(hex[i]), lo = hexval(hex[i + 1]);
        if (hi < 0 || lo < 0) {
            fprintf(stderr, "sim_batch: bad hex digit in '%s'\n", arg);
            exit(2);
        }
        injections[n_injections].when = when;
        injections[n_injections].byte = (uint8_t)(hi * 16 + lo);
        n_injections++;
        when += BYTE_CYCLES;
    }
}

int main(int argc, char **argv)
{
    if (argc < 3) {
        fprintf(stderr, "usage: sim_batch ELF DURATION_MS [--static-end ADDR] [T_MS:HEX ...]\n");
        return 2;
    }
    double duration_ms = strtod(argv[2], NULL);
    long static_end = 0;
    for (int i = 3; i < argc; i++) {
        if (strcmp(argv[i], "--static-end") == 0 && i + 1 < argc) {
            static_end = strtol(argv[++i], NULL, 0);
        } else {
            add_injection(argv[i]);
        }
    }
    avr_t *avr = harness_load(argv[1]);
    harness_timer1_fix_or_exit(avr);
    harness_quiet_uart(avr);
    avr->sleep = no_sleep;
    if (static_end > 0) {
        for (long a = static_end; a <= avr->ramend; a++) {
            avr->data[a] = PAINT;
        }
    }
    uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), on_tx, avr);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), IOPORT_IRQ_PIN1), on_pin, avr);
    avr_register_io(avr, &reset_watch);
    avr_uart_t *uart0 = find_uart0(avr);
    if (n_injections > 0) {
        avr_cycle_timer_register(avr, injections[0].when > 0 ? injections[0].when : 1, inject, uart0);
    }
    avr_cycle_count_t end = (avr_cycle_count_t)(duration_ms * 16000.0);
    int state = cpu_Running;
    while (avr->cycle < end) {
        /* An MCU reset (watchdog) clears simavr's cycle timers: schedule the rest again. */
        if (mcu_was_reset && next_injection < n_injections) {
            avr_cycle_count_t when = injections[next_injection].when;
            avr_cycle_timer_register(avr, when > avr->cycle ? when - avr->cycle : 1, inject, uart0);
        }
        mcu_was_reset = 0;
        state = avr_run(avr);
        if (state == cpu_Done || state == cpu_Crashed) {
            break;
        }
    }
    long stack_bytes = 0;
    if (static_end > 0) {
        long a = static_end;
        while (a <= avr->ramend && avr->data[a] == PAINT) {
            a++;
        }
        stack_bytes = avr->ramend + 1 - a;
    }
    avr_uart_t *uart = find_uart0(avr);
    if (uart != NULL) {
        printf("UART0 cycles_per_byte %llu\n", (unsigned long long)uart->cycles_per_byte);
    }
    printf("END %llu %d %ld\n", (unsigned long long)avr->cycle, state, stack_bytes);
    return 0;
}

/* Shared setup of the libsimavr harnesses: load the production ELF on an ATmega328P at
 * 16 MHz, quiet the UART model, and fix simavr's Timer1 mode-14 bug at runtime. */
#ifndef HARNESS_H
#define HARNESS_H

#include <stdbool.h>

#include "sim_avr.h"

#define HARNESS_MCU "atmega328p"
#define HARNESS_F_CPU 16000000u

/* Loads `elf_path`; exits with a message on failure. */
avr_t *harness_load(const char *elf_path);
/* Overwrites Timer1's mode-14 entry with fast PWM, TOP = ICR1 (simavr issue #579).
 * Returns false when the core has no timer '1'. */
bool harness_fix_timer1(avr_t *avr);
/* Applies the fix unless SIMAVR_NO_TIMER1_FIX=1; prints a FIX line; exits 3 without timer '1'. */
void harness_timer1_fix_or_exit(avr_t *avr);
/* Turns off the UART model's stdio echo and poll-sleep on UART0. */
void harness_quiet_uart(avr_t *avr);

#endif

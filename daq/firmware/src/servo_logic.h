/* Pure servo behaviour: clamp, slew limit, soft start, failsafe hold. No hardware, no globals.
 * Times are 20 ms frames, pulses are microseconds. The state struct is private: use
 * servo_state_size() and the accessors. */
#ifndef SERVO_LOGIC_H
#define SERVO_LOGIC_H

#include <stdbool.h>
#include <stdint.h>

typedef struct {
    uint16_t min_us;            /* output clamp, low */
    uint16_t max_us;            /* output clamp, high */
    uint16_t accept_min_us;     /* commands below are denied */
    uint16_t accept_max_us;     /* commands above are denied */
    uint16_t slew_us_per_frame; /* 0 = unlimited */
    uint16_t timeout_frames;    /* silent frames before failsafe */
} servo_config_t;

typedef struct {
    servo_config_t cfg;
    uint16_t target_us;
    uint16_t current_us;
    uint16_t frames_since_host;
    bool enabled;
    bool failsafe;
} servo_state_t;

typedef enum { SERVO_ACCEPTED = 0, SERVO_DENIED = 1 } servo_result_t;

unsigned servo_state_size(void);
void servo_default_config(servo_config_t *cfg);
void servo_init(servo_state_t *s, const servo_config_t *cfg);
/* Command a pulse (µs, may be fractional or NaN). */
servo_result_t servo_command(servo_state_t *s, float us);
/* Any valid message from the host keeps the link alive. */
void servo_host_seen(servo_state_t *s);
/* Advance one 20 ms frame; returns the pulse to output in µs, 0 = no pulse. */
uint16_t servo_frame(servo_state_t *s);

uint16_t servo_current_us(const servo_state_t *s);
uint16_t servo_target_us(const servo_state_t *s);
uint16_t servo_frames_since_host(const servo_state_t *s);
bool servo_enabled(const servo_state_t *s);
bool servo_failsafe(const servo_state_t *s);

/* Timer1 compare value for a pulse: high time is (OCR1A + 1) ticks of 0.5 µs. */
uint16_t servo_us_to_ocr(uint16_t us);
/* UART baud divisor (UBRR) for f_cpu/baud, with or without double speed (U2X). */
uint16_t uart_ubrr(uint32_t f_cpu_hz, uint32_t baud, bool u2x);
/* Error of the rate that divisor actually gives, parts per million (negative = slow). */
int32_t uart_baud_error_ppm(uint32_t f_cpu_hz, uint32_t baud, bool u2x);

#endif

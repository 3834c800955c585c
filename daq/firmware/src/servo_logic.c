/* Pure servo behaviour; see servo_logic.h and the firmware spec, section 3. */
#include "servo_logic.h"

#include "config.h"

unsigned servo_state_size(void) { return (unsigned)sizeof(servo_state_t); }

void servo_default_config(servo_config_t *cfg)
{
    cfg->min_us = SERVO_MIN_US;
    cfg->max_us = SERVO_MAX_US;
    cfg->accept_min_us = ACCEPT_MIN_US;
    cfg->accept_max_us = ACCEPT_MAX_US;
    cfg->slew_us_per_frame = SLEW_US_PER_FRAME;
    cfg->timeout_frames = TIMEOUT_FRAMES;
}

void servo_init(servo_state_t *s, const servo_config_t *cfg)
{
    s->cfg = *cfg;
    s->target_us = 0;
    s->current_us = 0;
    s->frames_since_host = 0;
    s->enabled = false;
    s->failsafe = false;
}

servo_result_t servo_command(servo_state_t *s, float us)
{
    /* NaN fails both comparisons, so it is denied too. */
    if (!(us >= (float)s->cfg.accept_min_us && us <= (float)s->cfg.accept_max_us)) {
        return SERVO_DENIED;
    }
    uint16_t value = (uint16_t)(us + 0.5f);
    if (value < s->cfg.min_us) {
        value = s->cfg.min_us;
    } else if (value > s->cfg.max_us) {
        value = s->cfg.max_us;
    }
    if (!s->enabled) {
        /* Soft start: the first command is the starting point itself, output unramped. */
        s->current_us = value;
        s->enabled = true;
    }
    s->target_us = value;
    servo_host_seen(s);
    return SERVO_ACCEPTED;
}

void servo_host_seen(servo_state_t *s)
{
    s->frames_since_host = 0;
    s->failsafe = false;
}

uint16_t servo_frame(servo_state_t *s)
{
    if (!s->enabled) {
        return 0;
    }
    if (s->frames_since_host != 0xFFFFu) {
        s->frames_since_host++;
    }
    if (s->frames_since_host >= s->cfg.timeout_frames) {
        s->failsafe = true; /* hold: the target is kept, a running slew completes */
    }
    uint16_t slew = s->cfg.slew_us_per_frame;
    if (s->target_us > s->current_us) {
        uint16_t gap = (uint16_t)(s->target_us - s->current_us);
        s->current_us = (slew == 0 || gap <= slew) ? s->target_us : (uint16_t)(s->current_us + slew);
    } else if (s->target_us < s->current_us) {
        uint16_t gap = (uint16_t)(s->current_us - s->target_us);
        s->current_us = (slew == 0 || gap <= slew) ? s->target_us : (uint16_t)(s->current_us - slew);
    }
    return s->current_us;
}

uint16_t servo_current_us(const servo_state_t *s) { return s->enabled ? s->current_us : 0; }
uint16_t servo_target_us(const servo_state_t *s) { return s->target_us; }
uint16_t servo_frames_since_host(const servo_state_t *s) { return s->frames_since_host; }
bool servo_enabled(const servo_state_t *s) { return s->enabled; }
bool servo_failsafe(const servo_state_t *s) { return s->failsafe; }

uint16_t servo_us_to_ocr(uint16_t us) { return (uint16_t)(2u * us - 1u); }

uint16_t uart_ubrr(uint32_t f_cpu_hz, uint32_t baud, bool u2x)
{
    uint32_t div = u2x ? 8u : 16u;
    uint32_t ubrr_plus_1 = (f_cpu_hz + (div * baud) / 2u) / (div * baud);
    return (uint16_t)(ubrr_plus_1 == 0 ? 0 : ubrr_plus_1 - 1u);
}

int32_t uart_baud_error_ppm(uint32_t f_cpu_hz, uint32_t baud, bool u2x)
{
    uint32_t div = u2x ? 8u : 16u;
    int64_t ticks = (int64_t)div * ((int64_t)uart_ubrr(f_cpu_hz, baud, u2x) + 1);
    /* actual/baud - 1 in ppm, actual = f_cpu / ticks */
    return (int32_t)(((int64_t)f_cpu_hz * 1000000) / (ticks * (int64_t)baud) - 1000000);
}

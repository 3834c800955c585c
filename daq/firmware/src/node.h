/* MAVLink glue of the servo node: bytes in -> servo logic -> frames out through a sink.
 * Hardware-free; one node per program. Pulses are microseconds, frames are 20 ms. */
#ifndef NODE_H
#define NODE_H

#include <stdbool.h>
#include <stdint.h>

#include "servo_logic.h"

/* Receives one whole encoded frame; returns false if it had to drop it. */
typedef bool (*node_sink_t)(const uint8_t *buf, uint16_t len);

void node_init(node_sink_t sink, uint8_t reset_cause);
/* Feed one received byte; a complete COMMAND_LONG for us is executed and ACKed at once. */
void node_rx_byte(uint8_t c);
/* Advance one frame: runs the logic, sends HEARTBEAT/SERVO_OUTPUT_RAW when due.
 * Returns the pulse to output in µs (0 = none). */
uint16_t node_frame(void);
/* Receive-ring overflow count reported in HEARTBEAT custom_mode bits 16-23. */
void node_set_rx_overflows(uint16_t count);

const servo_state_t *node_servo(void);
uint32_t node_frames(void);
uint16_t node_tx_dropped(void);
uint16_t node_rx_dropped(void);

#endif

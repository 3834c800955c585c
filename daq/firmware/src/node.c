/* MAVLink 2 subset of the servo node (firmware spec, section 5). */
#include "node.h"

#include <string.h>

#include "config.h"

#define MAVLINK_COMM_NUM_BUFFERS 1
#define MAVLINK_NO_SIGN_PACKET
#define MAVLINK_NO_SIGNATURE_CHECK
#ifndef MAVLINK_MAX_PAYLOAD_LEN
/* Our largest message is 37 B; longer frames are refused at the length byte (fast resync). */
#define MAVLINK_MAX_PAYLOAD_LEN 64
#endif
#include <antenna/mavlink.h>

#define SET_SERVO_CMD MAV_CMD_DO_SET_SERVO

typedef struct {
    servo_state_t servo;
    node_sink_t sink;
    uint32_t frames;
    uint16_t rx_overflows;
    uint16_t tx_dropped;
    uint16_t rx_dropped;
    uint8_t reset_cause;
    mavlink_status_t rx_status;
    mavlink_message_t rx_msg;
    mavlink_message_t tx_msg;
} node_t;

static node_t node;

void node_init(node_sink_t sink, uint8_t reset_cause)
{
    memset(&node, 0, sizeof(node));
    servo_config_t cfg;
    servo_default_config(&cfg);
    servo_init(&node.servo, &cfg);
    node.sink = sink;
    node.reset_cause = reset_cause;
    mavlink_status_t *tx_status = mavlink_get_channel_status(MAVLINK_COMM_0);
    memset(tx_status, 0, sizeof(*tx_status));
}

static void send_tx_msg(void)
{
    uint8_t buf[MAVLINK_MAX_PACKET_LEN];
    uint16_t len = mavlink_msg_to_send_buffer(buf, &node.tx_msg);
    if (!node.sink(buf, len)) {
        node.tx_dropped++;
    }
}

static void handle_command_long(const mavlink_message_t *msg)
{
    mavlink_command_long_t cmd;
    mavlink_msg_command_long_decode(msg, &cmd);
    if (cmd.target_system != NODE_SYSID ||
        (cmd.target_component != NODE_COMPID && cmd.target_component != 0)) {
        return;
    }
    uint8_t result;
    if (cmd.command != SET_SERVO_CMD) {
        result = MAV_RESULT_UNSUPPORTED;
    } else if (cmd.param1 != 1.0f) {
        result = MAV_RESULT_DENIED; /* only servo instance 1 exists */
    } else {
        result = servo_command(&node.servo, cmd.param2) == SERVO_ACCEPTED ? MAV_RESULT_ACCEPTED
                                                                          : MAV_RESULT_DENIED;
    }
    mavlink_msg_command_ack_pack(NODE_SYSID, NODE_COMPID, &node.tx_msg, cmd.command, result, 0, 0,
                                 msg->sysid, msg->compid);
    send_tx_msg();
}

void node_rx_byte(uint8_t c)
{
    uint8_t got = mavlink_frame_char_buffer(&node.rx_msg, &node.rx_status, c, NULL, NULL);
    if (got == MAVLINK_FRAMING_INCOMPLETE) {
        return;
    }
    if (got != MAVLINK_FRAMING_OK) {
        node.rx_dropped++; /* bad CRC or unknown message id */
        return;
    }
    const mavlink_message_t *msg = &node.rx_msg;
    if (msg->sysid == NODE_SYSID && msg->compid == NODE_COMPID) {
        return; /* our own frame echoed back */
    }
    servo_host_seen(&node.servo);
    if (msg->msgid == MAVLINK_MSG_ID_COMMAND_LONG) {
        handle_command_long(msg);
    }
}

static void send_heartbeat(void)
{
    uint8_t status;
    if (!servo_enabled(&node.servo)) {
        status = MAV_STATE_STANDBY;
    } else if (servo_failsafe(&node.servo)) {
        status = MAV_STATE_CRITICAL;
    } else {
        status = MAV_STATE_ACTIVE;
    }
    uint8_t overflows = node.rx_overflows > 0xFF ? 0xFF : (uint8_t)node.rx_overflows;
    uint32_t custom_mode = (servo_enabled(&node.servo) ? 1ul : 0ul) |
                           (servo_failsafe(&node.servo) ? 2ul : 0ul) |
                           ((uint32_t)node.reset_cause << 8) | ((uint32_t)overflows << 16);
    mavlink_msg_heartbeat_pack(NODE_SYSID, NODE_COMPID, &node.tx_msg, MAV_TYPE_GENERIC,
                               MAV_AUTOPILOT_GENERIC, 0, custom_mode, status);
    send_tx_msg();
}

static void send_servo_output_raw(uint16_t pulse_us)
{
    mavlink_msg_servo_output_raw_pack(NODE_SYSID, NODE_COMPID, &node.tx_msg,
                                      node.frames * 20000ul, 0, pulse_us, 0, 0, 0, 0, 0, 0, 0, 0,
                                      0, 0, 0, 0, 0, 0, 0);
    send_tx_msg();
}

uint16_t node_frame(void)
{
    uint16_t pulse_us = servo_frame(&node.servo);
    node.frames++;
    /* SERVO_OUTPUT_RAW first: it then leaves at a fixed phase of every SOR_EVERY-th frame. */
    if (node.frames % SOR_EVERY == 0) {
        send_servo_output_raw(pulse_us);
    }
    if (node.frames % HB_EVERY == 0) {
        send_heartbeat();
    }
    return pulse_us;
}

void node_set_rx_overflows(uint16_t count) { node.rx_overflows = count; }
const servo_state_t *node_servo(void) { return &node.servo; }
uint32_t node_frames(void) { return node.frames; }
uint16_t node_tx_dropped(void) { return node.tx_dropped; }
uint16_t node_rx_dropped(void) { return node.rx_dropped; }

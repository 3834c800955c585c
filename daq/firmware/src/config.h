/* Build-time constants of the antenna servo node; each can be overridden with -DNAME=value. */
#ifndef CONFIG_H
#define CONFIG_H

#ifndef NODE_SYSID
#define NODE_SYSID 1
#endif
#ifndef NODE_COMPID
#define NODE_COMPID 140 /* MAV_COMP_ID_SERVO1 */
#endif

/* Output clamp limits, microseconds. */
#ifndef SERVO_MIN_US
#define SERVO_MIN_US 750
#endif
#ifndef SERVO_MAX_US
#define SERVO_MAX_US 2250
#endif

/* Commands outside this range are refused (DENIED), microseconds. */
#ifndef ACCEPT_MIN_US
#define ACCEPT_MIN_US 500
#endif
#ifndef ACCEPT_MAX_US
#define ACCEPT_MAX_US 2500
#endif

/* Largest output change per 20 ms frame, microseconds; 0 = unlimited. */
#ifndef SLEW_US_PER_FRAME
#define SLEW_US_PER_FRAME 20
#endif

/* Frames without host traffic before failsafe (150 frames = 3 s). */
#ifndef TIMEOUT_FRAMES
#define TIMEOUT_FRAMES 150
#endif

/* Frames between HEARTBEATs (50 = 1 Hz) and SERVO_OUTPUT_RAWs (5 = 10 Hz). */
#ifndef HB_EVERY
#define HB_EVERY 50
#endif
#ifndef SOR_EVERY
#define SOR_EVERY 5
#endif

#ifndef UART_BAUD
#define UART_BAUD 57600UL
#endif

#endif

/* pty bridge harness: run the production ELF in real time with UART0 on a pseudo-terminal,
 * so host programs talk to the simulated MCU as to a USB serial port.
 *
 * Usage: sim_pty ELF
 * Prints "FIX timer1 applied", then "READY /dev/pts/N" (flushed) once the pty is open, and runs
 * until SIGINT/SIGTERM. Use the printed name, not simavr's shared /tmp/simavr-uart0 symlink.
 */
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <unistd.h>

#include "harness.h"
#include "uart_pty.h"

static volatile sig_atomic_t stop;

static void on_signal(int sig)
{
    (void)sig;
    stop = 1;
}

int main(int argc, char **argv)
{
    if (argc != 2) {
        fprintf(stderr, "usage: sim_pty ELF\n");
        return 2;
    }
    setvbuf(stdout, NULL, _IOLBF, 0);
    avr_t *avr = harness_load(argv[1]);
    harness_timer1_fix_or_exit(avr);
    harness_quiet_uart(avr);
    static uart_pty_t pty;
    uart_pty_init(avr, &pty);
    uart_pty_connect(&pty, '0');
    printf("READY %s\n", pty.pty.slavename);
    fflush(stdout);
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    int state = cpu_Running;
    while (!stop && state != cpu_Done && state != cpu_Crashed) {
        state = avr_run(avr);
    }
    /* No uart_pty_stop(): it signals and joins the pty thread, which can hang once our own
     * SIGINT handler is installed. Exiting releases the pty and the thread. */
    printf("END %llu %d\n", (unsigned long long)avr->cycle, state);
    fflush(stdout);
    _exit(state == cpu_Crashed ? 1 : 0);
}

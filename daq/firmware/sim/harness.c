/* Shared libsimavr harness setup; see harness.h. */
#include "harness.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "avr_timer.h"
#include "avr_uart.h"
#include "sim_elf.h"

avr_t *harness_load(const char *elf_path)
{
    elf_firmware_t fw;
    memset(&fw, 0, sizeof(fw));
    if (elf_read_firmware(elf_path, &fw) != 0) {
        fprintf(stderr, "harness: cannot read ELF %s\n", elf_path);
        exit(2);
    }
    strncpy(fw.mmcu, HARNESS_MCU, sizeof(fw.mmcu) - 1);
    fw.frequency = HARNESS_F_CPU;
    avr_t *avr = avr_make_mcu_by_name(HARNESS_MCU);
    if (avr == NULL) {
        fprintf(stderr, "harness: simavr has no core %s\n", HARNESS_MCU);
        exit(2);
    }
    avr_init(avr);
    avr_load_firmware(avr, &fw);
    avr->frequency = HARNESS_F_CPU;
    avr->log = 0;
    return avr;
}

bool harness_fix_timer1(avr_t *avr)
{
    for (avr_io_t *io = avr->io_port; io != NULL; io = io->next) {
        if (io->kind == NULL || strcmp(io->kind, "timer") != 0) {
            continue;
        }
        avr_timer_t *timer = (avr_timer_t *)io;
        if (timer->name == '1') {
            avr_timer_wgm_t fast_pwm_icr = AVR_TIMER_WGM_ICFASTPWM();
            timer->wgm_op[14] = fast_pwm_icr;
            return true;
        }
    }
    return false;
}

void harness_timer1_fix_or_exit(avr_t *avr)
{
    const char *skip = getenv("SIMAVR_NO_TIMER1_FIX");
    if (skip != NULL && strcmp(skip, "1") == 0) {
        printf("FIX timer1 skipped\n");
        return;
    }
    if (!harness_fix_timer1(avr)) {
        fprintf(stderr, "harness: no timer '1' found in the simavr core\n");
        exit(3);
    }
    printf("FIX timer1 applied\n");
}

void harness_quiet_uart(avr_t *avr)
{
    uint32_t flags = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(uint32_t)(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
}

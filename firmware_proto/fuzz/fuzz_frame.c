/*
 * libFuzzer target: the input is a script of frames, time steps and sensor
 * readings for one drive. Crashes, sanitizer reports and broken invariants
 * (trap) are findings.
 */
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "drive.h"
#include "hal.h"

typedef struct fuzz_board {
    int32_t position;
    uint32_t pulse_ns;
    bool fault;
    uint32_t sent;
} fuzz_board;

bool hal_can_send(void *hal, uint16_t cob_id, const uint8_t *data, uint8_t dlc)
{
    fuzz_board *b = hal;
    if (cob_id > 0x7FFu || dlc > 8u) {
        __builtin_trap();
    }
    volatile uint8_t sink = 0;
    for (uint8_t i = 0; i < dlc; i++) {
        sink ^= data[i]; /* ASan sees any read past the frame */
    }
    (void)sink;
    b->sent++;
    return (b->sent % 61u) != 0u; /* now and then the controller is full */
}

void hal_pwm_set_pulse_ns(void *hal, uint32_t pulse_ns) { ((fuzz_board *)hal)->pulse_ns = pulse_ns; }

int32_t hal_position_read(void *hal) { return ((fuzz_board *)hal)->position; }

void hal_fault_output(void *hal, bool active) { ((fuzz_board *)hal)->fault = active; }

static const uint16_t ids[] = {0x000, 0x080, 0x081, 0x181, 0x201, 0x301, 0x581, 0x601, 0x701, 0x77F, 0x602};

static void invariants(const drive *d, const fuzz_board *b)
{
    if (d->state > DS402_FAULT) {
        __builtin_trap();
    }
    if (!ds402_power_on(d) && b->pulse_ns != 0u) {
        __builtin_trap();
    }
    if (ds402_power_on(d) && (b->pulse_ns < 500000u || b->pulse_ns > 2500000u)) {
        __builtin_trap();
    }
    if (b->fault != (d->state == DS402_FAULT || d->state == DS402_FAULT_REACTION_ACTIVE)) {
        __builtin_trap();
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *in, size_t n)
{
    drive d;
    fuzz_board b;
    memset(&b, 0, sizeof b);
    drive_init(&d, &b, 1, 42);
    size_t i = 0;
    while (i < n) {
        uint8_t op = in[i++];
        switch (op & 3u) {
        case 0:
        case 3: {
            if (n - i < 2) {
                return 0;
            }
            uint8_t sel = in[i++];
            uint32_t id = sel < 0xC0u ? ids[sel % (sizeof ids / sizeof ids[0])] : (((uint32_t)sel << 8) | in[i]) & 0x7FFu;
            uint8_t dlc = (uint8_t)(in[i++] % 10u);
            uint8_t data[8] = {0};
            size_t take = n - i < 8 ? n - i : 8;
            memcpy(data, &in[i], take);
            i += take;
            uint8_t flags = (op & 3u) == 3u ? (uint8_t)((op >> 2) & 3u) : 0u;
            drive_rx(&d, id, flags, dlc <= 8 ? data : data, dlc);
            break;
        }
        case 1: {
            if (n - i < 2) {
                return 0;
            }
            uint32_t dt = ((uint32_t)in[i] | ((uint32_t)in[i + 1] << 8)) * 100u;
            i += 2;
            drive_process(&d, dt);
            break;
        }
        default: {
            if (n - i < 3) {
                return 0;
            }
            b.position = (int32_t)(((uint32_t)in[i] | ((uint32_t)in[i + 1] << 8) | ((uint32_t)in[i + 2] << 16)) & 0x3FFFFu) - 20000;
            i += 3;
            break;
        }
        }
        invariants(&d, &b);
    }
    return 0;
}

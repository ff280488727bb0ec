/*
 * CiA 402 drive state machine and Cyclic Synchronous Position mode.
 * Transition numbers in comments are those of CiA 402-2 figure "state machine".
 */
#include "drive.h"
#include "hal.h"

enum cmd { C_NONE, C_SHUTDOWN, C_SWITCH_ON, C_ENABLE, C_DISABLE_VOLTAGE, C_QUICK_STOP };

#define SW_VOLTAGE 0x0010u
#define SW_QS_OFF 0x0020u /* quick stop is active low */
#define SW_REMOTE 0x0200u
#define SW_LIMIT 0x0800u
#define SW_FOLLOWS 0x1000u
#define SW_FE 0x2000u

static const uint16_t state_bits[] = {
    0x0000, /* not ready to switch on */
    0x0040 | SW_QS_OFF, 0x0021, 0x0023, 0x0027, 0x0007, 0x000F, 0x0008,
};

static int64_t abs64(int64_t v) { return v < 0 ? -v : v; }

static enum cmd decode(uint16_t cw)
{
    if ((cw & 0x0080u) != 0) {
        return C_NONE; /* fault reset bit high: no other command is acted on */
    }
    if ((cw & 0x0002u) == 0) {
        return C_DISABLE_VOLTAGE;
    }
    if ((cw & 0x0006u) == 0x0002u) {
        return C_QUICK_STOP;
    }
    if ((cw & 0x0007u) == 0x0006u) {
        return C_SHUTDOWN;
    }
    return (cw & 0x0008u) ? C_ENABLE : C_SWITCH_ON;
}

bool ds402_power_on(const drive *d)
{
    return d->state == DS402_OPERATION_ENABLED || d->state == DS402_QUICK_STOP_ACTIVE ||
           d->state == DS402_FAULT_REACTION_ACTIVE;
}

void ds402_update_status(drive *d)
{
    uint16_t sw = state_bits[d->state];
    if (d->state != DS402_NOT_READY) {
        sw |= SW_VOLTAGE | SW_REMOTE;
    }
    if (d->limit_active) {
        sw |= SW_LIMIT;
    }
    if (d->state == DS402_OPERATION_ENABLED && d->mode_display == 8 && !d->fe_flag) {
        sw |= SW_FOLLOWS;
    }
    if (d->fe_flag) {
        sw |= SW_FE;
    }
    d->statusword = sw;
}

static void hold_here(drive *d)
{
    d->pos_actual = hal_position_read(d->hal);
    d->pos_demand = d->pos_actual;
    d->seg_from = d->pos_actual;
    d->seg_to = d->pos_actual;
    d->seg_elapsed_us = 0;
    d->fe_timer_us = 0;
}

static void enter(drive *d, uint8_t state)
{
    bool was_on = ds402_power_on(d);
    d->state = state;
    ds402_update_status(d);
    if (was_on != ds402_power_on(d)) {
        servo_output_now(d);
    }
}

void ds402_reset(drive *d)
{
    d->last_cw = 0;
    d->fe_flag = false;
    d->limit_active = false;
    d->state = DS402_NOT_READY;
    hold_here(d);
    hal_fault_output(d->hal, false);
    servo_output_now(d);
    enter(d, DS402_SWITCH_ON_DISABLED); /* transition 1 is automatic */
}

static void enable(drive *d)
{
    hold_here(d);
    d->fe_flag = false;
    enter(d, DS402_OPERATION_ENABLED);
    servo_output_now(d);
    /* The setpoint already in 0x607A must be the actual position. One elsewhere, even
     * inside the following-error window, would be a step over the first interpolation
     * period (9 mm in 10 ms is 9x the servo's speed): faulted, never followed. */
    if (d->mode_display == 8 &&
        abs64((int64_t)d->target - d->pos_actual) > (int64_t)DRIVE_ENABLE_WINDOW_COUNTS) {
        ds402_fault(d, ERR_FOLLOWING, FE_REASON_ENABLE);
        return;
    }
    ds402_on_target(d);
}

static void quick_stop(drive *d)
{
    hold_here(d);
    d->qs_timer_us = 0;
    enter(d, d->qs_option == 0 ? DS402_SWITCH_ON_DISABLED : DS402_QUICK_STOP_ACTIVE);
}

void ds402_fault(drive *d, uint16_t code, uint8_t reason)
{
    uint8_t mfr[5] = {reason, 0, 0, 0, 0};
    d->error_register |= 0x01u;
    if ((code & 0xFF00u) == 0x8100u || (code & 0xFF00u) == 0x8200u) {
        d->error_register |= 0x10u;
    } else if ((code & 0xF000u) == 0x8000u) {
        d->error_register |= 0x20u;
    }
    if (d->state != DS402_FAULT && d->state != DS402_FAULT_REACTION_ACTIVE) {
        d->error_code = code;
        d->fe_flag = code == ERR_FOLLOWING;
        hold_here(d);
        hal_fault_output(d->hal, true);
        enter(d, DS402_FAULT_REACTION_ACTIVE);
    }
    drive_emcy(d, code, mfr);
}

static void fault_reset(drive *d)
{
    d->error_code = ERR_NONE;
    d->error_register = 0;
    d->fe_flag = false;
    hal_fault_output(d->hal, false);
    enter(d, DS402_SWITCH_ON_DISABLED); /* transition 15 */
    drive_emcy(d, ERR_NONE, NULL);
}

void ds402_on_controlword(drive *d)
{
    uint16_t cw = d->controlword;
    bool edge = (cw & 0x0080u) != 0 && (d->last_cw & 0x0080u) == 0;
    d->last_cw = cw;
    enum cmd c = decode(cw);
    switch (d->state) {
    case DS402_FAULT:
        if (edge) {
            fault_reset(d);
        }
        break;
    case DS402_SWITCH_ON_DISABLED:
        if (c == C_SHUTDOWN) {
            enter(d, DS402_READY_TO_SWITCH_ON); /* 2 */
        }
        break;
    case DS402_READY_TO_SWITCH_ON:
        if (c == C_SWITCH_ON) {
            enter(d, DS402_SWITCHED_ON); /* 3 */
        } else if (c == C_ENABLE) {
            enter(d, DS402_SWITCHED_ON); /* 3 then 4 */
            enable(d);
        } else if (c == C_DISABLE_VOLTAGE || c == C_QUICK_STOP) {
            enter(d, DS402_SWITCH_ON_DISABLED); /* 7 */
        }
        break;
    case DS402_SWITCHED_ON:
        if (c == C_ENABLE) {
            enable(d); /* 4 */
        } else if (c == C_SHUTDOWN) {
            enter(d, DS402_READY_TO_SWITCH_ON); /* 6 */
        } else if (c == C_DISABLE_VOLTAGE || c == C_QUICK_STOP) {
            enter(d, DS402_SWITCH_ON_DISABLED); /* 10 */
        }
        break;
    case DS402_OPERATION_ENABLED:
        if (c == C_SWITCH_ON) {
            enter(d, DS402_SWITCHED_ON); /* 5 */
        } else if (c == C_SHUTDOWN) {
            enter(d, DS402_READY_TO_SWITCH_ON); /* 8 */
        } else if (c == C_DISABLE_VOLTAGE) {
            enter(d, DS402_SWITCH_ON_DISABLED); /* 9 */
        } else if (c == C_QUICK_STOP) {
            quick_stop(d); /* 11 */
        }
        break;
    case DS402_QUICK_STOP_ACTIVE:
        if (c == C_DISABLE_VOLTAGE) {
            enter(d, DS402_SWITCH_ON_DISABLED); /* 12 */
        } else if (c == C_ENABLE && (d->qs_option == 5 || d->qs_option == 6)) {
            enable(d); /* 16 */
        }
        break;
    default:
        break; /* not ready / fault reaction: commands wait */
    }
}

static uint32_t interp_period_us(const drive *d)
{
    /* 0x60C2: value * 10^index seconds, index limited to -6..-1 by the table */
    uint32_t us = d->interp_value;
    for (int8_t i = -6; i < d->interp_index; i++) {
        us *= 10u;
    }
    return us == 0u ? 1u : us;
}

void ds402_on_target(drive *d)
{
    if (d->state != DS402_OPERATION_ENABLED || d->mode_display != 8) {
        return;
    }
    int32_t t = d->target;
    d->limit_active = false;
    if (t < d->limit_min) {
        t = d->limit_min;
        d->limit_active = true;
    } else if (t > d->limit_max) {
        t = d->limit_max;
        d->limit_active = true;
    }
    if (abs64((int64_t)t - d->pos_demand) > (int64_t)d->fe_window) {
        ds402_fault(d, ERR_FOLLOWING, FE_REASON_JUMP); /* refuse to lunge */
        return;
    }
    d->seg_from = d->pos_demand;
    d->seg_to = t;
    d->seg_elapsed_us = 0;
    ds402_update_status(d);
}

static void follow(drive *d, uint32_t elapsed_us)
{
    uint32_t period = interp_period_us(d);
    d->seg_elapsed_us = d->seg_elapsed_us + elapsed_us > period ? period : d->seg_elapsed_us + elapsed_us;
    int64_t span = (int64_t)d->seg_to - d->seg_from;
    d->pos_demand = (int32_t)(d->seg_from + span * (int64_t)d->seg_elapsed_us / (int64_t)period);
    if (abs64((int64_t)d->pos_demand - d->pos_actual) > (int64_t)d->fe_window) {
        d->fe_timer_us += elapsed_us;
        if (d->fe_timer_us >= (uint32_t)d->fe_timeout_ms * 1000u) {
            ds402_fault(d, ERR_FOLLOWING, FE_REASON_TRACKING);
        }
    } else {
        d->fe_timer_us = 0;
    }
}

void ds402_process(drive *d, uint32_t elapsed_us)
{
    d->pos_actual = hal_position_read(d->hal);
    switch (d->state) {
    case DS402_FAULT_REACTION_ACTIVE:
        enter(d, DS402_FAULT); /* 14: the reaction (hold position) took one cycle */
        break;
    case DS402_OPERATION_ENABLED:
        if (d->mode_display == 8) {
            follow(d, elapsed_us);
        }
        break;
    case DS402_QUICK_STOP_ACTIVE:
        d->qs_timer_us = d->qs_timer_us + elapsed_us < d->qs_timer_us ? 0xFFFFFFFFu : d->qs_timer_us + elapsed_us;
        if ((d->qs_option == 1 || d->qs_option == 2) &&
            (abs64((int64_t)d->pos_actual - d->pos_demand) <= DRIVE_SETTLE_COUNTS || d->qs_timer_us >= DRIVE_QS_TIMEOUT_US)) {
            enter(d, DS402_SWITCH_ON_DISABLED); /* 12, automatic after the stop */
        }
        break;
    default:
        break;
    }
    d->fe_actual = (int32_t)((int64_t)d->pos_demand - d->pos_actual);
    d->screw_mrev = (int32_t)((int64_t)d->pos_demand * 1000 / (int64_t)d->lead_um);
    ds402_update_status(d);
}

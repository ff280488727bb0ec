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

static bool in_fault(const drive *d)
{
    /* a quick stop that ends in FAULT (0x6007 = 3) counts: its error is already decided */
    return d->state == DS402_FAULT || d->state == DS402_FAULT_REACTION_ACTIVE || d->qs_fault_code != 0u;
}

/* 0x1001 bits for an error code: generic always, plus communication or device profile. */
static uint8_t error_bits(uint16_t code)
{
    if ((code & 0xFF00u) == 0x8100u || (code & 0xFF00u) == 0x8200u) {
        return 0x11u;
    }
    return (code & 0xF000u) == 0x8000u ? 0x21u : 0x01u;
}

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
    d->demand_vel = 0;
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
    d->qs_fault_code = 0;
    d->qs_stop_us = 0;
    d->comm_errors = 0;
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

static uint64_t magnitude(int32_t v) { return v < 0 ? (uint64_t)(-(int64_t)v) : (uint64_t)v; }

/*
 * Start the quick-stop ramp (0x6085) from where the demand is and the speed it had over
 * the last tick. At DRIVE_QS_AT_ONCE (the default) there is no ramp: the demand takes the
 * actual position, the stop this drive made before 0x6085 existed. Called while still
 * OPERATION ENABLED; outside CSP the demand does not move, so there is nothing to ramp.
 */
static void ramp_start(drive *d)
{
    d->qs_timer_us = 0;
    d->qs_stop_us = 0;
    if (d->qs_decel == DRIVE_QS_AT_ONCE || d->state != DS402_OPERATION_ENABLED || d->mode_display != 8) {
        hold_here(d);
        return;
    }
    d->qs_from = d->pos_demand;
    d->qs_v0 = d->demand_vel;
    d->qs_a = d->qs_decel; /* a write to 0x6085 mid-ramp applies to the next stop */
    uint64_t t = magnitude(d->qs_v0) * 1000000u / d->qs_a;
    d->qs_stop_us = t > 0xFFFFFFFFu ? 0xFFFFFFFFu : (uint32_t)t;
    d->fe_timer_us = 0;
}

/*
 * The demand on the ramp at qs_timer_us, in closed form from the start so no rounding
 * builds up tick by tick: x = v t - a t^2 / 2 until t = v / a, then held. Crossing a
 * software limit (0x607D) ends the ramp there. Returns true once the ramp is over.
 */
static bool ramp_step(drive *d)
{
    if (d->qs_stop_us == 0u) {
        return true;
    }
    uint32_t t = d->qs_timer_us < d->qs_stop_us ? d->qs_timer_us : d->qs_stop_us;
    uint64_t v = magnitude(d->qs_v0);     /* counts/s, <= 2^24 */
    uint64_t at = (uint64_t)d->qs_a * t;  /* <= v * 10^6 while t <= v / a */
    uint64_t q = at / 1000000u, r = at % 1000000u;
    /* distance in 10^-6 counts; every product stays below 2^57 */
    uint64_t dist = v * t - (q * t + r * t / 1000000u) / 2u;
    int64_t step = (int64_t)(dist / 1000000u);
    int64_t p = (int64_t)d->qs_from + (d->qs_v0 < 0 ? -step : step);
    if (d->qs_v0 > 0 && p > d->limit_max && d->qs_from <= d->limit_max) {
        p = d->limit_max;
        d->qs_stop_us = t;
    } else if (d->qs_v0 < 0 && p < d->limit_min && d->qs_from >= d->limit_min) {
        p = d->limit_min;
        d->qs_stop_us = t;
    }
    d->pos_demand = (int32_t)p;
    return d->qs_timer_us >= d->qs_stop_us;
}

static void quick_stop(drive *d)
{
    if (d->qs_option == 0) {
        hold_here(d);
        enter(d, DS402_SWITCH_ON_DISABLED);
        return;
    }
    ramp_start(d);
    enter(d, DS402_QUICK_STOP_ACTIVE);
}

/* Transition 13 without the EMCY (the caller sends it, or already did). */
static void fault_latch(drive *d, uint16_t code)
{
    d->error_register |= error_bits(code);
    if (d->state != DS402_FAULT && d->state != DS402_FAULT_REACTION_ACTIVE) {
        d->error_code = code;
        d->fe_flag = code == ERR_FOLLOWING;
        d->qs_fault_code = 0;
        hold_here(d);
        hal_fault_output(d->hal, true);
        enter(d, DS402_FAULT_REACTION_ACTIVE);
    }
}

void ds402_fault(drive *d, uint16_t code, uint8_t reason)
{
    uint8_t mfr[5] = {reason, 0, 0, 0, 0};
    fault_latch(d, code);
    drive_emcy(d, code, mfr);
}

/*
 * A communication error (heartbeat consumer or RPDO time-out), reacted to as 0x6007 says.
 * One EMCY per error in every case. 1 is the fault this drive always made; 3 lets the legs
 * stop on the ramp and still leaves the drive in FAULT with the reason in 0x603F, so a
 * master that comes back finds the same thing as with 1. With 0 and 2 the drive is not in
 * FAULT, so nothing would clear the error: it clears when the frames come back.
 */
void ds402_comm_error(drive *d, uint16_t code, uint8_t reason, uint8_t source)
{
    uint8_t mfr[5] = {reason, 0, 0, 0, 0};
    if (!in_fault(d)) {
        switch (d->abort_option) {
        case ABORT_FAULT:
            ds402_fault(d, code, reason);
            return;
        case ABORT_QUICK_STOP:
            if (d->state == DS402_OPERATION_ENABLED) {
                ramp_start(d);
                enter(d, DS402_QUICK_STOP_ACTIVE); /* 11 */
            } else if (d->state != DS402_QUICK_STOP_ACTIVE) {
                ds402_fault(d, code, reason); /* nothing moving: FAULT at once */
                return;
            }
            d->qs_fault_code = code; /* a stop already under way ends in FAULT too */
            d->error_code = code;
            break;
        case ABORT_DISABLE_VOLTAGE:
            if (d->state != DS402_SWITCH_ON_DISABLED && d->state != DS402_NOT_READY) {
                enter(d, DS402_SWITCH_ON_DISABLED); /* 7/9/10/12: output off */
            }
            d->error_code = code;
            d->comm_errors |= source;
            break;
        default: /* ABORT_NONE */
            d->error_code = code;
            d->comm_errors |= source;
            break;
        }
    }
    d->error_register |= error_bits(code);
    drive_emcy(d, code, mfr);
}

/* The frames a communication error was about arrive again (or their watch is withdrawn). */
void ds402_comm_restored(drive *d, uint8_t source)
{
    if ((d->comm_errors & source) == 0u) {
        return;
    }
    d->comm_errors &= (uint8_t)~source;
    if (d->comm_errors != 0u || in_fault(d)) {
        return; /* another error still stands, or the fault reset clears it */
    }
    d->error_code = ERR_NONE;
    d->error_register = 0;
    drive_emcy(d, ERR_NONE, NULL);
}

static void fault_reset(drive *d)
{
    d->error_code = ERR_NONE;
    d->error_register = 0;
    d->comm_errors = 0;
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
        if (d->qs_fault_code != 0u) {
            break; /* on its way to FAULT (0x6007 = 3): like FAULT REACTION, commands wait */
        }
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
    int32_t before = d->pos_demand;
    /* Clamped at one period: with late SYNCs the demand stops at the last target and holds,
     * it never extrapolates. Saturating, so a huge elapsed_us cannot wrap it backwards. */
    uint32_t elapsed = drive_sat_add(d->seg_elapsed_us, elapsed_us);
    d->seg_elapsed_us = elapsed > period ? period : elapsed;
    int64_t span = (int64_t)d->seg_to - d->seg_from;
    d->pos_demand = (int32_t)(d->seg_from + span * (int64_t)d->seg_elapsed_us / (int64_t)period);
    if (elapsed_us != 0u) {
        /* the speed a quick-stop ramp starts from */
        int64_t v = ((int64_t)d->pos_demand - before) * 1000000 / (int64_t)elapsed_us;
        v = v > DRIVE_QS_VMAX_COUNTS_S ? DRIVE_QS_VMAX_COUNTS_S : v < -DRIVE_QS_VMAX_COUNTS_S ? -DRIVE_QS_VMAX_COUNTS_S : v;
        d->demand_vel = (int32_t)v;
    }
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
    case DS402_QUICK_STOP_ACTIVE: {
        d->qs_timer_us = drive_sat_add(d->qs_timer_us, elapsed_us);
        /* "Stopped": the ramp is over and the leg settled on it, or had 1 s to */
        bool stopped = ramp_step(d) &&
                       (abs64((int64_t)d->pos_actual - d->pos_demand) <= DRIVE_SETTLE_COUNTS ||
                        d->qs_timer_us - d->qs_stop_us >= DRIVE_QS_TIMEOUT_US);
        if (stopped && d->qs_fault_code != 0u) {
            fault_latch(d, d->qs_fault_code); /* 13, its EMCY went out when the error was found */
        } else if (stopped && (d->qs_option == 1 || d->qs_option == 2)) {
            enter(d, DS402_SWITCH_ON_DISABLED); /* 12, automatic after the stop */
        }
        break;
    }
    default:
        break;
    }
    d->fe_actual = (int32_t)((int64_t)d->pos_demand - d->pos_actual);
    d->screw_mrev = (int32_t)((int64_t)d->pos_demand * 1000 / (int64_t)d->lead_um);
    ds402_update_status(d);
}

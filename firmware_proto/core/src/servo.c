/*
 * The servo output: the position demand becomes the pulse width of the 50 Hz
 * servo frame. The pulse maps the stroke linearly, retracted..extended, as the
 * multi-turn servo turning the lead screw expects it.
 */
#include "drive.h"
#include "hal.h"

uint32_t servo_pulse_ns(const drive *d, int32_t demand)
{
    int64_t pos = demand < 0 ? 0 : demand;
    if (pos > (int64_t)d->stroke_counts) {
        pos = (int64_t)d->stroke_counts;
    }
    int64_t span_ns = ((int64_t)d->pulse_max_us - d->pulse_min_us) * 1000;
    return (uint32_t)((int64_t)d->pulse_min_us * 1000 + pos * span_ns / (int64_t)d->stroke_counts);
}

void servo_output_now(drive *d)
{
    d->pulse_ns = ds402_power_on(d) ? servo_pulse_ns(d, d->pos_demand) : 0u;
    hal_pwm_set_pulse_ns(d->hal, d->pulse_ns);
}

void servo_process(drive *d, uint32_t elapsed_us)
{
    d->pwm_timer_us += elapsed_us;
    if (d->pwm_timer_us >= DRIVE_PWM_PERIOD_US) {
        d->pwm_timer_us %= DRIVE_PWM_PERIOD_US;
        servo_output_now(d);
    }
}

/*
 * The only way the drive core reaches hardware. A board implements these four
 * functions; the core passes back the opaque context it was given at init, so
 * one image can run several drives (the host build runs six) without globals.
 */
#ifndef STEWART_HAL_H
#define STEWART_HAL_H

#include <stdbool.h>
#include <stdint.h>

/* Queue one classic CAN frame (11-bit id, dlc <= 8). Returns false if the
 * controller could not take it; the core counts the drop and carries on. */
bool hal_can_send(void *hal, uint16_t cob_id, const uint8_t *data, uint8_t dlc);

/* Servo PWM pulse width in nanoseconds for the 50 Hz frame; 0 = no pulses
 * (servo unpowered, the self-locking lead screw holds the load). */
void hal_pwm_set_pulse_ns(void *hal, uint32_t pulse_ns);

/* Actuator position sensor, in drive counts (1 count = 1 um of stroke). */
int32_t hal_position_read(void *hal);

/* Fault output line (brake/LED/relay): true while the drive is in fault. */
void hal_fault_output(void *hal, bool active);

#endif

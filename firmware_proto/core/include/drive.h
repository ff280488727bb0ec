/*
 * One CANopen CiA 301 / CiA 402 servo drive (CSP mode) for a lead-screw leg.
 *
 * All state lives in struct drive; time only enters through drive_process().
 * Position unit: 1 count = 1 um of actuator stroke, 0 = fully retracted.
 */
#ifndef STEWART_DRIVE_H
#define STEWART_DRIVE_H

#include <stdbool.h>
#include <stdint.h>

#include "od.h"

#define DRIVE_FRAME_EXT 0x01u /* 29-bit identifier */
#define DRIVE_FRAME_RTR 0x02u /* remote request */

#define DRIVE_PWM_PERIOD_US 20000u /* 50 Hz servo frame */
#define DRIVE_STROKE_COUNTS 190000 /* 0.190 m at 1 um/count */
#define DRIVE_SETTLE_COUNTS 50     /* "stopped" tolerance for quick stop */
#define DRIVE_ENABLE_WINDOW_COUNTS 50 /* target = actual at enable, to this */
#define DRIVE_QS_TIMEOUT_US 1000000u /* settle time allowed after the quick-stop ramp */
/* 0x6085 at its maximum: no ramp, the demand takes the actual position at once (the stop
 * this drive always made). Any lower value ramps the demand down from its speed. */
#define DRIVE_QS_AT_ONCE 0xFFFFFFFFu
/* Bounds the ramp's arithmetic (64-bit products); 16.7 m/s is far past any leg (0.1 m/s). */
#define DRIVE_QS_VMAX_COUNTS_S 16777216

enum nmt_state {
    NMT_INITIALISING = 0x00,
    NMT_STOPPED = 0x04,
    NMT_OPERATIONAL = 0x05,
    NMT_PRE_OPERATIONAL = 0x7F
};

enum ds402_state {
    DS402_NOT_READY = 0,
    DS402_SWITCH_ON_DISABLED,
    DS402_READY_TO_SWITCH_ON,
    DS402_SWITCHED_ON,
    DS402_OPERATION_ENABLED,
    DS402_QUICK_STOP_ACTIVE,
    DS402_FAULT_REACTION_ACTIVE,
    DS402_FAULT
};

/* Error codes (0x603F / EMCY) */
#define ERR_NONE 0x0000u
#define ERR_FOLLOWING 0x8611u     /* CiA 402 following error */
#define ERR_HEARTBEAT 0x8130u     /* life guard / heartbeat consumer */
#define ERR_PDO_LENGTH 0x8210u    /* PDO not processed: too short */
#define ERR_PDO_LONG 0x8220u      /* PDO longer than mapped */
#define ERR_RPDO_TIMEOUT 0x8250u  /* RPDO time-out (0x1400:5) */
/* manufacturer byte 0 of EMCY for ERR_FOLLOWING */
#define FE_REASON_JUMP 0x01u
#define FE_REASON_TRACKING 0x02u
#define FE_REASON_ENABLE 0x03u

/* 0x6007 abort connection option code: the reaction to a communication error */
#define ABORT_NONE 0
#define ABORT_FAULT 1
#define ABORT_DISABLE_VOLTAGE 2
#define ABORT_QUICK_STOP 3
/* 0x1029:1 error behaviour on a communication error */
#define ERRB_PRE_OPERATIONAL 0u
#define ERRB_NO_CHANGE 1u
#define ERRB_STOPPED 2u
/* Which watch raised a communication error (drive.comm_errors) */
#define COMM_ERR_HEARTBEAT 0x01u
#define COMM_ERR_RPDO 0x02u

typedef struct pdo_param {
    uint32_t cob_id;
    uint8_t trans_type;
    uint16_t inhibit_100us;
    uint16_t event_ms;
    uint8_t count;
    uint32_t map[8];
} pdo_param;

typedef struct drive_counters {
    uint32_t rx_frames;
    uint32_t ignored;   /* not addressed to this node, RTR, extended, unknown cmd */
    uint32_t bad_dlc;
    uint32_t sdo_aborts;
    uint32_t tx_dropped;
} drive_counters;

typedef struct drive {
    void *hal;
    uint8_t node_id;

    /* -- communication profile, 0x1000..0x1FFF -- */
    uint8_t error_register;
    uint16_t hb_producer_ms;
    uint32_t hb_consumer;
    uint32_t serial;
    uint32_t serial_boot;
    uint32_t comm_cycle_us;   /* 0x1006: stored only, no SYNC watchdog */
    uint32_t sync_window_us;  /* 0x1007: stored only */
    uint8_t err_behaviour;    /* 0x1029:1 */
    pdo_param rpdo;           /* rpdo.event_ms = 0x1400:5, the RPDO time-out */
    pdo_param tpdo;

    /* -- manufacturer, 0x2000..0x5FFF -- */
    uint16_t pulse_min_us;
    uint16_t pulse_max_us;
    uint32_t lead_um;
    uint32_t stroke_counts;
    uint32_t pulse_ns;
    int32_t screw_mrev;
    drive_counters cnt;
    uint8_t clear_counters;

    /* -- device profile, 0x6000.. -- */
    uint16_t error_code;
    uint16_t controlword;
    uint16_t statusword;
    int16_t abort_option; /* 0x6007 */
    int16_t qs_option;
    int8_t mode;
    int8_t mode_display;
    int32_t pos_demand;
    int32_t pos_actual;
    uint32_t fe_window;
    uint16_t fe_timeout_ms;
    int32_t target;
    int32_t limit_min;
    int32_t limit_max;
    uint8_t interp_value;
    int8_t interp_index;
    uint32_t qs_decel;    /* 0x6085, counts/s^2 */
    int32_t fe_actual;

    /* -- runtime, not in the dictionary -- */
    uint8_t nmt;
    uint8_t state; /* enum ds402_state */
    uint16_t last_cw;
    bool limit_active;
    bool fe_flag;
    uint32_t hb_prod_timer_us;
    uint32_t hb_cons_timer_us;
    bool hb_cons_armed;
    uint32_t pwm_timer_us;
    uint32_t fe_timer_us;
    uint32_t qs_timer_us;    /* since the quick stop began, saturating */
    int32_t demand_vel;      /* counts/s of the demand over the last tick */
    int32_t qs_from;         /* the ramp: demand and speed it started from, */
    int32_t qs_v0;
    uint32_t qs_a;           /* the deceleration it uses (0x6085 when it began), */
    uint32_t qs_stop_us;     /* and when it ends (0 = no ramp) */
    uint16_t qs_fault_code;  /* != 0: this quick stop ends in FAULT (0x6007 = 3) */
    uint8_t comm_errors;     /* COMM_ERR_*: raised by 0x6007 = 0/2, cleared when the frames return */
    int32_t seg_from;
    int32_t seg_to;
    uint32_t seg_elapsed_us;
    uint8_t rpdo_buf[8];
    bool rpdo_pending;
    bool rpdo_watch;         /* RPDO time-out armed (by the first RPDO in OPERATIONAL) */
    uint32_t rpdo_timer_us;
    uint8_t tpdo_sync_count;
    uint8_t tpdo_last[8];
    bool tpdo_sent_once;
    uint32_t tpdo_inhibit_us;
    uint32_t tpdo_event_us;
} drive;

/* Power-on: defaults, boot-up message, PRE-OPERATIONAL. */
void drive_init(drive *d, void *hal, uint8_t node_id, uint32_t serial);
/* One received CAN frame; never fails, bad frames are ignored/aborted/counted. */
void drive_rx(drive *d, uint32_t id, uint8_t flags, const uint8_t *data, uint8_t dlc);
/* Advance the drive's time by elapsed_us. */
void drive_process(drive *d, uint32_t elapsed_us);

/* --- internal services shared between the core's modules --- */
void drive_send(drive *d, uint16_t cob_id, const uint8_t *data, uint8_t dlc);
void drive_emcy(drive *d, uint16_t code, const uint8_t mfr[5]);
void drive_reset_comm(drive *d);
void drive_reset_node(drive *d);
void drive_nmt_enter(drive *d, uint8_t state);

void sdo_handle(drive *d, const uint8_t *data, uint8_t dlc);

uint8_t pdo_mapped_bytes(const pdo_param *p);
uint32_t pdo_check_entry(const drive *d, bool rpdo, uint32_t entry);
void pdo_rx(drive *d, const uint8_t *data, uint8_t dlc);
void pdo_sync(drive *d);
void pdo_process(drive *d, uint32_t elapsed_us);
void pdo_reset_runtime(drive *d);
bool pdo_rpdo_timed_out(drive *d, uint32_t elapsed_us);
void pdo_watch_stop(drive *d);

void ds402_reset(drive *d);
void ds402_on_controlword(drive *d);
void ds402_on_target(drive *d);
void ds402_fault(drive *d, uint16_t code, uint8_t reason);
void ds402_comm_error(drive *d, uint16_t code, uint8_t reason, uint8_t source);
void ds402_comm_restored(drive *d, uint8_t source);
void ds402_process(drive *d, uint32_t elapsed_us);
void ds402_update_status(drive *d);
bool ds402_power_on(const drive *d);

void servo_process(drive *d, uint32_t elapsed_us);
uint32_t servo_pulse_ns(const drive *d, int32_t demand);
void servo_output_now(drive *d);

/* a + b, stuck at the maximum instead of wrapping (timers fed by long gaps) */
uint32_t drive_sat_add(uint32_t a, uint32_t b);

/* hooks called by od_write */
uint32_t drive_check_write(drive *d, const od_entry *e, int64_t v);
void drive_after_write(drive *d, const od_entry *e);

#endif

/*
 * CiA 301 glue: frame dispatch, NMT slave, heartbeat producer and consumer,
 * EMCY producer, and the object-write hooks that tie the dictionary to the
 * services.
 */
#include <string.h>

#include "drive.h"
#include "hal.h"

#define COB_NMT 0x000u
#define COB_SYNC 0x080u
#define COB_SDO_RX 0x600u
#define COB_HB 0x700u

#define PDO_INVALID 0x80000000u
#define PDO_EXT_FRAME 0x20000000u
#define PDO_COB_MASK 0x1FFFFFFFu

uint32_t drive_sat_add(uint32_t a, uint32_t b) { return a + b < a ? 0xFFFFFFFFu : a + b; }

void drive_send(drive *d, uint16_t cob_id, const uint8_t *data, uint8_t dlc)
{
    if (!hal_can_send(d->hal, cob_id, data, dlc)) {
        d->cnt.tx_dropped++;
    }
}

void drive_emcy(drive *d, uint16_t code, const uint8_t mfr[5])
{
    if (d->nmt == NMT_STOPPED || d->nmt == NMT_INITIALISING) {
        return;
    }
    uint8_t f[8] = {(uint8_t)code, (uint8_t)(code >> 8), d->error_register, 0, 0, 0, 0, 0};
    if (mfr != NULL) {
        memcpy(&f[3], mfr, 5);
    }
    drive_send(d, (uint16_t)(0x80u + d->node_id), f, 8);
}

static void boot_up(drive *d)
{
    uint8_t zero = 0;
    d->nmt = NMT_PRE_OPERATIONAL;
    d->hb_prod_timer_us = 0;
    d->hb_cons_armed = false;
    d->hb_cons_timer_us = 0;
    pdo_reset_runtime(d);
    pdo_watch_stop(d);
    drive_send(d, (uint16_t)(COB_HB + d->node_id), &zero, 1);
}

void drive_reset_comm(drive *d)
{
    d->nmt = NMT_INITIALISING;
    od_reset(d, 0x1000, 0x1FFF);
    d->serial = d->serial_boot;
    boot_up(d);
}

void drive_reset_node(drive *d)
{
    d->nmt = NMT_INITIALISING;
    od_reset(d, 0x2000, 0xFFFF);
    memset(&d->cnt, 0, sizeof d->cnt);
    ds402_reset(d);
    drive_reset_comm(d);
}

void drive_init(drive *d, void *hal, uint8_t node_id, uint32_t serial)
{
    memset(d, 0, sizeof *d);
    d->hal = hal;
    d->node_id = (node_id >= 1 && node_id <= 127) ? node_id : 1;
    d->serial_boot = serial;
    drive_reset_node(d);
}

/* NMT state change; PDO handling, and the RPDO time-out with it, ends outside OPERATIONAL. */
void drive_nmt_enter(drive *d, uint8_t state)
{
    if (state != NMT_OPERATIONAL) {
        pdo_watch_stop(d);
    }
    d->nmt = state;
}

static void nmt_rx(drive *d, const uint8_t *data, uint8_t dlc)
{
    if (dlc != 2) {
        d->cnt.bad_dlc++;
        return;
    }
    if (data[1] != 0 && data[1] != d->node_id) {
        d->cnt.ignored++;
        return;
    }
    switch (data[0]) {
    case 0x01:
        drive_nmt_enter(d, NMT_OPERATIONAL);
        break;
    case 0x02:
        drive_nmt_enter(d, NMT_STOPPED);
        break;
    case 0x80:
        drive_nmt_enter(d, NMT_PRE_OPERATIONAL);
        break;
    case 0x81:
        drive_reset_node(d);
        break;
    case 0x82:
        drive_reset_comm(d);
        break;
    default:
        d->cnt.ignored++;
        break;
    }
}

static void heartbeat_rx(drive *d, uint8_t node, uint8_t dlc)
{
    uint8_t want = (uint8_t)((d->hb_consumer >> 16) & 0x7Fu);
    if (want == 0 || node != want || (d->hb_consumer & 0xFFFFu) == 0) {
        d->cnt.ignored++;
        return;
    }
    if (dlc != 1) {
        d->cnt.bad_dlc++;
        return;
    }
    d->hb_cons_armed = true;
    d->hb_cons_timer_us = 0;
    ds402_comm_restored(d, COMM_ERR_HEARTBEAT);
}

static bool cob_matches(uint32_t cob_param, uint32_t id)
{
    return (cob_param & (PDO_INVALID | PDO_EXT_FRAME)) == 0 && (cob_param & 0x7FFu) == id;
}

void drive_rx(drive *d, uint32_t id, uint8_t flags, const uint8_t *data, uint8_t dlc)
{
    d->cnt.rx_frames++;
    if ((flags & (DRIVE_FRAME_EXT | DRIVE_FRAME_RTR)) != 0 || id > 0x7FFu) {
        d->cnt.ignored++;
        return;
    }
    if (dlc > 8 || (dlc > 0 && data == NULL)) {
        d->cnt.bad_dlc++;
        return;
    }
    if (d->nmt == NMT_INITIALISING) {
        d->cnt.ignored++;
        return;
    }
    if (id == COB_NMT) {
        nmt_rx(d, data, dlc);
        return;
    }
    if (id > COB_HB && id <= COB_HB + 0x7Fu) {
        heartbeat_rx(d, (uint8_t)(id - COB_HB), dlc);
        return;
    }
    if (d->nmt == NMT_STOPPED) {
        d->cnt.ignored++;
        return;
    }
    if (id == COB_SDO_RX + d->node_id) {
        sdo_handle(d, data, dlc);
        return;
    }
    if (d->nmt != NMT_OPERATIONAL) {
        d->cnt.ignored++;
        return;
    }
    if (id == COB_SYNC) {
        if (dlc > 1) {
            d->cnt.bad_dlc++;
            return;
        }
        pdo_sync(d);
        return;
    }
    if (cob_matches(d->rpdo.cob_id, id)) {
        pdo_rx(d, data, dlc);
        return;
    }
    d->cnt.ignored++;
}

/*
 * A communication error: the device reaction of 0x6007 first (its EMCY goes out while the
 * node can still send one), then the NMT reaction of 0x1029:1.
 */
static void comm_error(drive *d, uint16_t code, uint8_t reason, uint8_t source)
{
    ds402_comm_error(d, code, reason, source);
    if (d->err_behaviour == ERRB_PRE_OPERATIONAL && d->nmt == NMT_OPERATIONAL) {
        drive_nmt_enter(d, NMT_PRE_OPERATIONAL);
    } else if (d->err_behaviour == ERRB_STOPPED) {
        drive_nmt_enter(d, NMT_STOPPED);
    }
}

static void heartbeat_process(drive *d, uint32_t elapsed_us)
{
    if (d->hb_producer_ms != 0) {
        uint32_t period = (uint32_t)d->hb_producer_ms * 1000u;
        d->hb_prod_timer_us += elapsed_us;
        if (d->hb_prod_timer_us >= period) {
            /* A long gap sends one heartbeat, not a burst of stale ones. */
            d->hb_prod_timer_us = d->hb_prod_timer_us >= 2u * period ? 0u : d->hb_prod_timer_us - period;
            uint8_t s = d->nmt;
            drive_send(d, (uint16_t)(COB_HB + d->node_id), &s, 1);
        }
    }
    uint32_t limit_ms = d->hb_consumer & 0xFFFFu;
    if (d->hb_cons_armed && limit_ms != 0) {
        d->hb_cons_timer_us = drive_sat_add(d->hb_cons_timer_us, elapsed_us);
        if (d->hb_cons_timer_us > limit_ms * 1000u) {
            d->hb_cons_armed = false;
            comm_error(d, ERR_HEARTBEAT, (uint8_t)((d->hb_consumer >> 16) & 0x7Fu), COMM_ERR_HEARTBEAT);
        }
    }
}

void drive_process(drive *d, uint32_t elapsed_us)
{
    if (d->nmt == NMT_INITIALISING) {
        return;
    }
    /* 402 first: a fault raised below stays in FAULT REACTION until the next call. */
    ds402_process(d, elapsed_us);
    heartbeat_process(d, elapsed_us);
    if (d->nmt == NMT_OPERATIONAL && pdo_rpdo_timed_out(d, elapsed_us)) {
        comm_error(d, ERR_RPDO_TIMEOUT, 1u /* RPDO number */, COMM_ERR_RPDO);
    }
    servo_process(d, elapsed_us);
    if (d->nmt == NMT_OPERATIONAL) {
        pdo_process(d, elapsed_us);
    }
}

static bool pdo_is_rx(const od_entry *e) { return e->index < 0x1800u; }

static pdo_param *pdo_of(drive *d, const od_entry *e) { return pdo_is_rx(e) ? &d->rpdo : &d->tpdo; }

static uint32_t check_cob(const pdo_param *p, uint32_t v)
{
    if ((v & PDO_EXT_FRAME) != 0 || (v & 0x1FFFF800u) != 0) {
        return 0x06090030u; /* 29-bit ids are not supported */
    }
    if ((p->cob_id & PDO_INVALID) == 0 && (v & PDO_INVALID) == 0 && (v & PDO_COB_MASK) != (p->cob_id & PDO_COB_MASK)) {
        return 0x06090030u; /* CiA 301: change the id only while the PDO is invalid */
    }
    if ((v & PDO_INVALID) == 0 && p->count == 0) {
        return 0x06090030u;
    }
    return 0;
}

static uint32_t check_pdo(drive *d, const od_entry *e, int64_t v)
{
    pdo_param *p = pdo_of(d, e);
    bool valid = (p->cob_id & PDO_INVALID) == 0;
    switch (e->hook) {
    case HOOK_PDO_COB:
        return check_cob(p, (uint32_t)v);
    case HOOK_PDO_TRANS:
        if (v > 240 && v < 254) {
            return 0x06090030u;
        }
        return 0;
    case HOOK_PDO_PARAM:
        return 0;
    case HOOK_PDO_COUNT: {
        if (valid || d->nmt == NMT_OPERATIONAL) {
            return 0x08000022u;
        }
        uint32_t bits = 0;
        for (uint8_t i = 0; i < (uint8_t)v; i++) {
            if (pdo_check_entry(d, pdo_is_rx(e), p->map[i]) != 0) {
                return 0x06040041u;
            }
            bits += p->map[i] & 0xFFu;
        }
        return bits > 64u ? 0x06040042u : 0u;
    }
    default: /* HOOK_PDO_ENTRY */
        if (valid || p->count != 0 || d->nmt == NMT_OPERATIONAL) {
            return 0x08000022u;
        }
        return v == 0 ? 0u : pdo_check_entry(d, pdo_is_rx(e), (uint32_t)v);
    }
}

uint32_t drive_check_write(drive *d, const od_entry *e, int64_t v)
{
    switch (e->hook) {
    case HOOK_MODE:
        return (v == 0 || v == 8) ? 0u : 0x06090030u;
    case HOOK_QS_OPTION:
        return (v == 0 || v == 1 || v == 2 || v == 5 || v == 6) ? 0u : 0x06090030u;
    case HOOK_ABORT_OPTION:
        return (v >= ABORT_NONE && v <= ABORT_QUICK_STOP) ? 0u : 0x06090030u;
    case HOOK_HB_CONSUMER:
        return ((v >> 16) & 0x7F) == d->node_id ? 0x06040043u : 0u;
    case HOOK_PDO_COB:
    case HOOK_PDO_TRANS:
    case HOOK_PDO_PARAM:
    case HOOK_PDO_COUNT:
    case HOOK_PDO_ENTRY:
        return check_pdo(d, e, v);
    case HOOK_LIMIT_MIN:
        return v >= d->limit_max ? 0x06090036u : 0u;
    case HOOK_LIMIT_MAX:
        return v <= d->limit_min ? 0x06090036u : 0u;
    case HOOK_PULSE_MIN:
        return v >= d->pulse_max_us ? 0x06090036u : 0u;
    case HOOK_PULSE_MAX:
        return v <= d->pulse_min_us ? 0x06090036u : 0u;
    default:
        return 0;
    }
}

/* CiA 301: an RPDO's deadline monitoring starts at the next RPDO received after it was
 * configured (as CANopenNode does); an error its old watch raised goes with it. */
static void rpdo_reconfigured(drive *d, const od_entry *e)
{
    if (pdo_is_rx(e)) {
        pdo_watch_stop(d);
        ds402_comm_restored(d, COMM_ERR_RPDO);
    }
}

void drive_after_write(drive *d, const od_entry *e)
{
    switch (e->hook) {
    case HOOK_CONTROLWORD:
        ds402_on_controlword(d);
        break;
    case HOOK_TARGET:
        ds402_on_target(d);
        break;
    case HOOK_MODE:
        d->mode_display = d->mode;
        ds402_update_status(d);
        break;
    case HOOK_HB_PRODUCER:
        d->hb_prod_timer_us = 0;
        break;
    case HOOK_HB_CONSUMER:
        d->hb_cons_armed = false;
        d->hb_cons_timer_us = 0;
        ds402_comm_restored(d, COMM_ERR_HEARTBEAT); /* the watch that raised it is withdrawn */
        break;
    case HOOK_PDO_COB:
    case HOOK_PDO_TRANS:
    case HOOK_PDO_COUNT:
        pdo_reset_runtime(d);
        rpdo_reconfigured(d, e);
        break;
    case HOOK_PDO_PARAM:
        rpdo_reconfigured(d, e);
        break;
    case HOOK_CLEAR_COUNTERS:
        memset(&d->cnt, 0, sizeof d->cnt);
        break;
    default:
        break;
    }
}

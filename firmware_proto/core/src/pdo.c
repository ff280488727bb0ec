/*
 * RPDO1 / TPDO1 with SDO-remappable content. Synchronous RPDOs (type 0..240)
 * are latched and applied at the next SYNC so all six axes move together;
 * TPDO1 is sampled and sent on SYNC (1..240) or on change (254/255).
 */
#include <string.h>

#include "drive.h"
#include "hal.h"

#define PDO_INVALID 0x80000000u

static bool valid(const pdo_param *p) { return (p->cob_id & PDO_INVALID) == 0; }

uint8_t pdo_mapped_bytes(const pdo_param *p)
{
    uint32_t bits = 0;
    for (uint8_t i = 0; i < p->count && i < 8u; i++) {
        bits += p->map[i] & 0xFFu;
    }
    return (uint8_t)((bits + 7u) / 8u);
}

uint32_t pdo_check_entry(const drive *d, bool rpdo, uint32_t entry)
{
    (void)d;
    const od_entry *e = od_find((uint16_t)(entry >> 16), (uint8_t)(entry >> 8));
    if (e == NULL) {
        return 0x06040041u;
    }
    if ((e->flags & (rpdo ? OD_F_RPDO : OD_F_TPDO)) == 0) {
        return 0x06040041u;
    }
    if ((entry & 0xFFu) != 8u * od_size(e)) {
        return 0x06040041u;
    }
    return 0;
}

void pdo_reset_runtime(drive *d)
{
    d->rpdo_pending = false;
    d->tpdo_sync_count = 0;
    d->tpdo_sent_once = false;
    d->tpdo_inhibit_us = 0;
    d->tpdo_event_us = 0;
}

void pdo_watch_stop(drive *d)
{
    d->rpdo_watch = false;
    d->rpdo_timer_us = 0;
}

/*
 * RPDO1 deadline monitoring (0x1400:5, ms; 0 = off). Armed by each RPDO1 taken in
 * OPERATIONAL, so it starts with the first one; true once when more than the time-out
 * passes without one, measured in drive ticks (a frame counts at the tick it came in).
 */
bool pdo_rpdo_timed_out(drive *d, uint32_t elapsed_us)
{
    if (!d->rpdo_watch || d->rpdo.event_ms == 0u || !valid(&d->rpdo)) {
        return false;
    }
    d->rpdo_timer_us = drive_sat_add(d->rpdo_timer_us, elapsed_us);
    if (d->rpdo_timer_us <= (uint32_t)d->rpdo.event_ms * 1000u) {
        return false;
    }
    pdo_watch_stop(d); /* one error per loss: the next RPDO arms it again */
    return true;
}

static void apply(drive *d, const uint8_t *data)
{
    uint8_t pos = 0;
    bool cw = false, tgt = false;
    for (uint8_t i = 0; i < d->rpdo.count && i < 8u; i++) {
        const od_entry *e = od_find((uint16_t)(d->rpdo.map[i] >> 16), (uint8_t)(d->rpdo.map[i] >> 8));
        if (e == NULL) {
            return; /* mapping was validated on write; defensive only */
        }
        uint8_t n = od_size(e);
        uint32_t raw = 0;
        for (uint8_t b = 0; b < n; b++) {
            raw |= (uint32_t)data[pos + b] << (8u * b);
        }
        pos = (uint8_t)(pos + n);
        int64_t v = od_is_signed(e) ? (n == 1 ? (int8_t)raw : n == 2 ? (int16_t)raw : (int32_t)raw) : (int64_t)raw;
        if (v < e->low || v > e->high || drive_check_write(d, e, v) != 0) {
            continue;
        }
        od_put(d, e, v);
        if (e->hook == HOOK_CONTROLWORD) {
            cw = true;
        } else if (e->hook == HOOK_TARGET) {
            tgt = true;
        } else {
            drive_after_write(d, e);
        }
    }
    /* Controlword first, so an enable and its first setpoint may share a PDO. */
    if (cw) {
        ds402_on_controlword(d);
    }
    if (tgt) {
        ds402_on_target(d);
    }
}

void pdo_rx(drive *d, const uint8_t *data, uint8_t dlc)
{
    uint8_t need = pdo_mapped_bytes(&d->rpdo);
    if (dlc < need) {
        d->cnt.bad_dlc++;
        drive_emcy(d, ERR_PDO_LENGTH, NULL);
        return;
    }
    if (dlc > need) {
        d->cnt.bad_dlc++; /* CiA 301 lets us use the leading bytes */
    }
    /* only a usable RPDO feeds the time-out: a short one carries no setpoint */
    d->rpdo_watch = true;
    d->rpdo_timer_us = 0;
    ds402_comm_restored(d, COMM_ERR_RPDO);
    if (d->rpdo.trans_type <= 240u) {
        memcpy(d->rpdo_buf, data, need);
        d->rpdo_pending = true;
    } else {
        apply(d, data);
    }
}

static uint8_t pack(drive *d, uint8_t out[8])
{
    uint8_t pos = 0;
    memset(out, 0, 8);
    for (uint8_t i = 0; i < d->tpdo.count && i < 8u; i++) {
        const od_entry *e = od_find((uint16_t)(d->tpdo.map[i] >> 16), (uint8_t)(d->tpdo.map[i] >> 8));
        if (e == NULL) {
            break;
        }
        uint8_t n = od_size(e);
        if (pos + n > 8u) {
            break;
        }
        uint32_t raw = (uint32_t)(od_get(d, e) & 0xFFFFFFFF);
        for (uint8_t b = 0; b < n; b++) {
            out[pos + b] = (uint8_t)(raw >> (8u * b));
        }
        pos = (uint8_t)(pos + n);
    }
    return pos;
}

static void send_tpdo(drive *d, const uint8_t *f, uint8_t n)
{
    drive_send(d, (uint16_t)(d->tpdo.cob_id & 0x7FFu), f, n);
    memcpy(d->tpdo_last, f, 8);
    d->tpdo_sent_once = true;
    d->tpdo_inhibit_us = (uint32_t)d->tpdo.inhibit_100us * 100u;
    d->tpdo_event_us = 0;
}

static void sample(drive *d)
{
    d->pos_actual = hal_position_read(d->hal);
    d->fe_actual = (int32_t)((int64_t)d->pos_demand - d->pos_actual);
    ds402_update_status(d);
}

void pdo_sync(drive *d)
{
    if (valid(&d->rpdo) && d->rpdo.trans_type <= 240u && d->rpdo_pending) {
        d->rpdo_pending = false;
        apply(d, d->rpdo_buf);
    }
    if (!valid(&d->tpdo)) {
        return;
    }
    uint8_t t = d->tpdo.trans_type;
    if (t > 240u) {
        return;
    }
    sample(d);
    uint8_t f[8];
    uint8_t n = pack(d, f);
    if (t == 0u) {
        if (!d->tpdo_sent_once || memcmp(f, d->tpdo_last, 8) != 0) {
            send_tpdo(d, f, n);
        }
        return;
    }
    if (++d->tpdo_sync_count >= t) {
        d->tpdo_sync_count = 0;
        send_tpdo(d, f, n);
    }
}

void pdo_process(drive *d, uint32_t elapsed_us)
{
    if (!valid(&d->tpdo) || d->tpdo.trans_type < 254u) {
        return;
    }
    d->tpdo_inhibit_us = d->tpdo_inhibit_us > elapsed_us ? d->tpdo_inhibit_us - elapsed_us : 0u;
    d->tpdo_event_us += elapsed_us;
    uint8_t f[8];
    uint8_t n = pack(d, f);
    bool changed = !d->tpdo_sent_once || memcmp(f, d->tpdo_last, 8) != 0;
    bool timer = d->tpdo.event_ms != 0 && d->tpdo_event_us >= (uint32_t)d->tpdo.event_ms * 1000u;
    if ((changed || timer) && d->tpdo_inhibit_us == 0u) {
        send_tpdo(d, f, n);
    }
}

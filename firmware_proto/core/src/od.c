/*
 * The object dictionary table and generic SDO-style access to it.
 * Sorted by (index, sub): od_find() bisects, and a test checks the order.
 */
#include <string.h>

#include "drive.h"

#ifndef OD_NAMES
#define OD_NAMES 1
#endif
#if OD_NAMES
#define N(s) s
#else
#define N(s) NULL
#endif

#define OFF(f) ((uint16_t)offsetof(drive, f))
#define U8MAX 255
#define U16MAX 65535
#define U32MAX 4294967295LL
#define I16MIN (-32768)
#define I16MAX 32767
#define I32MIN (-2147483647LL - 1)
#define I32MAX 2147483647LL

/* index, sub, access, type, flags, hook, storage, low, high, default, name */
#define E(i, s, a, t, f, h, o, lo, hi, df, n) {i, s, a, t, f, h, o, lo, hi, df, N(n)}
#define SUB0(i, cnt, n) E(i, 0, OD_CONST, OD_U8, OD_F_RECORD, HOOK_NONE, OD_NOSTORE, 0, U8MAX, cnt, n)
#define MAPENTRY(i, s, fld, df) \
    E(i, s, OD_RW, OD_U32, 0, HOOK_PDO_ENTRY, OFF(fld), 0, U32MAX, df, "Mapping entry " #s)

static const od_entry table[] = {
    E(0x1000, 0, OD_CONST, OD_U32, 0, HOOK_NONE, OD_NOSTORE, 0, U32MAX, 0x00020192, "Device type"),
    E(0x1001, 0, OD_RO, OD_U8, OD_F_TPDO, HOOK_NONE, OFF(error_register), 0, U8MAX, 0, "Error register"),
    E(0x1005, 0, OD_CONST, OD_U32, 0, HOOK_NONE, OD_NOSTORE, 0, U32MAX, 0x80, "COB-ID SYNC"),
    E(0x1006, 0, OD_RW, OD_U32, 0, HOOK_NONE, OFF(comm_cycle_us), 0, U32MAX, 0, "Communication cycle period"),
    E(0x1007, 0, OD_RW, OD_U32, 0, HOOK_NONE, OFF(sync_window_us), 0, U32MAX, 0, "Synchronous window length"),
    E(0x1014, 0, OD_CONST, OD_U32, OD_F_NODEID, HOOK_NONE, OD_NOSTORE, 0, U32MAX, 0x80, "COB-ID EMCY"),
    SUB0(0x1016, 1, "Consumer heartbeat time"),
    E(0x1016, 1, OD_RW, OD_U32, 0, HOOK_HB_CONSUMER, OFF(hb_consumer), 0, 0x007FFFFF, 0, "Consumer heartbeat time 1"),
    E(0x1017, 0, OD_RW, OD_U16, 0, HOOK_HB_PRODUCER, OFF(hb_producer_ms), 0, U16MAX, 1000, "Producer heartbeat time"),
    SUB0(0x1018, 4, "Identity object"),
    E(0x1018, 1, OD_CONST, OD_U32, 0, HOOK_NONE, OD_NOSTORE, 0, U32MAX, 0x00000000, "Vendor-ID"),
    E(0x1018, 2, OD_CONST, OD_U32, 0, HOOK_NONE, OD_NOSTORE, 0, U32MAX, 0x53480001, "Product code"),
    E(0x1018, 3, OD_CONST, OD_U32, 0, HOOK_NONE, OD_NOSTORE, 0, U32MAX, 0x00010000, "Revision number"),
    E(0x1018, 4, OD_RO, OD_U32, 0, HOOK_NONE, OFF(serial), 0, U32MAX, 0, "Serial number"),
    SUB0(0x1029, 1, "Error behaviour"),
    E(0x1029, 1, OD_RW, OD_U8, 0, HOOK_NONE, OFF(err_behaviour), 0, 2, ERRB_NO_CHANGE, "Communication error"),
    /* CiA 301 keeps 3 (inhibit time) and 4 (reserved) of an RPDO record unused: absent here. */
    SUB0(0x1400, 5, "RPDO1 communication parameter"),
    E(0x1400, 1, OD_RW, OD_U32, OD_F_NODEID, HOOK_PDO_COB, OFF(rpdo.cob_id), 0, U32MAX, 0x200, "COB-ID used by RPDO"),
    E(0x1400, 2, OD_RW, OD_U8, 0, HOOK_PDO_TRANS, OFF(rpdo.trans_type), 0, U8MAX, 1, "Transmission type"),
    E(0x1400, 5, OD_RW, OD_U16, 0, HOOK_PDO_PARAM, OFF(rpdo.event_ms), 0, U16MAX, 0, "Event timer"),
    E(0x1600, 0, OD_RW, OD_U8, OD_F_RECORD, HOOK_PDO_COUNT, OFF(rpdo.count), 0, 8, 2, "RPDO1 mapping parameter"),
    MAPENTRY(0x1600, 1, rpdo.map[0], 0x60400010),
    MAPENTRY(0x1600, 2, rpdo.map[1], 0x607A0020),
    MAPENTRY(0x1600, 3, rpdo.map[2], 0),
    MAPENTRY(0x1600, 4, rpdo.map[3], 0),
    MAPENTRY(0x1600, 5, rpdo.map[4], 0),
    MAPENTRY(0x1600, 6, rpdo.map[5], 0),
    MAPENTRY(0x1600, 7, rpdo.map[6], 0),
    MAPENTRY(0x1600, 8, rpdo.map[7], 0),
    SUB0(0x1800, 5, "TPDO1 communication parameter"),
    E(0x1800, 1, OD_RW, OD_U32, OD_F_NODEID, HOOK_PDO_COB, OFF(tpdo.cob_id), 0, U32MAX, 0x180, "COB-ID used by TPDO"),
    E(0x1800, 2, OD_RW, OD_U8, 0, HOOK_PDO_TRANS, OFF(tpdo.trans_type), 0, U8MAX, 1, "Transmission type"),
    E(0x1800, 3, OD_RW, OD_U16, 0, HOOK_PDO_PARAM, OFF(tpdo.inhibit_100us), 0, U16MAX, 0, "Inhibit time"),
    E(0x1800, 5, OD_RW, OD_U16, 0, HOOK_PDO_PARAM, OFF(tpdo.event_ms), 0, U16MAX, 0, "Event timer"),
    E(0x1A00, 0, OD_RW, OD_U8, OD_F_RECORD, HOOK_PDO_COUNT, OFF(tpdo.count), 0, 8, 2, "TPDO1 mapping parameter"),
    MAPENTRY(0x1A00, 1, tpdo.map[0], 0x60410010),
    MAPENTRY(0x1A00, 2, tpdo.map[1], 0x60640020),
    MAPENTRY(0x1A00, 3, tpdo.map[2], 0),
    MAPENTRY(0x1A00, 4, tpdo.map[3], 0),
    MAPENTRY(0x1A00, 5, tpdo.map[4], 0),
    MAPENTRY(0x1A00, 6, tpdo.map[5], 0),
    MAPENTRY(0x1A00, 7, tpdo.map[6], 0),
    MAPENTRY(0x1A00, 8, tpdo.map[7], 0),
    E(0x2000, 0, OD_RW, OD_U16, 0, HOOK_PULSE_MIN, OFF(pulse_min_us), 500, 2500, 1000, "PWM pulse retracted us"),
    E(0x2001, 0, OD_RW, OD_U16, 0, HOOK_PULSE_MAX, OFF(pulse_max_us), 500, 2500, 2000, "PWM pulse extended us"),
    E(0x2002, 0, OD_RW, OD_U32, 0, HOOK_NONE, OFF(lead_um), 100, 100000, 5000, "Lead screw lead um"),
    E(0x2003, 0, OD_RW, OD_U32, 0, HOOK_NONE, OFF(stroke_counts), 1000, 10000000, DRIVE_STROKE_COUNTS, "Stroke counts"),
    E(0x2004, 0, OD_RO, OD_U32, OD_F_TPDO, HOOK_NONE, OFF(pulse_ns), 0, U32MAX, 0, "PWM pulse output ns"),
    E(0x2005, 0, OD_RO, OD_I32, OD_F_TPDO, HOOK_NONE, OFF(screw_mrev), I32MIN, I32MAX, 0, "Screw angle demand mrev"),
    SUB0(0x2100, 5, "Frame counters"),
    E(0x2100, 1, OD_RO, OD_U32, OD_F_TPDO, HOOK_NONE, OFF(cnt.rx_frames), 0, U32MAX, 0, "Frames received"),
    E(0x2100, 2, OD_RO, OD_U32, OD_F_TPDO, HOOK_NONE, OFF(cnt.ignored), 0, U32MAX, 0, "Frames ignored"),
    E(0x2100, 3, OD_RO, OD_U32, OD_F_TPDO, HOOK_NONE, OFF(cnt.bad_dlc), 0, U32MAX, 0, "Frames with bad DLC"),
    E(0x2100, 4, OD_RO, OD_U32, OD_F_TPDO, HOOK_NONE, OFF(cnt.sdo_aborts), 0, U32MAX, 0, "SDO aborts sent"),
    E(0x2100, 5, OD_RO, OD_U32, OD_F_TPDO, HOOK_NONE, OFF(cnt.tx_dropped), 0, U32MAX, 0, "Frames not sent"),
    E(0x2101, 0, OD_WO, OD_U8, 0, HOOK_CLEAR_COUNTERS, OFF(clear_counters), 1, 1, 1, "Clear frame counters"),
    E(0x6007, 0, OD_RW, OD_I16, 0, HOOK_ABORT_OPTION, OFF(abort_option), I16MIN, I16MAX, ABORT_FAULT, "Abort connection option code"),
    E(0x603F, 0, OD_RO, OD_U16, OD_F_TPDO, HOOK_NONE, OFF(error_code), 0, U16MAX, 0, "Error code"),
    E(0x6040, 0, OD_RW, OD_U16, OD_F_RPDO, HOOK_CONTROLWORD, OFF(controlword), 0, U16MAX, 0, "Controlword"),
    E(0x6041, 0, OD_RO, OD_U16, OD_F_TPDO, HOOK_NONE, OFF(statusword), 0, U16MAX, 0, "Statusword"),
    E(0x605A, 0, OD_RW, OD_I16, 0, HOOK_QS_OPTION, OFF(qs_option), 0, 6, 6, "Quick stop option code"),
    E(0x6060, 0, OD_RW, OD_I8, OD_F_RPDO, HOOK_MODE, OFF(mode), -128, 127, 8, "Modes of operation"),
    E(0x6061, 0, OD_RO, OD_I8, OD_F_TPDO, HOOK_NONE, OFF(mode_display), -128, 127, 8, "Modes of operation display"),
    E(0x6062, 0, OD_RO, OD_I32, OD_F_TPDO, HOOK_NONE, OFF(pos_demand), I32MIN, I32MAX, 0, "Position demand value"),
    E(0x6064, 0, OD_RO, OD_I32, OD_F_TPDO, HOOK_NONE, OFF(pos_actual), I32MIN, I32MAX, 0, "Position actual value"),
    E(0x6065, 0, OD_RW, OD_U32, 0, HOOK_NONE, OFF(fe_window), 100, DRIVE_STROKE_COUNTS, 10000, "Following error window"),
    E(0x6066, 0, OD_RW, OD_U16, 0, HOOK_NONE, OFF(fe_timeout_ms), 0, 60000, 100, "Following error time out"),
    E(0x607A, 0, OD_RW, OD_I32, OD_F_RPDO, HOOK_TARGET, OFF(target), I32MIN, I32MAX, 0, "Target position"),
    SUB0(0x607D, 2, "Software position limit"),
    E(0x607D, 1, OD_RW, OD_I32, 0, HOOK_LIMIT_MIN, OFF(limit_min), 0, 10000000, 0, "Min position limit"),
    E(0x607D, 2, OD_RW, OD_I32, 0, HOOK_LIMIT_MAX, OFF(limit_max), 0, 10000000, DRIVE_STROKE_COUNTS, "Max position limit"),
    E(0x6085, 0, OD_RW, OD_U32, 0, HOOK_NONE, OFF(qs_decel), 1, U32MAX, DRIVE_QS_AT_ONCE, "Quick stop deceleration"),
    SUB0(0x60C2, 2, "Interpolation time period"),
    E(0x60C2, 1, OD_RW, OD_U8, 0, HOOK_NONE, OFF(interp_value), 1, 255, 10, "Interpolation time period value"),
    E(0x60C2, 2, OD_RW, OD_I8, 0, HOOK_NONE, OFF(interp_index), -6, -1, -3, "Interpolation time index"),
    E(0x60F4, 0, OD_RO, OD_I32, OD_F_TPDO, HOOK_NONE, OFF(fe_actual), I32MIN, I32MAX, 0, "Following error actual value"),
    E(0x6502, 0, OD_CONST, OD_U32, 0, HOOK_NONE, OD_NOSTORE, 0, U32MAX, 0x00000080, "Supported drive modes"),
};

#define TABLE_LEN ((uint16_t)(sizeof table / sizeof table[0]))

uint16_t od_table_count(void) { return TABLE_LEN; }

const od_entry *od_table_at(uint16_t i) { return i < TABLE_LEN ? &table[i] : NULL; }

static uint32_t key(uint16_t index, uint8_t sub) { return ((uint32_t)index << 8) | sub; }

const od_entry *od_find(uint16_t index, uint8_t sub)
{
    uint16_t lo = 0, hi = TABLE_LEN;
    uint32_t k = key(index, sub);
    while (lo < hi) {
        uint16_t mid = (uint16_t)((lo + hi) / 2u);
        uint32_t km = key(table[mid].index, table[mid].sub);
        if (km == k) {
            return &table[mid];
        }
        if (km < k) {
            lo = (uint16_t)(mid + 1u);
        } else {
            hi = mid;
        }
    }
    return NULL;
}

int od_index_exists(uint16_t index)
{
    for (uint16_t i = 0; i < TABLE_LEN; i++) {
        if (table[i].index == index) {
            return 1;
        }
    }
    return 0;
}

uint8_t od_size(const od_entry *e)
{
    switch (e->type) {
    case OD_I16:
    case OD_U16:
        return 2;
    case OD_I32:
    case OD_U32:
        return 4;
    default:
        return 1;
    }
}

int od_is_signed(const od_entry *e)
{
    return e->type == OD_I8 || e->type == OD_I16 || e->type == OD_I32;
}

static int64_t extend(const od_entry *e, uint32_t raw)
{
    switch (e->type) {
    case OD_I8:
        return (int8_t)(uint8_t)raw;
    case OD_I16:
        return (int16_t)(uint16_t)raw;
    case OD_I32:
        return (int32_t)raw;
    case OD_U8:
    case OD_BOOL:
        return raw & 0xFFu;
    case OD_U16:
        return raw & 0xFFFFu;
    default:
        return raw;
    }
}

static int64_t default_of(const drive *d, const od_entry *e)
{
    return (e->flags & OD_F_NODEID) ? e->def + d->node_id : e->def;
}

int64_t od_get(const drive *d, const od_entry *e)
{
    if (e->offset == OD_NOSTORE) {
        return default_of(d, e);
    }
    const uint8_t *p = (const uint8_t *)d + e->offset;
    uint32_t raw = 0;
    switch (od_size(e)) {
    case 1: {
        uint8_t v;
        memcpy(&v, p, 1);
        raw = v;
        break;
    }
    case 2: {
        uint16_t v;
        memcpy(&v, p, 2);
        raw = v;
        break;
    }
    default:
        memcpy(&raw, p, 4);
        break;
    }
    return extend(e, raw);
}

void od_put(drive *d, const od_entry *e, int64_t v)
{
    if (e->offset == OD_NOSTORE) {
        return;
    }
    uint8_t *p = (uint8_t *)d + e->offset;
    uint32_t raw = (uint32_t)(v & 0xFFFFFFFF);
    switch (od_size(e)) {
    case 1: {
        uint8_t b = (uint8_t)raw;
        memcpy(p, &b, 1);
        break;
    }
    case 2: {
        uint16_t h = (uint16_t)raw;
        memcpy(p, &h, 2);
        break;
    }
    default:
        memcpy(p, &raw, 4);
        break;
    }
}

void od_reset(drive *d, uint16_t lo, uint16_t hi)
{
    for (uint16_t i = 0; i < TABLE_LEN; i++) {
        const od_entry *e = &table[i];
        if (e->index >= lo && e->index <= hi && e->access != OD_WO) {
            od_put(d, e, default_of(d, e));
        }
    }
}

static uint32_t missing(uint16_t index)
{
    return od_index_exists(index) ? 0x06090011u : 0x06020000u;
}

uint32_t od_read(drive *d, uint16_t index, uint8_t sub, uint8_t out[4], uint8_t *len)
{
    const od_entry *e = od_find(index, sub);
    if (e == NULL) {
        return missing(index);
    }
    if (e->access == OD_WO) {
        return 0x06010001u;
    }
    uint32_t raw = (uint32_t)(od_get(d, e) & 0xFFFFFFFF);
    *len = od_size(e);
    for (uint8_t i = 0; i < 4; i++) {
        out[i] = (uint8_t)(i < *len ? raw >> (8u * i) : 0u);
    }
    return 0;
}

uint32_t od_write(drive *d, uint16_t index, uint8_t sub, const uint8_t *in, uint8_t len)
{
    const od_entry *e = od_find(index, sub);
    if (e == NULL) {
        return missing(index);
    }
    if (e->access == OD_RO || e->access == OD_CONST) {
        return 0x06010002u;
    }
    uint8_t size = od_size(e);
    if (len > size) {
        return 0x06070012u;
    }
    if (len < size) {
        return 0x06070013u;
    }
    uint32_t raw = 0;
    for (uint8_t i = 0; i < size; i++) {
        raw |= (uint32_t)in[i] << (8u * i);
    }
    int64_t v = extend(e, raw);
    if (v > e->high) {
        return 0x06090031u;
    }
    if (v < e->low) {
        return 0x06090032u;
    }
    uint32_t abort = drive_check_write(d, e, v);
    if (abort != 0) {
        return abort;
    }
    od_put(d, e, v);
    drive_after_write(d, e);
    return 0;
}

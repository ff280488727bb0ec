/*
 * Object dictionary: one const table (od.c) that the SDO server, the PDO
 * mapper and the EDS generator all read, so the EDS cannot drift from the code.
 */
#ifndef STEWART_OD_H
#define STEWART_OD_H

#include <stddef.h>
#include <stdint.h>

struct drive;

enum od_type {
    OD_BOOL = 0x0001,
    OD_I8 = 0x0002,
    OD_I16 = 0x0003,
    OD_I32 = 0x0004,
    OD_U8 = 0x0005,
    OD_U16 = 0x0006,
    OD_U32 = 0x0007
};

enum od_access { OD_RO = 0, OD_WO = 1, OD_RW = 2, OD_CONST = 3 };

/* flags */
#define OD_F_RPDO 0x01u   /* may be mapped into an RPDO */
#define OD_F_TPDO 0x02u   /* may be mapped into a TPDO */
#define OD_F_NODEID 0x04u /* default is relative to the node id ($NODEID+x) */
#define OD_F_RECORD 0x08u /* sub 0 of a record/array: "highest sub-index" */

/* Side effects and cross-field checks a plain range cannot express. */
enum od_hook {
    HOOK_NONE = 0,
    HOOK_CONTROLWORD,
    HOOK_TARGET,
    HOOK_MODE,
    HOOK_QS_OPTION,
    HOOK_ABORT_OPTION,
    HOOK_HB_PRODUCER,
    HOOK_HB_CONSUMER,
    HOOK_PDO_COB,
    HOOK_PDO_TRANS,
    HOOK_PDO_COUNT,
    HOOK_PDO_ENTRY,
    HOOK_PDO_PARAM,
    HOOK_LIMIT_MIN,
    HOOK_LIMIT_MAX,
    HOOK_PULSE_MIN,
    HOOK_PULSE_MAX,
    HOOK_CLEAR_COUNTERS
};

#define OD_NOSTORE 0xFFFFu

typedef struct od_entry {
    uint16_t index;
    uint8_t sub;
    uint8_t access;   /* enum od_access */
    uint16_t type;    /* enum od_type */
    uint8_t flags;
    uint8_t hook;     /* enum od_hook */
    uint16_t offset;  /* into struct drive, or OD_NOSTORE: value is the default */
    int64_t low;
    int64_t high;
    int64_t def;
    const char *name; /* NULL when built with OD_NAMES=0 (flash-tight boards) */
} od_entry;

const od_entry *od_find(uint16_t index, uint8_t sub);
int od_index_exists(uint16_t index);
uint8_t od_size(const od_entry *e);
int od_is_signed(const od_entry *e);

/* Value as a sign- or zero-extended integer. */
int64_t od_get(const struct drive *d, const od_entry *e);
/* Store without checks (caller validated). */
void od_put(struct drive *d, const od_entry *e, int64_t v);
/* Restore defaults for all entries with lo <= index <= hi. */
void od_reset(struct drive *d, uint16_t lo, uint16_t hi);

/* SDO-style access. Return 0 or a CiA 301 abort code. */
uint32_t od_read(struct drive *d, uint16_t index, uint8_t sub, uint8_t out[4], uint8_t *len);
uint32_t od_write(struct drive *d, uint16_t index, uint8_t sub, const uint8_t *in, uint8_t len);

/* Table introspection for the EDS generator and tests. */
uint16_t od_table_count(void);
const od_entry *od_table_at(uint16_t i);

#endif

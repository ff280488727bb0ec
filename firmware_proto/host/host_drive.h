/*
 * Host build of the drive: the core plus a HAL that buffers what a board would
 * put on wires, so Python (ctypes) polls it instead of being called back.
 */
#ifndef STEWART_HOST_DRIVE_H
#define STEWART_HOST_DRIVE_H

#include <stdint.h>

#include "drive.h"

#define HOST_TX_QUEUE 64u

typedef struct host_frame {
    uint16_t id;
    uint8_t dlc;
    uint8_t data[8];
} host_frame;

typedef struct host_board {
    host_frame tx[HOST_TX_QUEUE];
    uint16_t tx_head;
    uint16_t tx_len;
    int32_t position;
    uint32_t pulse_ns;
    uint32_t pwm_writes;
    uint8_t fault;
} host_board;

typedef struct host_drive {
    drive core;
    host_board board;
} host_drive;

uint32_t host_drive_size(void);
void host_drive_init(host_drive *h, uint8_t node_id, uint32_t serial);
void host_drive_rx(host_drive *h, uint32_t id, uint8_t flags, const uint8_t *data, uint8_t dlc);
void host_drive_process(host_drive *h, uint32_t elapsed_us);
void host_drive_set_position(host_drive *h, int32_t counts);
/* Pop the oldest queued frame: returns 1 and fills id/data/dlc, or 0 if empty. */
int host_drive_pop_tx(host_drive *h, uint16_t *id, uint8_t *data, uint8_t *dlc);
uint32_t host_drive_pulse_ns(const host_drive *h);
int host_drive_fault_output(const host_drive *h);
uint8_t host_drive_nmt_state(const host_drive *h);
uint8_t host_drive_402_state(const host_drive *h);
/* Local (not SDO) access, same checks and abort codes as the SDO server. */
uint32_t host_drive_read(host_drive *h, uint16_t index, uint8_t sub, uint32_t *value);
uint32_t host_drive_write(host_drive *h, uint16_t index, uint8_t sub, uint32_t value, uint8_t len);
/* Dictionary table: returns 0 past the end. */
int host_od_entry(uint16_t i, uint16_t *index, uint8_t *sub, uint8_t *access, uint16_t *type,
                  uint8_t *flags, int64_t *low, int64_t *high, int64_t *def, const char **name);

#endif

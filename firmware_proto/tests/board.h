/* Test board: records what the drive put on its "wires". */
#ifndef TEST_BOARD_H
#define TEST_BOARD_H

#include <stdbool.h>
#include <stdint.h>

#include "drive.h"

#define BOARD_TX_MAX 128

typedef struct tx_frame {
    uint16_t id;
    uint8_t dlc;
    uint8_t data[8];
} tx_frame;

typedef struct board {
    tx_frame tx[BOARD_TX_MAX];
    int n_tx;
    int n_read; /* frames already consumed by board_pop */
    bool refuse_tx;
    int32_t position;
    uint32_t pulse_ns;
    int pwm_writes;
    bool fault;
} board;

void board_clear(board *b);
const tx_frame *board_pop(board *b);
int board_pending(const board *b);
/* Send a frame to the drive from the test's bus. */
void bus_rx(drive *d, uint32_t id, uint8_t dlc, const uint8_t *data);
/* Convenience: start a node with a fresh board and drop its boot-up frame. */
void start(drive *d, board *b, uint8_t node);
/* Expedited SDO write/read through frames; return the abort code or 0. */
uint32_t sdo_write(drive *d, board *b, uint16_t index, uint8_t sub, uint32_t value, uint8_t len);
uint32_t sdo_read(drive *d, board *b, uint16_t index, uint8_t sub, uint32_t *value);
void nmt(drive *d, uint8_t cmd, uint8_t node);
void bus_sync(drive *d);
void rpdo(drive *d, uint16_t cw, int32_t target);
/* Bring a started node to OPERATIONAL + OPERATION ENABLED at the board position. */
void enable_csp(drive *d, board *b);

#endif

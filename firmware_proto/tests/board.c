#include <string.h>

#include "board.h"
#include "hal.h"

bool hal_can_send(void *hal, uint16_t cob_id, const uint8_t *data, uint8_t dlc)
{
    board *b = hal;
    if (b->refuse_tx || b->n_tx >= BOARD_TX_MAX || dlc > 8) {
        return false;
    }
    tx_frame *f = &b->tx[b->n_tx++];
    f->id = cob_id;
    f->dlc = dlc;
    memset(f->data, 0, 8);
    memcpy(f->data, data, dlc);
    return true;
}

void hal_pwm_set_pulse_ns(void *hal, uint32_t pulse_ns)
{
    board *b = hal;
    b->pulse_ns = pulse_ns;
    b->pwm_writes++;
}

int32_t hal_position_read(void *hal) { return ((board *)hal)->position; }

void hal_fault_output(void *hal, bool active) { ((board *)hal)->fault = active; }

void board_clear(board *b)
{
    b->n_tx = 0;
    b->n_read = 0;
}

const tx_frame *board_pop(board *b) { return b->n_read < b->n_tx ? &b->tx[b->n_read++] : NULL; }

int board_pending(const board *b) { return b->n_tx - b->n_read; }

void bus_rx(drive *d, uint32_t id, uint8_t dlc, const uint8_t *data) { drive_rx(d, id, 0, data, dlc); }

void start(drive *d, board *b, uint8_t node)
{
    memset(b, 0, sizeof *b);
    drive_init(d, b, node, 0xC0FFEEu);
    board_clear(b);
}

static const tx_frame *sdo_exchange(drive *d, board *b, const uint8_t req[8])
{
    board_clear(b);
    bus_rx(d, 0x600u + d->node_id, 8, req);
    const tx_frame *f = board_pop(b);
    return f;
}

static uint32_t le32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

uint32_t sdo_write(drive *d, board *b, uint16_t index, uint8_t sub, uint32_t value, uint8_t len)
{
    uint8_t req[8] = {(uint8_t)(0x23u | ((4u - len) << 2)), (uint8_t)index, (uint8_t)(index >> 8), sub,
                      (uint8_t)value, (uint8_t)(value >> 8), (uint8_t)(value >> 16), (uint8_t)(value >> 24)};
    const tx_frame *f = sdo_exchange(d, b, req);
    if (f == NULL || f->id != 0x580u + d->node_id) {
        return 0xFFFFFFFFu;
    }
    if (f->data[0] == 0x80) {
        return le32(&f->data[4]);
    }
    return f->data[0] == 0x60 ? 0u : 0xFFFFFFFEu;
}

uint32_t sdo_read(drive *d, board *b, uint16_t index, uint8_t sub, uint32_t *value)
{
    uint8_t req[8] = {0x40, (uint8_t)index, (uint8_t)(index >> 8), sub, 0, 0, 0, 0};
    const tx_frame *f = sdo_exchange(d, b, req);
    if (f == NULL || f->id != 0x580u + d->node_id) {
        return 0xFFFFFFFFu;
    }
    if (f->data[0] == 0x80) {
        return le32(&f->data[4]);
    }
    *value = le32(&f->data[4]);
    return 0;
}

void nmt(drive *d, uint8_t cmd, uint8_t node)
{
    uint8_t f[2] = {cmd, node};
    bus_rx(d, 0, 2, f);
}

void bus_sync(drive *d) { bus_rx(d, 0x80, 0, NULL); }

void rpdo(drive *d, uint16_t cw, int32_t target)
{
    uint32_t t = (uint32_t)target;
    uint8_t f[6] = {(uint8_t)cw, (uint8_t)(cw >> 8), (uint8_t)t, (uint8_t)(t >> 8), (uint8_t)(t >> 16), (uint8_t)(t >> 24)};
    bus_rx(d, 0x200u + d->node_id, 6, f);
}

void enable_csp(drive *d, board *b)
{
    nmt(d, 0x01, d->node_id);
    static const uint16_t seq[] = {0x06, 0x07, 0x0F};
    for (unsigned i = 0; i < 3; i++) {
        rpdo(d, seq[i], b->position);
        bus_sync(d);
    }
    board_clear(b);
}

#include <string.h>

#include "hal.h"
#include "host_drive.h"

bool hal_can_send(void *hal, uint16_t cob_id, const uint8_t *data, uint8_t dlc)
{
    host_board *b = hal;
    if (b->tx_len >= HOST_TX_QUEUE || dlc > 8u) {
        return false;
    }
    host_frame *f = &b->tx[(b->tx_head + b->tx_len) % HOST_TX_QUEUE];
    f->id = cob_id;
    f->dlc = dlc;
    memset(f->data, 0, sizeof f->data);
    if (dlc > 0u) {
        memcpy(f->data, data, dlc);
    }
    b->tx_len++;
    return true;
}

void hal_pwm_set_pulse_ns(void *hal, uint32_t pulse_ns)
{
    host_board *b = hal;
    b->pulse_ns = pulse_ns;
    b->pwm_writes++;
}

int32_t hal_position_read(void *hal) { return ((host_board *)hal)->position; }

void hal_fault_output(void *hal, bool active) { ((host_board *)hal)->fault = active ? 1u : 0u; }

uint32_t host_drive_size(void) { return (uint32_t)sizeof(host_drive); }

void host_drive_init(host_drive *h, uint8_t node_id, uint32_t serial)
{
    memset(&h->board, 0, sizeof h->board);
    drive_init(&h->core, &h->board, node_id, serial);
}

void host_drive_rx(host_drive *h, uint32_t id, uint8_t flags, const uint8_t *data, uint8_t dlc)
{
    drive_rx(&h->core, id, flags, data, dlc);
}

void host_drive_process(host_drive *h, uint32_t elapsed_us) { drive_process(&h->core, elapsed_us); }

void host_drive_set_position(host_drive *h, int32_t counts) { h->board.position = counts; }

int host_drive_pop_tx(host_drive *h, uint16_t *id, uint8_t *data, uint8_t *dlc)
{
    host_board *b = &h->board;
    if (b->tx_len == 0u) {
        return 0;
    }
    const host_frame *f = &b->tx[b->tx_head];
    *id = f->id;
    *dlc = f->dlc;
    memcpy(data, f->data, 8);
    b->tx_head = (uint16_t)((b->tx_head + 1u) % HOST_TX_QUEUE);
    b->tx_len--;
    return 1;
}

uint32_t host_drive_pulse_ns(const host_drive *h) { return h->board.pulse_ns; }

int host_drive_fault_output(const host_drive *h) { return h->board.fault; }

uint8_t host_drive_nmt_state(const host_drive *h) { return h->core.nmt; }

uint8_t host_drive_402_state(const host_drive *h) { return h->core.state; }

uint32_t host_drive_read(host_drive *h, uint16_t index, uint8_t sub, uint32_t *value)
{
    uint8_t b[4];
    uint8_t len = 0;
    uint32_t code = od_read(&h->core, index, sub, b, &len);
    if (code == 0) {
        *value = (uint32_t)b[0] | ((uint32_t)b[1] << 8) | ((uint32_t)b[2] << 16) | ((uint32_t)b[3] << 24);
    }
    return code;
}

uint32_t host_drive_write(host_drive *h, uint16_t index, uint8_t sub, uint32_t value, uint8_t len)
{
    uint8_t b[4] = {(uint8_t)value, (uint8_t)(value >> 8), (uint8_t)(value >> 16), (uint8_t)(value >> 24)};
    return od_write(&h->core, index, sub, b, len > 4u ? 4u : len);
}

int host_od_entry(uint16_t i, uint16_t *index, uint8_t *sub, uint8_t *access, uint16_t *type,
                  uint8_t *flags, int64_t *low, int64_t *high, int64_t *def, const char **name)
{
    const od_entry *e = od_table_at(i);
    if (e == NULL) {
        return 0;
    }
    *index = e->index;
    *sub = e->sub;
    *access = e->access;
    *type = e->type;
    *flags = e->flags;
    *low = e->low;
    *high = e->high;
    *def = e->def;
    *name = e->name;
    return 1;
}

#include <string.h>

#include "board.h"
#include "unit.h"

static drive d;
static board b;

static void test_rtr_extended_and_oversize(void)
{
    start(&d, &b, 1);
    uint8_t f[8] = {0x40, 0x00, 0x10, 0, 0, 0, 0, 0};
    drive_rx(&d, 0x601, DRIVE_FRAME_RTR, f, 8);
    drive_rx(&d, 0x601, DRIVE_FRAME_EXT, f, 8);
    drive_rx(&d, 0x12345, 0, f, 8);
    CHECK_EQ(d.cnt.ignored, 3);
    drive_rx(&d, 0x601, 0, f, 9);
    drive_rx(&d, 0x601, 0, NULL, 3);
    CHECK_EQ(d.cnt.bad_dlc, 2);
    CHECK_EQ(b.n_tx, 0);
}

static void test_bad_sync_and_unknown_ids(void)
{
    start(&d, &b, 1);
    nmt(&d, 0x01, 1);
    uint8_t f[8] = {0};
    bus_rx(&d, 0x80, 2, f);
    CHECK_EQ(d.cnt.bad_dlc, 1);
    CHECK_EQ(b.n_tx, 0);
    bus_rx(&d, 0x80, 1, f); /* SYNC with counter is fine */
    CHECK_EQ(b.n_tx, 1);
    uint32_t before = d.cnt.ignored;
    bus_rx(&d, 0x123, 8, f);
    bus_rx(&d, 0x202, 6, f); /* someone else's RPDO */
    bus_rx(&d, 0x581, 8, f); /* an SDO response is not a request */
    CHECK_EQ(d.cnt.ignored, before + 3);
    CHECK_EQ(b.n_tx, 1);
}

static void test_tx_refused_is_counted(void)
{
    start(&d, &b, 1);
    b.refuse_tx = true;
    uint32_t v = 0;
    CHECK_EQ(sdo_read(&d, &b, 0x1000, 0, &v), 0xFFFFFFFFu);
    CHECK_EQ(d.cnt.tx_dropped, 1);
    b.refuse_tx = false;
    CHECK_EQ(sdo_read(&d, &b, 0x2100, 5, &v), 0);
    CHECK_EQ(v, 1);
    CHECK_EQ(sdo_write(&d, &b, 0x2101, 0, 1, 1), 0);
    CHECK_EQ(sdo_read(&d, &b, 0x2100, 5, &v), 0);
    CHECK_EQ(v, 0);
    CHECK_EQ(sdo_write(&d, &b, 0x2101, 0, 2, 1), 0x06090031u);
}

static uint32_t lcg = 12345u;
static uint32_t rnd(void)
{
    lcg = lcg * 1664525u + 1013904223u;
    return lcg >> 8;
}

static void test_garbage_never_wedges(void)
{
    start(&d, &b, 1);
    static const uint16_t ids[] = {0x000, 0x080, 0x081, 0x181, 0x201, 0x581, 0x601, 0x701, 0x77F};
    for (int i = 0; i < 200000; i++) {
        uint8_t f[8];
        for (int k = 0; k < 8; k++) {
            f[k] = (uint8_t)rnd();
        }
        uint32_t id = (rnd() & 3u) ? ids[rnd() % 9u] : (rnd() & 0x7FFu);
        if (id == 0 && f[0] == 0x81) {
            f[0] = 0x01; /* keep resets rare so the walk goes deep */
        }
        drive_rx(&d, id, 0, f, (uint8_t)(rnd() % 10u));
        if ((i & 63) == 0) {
            b.position = (int32_t)(rnd() % 200000u);
            drive_process(&d, rnd() % 30000u);
        }
        board_clear(&b);
        CHECK(d.state <= DS402_FAULT);
    }
    /* still a working drive afterwards */
    nmt(&d, 0x81, 0);
    board_clear(&b);
    uint32_t v = 0;
    CHECK_EQ(sdo_read(&d, &b, 0x1000, 0, &v), 0);
    CHECK_EQ(v, 0x00020192u);
    CHECK(d.cnt.rx_frames < 5u); /* counters were reset with the node */
}

const unit_case bad_cases[] = {
    {"RTR, extended and oversize frames", test_rtr_extended_and_oversize},
    {"bad SYNC and unknown COB-IDs", test_bad_sync_and_unknown_ids},
    {"refused transmit counted", test_tx_refused_is_counted},
    {"200k garbage frames", test_garbage_never_wedges},
    {NULL, NULL},
};

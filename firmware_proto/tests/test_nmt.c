#include <string.h>

#include "board.h"
#include "unit.h"

static drive d;
static board b;

static void test_boot_up_frame(void)
{
    memset(&b, 0, sizeof b);
    drive_init(&d, &b, 5, 1);
    CHECK_EQ(b.n_tx, 1);
    CHECK_EQ(b.tx[0].id, 0x705);
    CHECK_EQ(b.tx[0].dlc, 1);
    CHECK_EQ(b.tx[0].data[0], 0x00);
    CHECK_EQ(d.nmt, NMT_PRE_OPERATIONAL);
}

static void test_nmt_states(void)
{
    start(&d, &b, 3);
    nmt(&d, 0x01, 3);
    CHECK_EQ(d.nmt, NMT_OPERATIONAL);
    nmt(&d, 0x02, 3);
    CHECK_EQ(d.nmt, NMT_STOPPED);
    nmt(&d, 0x80, 3);
    CHECK_EQ(d.nmt, NMT_PRE_OPERATIONAL);
    nmt(&d, 0x01, 0); /* node 0 = all */
    CHECK_EQ(d.nmt, NMT_OPERATIONAL);
    CHECK_EQ(b.n_tx, 0);
}

static void test_nmt_other_node_ignored(void)
{
    start(&d, &b, 3);
    uint32_t before = d.cnt.ignored;
    nmt(&d, 0x01, 4);
    CHECK_EQ(d.nmt, NMT_PRE_OPERATIONAL);
    CHECK_EQ(d.cnt.ignored, before + 1);
    nmt(&d, 0x55, 3); /* unknown command */
    CHECK_EQ(d.nmt, NMT_PRE_OPERATIONAL);
    CHECK_EQ(d.cnt.ignored, before + 2);
    uint8_t three[3] = {0x01, 3, 0};
    bus_rx(&d, 0, 3, three);
    CHECK_EQ(d.nmt, NMT_PRE_OPERATIONAL);
    CHECK_EQ(d.cnt.bad_dlc, 1);
}

static void test_reset_node_restores_everything(void)
{
    start(&d, &b, 3);
    CHECK_EQ(sdo_write(&d, &b, 0x1017, 0, 250, 2), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x6065, 0, 5000, 4), 0);
    board_clear(&b);
    nmt(&d, 0x81, 3);
    CHECK_EQ(b.n_tx, 1);
    CHECK_EQ(b.tx[0].id, 0x703);
    CHECK_EQ(b.tx[0].data[0], 0);
    CHECK_EQ(d.hb_producer_ms, 1000);
    CHECK_EQ(d.fe_window, 10000);
    CHECK_EQ(d.nmt, NMT_PRE_OPERATIONAL);
}

static void test_reset_comm_keeps_application(void)
{
    start(&d, &b, 3);
    CHECK_EQ(sdo_write(&d, &b, 0x1017, 0, 250, 2), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x6065, 0, 5000, 4), 0);
    nmt(&d, 0x01, 3);
    board_clear(&b);
    nmt(&d, 0x82, 0);
    CHECK_EQ(b.n_tx, 1);
    CHECK_EQ(b.tx[0].id, 0x703);
    CHECK_EQ(d.hb_producer_ms, 1000);
    CHECK_EQ(d.fe_window, 5000);
    CHECK_EQ(d.nmt, NMT_PRE_OPERATIONAL);
}

static void test_stopped_is_silent_but_beats(void)
{
    start(&d, &b, 2);
    nmt(&d, 0x02, 2);
    uint32_t v = 0;
    CHECK_EQ(sdo_read(&d, &b, 0x1000, 0, &v), 0xFFFFFFFFu); /* no answer */
    board_clear(&b);
    drive_process(&d, 1000000);
    CHECK_EQ(b.n_tx, 1);
    CHECK_EQ(b.tx[0].id, 0x702);
    CHECK_EQ(b.tx[0].data[0], 0x04);
}

const unit_case nmt_cases[] = {
    {"boot-up frame", test_boot_up_frame},
    {"nmt states", test_nmt_states},
    {"nmt for another node", test_nmt_other_node_ignored},
    {"reset node", test_reset_node_restores_everything},
    {"reset communication", test_reset_comm_keeps_application},
    {"stopped: no SDO, heartbeat 0x04", test_stopped_is_silent_but_beats},
    {NULL, NULL},
};

#include "board.h"
#include "unit.h"

static drive d;
static board b;

static void test_producer_period(void)
{
    start(&d, &b, 6);
    drive_process(&d, 999000);
    CHECK_EQ(b.n_tx, 0);
    drive_process(&d, 1000);
    CHECK_EQ(b.n_tx, 1);
    CHECK_EQ(b.tx[0].id, 0x706);
    CHECK_EQ(b.tx[0].data[0], 0x7F);
    CHECK_EQ(sdo_write(&d, &b, 0x1017, 0, 100, 2), 0);
    nmt(&d, 0x01, 6);
    board_clear(&b);
    for (int i = 0; i < 10; i++) {
        drive_process(&d, 50000);
    }
    CHECK_EQ(b.n_tx, 5);
    CHECK_EQ(b.tx[4].data[0], 0x05);
    CHECK_EQ(sdo_write(&d, &b, 0x1017, 0, 0, 2), 0);
    board_clear(&b);
    drive_process(&d, 5000000);
    CHECK_EQ(b.n_tx, 0);
}

static void test_long_gap_one_beat(void)
{
    start(&d, &b, 6);
    drive_process(&d, 10000000);
    CHECK_EQ(b.n_tx, 1);
}

static void beat(uint8_t node) { uint8_t s = 0x05; bus_rx(&d, 0x700u + node, 1, &s); }

static void test_consumer_faults_when_master_silent(void)
{
    start(&d, &b, 1);
    CHECK_EQ(sdo_write(&d, &b, 0x1017, 0, 0, 2), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1016, 1, (0x7Fu << 16) | 200u, 4), 0);
    enable_csp(&d, &b);
    CHECK_EQ(d.state, DS402_OPERATION_ENABLED);
    drive_process(&d, 500000); /* not armed before the first heartbeat */
    CHECK_EQ(d.state, DS402_OPERATION_ENABLED);
    beat(0x7F);
    drive_process(&d, 150000);
    beat(0x7F);
    drive_process(&d, 150000);
    CHECK_EQ(d.state, DS402_OPERATION_ENABLED);
    CHECK_EQ(b.n_tx, 0);
    drive_process(&d, 60000);
    CHECK_EQ(d.state, DS402_FAULT_REACTION_ACTIVE);
    CHECK_EQ(b.n_tx, 1);
    const uint8_t want[8] = {0x30, 0x81, 0x11, 0x7F, 0, 0, 0, 0};
    CHECK_EQ(b.tx[0].id, 0x81);
    CHECK_EQ(b.tx[0].dlc, 8);
    for (int i = 0; i < 8; i++) {
        CHECK_EQ(b.tx[0].data[i], want[i]);
    }
    drive_process(&d, 1000);
    CHECK_EQ(d.state, DS402_FAULT);
    CHECK_EQ(d.error_code, 0x8130);
    CHECK(b.fault);
}

static void test_consumer_other_nodes_dont_feed(void)
{
    start(&d, &b, 1);
    CHECK_EQ(sdo_write(&d, &b, 0x1016, 1, (0x7Fu << 16) | 100u, 4), 0);
    beat(0x7F);
    for (int i = 0; i < 5; i++) {
        beat(0x02); /* another slave's heartbeat is not the master's */
        drive_process(&d, 30000);
    }
    CHECK_EQ(d.state, DS402_FAULT);
    CHECK_EQ(d.error_code, 0x8130);
}

static void test_consumer_rejects_own_id(void)
{
    start(&d, &b, 4);
    CHECK_EQ(sdo_write(&d, &b, 0x1016, 1, (4u << 16) | 100u, 4), 0x06040043u);
    CHECK_EQ(sdo_write(&d, &b, 0x1016, 1, (0x80u << 16) | 100u, 4), 0x06090031u);
}

const unit_case hb_cases[] = {
    {"heartbeat producer", test_producer_period},
    {"heartbeat after a long gap", test_long_gap_one_beat},
    {"heartbeat consumer timeout faults", test_consumer_faults_when_master_silent},
    {"heartbeat consumer only counts its node", test_consumer_other_nodes_dont_feed},
    {"heartbeat consumer own id", test_consumer_rejects_own_id},
    {NULL, NULL},
};

#include "board.h"
#include "unit.h"

static drive d;
static board b;

static void test_tpdo_on_sync_bytes(void)
{
    start(&d, &b, 3);
    b.position = 0x01020304;
    nmt(&d, 0x01, 3);
    bus_sync(&d);
    CHECK_EQ(b.n_tx, 1);
    CHECK_EQ(b.tx[0].id, 0x183);
    CHECK_EQ(b.tx[0].dlc, 6);
    const uint8_t want[6] = {0x70, 0x02, 0x04, 0x03, 0x02, 0x01};
    for (int i = 0; i < 6; i++) {
        CHECK_EQ(b.tx[0].data[i], want[i]);
    }
}

static void test_no_pdo_outside_operational(void)
{
    start(&d, &b, 3);
    bus_sync(&d);
    rpdo(&d, 0x06, 0);
    bus_sync(&d);
    CHECK_EQ(b.n_tx, 0);
    CHECK_EQ(d.state, DS402_SWITCH_ON_DISABLED);
}

static void test_rpdo_latched_at_sync(void)
{
    start(&d, &b, 3);
    nmt(&d, 0x01, 3);
    rpdo(&d, 0x06, 1234);
    CHECK_EQ(d.controlword, 0);
    CHECK_EQ(d.state, DS402_SWITCH_ON_DISABLED);
    bus_sync(&d);
    CHECK_EQ(d.controlword, 0x06);
    CHECK_EQ(d.target, 1234);
    CHECK_EQ(d.state, DS402_READY_TO_SWITCH_ON);
    /* the TPDO sent at this SYNC already shows the new state */
    CHECK_EQ(b.tx[b.n_tx - 1].data[0] & 0x6F, 0x21);
}

static void test_tpdo_every_nth_sync(void)
{
    start(&d, &b, 3);
    CHECK_EQ(sdo_write(&d, &b, 0x1800, 2, 3, 1), 0);
    nmt(&d, 0x01, 3);
    board_clear(&b);
    for (int i = 0; i < 9; i++) {
        bus_sync(&d);
    }
    CHECK_EQ(b.n_tx, 3);
}

static void test_remap_tpdo(void)
{
    start(&d, &b, 3);
    CHECK_EQ(sdo_write(&d, &b, 0x1A00, 1, 0x60610008, 4), 0x08000022u); /* still valid */
    CHECK_EQ(sdo_write(&d, &b, 0x1800, 1, 0x80000183u, 4), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1A00, 1, 0x60610008, 4), 0x08000022u); /* count != 0 */
    CHECK_EQ(sdo_write(&d, &b, 0x1A00, 0, 0, 1), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1A00, 1, 0x10000020, 4), 0x06040041u); /* not mappable */
    CHECK_EQ(sdo_write(&d, &b, 0x1A00, 1, 0x60410020, 4), 0x06040041u); /* wrong length */
    CHECK_EQ(sdo_write(&d, &b, 0x1A00, 1, 0x60400010, 4), 0x06040041u); /* RPDO-only */
    CHECK_EQ(sdo_write(&d, &b, 0x1A00, 1, 0x60410010, 4), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1A00, 2, 0x60610008, 4), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1A00, 3, 0x60620020, 4), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1A00, 4, 0x60640020, 4), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1A00, 0, 4, 1), 0x06040042u); /* 88 bits */
    CHECK_EQ(sdo_write(&d, &b, 0x1A00, 0, 3, 1), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1800, 1, 0x184u, 4), 0);
    nmt(&d, 0x01, 3);
    CHECK_EQ(sdo_write(&d, &b, 0x1A00, 0, 0, 1), 0x08000022u); /* OPERATIONAL */
    b.position = 77;
    board_clear(&b);
    bus_sync(&d);
    CHECK_EQ(b.n_tx, 1);
    CHECK_EQ(b.tx[0].id, 0x184);
    CHECK_EQ(b.tx[0].dlc, 7);
    const uint8_t want[7] = {0x70, 0x02, 0x08, 0, 0, 0, 0};
    for (int i = 0; i < 7; i++) {
        CHECK_EQ(b.tx[0].data[i], want[i]);
    }
}

static void test_cob_change_needs_invalid(void)
{
    start(&d, &b, 3);
    CHECK_EQ(sdo_write(&d, &b, 0x1400, 1, 0x203, 4), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1400, 1, 0x301, 4), 0x06090030u);
    CHECK_EQ(sdo_write(&d, &b, 0x1400, 1, 0xA0000203u, 4), 0x06090030u); /* 29-bit */
    CHECK_EQ(sdo_write(&d, &b, 0x1400, 2, 245, 1), 0x06090030u);
    CHECK_EQ(sdo_write(&d, &b, 0x1400, 1, 0x80000203u, 4), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1400, 1, 0x301, 4), 0);
    nmt(&d, 0x01, 3);
    uint8_t f[6] = {0x06, 0, 0, 0, 0, 0};
    bus_rx(&d, 0x301, 6, f);
    bus_sync(&d);
    CHECK_EQ(d.state, DS402_READY_TO_SWITCH_ON);
}

static void test_rpdo_length_errors(void)
{
    start(&d, &b, 3);
    nmt(&d, 0x01, 3);
    uint8_t f[8] = {0x06, 0, 0, 0, 0, 0, 0, 0};
    bus_rx(&d, 0x203, 4, f);
    CHECK_EQ(d.cnt.bad_dlc, 1);
    CHECK_EQ(b.n_tx, 1);
    CHECK_EQ(b.tx[0].id, 0x83);
    CHECK_EQ(b.tx[0].data[0], 0x10);
    CHECK_EQ(b.tx[0].data[1], 0x82);
    bus_sync(&d);
    CHECK_EQ(d.state, DS402_SWITCH_ON_DISABLED); /* short PDO not applied */
    bus_rx(&d, 0x203, 8, f);
    bus_sync(&d);
    CHECK_EQ(d.cnt.bad_dlc, 2);
    CHECK_EQ(d.state, DS402_READY_TO_SWITCH_ON); /* long PDO: leading bytes used */
}

static void test_event_driven_pdos(void)
{
    start(&d, &b, 3);
    CHECK_EQ(sdo_write(&d, &b, 0x1400, 2, 255, 1), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1800, 2, 255, 1), 0);
    nmt(&d, 0x01, 3);
    board_clear(&b);
    drive_process(&d, 1000);
    CHECK_EQ(b.n_tx, 1); /* first sample always goes out */
    drive_process(&d, 1000);
    CHECK_EQ(b.n_tx, 1);
    rpdo(&d, 0x06, 0); /* applied at once, no SYNC */
    CHECK_EQ(d.state, DS402_READY_TO_SWITCH_ON);
    drive_process(&d, 1000);
    CHECK_EQ(b.n_tx, 2);
    b.position = 5;
    drive_process(&d, 1000);
    CHECK_EQ(b.n_tx, 3);
}

const unit_case pdo_cases[] = {
    {"TPDO1 on SYNC, exact bytes", test_tpdo_on_sync_bytes},
    {"no PDOs outside OPERATIONAL", test_no_pdo_outside_operational},
    {"RPDO1 latched at SYNC", test_rpdo_latched_at_sync},
    {"TPDO every 3rd SYNC", test_tpdo_every_nth_sync},
    {"TPDO remapping", test_remap_tpdo},
    {"PDO COB-ID change", test_cob_change_needs_invalid},
    {"RPDO length errors", test_rpdo_length_errors},
    {"event-driven PDOs", test_event_driven_pdos},
    {NULL, NULL},
};

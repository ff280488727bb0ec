#include "board.h"
#include "unit.h"

static drive d;
static board b;

static void cw(uint16_t v)
{
    rpdo(&d, v, b.position);
    bus_sync(&d);
}

static uint16_t sw(void) { return d.statusword; }

static void test_walk_to_operation_enabled(void)
{
    start(&d, &b, 1);
    CHECK_EQ(sw() & 0x4F, 0x40);
    CHECK(sw() & 0x0200); /* remote */
    CHECK(sw() & 0x0010); /* voltage enabled */
    nmt(&d, 0x01, 1);
    cw(0x06);
    CHECK_EQ(sw() & 0x6F, 0x21);
    cw(0x07);
    CHECK_EQ(sw() & 0x6F, 0x23);
    CHECK_EQ(b.pulse_ns, 0); /* no pulses until enabled */
    cw(0x0F);
    CHECK_EQ(sw() & 0x6F, 0x27);
    CHECK(sw() & 0x1000); /* CSP: following the command */
    CHECK_EQ(b.pulse_ns, 1000000);
    cw(0x07); /* 5: disable operation */
    CHECK_EQ(sw() & 0x6F, 0x23);
    CHECK_EQ(b.pulse_ns, 0);
    cw(0x0F);
    cw(0x06); /* 8 */
    CHECK_EQ(sw() & 0x6F, 0x21);
    cw(0x0F); /* 3+4 in one command */
    CHECK_EQ(sw() & 0x6F, 0x27);
    cw(0x00); /* 9 */
    CHECK_EQ(sw() & 0x4F, 0x40);
}

static void test_disable_voltage_everywhere(void)
{
    static const uint16_t path[] = {0x06, 0x07};
    for (int depth = 1; depth <= 2; depth++) {
        start(&d, &b, 1);
        nmt(&d, 0x01, 1);
        for (int i = 0; i < depth; i++) {
            cw(path[i]);
        }
        cw(0x00); /* 7 / 10 */
        CHECK_EQ(sw() & 0x4F, 0x40);
    }
    start(&d, &b, 1);
    nmt(&d, 0x01, 1);
    cw(0x06);
    cw(0x02); /* quick stop from ready: 7 */
    CHECK_EQ(sw() & 0x4F, 0x40);
}

static void test_illegal_commands_do_nothing(void)
{
    start(&d, &b, 1);
    nmt(&d, 0x01, 1);
    cw(0x0F); /* enable from switch on disabled */
    CHECK_EQ(sw() & 0x4F, 0x40);
    cw(0x07);
    CHECK_EQ(sw() & 0x4F, 0x40);
}

static void test_quick_stop_option_6_holds(void)
{
    start(&d, &b, 1);
    b.position = 5000;
    enable_csp(&d, &b);
    cw(0x02);
    CHECK_EQ(sw() & 0x6F, 0x07);
    CHECK(b.pulse_ns != 0); /* holding position under power */
    drive_process(&d, 2000000);
    CHECK_EQ(sw() & 0x6F, 0x07);
    cw(0x0F); /* 16 */
    CHECK_EQ(sw() & 0x6F, 0x27);
    cw(0x02);
    cw(0x00); /* 12 */
    CHECK_EQ(sw() & 0x4F, 0x40);
}

static void test_quick_stop_option_2_disables(void)
{
    start(&d, &b, 1);
    CHECK_EQ(sdo_write(&d, &b, 0x605A, 0, 2, 2), 0);
    b.position = 5000;
    enable_csp(&d, &b);
    cw(0x02);
    CHECK_EQ(sw() & 0x6F, 0x07);
    cw(0x0F); /* not allowed for option 2 */
    CHECK_EQ(sw() & 0x6F, 0x07);
    drive_process(&d, 1000); /* already stopped: settles at once */
    CHECK_EQ(sw() & 0x4F, 0x40);
    CHECK_EQ(b.pulse_ns, 0);
}

static void test_quick_stop_option_0(void)
{
    start(&d, &b, 1);
    CHECK_EQ(sdo_write(&d, &b, 0x605A, 0, 0, 2), 0);
    enable_csp(&d, &b);
    cw(0x02);
    CHECK_EQ(sw() & 0x4F, 0x40);
}

static void test_fault_reset_rising_edge(void)
{
    start(&d, &b, 1);
    enable_csp(&d, &b);
    rpdo(&d, 0x0F, 50000); /* jump: faults */
    bus_sync(&d);
    CHECK_EQ(sw() & 0x4F, 0x0F); /* fault reaction active */
    drive_process(&d, 1000);
    CHECK_EQ(sw() & 0x4F, 0x08);
    CHECK(b.fault);
    CHECK_EQ(b.pulse_ns, 0);
    cw(0x0F); /* no edge */
    CHECK_EQ(sw() & 0x4F, 0x08);
    board_clear(&b);
    cw(0x80);
    CHECK_EQ(sw() & 0x4F, 0x40);
    CHECK(!b.fault);
    CHECK_EQ(d.error_code, 0);
    CHECK_EQ(d.error_register, 0);
    /* EMCY "error reset" precedes the TPDO */
    CHECK_EQ(b.tx[0].id, 0x81);
    CHECK_EQ(b.tx[0].data[0], 0);
    CHECK_EQ(b.tx[0].data[1], 0);
    CHECK_EQ(b.tx[0].data[2], 0);
}

static void test_fault_reset_needs_edge(void)
{
    start(&d, &b, 1);
    enable_csp(&d, &b);
    ds402_fault(&d, 0x8611, 0);
    drive_process(&d, 1000);
    cw(0x80);
    CHECK_EQ(sw() & 0x4F, 0x40);
    ds402_fault(&d, 0x8611, 0); /* a second fault while bit 7 is still high */
    drive_process(&d, 1000);
    cw(0x80);
    CHECK_EQ(sw() & 0x4F, 0x08); /* level, not edge: stays in fault */
    cw(0x00);
    CHECK_EQ(sw() & 0x4F, 0x08);
    cw(0x80);
    CHECK_EQ(sw() & 0x4F, 0x40);
}

static void test_modes(void)
{
    start(&d, &b, 1);
    uint32_t v = 0;
    CHECK_EQ(sdo_read(&d, &b, 0x6061, 0, &v), 0);
    CHECK_EQ(v, 8);
    CHECK_EQ(sdo_write(&d, &b, 0x6060, 0, 0, 1), 0);
    CHECK_EQ(sdo_read(&d, &b, 0x6061, 0, &v), 0);
    CHECK_EQ(v, 0);
    enable_csp(&d, &b);
    CHECK(!(sw() & 0x1000)); /* no mode: not following */
    rpdo(&d, 0x0F, 50000);
    bus_sync(&d);
    CHECK_EQ(sw() & 0x6F, 0x27); /* ignored in mode 0, no fault */
    CHECK_EQ(d.pos_demand, 0);
    CHECK_EQ(sdo_write(&d, &b, 0x6060, 0, 0xFF, 1), 0x06090030u); /* -1 */
}

const unit_case ds402_cases[] = {
    {"402 walk to operation enabled", test_walk_to_operation_enabled},
    {"402 disable voltage", test_disable_voltage_everywhere},
    {"402 illegal commands", test_illegal_commands_do_nothing},
    {"402 quick stop option 6", test_quick_stop_option_6_holds},
    {"402 quick stop option 2", test_quick_stop_option_2_disables},
    {"402 quick stop option 0", test_quick_stop_option_0},
    {"402 fault reset rising edge", test_fault_reset_rising_edge},
    {"402 fault reset needs a low first", test_fault_reset_needs_edge},
    {"402 modes 0x6060/0x6061", test_modes},
    {NULL, NULL},
};

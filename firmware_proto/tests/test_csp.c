#include "board.h"
#include "unit.h"

static drive d;
static board b;

static void step_to(int32_t target)
{
    rpdo(&d, 0x0F, target);
    bus_sync(&d);
}

static void test_enable_with_target_equal_actual(void)
{
    start(&d, &b, 1);
    b.position = 80000;
    enable_csp(&d, &b);
    CHECK_EQ(d.state, DS402_OPERATION_ENABLED);
    CHECK_EQ(d.pos_demand, 80000);
    CHECK_EQ(b.pulse_ns, 1000000u + (uint32_t)(80000ull * 1000000ull / 190000ull));
}

static void test_enable_with_stale_target_faults(void)
{
    start(&d, &b, 2);
    b.position = 20000;
    nmt(&d, 0x01, 2);
    rpdo(&d, 0x06, 0);
    bus_sync(&d);
    rpdo(&d, 0x07, 0);
    bus_sync(&d);
    board_clear(&b);
    rpdo(&d, 0x0F, 0); /* target 0 while the leg is at 20 mm */
    bus_sync(&d);
    CHECK_EQ(d.state, DS402_FAULT_REACTION_ACTIVE);
    CHECK_EQ(d.error_code, 0x8611);
    CHECK(b.n_tx >= 1);
    const uint8_t want[8] = {0x11, 0x86, 0x21, FE_REASON_ENABLE, 0, 0, 0, 0};
    CHECK_EQ(b.tx[0].id, 0x82);
    for (int i = 0; i < 8; i++) {
        CHECK_EQ(b.tx[0].data[i], want[i]);
    }
    CHECK(d.statusword & 0x2000);
    CHECK_EQ(d.pos_demand, 20000); /* no lunge */
}

static void test_enable_with_a_target_inside_the_window_faults(void)
{
    /* 9 mm off: inside the 10 mm following-error window, still not target = actual */
    start(&d, &b, 3);
    b.position = 20000;
    nmt(&d, 0x01, 3);
    rpdo(&d, 0x06, 29000);
    bus_sync(&d);
    rpdo(&d, 0x07, 29000);
    bus_sync(&d);
    board_clear(&b);
    rpdo(&d, 0x0F, 29000);
    bus_sync(&d);
    CHECK_EQ(d.state, DS402_FAULT_REACTION_ACTIVE);
    CHECK_EQ(d.error_code, 0x8611);
    CHECK(b.n_tx >= 1);
    CHECK_EQ(b.tx[0].id, 0x83);
    CHECK_EQ(b.tx[0].data[3], FE_REASON_ENABLE);
    for (int k = 0; k < 10; k++) {
        drive_process(&d, 1000);
        CHECK_EQ(d.pos_demand, 20000); /* held, no ramp toward the stale target */
    }
    /* within DRIVE_ENABLE_WINDOW_COUNTS of the actual position it enables */
    start(&d, &b, 4);
    b.position = 20000;
    nmt(&d, 0x01, 4);
    static const uint16_t seq[] = {0x06, 0x07, 0x0F};
    for (unsigned i = 0; i < 3; i++) {
        rpdo(&d, seq[i], 20000 + DRIVE_ENABLE_WINDOW_COUNTS);
        bus_sync(&d);
    }
    CHECK_EQ(d.state, DS402_OPERATION_ENABLED);
}

static void test_jump_in_operation_faults(void)
{
    start(&d, &b, 1);
    enable_csp(&d, &b);
    step_to(9000);
    CHECK_EQ(d.state, DS402_OPERATION_ENABLED);
    drive_process(&d, 10000);
    CHECK_EQ(d.pos_demand, 9000);
    b.position = 9000;
    step_to(9000 + 10001);
    CHECK_EQ(d.state, DS402_FAULT_REACTION_ACTIVE);
}

static void test_interpolation(void)
{
    start(&d, &b, 1);
    enable_csp(&d, &b);
    step_to(1000);
    drive_process(&d, 5000);
    CHECK_EQ(d.pos_demand, 500);
    drive_process(&d, 5000);
    CHECK_EQ(d.pos_demand, 1000);
    drive_process(&d, 5000);
    CHECK_EQ(d.pos_demand, 1000);
    CHECK_EQ(sdo_write(&d, &b, 0x60C2, 1, 20, 1), 0);
    step_to(2000);
    drive_process(&d, 5000);
    CHECK_EQ(d.pos_demand, 1250);
    CHECK_EQ(sdo_write(&d, &b, 0x60C2, 2, 0xFC, 1), 0); /* 20 x 100 us = 2 ms */
    step_to(3000);
    drive_process(&d, 1000);
    CHECK_EQ(d.pos_demand, 1250 + 875);
}

static void test_following_error_timeout(void)
{
    start(&d, &b, 1);
    CHECK_EQ(sdo_write(&d, &b, 0x6065, 0, 2000, 4), 0);
    enable_csp(&d, &b);
    int32_t t = 0;
    int cycles = 0;
    while (d.state == DS402_OPERATION_ENABLED && cycles < 200) {
        t += 1000; /* the leg (board position) never moves */
        step_to(t);
        drive_process(&d, 10000);
        cycles++;
    }
    CHECK_EQ(d.state, DS402_FAULT_REACTION_ACTIVE);
    CHECK_EQ(d.error_code, 0x8611);
    /* window 2 mm reached after 3 cycles, then 100 ms of timeout */
    CHECK(cycles >= 12 && cycles <= 14);
}

static void test_following_error_recovers_inside_timeout(void)
{
    start(&d, &b, 1);
    CHECK_EQ(sdo_write(&d, &b, 0x6065, 0, 2000, 4), 0);
    enable_csp(&d, &b);
    for (int32_t t = 1000; t <= 3000; t += 1000) {
        step_to(t);
        drive_process(&d, 10000);
    }
    drive_process(&d, 50000);
    b.position = 3000; /* the leg catches up before the timeout */
    drive_process(&d, 1000);
    drive_process(&d, 200000);
    CHECK_EQ(d.state, DS402_OPERATION_ENABLED);
}

static void test_software_limits(void)
{
    start(&d, &b, 1);
    CHECK_EQ(sdo_write(&d, &b, 0x607D, 2, 5000, 4), 0);
    b.position = 4000;
    enable_csp(&d, &b);
    step_to(8000);
    drive_process(&d, 10000);
    CHECK_EQ(d.pos_demand, 5000);
    CHECK(d.statusword & 0x0800);
    step_to(4500);
    CHECK(!(d.statusword & 0x0800));
}

static void test_pwm_50hz_and_mapping(void)
{
    start(&d, &b, 1);
    b.position = 95000;
    enable_csp(&d, &b);
    CHECK_EQ(b.pulse_ns, 1500000);
    int before = b.pwm_writes;
    for (int i = 0; i < 100; i++) {
        drive_process(&d, 1000);
    }
    CHECK_EQ(b.pwm_writes - before, 5);
    CHECK_EQ(d.screw_mrev, 95000 * 1000 / 5000);
    CHECK_EQ(sdo_write(&d, &b, 0x2001, 0, 2200, 2), 0);
    drive_process(&d, 20000);
    CHECK_EQ(b.pulse_ns, 1600000);
    b.position = 190000;
    CHECK_EQ(servo_pulse_ns(&d, 250000), 2200000);
    CHECK_EQ(servo_pulse_ns(&d, -5), 1000000);
}

/* 20 ms interpolation period, enabled at 20 mm, five on-time cycles of +500 counts. */
static int32_t run_on_time(void)
{
    start(&d, &b, 1);
    CHECK_EQ(sdo_write(&d, &b, 0x60C2, 1, 20, 1), 0);
    b.position = 20000;
    enable_csp(&d, &b);
    int32_t t = 20000;
    for (int c = 0; c < 5; c++) {
        t += 500;
        step_to(t);
        for (int ms = 0; ms < 20; ms++) {
            drive_process(&d, 1000);
            b.position = d.pos_demand;
            CHECK(d.pos_demand <= t);
        }
    }
    CHECK_EQ(d.pos_demand, t);
    board_clear(&b);
    return t;
}

/* A master stall: the SYNC after the last target comes 60 ms late. The demand reaches the
 * last target one period after its SYNC and holds there; it never extrapolates past it. */
static void test_late_syncs_hold_the_last_target(void)
{
    int32_t last = run_on_time() + 500;
    step_to(last);
    int32_t prev = d.pos_demand;
    for (int ms = 1; ms <= 60; ms++) {
        drive_process(&d, 1000);
        b.position = d.pos_demand;
        CHECK(d.pos_demand <= last);
        CHECK(d.pos_demand >= prev);
        if (ms >= 20) {
            CHECK_EQ(d.pos_demand, last);
        }
        prev = d.pos_demand;
    }
    bus_sync(&d); /* a SYNC whose setpoint was lost: nothing new, still held */
    for (int ms = 0; ms < 60; ms++) {
        drive_process(&d, 1000);
        CHECK_EQ(d.pos_demand, last);
    }
    /* the master is back, its trajectory three periods on: one period to get there */
    step_to(last + 1500);
    drive_process(&d, 10000);
    CHECK_EQ(d.pos_demand, last + 750);
    drive_process(&d, 10000);
    CHECK_EQ(d.pos_demand, last + 1500);
    drive_process(&d, 30000);
    CHECK_EQ(d.pos_demand, last + 1500);
    CHECK_EQ(d.state, DS402_OPERATION_ENABLED);
}

/* Two RPDOs late, back to back, before one SYNC: taken in order, so the later one is what
 * that SYNC applies; the earlier one is never a target. */
static void test_late_rpdos_back_to_back(void)
{
    int32_t held = run_on_time();
    drive_process(&d, 40000); /* stalled: 60 ms since the last SYNC */
    rpdo(&d, 0x0F, held + 1000);
    rpdo(&d, 0x0F, held + 1500);
    CHECK_EQ(d.target, held); /* synchronous: nothing before the SYNC */
    bus_sync(&d);
    CHECK_EQ(d.target, held + 1500);
    drive_process(&d, 10000);
    CHECK_EQ(d.pos_demand, held + 750); /* halfway to the later one, not to the earlier */
    drive_process(&d, 10000);
    CHECK_EQ(d.pos_demand, held + 1500);
    drive_process(&d, 100000);
    CHECK_EQ(d.pos_demand, held + 1500);
    /* the controlword too: quick stop then enable, late -> the enable is what counts */
    rpdo(&d, 0x02, held + 1500);
    rpdo(&d, 0x0F, held + 2000);
    bus_sync(&d);
    CHECK_EQ(d.state, DS402_OPERATION_ENABLED);
    CHECK_EQ(d.target, held + 2000);
    /* and the other way round the quick stop wins */
    rpdo(&d, 0x0F, held + 2000);
    rpdo(&d, 0x02, held + 2000);
    bus_sync(&d);
    CHECK_EQ(d.state, DS402_QUICK_STOP_ACTIVE);
}

/* One huge drive_process() (a host that slept) cannot wrap the segment clock backwards. */
static void test_interpolation_huge_elapsed(void)
{
    start(&d, &b, 1);
    b.position = 20000;
    enable_csp(&d, &b);
    step_to(21000);
    drive_process(&d, 5000);
    CHECK_EQ(d.pos_demand, 20500);
    b.position = 20500;
    drive_process(&d, 0xFFFFFFF0u);
    CHECK_EQ(d.pos_demand, 21000);
}

const unit_case csp_cases[] = {
    {"CSP enable at target = actual", test_enable_with_target_equal_actual},
    {"CSP stale target at enable faults", test_enable_with_stale_target_faults},
    {"CSP target inside the window at enable faults", test_enable_with_a_target_inside_the_window_faults},
    {"CSP setpoint jump faults", test_jump_in_operation_faults},
    {"CSP interpolation 0x60C2", test_interpolation},
    {"CSP following error timeout", test_following_error_timeout},
    {"CSP following error recovers", test_following_error_recovers_inside_timeout},
    {"CSP software position limits", test_software_limits},
    {"servo PWM 50 Hz and mapping", test_pwm_50hz_and_mapping},
    {"CSP late SYNCs: hold the last target", test_late_syncs_hold_the_last_target},
    {"CSP late RPDOs back to back: in order", test_late_rpdos_back_to_back},
    {"CSP huge elapsed time: no wrap", test_interpolation_huge_elapsed},
    {NULL, NULL},
};

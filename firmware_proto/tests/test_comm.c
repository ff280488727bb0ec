/*
 * Losing the master: RPDO time-out (0x1400:5), abort connection option (0x6007), the
 * quick-stop ramp (0x6085), error behaviour (0x1029) and the stored 0x1006/0x1007.
 */
#include "board.h"
#include "unit.h"

static drive d;
static board b;

static void tick(int n)
{
    for (int i = 0; i < n; i++) {
        drive_process(&d, 1000);
    }
}

/* The leg follows the demand exactly (a perfect servo). */
static void tick_follow(int n)
{
    for (int i = 0; i < n; i++) {
        drive_process(&d, 1000);
        b.position = d.pos_demand;
    }
}

static int emcy_count(uint16_t code)
{
    int n = 0;
    for (int i = 0; i < b.n_tx; i++) {
        if (b.tx[i].id == 0x80u + d.node_id && (b.tx[i].data[0] | (b.tx[i].data[1] << 8)) == code) {
            n++;
        }
    }
    return n;
}

static void beat(void)
{
    uint8_t s = 0x05;
    bus_rx(&d, 0x77F, 1, &s);
}

/* Node 1, no heartbeat producer in the way, RPDO time-out as given, enabled at 20 mm. */
static void setup(uint16_t rpdo_timeout_ms)
{
    start(&d, &b, 1);
    CHECK_EQ(sdo_write(&d, &b, 0x1017, 0, 0, 2), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1400, 5, rpdo_timeout_ms, 2), 0);
    b.position = 20000;
    enable_csp(&d, &b);
    CHECK_EQ(d.state, DS402_OPERATION_ENABLED);
}

/* One 10 ms master cycle: setpoint, SYNC, ten 1 ms drive ticks with the leg following. */
static void cycle(int32_t target)
{
    rpdo(&d, 0x0F, target);
    bus_sync(&d);
    tick_follow(10);
    board_clear(&b);
}

static void test_rpdo_record_subs(void)
{
    start(&d, &b, 1);
    uint32_t v = 0;
    CHECK_EQ(sdo_read(&d, &b, 0x1400, 0, &v), 0);
    CHECK_EQ(v, 5);
    /* CiA 301: 3 (inhibit time) and 4 (reserved) are unused in an RPDO record */
    CHECK_EQ(sdo_read(&d, &b, 0x1400, 3, &v), 0x06090011u);
    CHECK_EQ(sdo_read(&d, &b, 0x1400, 4, &v), 0x06090011u);
    CHECK_EQ(sdo_write(&d, &b, 0x1400, 3, 10, 2), 0x06090011u);
    CHECK_EQ(sdo_read(&d, &b, 0x1400, 6, &v), 0x06090011u);
    CHECK_EQ(sdo_read(&d, &b, 0x1400, 5, &v), 0);
    CHECK_EQ(v, 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1400, 5, 50, 4), 0x06070012u);
    /* the event timer follows the TPDO's rule (HOOK_PDO_PARAM): writable valid or not */
    CHECK_EQ(sdo_write(&d, &b, 0x1400, 5, 50, 2), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1800, 5, 50, 2), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1400, 1, 0x80000201u, 4), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1400, 5, 70, 2), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1400, 1, 0x201u, 4), 0);
    CHECK_EQ(sdo_read(&d, &b, 0x1400, 5, &v), 0);
    CHECK_EQ(v, 70);
    nmt(&d, 0x01, 1);
    CHECK_EQ(sdo_write(&d, &b, 0x1400, 5, 60, 2), 0); /* in OPERATIONAL too */
    nmt(&d, 0x82, 1);
    CHECK_EQ(d.rpdo.event_ms, 0); /* communication parameter: reset communication restores it */
}

static void test_rpdo_timeout_reacts_on_time(void)
{
    setup(50);
    for (int i = 0; i < 5; i++) {
        cycle(20000);
    }
    rpdo(&d, 0x0F, 20000); /* the last one before the master stalls */
    bus_sync(&d);
    board_clear(&b);
    tick(50); /* exactly the time-out: not yet */
    CHECK_EQ(d.state, DS402_OPERATION_ENABLED);
    CHECK_EQ(b.n_tx, 0);
    tick(1); /* more than the time-out: at this tick */
    CHECK_EQ(d.state, DS402_FAULT_REACTION_ACTIVE);
    CHECK_EQ(b.n_tx, 1);
    const uint8_t want[8] = {0x50, 0x82, 0x11, 0x01, 0, 0, 0, 0};
    CHECK_EQ(b.tx[0].id, 0x81);
    for (int i = 0; i < 8; i++) {
        CHECK_EQ(b.tx[0].data[i], want[i]);
    }
    tick(1);
    CHECK_EQ(d.state, DS402_FAULT);
    CHECK_EQ(d.error_code, 0x8250);
    CHECK_EQ(d.error_register, 0x11);
    CHECK_EQ(d.nmt, NMT_OPERATIONAL); /* 0x1029:1 default 1: no NMT change */
    CHECK(b.fault);
    tick(2000);
    CHECK_EQ(b.n_tx, 1); /* one EMCY per loss */
}

/* Whatever the tick, the reaction comes after the time-out and at most one tick late. */
static void test_rpdo_timeout_within_one_tick(void)
{
    static const uint32_t ticks_us[] = {1000, 3000, 7000, 10000, 25000, 49999, 50000, 80000};
    for (unsigned k = 0; k < sizeof ticks_us / sizeof ticks_us[0]; k++) {
        setup(50);
        rpdo(&d, 0x0F, 20000);
        bus_sync(&d);
        board_clear(&b);
        uint32_t t = 0;
        while (b.n_tx == 0 && t < 1000000u) {
            drive_process(&d, ticks_us[k]);
            t += ticks_us[k];
        }
        CHECK(t > 50000u);
        CHECK(t <= 50000u + ticks_us[k]);
        CHECK_EQ(emcy_count(0x8250), 1);
    }
}

static void test_rpdo_timeout_only_in_operational(void)
{
    start(&d, &b, 1);
    CHECK_EQ(sdo_write(&d, &b, 0x1017, 0, 0, 2), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1400, 5, 20, 2), 0);
    nmt(&d, 0x01, 1);
    board_clear(&b);
    tick(1000); /* not armed before the first RPDO */
    CHECK_EQ(b.n_tx, 0);
    rpdo(&d, 0x06, 0);
    bus_sync(&d);
    board_clear(&b);
    nmt(&d, 0x80, 1); /* PRE-OPERATIONAL: no PDOs, no watch */
    tick(1000);
    CHECK_EQ(b.n_tx, 0);
    nmt(&d, 0x01, 1); /* back: waits for the first RPDO again */
    tick(1000);
    CHECK_EQ(b.n_tx, 0);
    nmt(&d, 0x02, 1);
    nmt(&d, 0x01, 1);
    rpdo(&d, 0x06, 0);
    tick(20);
    CHECK_EQ(b.n_tx, 0);
    tick(1);
    CHECK_EQ(emcy_count(0x8250), 1);
    CHECK_EQ(d.state, DS402_FAULT_REACTION_ACTIVE); /* from READY TO SWITCH ON too */
}

static void test_rpdo_timeout_short_rpdo_does_not_feed(void)
{
    setup(30);
    uint8_t f[4] = {0x0F, 0, 0x20, 0x4E};
    tick(20);
    bus_rx(&d, 0x201, 4, f); /* too short: EMCY 0x8210, carries no setpoint */
    CHECK_EQ(emcy_count(0x8210), 1);
    tick(10);
    CHECK_EQ(d.state, DS402_OPERATION_ENABLED);
    tick(1);
    CHECK_EQ(emcy_count(0x8250), 1);
}

static void test_rpdo_timeout_rearmed_by_write_and_off_at_zero(void)
{
    setup(30);
    tick(20);
    /* CiA 301: a new event timer is monitored from the next RPDO on */
    CHECK_EQ(sdo_write(&d, &b, 0x1400, 5, 40, 2), 0);
    board_clear(&b);
    tick(1000);
    CHECK_EQ(b.n_tx, 0);
    rpdo(&d, 0x0F, 20000);
    tick(40);
    CHECK_EQ(b.n_tx, 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1400, 5, 0, 2), 0); /* 0 = off */
    board_clear(&b);
    rpdo(&d, 0x0F, 20000);
    tick(100000);
    CHECK_EQ(b.n_tx, 0);
    CHECK_EQ(d.state, DS402_OPERATION_ENABLED);
}

static void test_abort_option_values(void)
{
    start(&d, &b, 1);
    uint32_t v = 0;
    CHECK_EQ(sdo_read(&d, &b, 0x6007, 0, &v), 0);
    CHECK_EQ(v, 1);
    for (uint32_t opt = 0; opt <= 3; opt++) {
        CHECK_EQ(sdo_write(&d, &b, 0x6007, 0, opt, 2), 0);
        CHECK_EQ(d.abort_option, (int16_t)opt);
    }
    CHECK_EQ(sdo_write(&d, &b, 0x6007, 0, 4, 2), 0x06090030u);
    CHECK_EQ(sdo_write(&d, &b, 0x6007, 0, 0xFFFF, 2), 0x06090030u); /* -1 */
    CHECK_EQ(sdo_write(&d, &b, 0x6007, 0, 0x8000, 2), 0x06090030u);
    CHECK_EQ(sdo_write(&d, &b, 0x6007, 0, 1, 1), 0x06070013u);
    CHECK_EQ(d.abort_option, 3);
    nmt(&d, 0x82, 1); /* device profile: reset communication keeps it */
    CHECK_EQ(d.abort_option, 3);
    nmt(&d, 0x81, 1);
    CHECK_EQ(d.abort_option, 1);
}

static void test_abort_option_1_heartbeat_as_before(void)
{
    start(&d, &b, 1);
    CHECK_EQ(sdo_write(&d, &b, 0x1017, 0, 0, 2), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1016, 1, (0x7Fu << 16) | 100u, 4), 0);
    enable_csp(&d, &b);
    beat();
    tick(100);
    CHECK_EQ(b.n_tx, 0);
    tick(1);
    CHECK_EQ(d.state, DS402_FAULT_REACTION_ACTIVE);
    CHECK_EQ(emcy_count(0x8130), 1);
    beat(); /* the master is back: a FAULT waits for its fault reset */
    tick(1);
    CHECK_EQ(d.state, DS402_FAULT);
    CHECK_EQ(d.error_code, 0x8130);
    CHECK_EQ(b.n_tx, 1);
}

static void test_abort_option_2_disables_voltage(void)
{
    start(&d, &b, 1);
    CHECK_EQ(sdo_write(&d, &b, 0x1017, 0, 0, 2), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1016, 1, (0x7Fu << 16) | 100u, 4), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x6007, 0, 2, 2), 0);
    b.position = 30000;
    enable_csp(&d, &b);
    CHECK(b.pulse_ns != 0);
    beat();
    tick(101);
    CHECK_EQ(d.state, DS402_SWITCH_ON_DISABLED);
    CHECK_EQ(b.pulse_ns, 0); /* output off at once */
    CHECK(!b.fault);
    CHECK_EQ(b.n_tx, 1);
    const uint8_t want[8] = {0x30, 0x81, 0x11, 0x7F, 0, 0, 0, 0};
    for (int i = 0; i < 8; i++) {
        CHECK_EQ(b.tx[0].data[i], want[i]);
    }
    CHECK_EQ(d.error_code, 0x8130);
    CHECK_EQ(d.error_register, 0x11);
    tick(1000);
    CHECK_EQ(b.n_tx, 1);
    /* the master's heartbeat returns: the error goes, with the EMCY that says so */
    beat();
    CHECK_EQ(b.n_tx, 2);
    CHECK_EQ(b.tx[1].id, 0x81);
    CHECK_EQ(b.tx[1].data[0], 0);
    CHECK_EQ(b.tx[1].data[1], 0);
    CHECK_EQ(b.tx[1].data[2], 0);
    CHECK_EQ(d.error_code, 0);
    CHECK_EQ(d.error_register, 0);
    beat();
    CHECK_EQ(b.n_tx, 2);
    enable_csp(&d, &b); /* and it can be enabled again, no fault reset needed */
    CHECK_EQ(d.state, DS402_OPERATION_ENABLED);
}

static void test_abort_option_0_only_the_emcy(void)
{
    start(&d, &b, 1);
    CHECK_EQ(sdo_write(&d, &b, 0x6007, 0, 0, 2), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1017, 0, 0, 2), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1400, 5, 50, 2), 0);
    b.position = 20000;
    enable_csp(&d, &b);
    tick_follow(51);
    CHECK_EQ(d.state, DS402_OPERATION_ENABLED); /* holds the last target */
    CHECK_EQ(d.pos_demand, 20000);
    CHECK_EQ(emcy_count(0x8250), 1);
    CHECK_EQ(d.error_code, 0x8250);
    CHECK_EQ(d.nmt, NMT_OPERATIONAL);
    tick(500);
    CHECK_EQ(b.n_tx, 1);
    rpdo(&d, 0x0F, 20000); /* the setpoints come back */
    CHECK_EQ(b.n_tx, 2);
    CHECK_EQ(emcy_count(0x0000), 1);
    CHECK_EQ(d.error_code, 0);
    bus_sync(&d);
    CHECK_EQ(d.state, DS402_OPERATION_ENABLED);
}

/* The heartbeat lost while SYNCs and setpoints still flow: the leg is moving, so the ramp
 * has speed to take off. 0.1 m/s at 1 m/s^2: 100 ms, 5000 counts. */
static void test_abort_option_3_ramps_then_faults(void)
{
    start(&d, &b, 1);
    CHECK_EQ(sdo_write(&d, &b, 0x1017, 0, 0, 2), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1016, 1, (0x7Fu << 16) | 100u, 4), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x6007, 0, 3, 2), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x6085, 0, 1000000u, 4), 0);
    b.position = 20000;
    enable_csp(&d, &b);
    beat();
    int32_t t = 20000;
    for (int i = 0; i < 10; i++) { /* 100 ms: 0.1 m/s, +1000 counts per 10 ms */
        t += 1000;
        cycle(t);
    }
    CHECK_EQ(d.state, DS402_OPERATION_ENABLED);
    t += 1000;
    rpdo(&d, 0x0F, t);
    bus_sync(&d);
    board_clear(&b);
    tick_follow(1); /* 101 ms: the heartbeat consumer times out at this tick */
    CHECK_EQ(d.state, DS402_QUICK_STOP_ACTIVE);
    CHECK_EQ(emcy_count(0x8130), 1);
    CHECK_EQ(b.n_tx, 1);
    CHECK_EQ(d.error_code, 0x8130); /* the reason is there while it stops */
    CHECK(!b.fault);
    CHECK(b.pulse_ns != 0);
    int32_t from = d.pos_demand;
    CHECK_EQ(from, t - 900);
    int32_t last = from;
    for (int ms = 1; ms <= 99; ms++) {
        if (ms % 10 == 0) { /* the master's frames still come: they change nothing now */
            rpdo(&d, (uint16_t)(ms == 50 ? 0x00 : 0x0F), t + 1000);
            bus_sync(&d);
        }
        tick_follow(1);
        int64_t want = (100LL * ms * 1000 - (long long)ms * ms * 1000 / 2) / 1000; /* v t - a t^2 / 2 */
        CHECK_EQ(d.pos_demand, from + want);
        CHECK(d.pos_demand >= last); /* never back */
        last = d.pos_demand;
        CHECK_EQ(d.state, DS402_QUICK_STOP_ACTIVE);
    }
    drive_process(&d, 1000); /* 100 ms: the ramp is over (5000 counts), the leg on it: FAULT */
    CHECK_EQ(d.state, DS402_FAULT_REACTION_ACTIVE);
    CHECK_EQ(d.pos_demand, from + 4999); /* the fault reaction holds where the leg is */
    tick_follow(1);
    CHECK_EQ(d.state, DS402_FAULT);
    CHECK_EQ(d.error_code, 0x8130);
    CHECK_EQ(d.error_register, 0x11);
    CHECK(b.fault);
    CHECK_EQ(b.pulse_ns, 0);
    int emcys = 0;
    for (int i = 0; i < b.n_tx; i++) {
        emcys += b.tx[i].id == 0x81;
    }
    CHECK_EQ(emcys, 1); /* one EMCY for the one error */
}

/* The master stalls: RPDOs stop, the demand already stopped at the last target one period
 * after the last SYNC, so there is no speed left to ramp; FAULT once the leg is on it. */
static void test_abort_option_3_rpdo_timeout(void)
{
    start(&d, &b, 1);
    CHECK_EQ(sdo_write(&d, &b, 0x1017, 0, 0, 2), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1400, 5, 50, 2), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x6007, 0, 3, 2), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x6085, 0, 2000000u, 4), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1029, 1, 0, 1), 0);
    b.position = 20000;
    enable_csp(&d, &b);
    int32_t t = 20000;
    for (int i = 0; i < 5; i++) {
        t += 1000;
        cycle(t);
    }
    t += 1000;
    rpdo(&d, 0x0F, t);
    bus_sync(&d);
    board_clear(&b);
    tick(50);
    CHECK_EQ(d.pos_demand, t);
    b.position = t - 300; /* the leg is still on its way */
    tick(1);
    CHECK_EQ(d.state, DS402_QUICK_STOP_ACTIVE);
    CHECK_EQ(d.nmt, NMT_PRE_OPERATIONAL); /* 0x1029:1 = 0, after the EMCY */
    CHECK_EQ(b.n_tx, 1);
    CHECK_EQ(emcy_count(0x8250), 1);
    tick(20);
    CHECK_EQ(d.state, DS402_QUICK_STOP_ACTIVE);
    CHECK_EQ(d.pos_demand, t);
    b.position = t - DRIVE_SETTLE_COUNTS;
    tick(1);
    CHECK_EQ(d.state, DS402_FAULT_REACTION_ACTIVE);
    tick(1);
    CHECK_EQ(d.state, DS402_FAULT);
    CHECK_EQ(d.error_code, 0x8250);
    CHECK_EQ(b.n_tx, 1);
}

static void test_abort_option_3_leg_stuck_faults_after_1s(void)
{
    start(&d, &b, 1);
    CHECK_EQ(sdo_write(&d, &b, 0x1017, 0, 0, 2), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1400, 5, 20, 2), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x6007, 0, 3, 2), 0);
    b.position = 20000;
    enable_csp(&d, &b);
    rpdo(&d, 0x0F, 21000);
    bus_sync(&d);
    tick(21); /* the leg never moves */
    CHECK_EQ(d.state, DS402_QUICK_STOP_ACTIVE);
    CHECK_EQ(d.pos_demand, 20000); /* default 0x6085: at once, the demand takes the leg's position */
    b.position = 25000;            /* pushed away: not settled */
    tick(999);
    CHECK_EQ(d.state, DS402_QUICK_STOP_ACTIVE);
    tick(1);
    CHECK_EQ(d.state, DS402_FAULT_REACTION_ACTIVE);
}

static void test_abort_option_3_not_moving_faults_at_once(void)
{
    start(&d, &b, 1);
    CHECK_EQ(sdo_write(&d, &b, 0x1017, 0, 0, 2), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1016, 1, (0x7Fu << 16) | 100u, 4), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x6007, 0, 3, 2), 0);
    nmt(&d, 0x01, 1);
    rpdo(&d, 0x06, 0);
    bus_sync(&d);
    rpdo(&d, 0x07, 0);
    bus_sync(&d);
    CHECK_EQ(d.state, DS402_SWITCHED_ON);
    board_clear(&b);
    beat();
    tick(101);
    CHECK_EQ(d.state, DS402_FAULT_REACTION_ACTIVE);
    CHECK_EQ(d.error_code, 0x8130);
    CHECK_EQ(b.n_tx, 1);
}

static void test_abort_option_3_during_a_quick_stop(void)
{
    /* the master's own quick stop (0x605A = 6 holds), then the heartbeat goes: FAULT */
    start(&d, &b, 1);
    CHECK_EQ(sdo_write(&d, &b, 0x1017, 0, 0, 2), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1016, 1, (0x7Fu << 16) | 100u, 4), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x6007, 0, 3, 2), 0);
    b.position = 20000;
    enable_csp(&d, &b);
    rpdo(&d, 0x02, 20000);
    bus_sync(&d);
    CHECK_EQ(d.state, DS402_QUICK_STOP_ACTIVE);
    beat();
    tick(100);
    CHECK_EQ(d.state, DS402_QUICK_STOP_ACTIVE);
    tick(1);
    tick(1);
    CHECK_EQ(d.state, DS402_FAULT_REACTION_ACTIVE);
    CHECK_EQ(d.error_code, 0x8130);
}

static void test_quick_stop_deceleration_object(void)
{
    start(&d, &b, 1);
    uint32_t v = 0;
    CHECK_EQ(sdo_read(&d, &b, 0x6085, 0, &v), 0);
    CHECK_EQ(v, DRIVE_QS_AT_ONCE);
    CHECK_EQ(sdo_write(&d, &b, 0x6085, 0, 0, 4), 0x06090032u);
    CHECK_EQ(sdo_write(&d, &b, 0x6085, 0, 1, 4), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x6085, 0, 2000000u, 2), 0x06070013u);
    CHECK_EQ(sdo_write(&d, &b, 0x6085, 0, 2000000u, 4), 0);
    CHECK_EQ(d.qs_decel, 2000000u);
    nmt(&d, 0x81, 1);
    CHECK_EQ(d.qs_decel, DRIVE_QS_AT_ONCE);
}

/* Controlword quick stop in motion: 0x605A = 6 ramps on 0x6085 and holds. */
static void test_quick_stop_ramp_controlword(void)
{
    start(&d, &b, 1);
    CHECK_EQ(sdo_write(&d, &b, 0x6085, 0, 2000000u, 4), 0); /* 2 m/s^2 */
    b.position = 50000;
    enable_csp(&d, &b);
    int32_t t = 50000;
    for (int i = 0; i < 5; i++) { /* down at 0.1 m/s */
        t -= 1000;
        cycle(t);
    }
    CHECK_EQ(d.demand_vel, -100000);
    int32_t from = d.pos_demand;
    rpdo(&d, 0x02, t - 1000);
    bus_sync(&d);
    CHECK_EQ(d.state, DS402_QUICK_STOP_ACTIVE);
    CHECK_EQ(d.pos_demand, from); /* no step: the ramp starts where the demand is */
    tick_follow(25);
    CHECK_EQ(d.pos_demand, from - (2500 - 625)); /* v t - a t^2 / 2 at 25 ms */
    tick_follow(25);
    CHECK_EQ(d.pos_demand, from - 2500); /* v^2 / 2a, reached at v / a = 50 ms */
    tick_follow(1000);
    CHECK_EQ(d.pos_demand, from - 2500);
    CHECK_EQ(d.state, DS402_QUICK_STOP_ACTIVE); /* 6: stays */
    rpdo(&d, 0x0F, b.position);
    bus_sync(&d);
    CHECK_EQ(d.state, DS402_OPERATION_ENABLED); /* 16 */
}

static void test_quick_stop_ramp_option_2_and_limit(void)
{
    start(&d, &b, 1);
    CHECK_EQ(sdo_write(&d, &b, 0x6085, 0, 1000000u, 4), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x605A, 0, 2, 2), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x607D, 2, 23000, 4), 0);
    b.position = 20000;
    enable_csp(&d, &b);
    int32_t t = 20000;
    for (int i = 0; i < 2; i++) {
        t += 1000;
        cycle(t);
    }
    int32_t from = d.pos_demand;
    CHECK_EQ(from, 22000);
    rpdo(&d, 0x02, t);
    bus_sync(&d);
    /* 5000 counts to stop, 1000 to the limit: the ramp ends at 23000 (after 10.6 ms) */
    tick(10);
    CHECK_EQ(d.pos_demand, 22950);
    CHECK_EQ(d.state, DS402_QUICK_STOP_ACTIVE);
    tick(1);
    CHECK_EQ(d.pos_demand, 23000);
    tick(100);
    CHECK_EQ(d.pos_demand, 23000);
    CHECK_EQ(d.state, DS402_QUICK_STOP_ACTIVE); /* the leg (at 22000) is not there yet */
    b.position = 22990;
    tick(1);
    CHECK_EQ(d.state, DS402_SWITCH_ON_DISABLED); /* 2: off after the stop */
    CHECK_EQ(b.pulse_ns, 0);
}

static void test_quick_stop_default_is_the_old_stop(void)
{
    /* 0x6085 at its default: demand = actual at once, even when moving */
    start(&d, &b, 1);
    b.position = 20000;
    enable_csp(&d, &b);
    rpdo(&d, 0x0F, 21000);
    bus_sync(&d);
    tick(5);
    b.position = 20300;
    rpdo(&d, 0x02, 21000);
    bus_sync(&d);
    CHECK_EQ(d.state, DS402_QUICK_STOP_ACTIVE);
    CHECK_EQ(d.pos_demand, 20300);
    tick(100);
    CHECK_EQ(d.pos_demand, 20300);
}

static void test_error_behaviour(void)
{
    start(&d, &b, 1);
    uint32_t v = 0;
    CHECK_EQ(sdo_read(&d, &b, 0x1029, 0, &v), 0);
    CHECK_EQ(v, 1);
    CHECK_EQ(sdo_read(&d, &b, 0x1029, 1, &v), 0);
    CHECK_EQ(v, 1);
    CHECK_EQ(sdo_write(&d, &b, 0x1029, 0, 1, 1), 0x06010002u);
    CHECK_EQ(sdo_write(&d, &b, 0x1029, 1, 3, 1), 0x06090031u);
    CHECK_EQ(sdo_read(&d, &b, 0x1029, 2, &v), 0x06090011u);
    CHECK_EQ(sdo_write(&d, &b, 0x1029, 1, 2, 1), 0);
    nmt(&d, 0x82, 1);
    CHECK_EQ(d.err_behaviour, 1); /* communication profile: back to the default */

    /* 0: OPERATIONAL -> PRE-OPERATIONAL, after the EMCY */
    start(&d, &b, 1);
    CHECK_EQ(sdo_write(&d, &b, 0x1029, 1, 0, 1), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1017, 0, 100, 2), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1016, 1, (0x7Fu << 16) | 150u, 4), 0);
    nmt(&d, 0x01, 1);
    board_clear(&b);
    beat();
    tick(151);
    CHECK_EQ(d.nmt, NMT_PRE_OPERATIONAL);
    CHECK_EQ(emcy_count(0x8130), 1);
    int hb = -1;
    for (int i = 0; i < b.n_tx; i++) {
        if (b.tx[i].id == 0x701) {
            hb = b.tx[i].data[0];
        }
    }
    CHECK_EQ(hb, 0x05);
    board_clear(&b);
    tick(100);
    CHECK_EQ(b.n_tx, 1);
    CHECK_EQ(b.tx[0].data[0], 0x7F); /* the heartbeat says so */

    /* 0 outside OPERATIONAL: no change */
    start(&d, &b, 1);
    CHECK_EQ(sdo_write(&d, &b, 0x1029, 1, 0, 1), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1016, 1, (0x7Fu << 16) | 150u, 4), 0);
    beat();
    tick(151);
    CHECK_EQ(d.nmt, NMT_PRE_OPERATIONAL);
    nmt(&d, 0x02, 1);
    beat();
    tick(151);
    CHECK_EQ(d.nmt, NMT_STOPPED);

    /* 2: STOPPED, the EMCY still sent first */
    start(&d, &b, 1);
    CHECK_EQ(sdo_write(&d, &b, 0x1029, 1, 2, 1), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1017, 0, 0, 2), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1400, 5, 30, 2), 0);
    b.position = 1000;
    enable_csp(&d, &b);
    tick(31);
    CHECK_EQ(d.nmt, NMT_STOPPED);
    CHECK_EQ(emcy_count(0x8250), 1);
    CHECK_EQ(d.state, DS402_FAULT_REACTION_ACTIVE);
    tick(1);
    CHECK_EQ(d.state, DS402_FAULT);
}

static void test_cycle_period_and_window_stored(void)
{
    start(&d, &b, 1);
    uint32_t v = 1;
    CHECK_EQ(sdo_read(&d, &b, 0x1006, 0, &v), 0);
    CHECK_EQ(v, 0);
    CHECK_EQ(sdo_read(&d, &b, 0x1007, 0, &v), 0);
    CHECK_EQ(v, 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1006, 0, 10000, 4), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1007, 0, 8000, 4), 0);
    CHECK_EQ(sdo_write(&d, &b, 0x1006, 0, 10000, 2), 0x06070013u);
    CHECK_EQ(sdo_read(&d, &b, 0x1006, 0, &v), 0);
    CHECK_EQ(v, 10000);
    CHECK_EQ(sdo_read(&d, &b, 0x1007, 0, &v), 0);
    CHECK_EQ(v, 8000);
    /* no SYNC watchdog: a 40 ms stall of the SYNCs at a 10 ms cycle changes nothing */
    CHECK_EQ(sdo_write(&d, &b, 0x1017, 0, 0, 2), 0);
    b.position = 20000;
    enable_csp(&d, &b);
    tick(40);
    rpdo(&d, 0x0F, 20000);
    tick(9); /* an RPDO late in the window is still taken at the SYNC */
    bus_sync(&d);
    CHECK_EQ(d.state, DS402_OPERATION_ENABLED);
    CHECK_EQ(b.n_tx, 1); /* the TPDO, no EMCY */
    nmt(&d, 0x82, 1);
    CHECK_EQ(d.comm_cycle_us, 0);
    CHECK_EQ(d.sync_window_us, 0);
}

const unit_case comm_cases[] = {
    {"RPDO1 record: sub 5, no sub 3/4", test_rpdo_record_subs},
    {"RPDO time-out: at time-out + 1 tick", test_rpdo_timeout_reacts_on_time},
    {"RPDO time-out: within one tick, any tick", test_rpdo_timeout_within_one_tick},
    {"RPDO time-out: only in OPERATIONAL, from the 1st RPDO", test_rpdo_timeout_only_in_operational},
    {"RPDO time-out: a short RPDO does not feed it", test_rpdo_timeout_short_rpdo_does_not_feed},
    {"RPDO time-out: rearmed by a write, 0 = off", test_rpdo_timeout_rearmed_by_write_and_off_at_zero},
    {"0x6007 values", test_abort_option_values},
    {"0x6007 = 1: heartbeat loss faults as before", test_abort_option_1_heartbeat_as_before},
    {"0x6007 = 2: disable voltage, cleared on return", test_abort_option_2_disables_voltage},
    {"0x6007 = 0: only the EMCY", test_abort_option_0_only_the_emcy},
    {"0x6007 = 3: ramp, then FAULT", test_abort_option_3_ramps_then_faults},
    {"0x6007 = 3: RPDO time-out", test_abort_option_3_rpdo_timeout},
    {"0x6007 = 3: leg stuck, FAULT after 1 s", test_abort_option_3_leg_stuck_faults_after_1s},
    {"0x6007 = 3: not moving, FAULT at once", test_abort_option_3_not_moving_faults_at_once},
    {"0x6007 = 3: during a quick stop", test_abort_option_3_during_a_quick_stop},
    {"0x6085 object", test_quick_stop_deceleration_object},
    {"0x6085 ramp on a controlword quick stop", test_quick_stop_ramp_controlword},
    {"0x6085 ramp, option 2, software limit", test_quick_stop_ramp_option_2_and_limit},
    {"0x6085 default: the old stop", test_quick_stop_default_is_the_old_stop},
    {"0x1029 error behaviour", test_error_behaviour},
    {"0x1006 / 0x1007 stored", test_cycle_period_and_window_stored},
    {NULL, NULL},
};

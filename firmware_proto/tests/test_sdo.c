#include <string.h>

#include "board.h"
#include "unit.h"

static drive d;
static board b;

static const tx_frame *ask(const uint8_t req[8])
{
    board_clear(&b);
    bus_rx(&d, 0x600u + d.node_id, 8, req);
    CHECK_EQ(board_pending(&b), 1);
    return board_pop(&b);
}

static void expect_frame(const tx_frame *f, uint16_t id, const uint8_t want[8])
{
    CHECK(f != NULL);
    if (f == NULL) {
        return;
    }
    CHECK_EQ(f->id, id);
    CHECK_EQ(f->dlc, 8);
    for (int i = 0; i < 8; i++) {
        CHECK_EQ(f->data[i], want[i]);
    }
}

static void test_identity(void)
{
    start(&d, &b, 5);
    const uint8_t r1[8] = {0x40, 0x00, 0x10, 0x00, 0, 0, 0, 0};
    const uint8_t w1[8] = {0x43, 0x00, 0x10, 0x00, 0x92, 0x01, 0x02, 0x00};
    expect_frame(ask(r1), 0x585, w1);
    uint32_t v = 0;
    CHECK_EQ(sdo_read(&d, &b, 0x1018, 0, &v), 0);
    CHECK_EQ(v & 0xFF, 4);
    CHECK_EQ(sdo_read(&d, &b, 0x1018, 2, &v), 0);
    CHECK_EQ(v, 0x53480001u);
    CHECK_EQ(sdo_read(&d, &b, 0x1018, 3, &v), 0);
    CHECK_EQ(v, 0x00010000u);
    CHECK_EQ(sdo_read(&d, &b, 0x1018, 4, &v), 0);
    CHECK_EQ(v, 0xC0FFEEu);
    CHECK_EQ(sdo_read(&d, &b, 0x1001, 0, &v), 0);
    CHECK_EQ(v & 0xFF, 0);
    CHECK_EQ(sdo_read(&d, &b, 0x1014, 0, &v), 0);
    CHECK_EQ(v, 0x85);
    CHECK_EQ(sdo_read(&d, &b, 0x6502, 0, &v), 0);
    CHECK_EQ(v, 0x80);
}

static void test_upload_sizes(void)
{
    start(&d, &b, 1);
    const uint8_t r8[8] = {0x40, 0x01, 0x10, 0x00, 0, 0, 0, 0};
    const uint8_t w8[8] = {0x4F, 0x01, 0x10, 0x00, 0, 0, 0, 0};
    expect_frame(ask(r8), 0x581, w8);
    const uint8_t r16[8] = {0x40, 0x17, 0x10, 0x00, 0, 0, 0, 0};
    const uint8_t w16[8] = {0x4B, 0x17, 0x10, 0x00, 0xE8, 0x03, 0, 0};
    expect_frame(ask(r16), 0x581, w16);
}

static void test_download_and_response(void)
{
    start(&d, &b, 1);
    const uint8_t req[8] = {0x2B, 0x17, 0x10, 0x00, 0x64, 0x00, 0, 0};
    const uint8_t ok[8] = {0x60, 0x17, 0x10, 0x00, 0, 0, 0, 0};
    expect_frame(ask(req), 0x581, ok);
    CHECK_EQ(d.hb_producer_ms, 100);
    /* expedited, size not indicated: the object's own size is used */
    const uint8_t uns[8] = {0x22, 0x65, 0x60, 0x00, 0x88, 0x13, 0, 0};
    const uint8_t ok2[8] = {0x60, 0x65, 0x60, 0x00, 0, 0, 0, 0};
    expect_frame(ask(uns), 0x581, ok2);
    CHECK_EQ(d.fe_window, 5000);
}

static void test_abort_codes(void)
{
    start(&d, &b, 1);
    uint32_t v = 0;
    CHECK_EQ(sdo_read(&d, &b, 0x1234, 0, &v), 0x06020000u);
    CHECK_EQ(sdo_read(&d, &b, 0x1018, 9, &v), 0x06090011u);
    CHECK_EQ(sdo_read(&d, &b, 0x1800, 4, &v), 0x06090011u);
    CHECK_EQ(sdo_write(&d, &b, 0x1234, 0, 0, 4), 0x06020000u);
    CHECK_EQ(sdo_write(&d, &b, 0x6041, 0, 0, 2), 0x06010002u);
    CHECK_EQ(sdo_write(&d, &b, 0x1000, 0, 0, 4), 0x06010002u);
    CHECK_EQ(sdo_read(&d, &b, 0x2101, 0, &v), 0x06010001u);
    CHECK_EQ(sdo_write(&d, &b, 0x1017, 0, 5, 4), 0x06070012u);
    CHECK_EQ(sdo_write(&d, &b, 0x607A, 0, 5, 2), 0x06070013u);
    CHECK_EQ(sdo_write(&d, &b, 0x6065, 0, 50, 4), 0x06090032u);
    CHECK_EQ(sdo_write(&d, &b, 0x6065, 0, 500000, 4), 0x06090031u);
    CHECK_EQ(sdo_write(&d, &b, 0x6060, 0, 7, 1), 0x06090030u);
    CHECK_EQ(sdo_write(&d, &b, 0x605A, 0, 3, 2), 0x06090030u);
    CHECK_EQ(sdo_write(&d, &b, 0x607D, 1, 200000, 4), 0x06090036u);
    CHECK_EQ(sdo_write(&d, &b, 0x2000, 0, 2100, 2), 0x06090036u);
    CHECK_EQ(d.fe_window, 10000);
    CHECK_EQ(d.mode, 8);
    CHECK_EQ(d.cnt.sdo_aborts, 15);
}

static void test_abort_frame_bytes(void)
{
    start(&d, &b, 2);
    const uint8_t req[8] = {0x40, 0x34, 0x12, 0x07, 0, 0, 0, 0};
    const uint8_t want[8] = {0x80, 0x34, 0x12, 0x07, 0x00, 0x00, 0x02, 0x06};
    expect_frame(ask(req), 0x582, want);
}

static void test_bad_command_specifiers(void)
{
    start(&d, &b, 1);
    for (uint8_t ccs = 0; ccs < 8; ccs++) {
        if (ccs == 1 || ccs == 2 || ccs == 4) {
            continue;
        }
        uint8_t req[8] = {(uint8_t)(ccs << 5), 0x00, 0x10, 0x00, 0, 0, 0, 0};
        const uint8_t want[8] = {0x80, 0x00, 0x10, 0x00, 0x01, 0x00, 0x04, 0x05};
        expect_frame(ask(req), 0x581, want);
    }
    /* a client abort needs no answer */
    const uint8_t abort[8] = {0x80, 0x00, 0x10, 0x00, 0, 0, 0, 0};
    board_clear(&b);
    bus_rx(&d, 0x601, 8, abort);
    CHECK_EQ(b.n_tx, 0);
}

static void test_segmented_download_refused(void)
{
    start(&d, &b, 1);
    const uint8_t seg[8] = {0x21, 0x17, 0x10, 0x00, 0x02, 0, 0, 0};
    const uint8_t want[8] = {0x80, 0x17, 0x10, 0x00, 0x00, 0x00, 0x01, 0x06};
    expect_frame(ask(seg), 0x581, want);
    const uint8_t big[8] = {0x21, 0x17, 0x10, 0x00, 0x10, 0, 0, 0};
    const uint8_t want2[8] = {0x80, 0x17, 0x10, 0x00, 0x12, 0x00, 0x07, 0x06};
    expect_frame(ask(big), 0x581, want2);
}

static void test_short_sdo_ignored(void)
{
    start(&d, &b, 1);
    const uint8_t req[8] = {0x40, 0x00, 0x10, 0x00, 0, 0, 0, 0};
    bus_rx(&d, 0x601, 4, req);
    CHECK_EQ(b.n_tx, 0);
    CHECK_EQ(d.cnt.bad_dlc, 1);
    bus_rx(&d, 0x602, 8, req); /* another node's SDO */
    CHECK_EQ(b.n_tx, 0);
}

const unit_case sdo_cases[] = {
    {"identity objects", test_identity},
    {"upload sizes", test_upload_sizes},
    {"download", test_download_and_response},
    {"abort codes", test_abort_codes},
    {"abort frame bytes", test_abort_frame_bytes},
    {"invalid command specifiers", test_bad_command_specifiers},
    {"segmented download refused", test_segmented_download_refused},
    {"short SDO frame ignored", test_short_sdo_ignored},
    {NULL, NULL},
};

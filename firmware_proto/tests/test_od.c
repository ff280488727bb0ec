#include <stddef.h>

#include "board.h"
#include "unit.h"

static void test_table_sorted_unique(void)
{
    for (uint16_t i = 1; i < od_table_count(); i++) {
        const od_entry *a = od_table_at((uint16_t)(i - 1)), *e = od_table_at(i);
        uint32_t ka = ((uint32_t)a->index << 8) | a->sub, ke = ((uint32_t)e->index << 8) | e->sub;
        CHECK(ka < ke);
    }
    CHECK(od_table_at(od_table_count()) == NULL);
}

static void test_table_consistent(void)
{
    drive d;
    board b;
    start(&d, &b, 1);
    for (uint16_t i = 0; i < od_table_count(); i++) {
        const od_entry *e = od_table_at(i);
        CHECK(od_find(e->index, e->sub) == e);
        CHECK(e->low <= e->def && e->def <= e->high);
        if (e->offset != OD_NOSTORE) {
            CHECK(e->offset + od_size(e) <= sizeof(drive));
        }
        if (e->sub == 0 && (e->flags & OD_F_RECORD) && e->offset == OD_NOSTORE) {
            /* "highest sub-index" must name an existing last entry */
            CHECK(od_find(e->index, (uint8_t)e->def) != NULL);
            CHECK(od_find(e->index, (uint8_t)(e->def + 1)) == NULL);
        }
        if (e->access != OD_WO) {
            int64_t want = (e->flags & OD_F_NODEID) ? e->def + 1 : e->def;
            int runtime = e->index == 0x6041 || e->index == 0x1018;
            if (!runtime) {
                CHECK_EQ(od_get(&d, e), want);
            }
        }
    }
}

const unit_case od_cases[] = {
    {"dictionary sorted and unique", test_table_sorted_unique},
    {"dictionary defaults and storage", test_table_consistent},
    {NULL, NULL},
};

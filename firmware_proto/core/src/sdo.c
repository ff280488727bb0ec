/*
 * Expedited SDO server (CiA 301 7.2.4). Segmented and block transfers are
 * refused with an abort: every object in this drive fits in four bytes.
 */
#include "drive.h"

#define SDO_ABORT_CS 0x05040001u
#define SDO_UNSUPPORTED 0x06010000u

static void respond(drive *d, const uint8_t f[8])
{
    drive_send(d, (uint16_t)(0x580u + d->node_id), f, 8);
}

static void abort_with(drive *d, uint16_t index, uint8_t sub, uint32_t code)
{
    uint8_t f[8] = {0x80, (uint8_t)index, (uint8_t)(index >> 8), sub,
                    (uint8_t)code, (uint8_t)(code >> 8), (uint8_t)(code >> 16), (uint8_t)(code >> 24)};
    d->cnt.sdo_aborts++;
    respond(d, f);
}

static void upload(drive *d, uint16_t index, uint8_t sub)
{
    uint8_t val[4];
    uint8_t len = 0;
    uint32_t code = od_read(d, index, sub, val, &len);
    if (code != 0) {
        abort_with(d, index, sub, code);
        return;
    }
    uint8_t f[8] = {(uint8_t)(0x43u | ((4u - len) << 2)), (uint8_t)index, (uint8_t)(index >> 8), sub,
                    val[0], val[1], val[2], val[3]};
    respond(d, f);
}

static void download(drive *d, const uint8_t *r, uint16_t index, uint8_t sub)
{
    bool expedited = (r[0] & 0x02u) != 0;
    bool sized = (r[0] & 0x01u) != 0;
    const od_entry *e = od_find(index, sub);
    uint8_t len;
    if (!expedited) {
        /* Segmented download: refuse, but with the most telling code. */
        uint32_t code = SDO_UNSUPPORTED;
        if (e == NULL) {
            code = od_index_exists(index) ? 0x06090011u : 0x06020000u;
        } else if (e->access == OD_RO || e->access == OD_CONST) {
            code = 0x06010002u;
        } else if (sized) {
            uint32_t n = (uint32_t)r[4] | ((uint32_t)r[5] << 8) | ((uint32_t)r[6] << 16) | ((uint32_t)r[7] << 24);
            if (n != od_size(e)) {
                code = n > od_size(e) ? 0x06070012u : 0x06070013u;
            }
        }
        abort_with(d, index, sub, code);
        return;
    }
    if (sized) {
        len = (uint8_t)(4u - ((r[0] >> 2) & 0x03u));
    } else {
        len = e != NULL ? od_size(e) : 4u; /* size not indicated: the object's own */
    }
    uint32_t code = od_write(d, index, sub, &r[4], len);
    if (code != 0) {
        abort_with(d, index, sub, code);
        return;
    }
    uint8_t f[8] = {0x60, (uint8_t)index, (uint8_t)(index >> 8), sub, 0, 0, 0, 0};
    respond(d, f);
}

void sdo_handle(drive *d, const uint8_t *r, uint8_t dlc)
{
    if (dlc != 8) {
        d->cnt.bad_dlc++;
        return;
    }
    uint16_t index = (uint16_t)(r[1] | (r[2] << 8));
    uint8_t sub = r[3];
    switch (r[0] >> 5) {
    case 1:
        download(d, r, index, sub);
        break;
    case 2:
        upload(d, index, sub);
        break;
    case 4:
        break; /* abort from the client: nothing in flight to cancel */
    default:
        abort_with(d, index, sub, SDO_ABORT_CS);
        break;
    }
}

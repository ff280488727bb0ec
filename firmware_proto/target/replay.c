/*
 * Replays a script in the shared vector format (see vectors/frames.txt) on one
 * drive core and logs, in order, every command and every HAL call the core
 * made. Checks the script's tx and expect lines as tests/test_vectors.c does.
 *
 * Portable C99 with nothing from the C library but memset/memcpy, and no
 * printf/scanf: the host and the Cortex-M4 build parse and print with this
 * same code, so any difference in their logs comes from the core.
 */
#include <stdbool.h>
#include <string.h>

#include "drive.h"
#include "hal.h"
#include "replay.h"

#define LINE_MAX 256u
#define MAX_EVENTS 64u
#define OUT_CAP 4096u

enum ev_kind { EV_TX, EV_PWM, EV_READ, EV_FAULT };

typedef struct event {
    uint8_t kind; /* enum ev_kind */
    uint8_t dlc;
    uint16_t id;
    uint8_t data[8];
    uint32_t value;
} event;

typedef struct outbuf {
    char buf[OUT_CAP];
    size_t len;
    bool stat; /* board_stat instead of board_log */
} outbuf;

typedef struct replay {
    drive d;
    bool have_drive;
    int32_t position; /* what hal_position_read returns */
    event ev[MAX_EVENTS];
    uint32_t n_ev;
    bool ev_overflow;
    event sent[MAX_EVENTS]; /* frames of the last command, for the script's tx lines */
    uint32_t n_sent;
    uint32_t n_matched;
    char in[512];
    size_t in_len;
    size_t in_pos;
    char line[LINE_MAX];
    uint32_t line_no;
    char case_name[48];
    long failures;
    unsigned long checks;
    unsigned long cases;
    outbuf log;
    outbuf st;
} replay;

/* ---------------------------------------------------------------- output -- */

static void out_flush(outbuf *o)
{
    if (o->len > 0u) {
        if (o->stat) {
            board_stat(o->buf, o->len);
        } else {
            board_log(o->buf, o->len);
        }
        o->len = 0;
    }
}

static void out_str(outbuf *o, const char *s)
{
    size_t n = strlen(s);
    if (o->len + n > OUT_CAP) {
        out_flush(o);
    }
    if (n > OUT_CAP) {
        n = OUT_CAP;
    }
    memcpy(&o->buf[o->len], s, n);
    o->len += n;
}

static void out_char(outbuf *o, char c)
{
    char s[2] = {c, '\0'};
    out_str(o, s);
}

static void out_hex(outbuf *o, uint32_t v, unsigned width)
{
    char s[9];
    unsigned n = 0;
    uint32_t t = v;
    do {
        n++;
        t >>= 4;
    } while (t != 0u);
    if (n < width) {
        n = width;
    }
    if (n > 8u) {
        n = 8u;
    }
    s[n] = '\0';
    for (unsigned i = n; i > 0u; i--) {
        s[i - 1u] = "0123456789ABCDEF"[v & 0xFu];
        v >>= 4;
    }
    out_str(o, s);
}

const char *replay_udec(uint32_t v, char buf[REPLAY_UDEC_LEN])
{
    unsigned i = REPLAY_UDEC_LEN - 1u;
    buf[i] = '\0';
    do {
        buf[--i] = (char)('0' + (char)(v % 10u));
        v /= 10u;
    } while (v != 0u && i > 0u);
    return &buf[i];
}

static void out_udec(outbuf *o, uint32_t v)
{
    char s[REPLAY_UDEC_LEN];
    out_str(o, replay_udec(v, s));
}

static void out_sdec(outbuf *o, int32_t v)
{
    if (v < 0) {
        out_char(o, '-');
        out_udec(o, 0u - (uint32_t)v);
    } else {
        out_udec(o, (uint32_t)v);
    }
}

static void out_frame(outbuf *o, const char *what, uint32_t id, const uint8_t *data, uint8_t dlc)
{
    out_str(o, what);
    out_char(o, ' ');
    out_hex(o, id, 3);
    for (uint8_t i = 0; i < dlc; i++) {
        out_char(o, ' ');
        out_hex(o, data[i], 2);
    }
    out_char(o, '\n');
}

static void fail(replay *r, const char *what)
{
    r->failures++;
    out_str(&r->log, "FAIL line ");
    out_udec(&r->log, r->line_no);
    out_str(&r->log, " (case ");
    out_str(&r->log, r->case_name);
    out_str(&r->log, "): ");
    out_str(&r->log, what);
    out_char(&r->log, '\n');
}

/* ------------------------------------------------------------------- HAL -- */

static event *new_event(replay *r, uint8_t kind)
{
    if (r->n_ev >= MAX_EVENTS) {
        r->ev_overflow = true;
        return NULL;
    }
    event *e = &r->ev[r->n_ev++];
    memset(e, 0, sizeof *e);
    e->kind = kind;
    return e;
}

bool hal_can_send(void *hal, uint16_t cob_id, const uint8_t *data, uint8_t dlc)
{
    replay *r = hal;
    if (dlc > 8u) {
        return false;
    }
    event *e = new_event(r, EV_TX);
    if (e == NULL) {
        return false;
    }
    e->id = cob_id;
    e->dlc = dlc;
    if (dlc > 0u) {
        memcpy(e->data, data, dlc);
    }
    return true;
}

void hal_pwm_set_pulse_ns(void *hal, uint32_t pulse_ns)
{
    event *e = new_event(hal, EV_PWM);
    if (e != NULL) {
        e->value = pulse_ns;
    }
}

int32_t hal_position_read(void *hal)
{
    replay *r = hal;
    event *e = new_event(r, EV_READ);
    if (e != NULL) {
        e->value = (uint32_t)r->position;
    }
    return r->position;
}

void hal_fault_output(void *hal, bool active)
{
    event *e = new_event(hal, EV_FAULT);
    if (e != NULL) {
        e->value = active ? 1u : 0u;
    }
}

/* The HAL calls of one command, logged in order; its frames kept for the tx lines. */
static void flush_events(replay *r)
{
    for (uint32_t i = 0; i < r->n_ev; i++) {
        const event *e = &r->ev[i];
        switch (e->kind) {
        case EV_TX:
            out_frame(&r->log, "tx", e->id, e->data, e->dlc);
            r->sent[r->n_sent++] = *e;
            break;
        case EV_PWM:
            out_str(&r->log, "pwm ");
            out_udec(&r->log, e->value);
            out_char(&r->log, '\n');
            break;
        case EV_READ:
            out_str(&r->log, "read ");
            out_sdec(&r->log, (int32_t)e->value);
            out_char(&r->log, '\n');
            break;
        default:
            out_str(&r->log, "fault ");
            out_udec(&r->log, e->value);
            out_char(&r->log, '\n');
            break;
        }
    }
    r->n_ev = 0;
    if (r->ev_overflow) {
        r->ev_overflow = false;
        fail(r, "more HAL calls in one command than the replay records");
    }
}

/* --------------------------------------------------------------- parsing -- */

static bool is_space(char c) { return c == ' ' || c == '\t'; }

/* Next token of *p (advanced past it); NULL at the end of the line. */
static const char *token(const char **p, size_t *len)
{
    const char *s = *p;
    while (is_space(*s)) {
        s++;
    }
    if (*s == '\0') {
        *p = s;
        return NULL;
    }
    const char *t = s;
    while (*s != '\0' && !is_space(*s)) {
        s++;
    }
    *len = (size_t)(s - t);
    *p = s;
    return t;
}

static bool parse_hex(const char *t, size_t n, uint32_t *v)
{
    uint32_t x = 0;
    if (n == 0u || n > 8u) {
        return false;
    }
    for (size_t i = 0; i < n; i++) {
        char c = t[i];
        uint32_t digit;
        if (c >= '0' && c <= '9') {
            digit = (uint32_t)(c - '0');
        } else if (c >= 'a' && c <= 'f') {
            digit = (uint32_t)(c - 'a') + 10u;
        } else if (c >= 'A' && c <= 'F') {
            digit = (uint32_t)(c - 'A') + 10u;
        } else {
            return false;
        }
        x = (x << 4) | digit;
    }
    *v = x;
    return true;
}

static bool parse_dec(const char *t, size_t n, int64_t lo, int64_t hi, int64_t *v)
{
    bool neg = n > 0u && t[0] == '-';
    size_t i = neg ? 1u : 0u;
    int64_t x = 0;
    if (i >= n || n > 11u) {
        return false;
    }
    for (; i < n; i++) {
        if (t[i] < '0' || t[i] > '9') {
            return false;
        }
        x = x * 10 + (t[i] - '0');
    }
    if (neg) {
        x = -x;
    }
    if (x < lo || x > hi) {
        return false;
    }
    *v = x;
    return true;
}

static bool next_hex(const char **p, uint32_t *v)
{
    size_t n = 0;
    const char *t = token(p, &n);
    return t != NULL && parse_hex(t, n, v);
}

static bool next_dec(const char **p, int64_t lo, int64_t hi, int64_t *v)
{
    size_t n = 0;
    const char *t = token(p, &n);
    return t != NULL && parse_dec(t, n, lo, hi, v);
}

static bool at_end(const char **p)
{
    size_t n = 0;
    return token(p, &n) == NULL;
}

/* "ID B0 B1 ..." with at most 8 data bytes. */
static bool parse_frame(const char **p, uint32_t *id, uint8_t data[8], uint8_t *dlc)
{
    if (!next_hex(p, id)) {
        return false;
    }
    *dlc = 0;
    size_t n = 0;
    const char *t;
    while ((t = token(p, &n)) != NULL) {
        uint32_t b;
        if (*dlc >= 8u || n > 2u || !parse_hex(t, n, &b)) {
            return false;
        }
        data[(*dlc)++] = (uint8_t)b;
    }
    return true;
}

/* -------------------------------------------------------------- commands -- */

/* The end of a stat line, after its kind and arguments: instructions, stack bytes. */
static void stat_line(replay *r, uint32_t insns, uint32_t stack)
{
    out_char(&r->st, ' ');
    out_udec(&r->st, insns);
    out_char(&r->st, ' ');
    out_udec(&r->st, stack);
    out_char(&r->st, '\n');
}

/* Before every command but tx: the last one's frames must all have been listed. */
static void drain_check(replay *r)
{
    if (r->n_matched < r->n_sent) {
        r->checks++;
        const event *e = &r->sent[r->n_matched];
        fail(r, "the last command sent a frame the script does not list:");
        out_frame(&r->log, "  unlisted", e->id, e->data, e->dlc);
    }
    r->n_sent = 0;
    r->n_matched = 0;
}

static void cmd_tx(replay *r, const char *p)
{
    uint32_t id;
    uint8_t data[8] = {0};
    uint8_t dlc;
    r->checks++;
    if (!parse_frame(&p, &id, data, &dlc)) {
        fail(r, "bad tx line");
        return;
    }
    if (r->n_matched >= r->n_sent) {
        fail(r, "expected frame was not sent");
        return;
    }
    const event *e = &r->sent[r->n_matched++];
    if (e->id != id || e->dlc != dlc || memcmp(e->data, data, dlc) != 0) {
        fail(r, "frame differs from the tx line");
    }
}

static void cmd_expect(replay *r, const char *p)
{
    uint32_t idx, sub, want;
    r->checks++;
    if (!next_hex(&p, &idx) || !next_hex(&p, &sub) || !next_hex(&p, &want) || !at_end(&p) ||
        idx > 0xFFFFu || sub > 0xFFu) {
        fail(r, "bad expect line");
        return;
    }
    uint8_t out[4] = {0};
    uint8_t len = 0;
    uint32_t code = od_read(&r->d, (uint16_t)idx, (uint8_t)sub, out, &len);
    uint32_t got = (uint32_t)out[0] | ((uint32_t)out[1] << 8) | ((uint32_t)out[2] << 16) | ((uint32_t)out[3] << 24);
    out_str(&r->log, "expect ");
    out_hex(&r->log, idx, 4);
    out_char(&r->log, ' ');
    out_hex(&r->log, sub, 2);
    out_str(&r->log, code == 0u ? " = " : " abort ");
    out_hex(&r->log, code == 0u ? got : code, 1);
    out_char(&r->log, '\n');
    flush_events(r);
    if (code != 0u || got != want) {
        fail(r, "expect: the object does not read as listed");
    }
}

static void command(replay *r, const char *p)
{
    size_t n = 0;
    const char *cmd = token(&p, &n);
    if (cmd == NULL) {
        return;
    }
    if (n == 2u && memcmp(cmd, "tx", 2) == 0) {
        cmd_tx(r, p);
        return;
    }
    drain_check(r);
    if (n == 4u && memcmp(cmd, "case", 4) == 0) {
        size_t len = 0;
        const char *name = token(&p, &len);
        if (name == NULL) {
            fail(r, "case without a name");
            return;
        }
        if (len >= sizeof r->case_name) {
            len = sizeof r->case_name - 1u;
        }
        memcpy(r->case_name, name, len);
        r->case_name[len] = '\0';
        r->cases++;
        out_str(&r->log, "case ");
        out_str(&r->log, r->case_name);
        out_char(&r->log, '\n');
        out_str(&r->st, "c ");
        out_str(&r->st, r->case_name);
        out_char(&r->st, '\n');
        return;
    }
    if (n == 4u && memcmp(cmd, "init", 4) == 0) {
        int64_t node;
        uint32_t serial;
        if (!next_dec(&p, 1, 127, &node) || !next_hex(&p, &serial) || !at_end(&p)) {
            fail(r, "bad init line");
            return;
        }
        r->position = 0;
        out_str(&r->log, "init ");
        out_udec(&r->log, (uint32_t)node);
        out_char(&r->log, ' ');
        out_hex(&r->log, serial, 1);
        out_char(&r->log, '\n');
        uint32_t stack = 0;
        board_call_begin();
        drive_init(&r->d, r, (uint8_t)node, serial);
        uint32_t insns = board_call_end(&stack);
        out_str(&r->st, "i ");
        out_udec(&r->st, (uint32_t)node);
        stat_line(r, insns, stack);
        r->have_drive = true;
        flush_events(r);
        return;
    }
    if (!r->have_drive) {
        fail(r, "command before init");
        return;
    }
    if (n == 3u && memcmp(cmd, "pos", 3) == 0) {
        int64_t v;
        if (!next_dec(&p, INT32_MIN, INT32_MAX, &v) || !at_end(&p)) {
            fail(r, "bad pos line");
            return;
        }
        r->position = (int32_t)v;
        out_str(&r->log, "pos ");
        out_sdec(&r->log, r->position);
        out_char(&r->log, '\n');
    } else if (n == 4u && memcmp(cmd, "time", 4) == 0) {
        int64_t us;
        if (!next_dec(&p, 0, UINT32_MAX, &us) || !at_end(&p)) {
            fail(r, "bad time line");
            return;
        }
        out_str(&r->log, "time ");
        out_udec(&r->log, (uint32_t)us);
        out_char(&r->log, '\n');
        uint32_t stack = 0;
        board_call_begin();
        drive_process(&r->d, (uint32_t)us);
        uint32_t insns = board_call_end(&stack);
        out_str(&r->st, "p ");
        out_udec(&r->st, (uint32_t)us);
        stat_line(r, insns, stack);
        flush_events(r);
    } else if (n == 2u && memcmp(cmd, "rx", 2) == 0) {
        uint32_t id;
        uint8_t data[8] = {0};
        uint8_t dlc;
        if (!parse_frame(&p, &id, data, &dlc)) {
            fail(r, "bad rx line");
            return;
        }
        out_frame(&r->log, "rx", id, data, dlc);
        uint32_t stack = 0;
        board_call_begin();
        drive_rx(&r->d, id, 0, data, dlc);
        uint32_t insns = board_call_end(&stack);
        out_str(&r->st, "r ");
        out_hex(&r->st, id, 3);
        out_char(&r->st, ' ');
        out_udec(&r->st, dlc);
        stat_line(r, insns, stack);
        flush_events(r);
    } else if (n == 6u && memcmp(cmd, "expect", 6) == 0) {
        cmd_expect(r, p);
    } else {
        fail(r, "unknown command");
    }
}

/* One line of the script into r->line (comment cut); false at the end of the script. */
static bool read_line(replay *r, bool *too_long)
{
    size_t len = 0;
    bool any = false;
    bool comment = false;
    *too_long = false;
    for (;;) {
        if (r->in_pos >= r->in_len) {
            r->in_len = board_read(r->in, sizeof r->in);
            r->in_pos = 0;
            if (r->in_len == 0u) {
                r->line[len] = '\0';
                return any;
            }
        }
        char c = r->in[r->in_pos++];
        any = true;
        if (c == '\n') {
            r->line[len] = '\0';
            return true;
        }
        if (c == '#') {
            comment = true;
        }
        if (comment || c == '\r') {
            continue;
        }
        if (len + 1u >= LINE_MAX) {
            *too_long = true;
            continue;
        }
        r->line[len++] = c;
    }
}

static replay the_replay;

long replay_run(void)
{
    replay *r = &the_replay;
    memset(r, 0, sizeof *r);
    r->st.stat = true;
    memcpy(r->case_name, "-", 2);
    bool too_long = false;
    while (read_line(r, &too_long)) {
        r->line_no++;
        if (too_long) {
            fail(r, "line too long");
            continue;
        }
        command(r, r->line);
    }
    drain_check(r);
    out_str(&r->log, "end cases ");
    out_udec(&r->log, (uint32_t)r->cases);
    out_str(&r->log, " checks ");
    out_udec(&r->log, (uint32_t)r->checks);
    out_str(&r->log, " failures ");
    out_udec(&r->log, (uint32_t)r->failures);
    out_char(&r->log, '\n');
    out_flush(&r->log);
    out_flush(&r->st);
    return r->failures;
}

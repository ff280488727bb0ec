/* Replays vectors/frames.txt (the file the Python tests read too). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "board.h"
#include "unit.h"

const char *vectors_path = "vectors/frames.txt";
int vectors_cases;

static drive d;
static board b;
static int line_no;
static char case_name[64];

static void fail(const char *what)
{
    unit_failures++;
    fprintf(stderr, "%s:%d (case %s): %s\n", vectors_path, line_no, case_name, what);
}

static void drain_check(void)
{
    unit_checks++;
    if (board_pending(&b) != 0) {
        const tx_frame *f = board_pop(&b);
        char msg[96];
        snprintf(msg, sizeof msg, "unlisted frame sent: %03X dlc %u", f->id, f->dlc);
        fail(msg);
    }
    board_clear(&b);
}

static int parse_frame(char *rest, uint32_t *id, uint8_t data[8], uint8_t *dlc)
{
    char *tok = strtok(rest, " \t");
    if (tok == NULL) {
        return 0;
    }
    *id = (uint32_t)strtoul(tok, NULL, 16);
    *dlc = 0;
    while ((tok = strtok(NULL, " \t")) != NULL) {
        if (*dlc >= 8) {
            return 0;
        }
        data[(*dlc)++] = (uint8_t)strtoul(tok, NULL, 16);
    }
    return 1;
}

static void tx_line(char *rest)
{
    uint32_t id;
    uint8_t data[8] = {0}, dlc;
    unit_checks++;
    if (!parse_frame(rest, &id, data, &dlc)) {
        fail("bad tx line");
        return;
    }
    const tx_frame *f = board_pop(&b);
    if (f == NULL) {
        fail("expected frame was not sent");
        return;
    }
    if (f->id != id || f->dlc != dlc || memcmp(f->data, data, dlc) != 0) {
        char msg[160];
        int n = snprintf(msg, sizeof msg, "frame differs, sent %03X:", f->id);
        for (int i = 0; i < f->dlc && n < 150; i++) {
            n += snprintf(msg + n, sizeof msg - (size_t)n, " %02X", f->data[i]);
        }
        fail(msg);
    }
}

static void command(char *line)
{
    char *cmd = strtok(line, " \t");
    char *rest = strtok(NULL, "");
    if (cmd == NULL) {
        return;
    }
    if (strcmp(cmd, "tx") == 0) {
        tx_line(rest != NULL ? rest : (char *)"");
        return;
    }
    drain_check();
    if (strcmp(cmd, "case") == 0) {
        snprintf(case_name, sizeof case_name, "%s", rest != NULL ? rest : "?");
        vectors_cases++;
    } else if (strcmp(cmd, "init") == 0 && rest != NULL) {
        unsigned node = 0;
        unsigned long serial = 0;
        sscanf(rest, "%u %lx", &node, &serial);
        memset(&b, 0, sizeof b);
        drive_init(&d, &b, (uint8_t)node, (uint32_t)serial);
    } else if (strcmp(cmd, "pos") == 0 && rest != NULL) {
        b.position = (int32_t)strtol(rest, NULL, 10);
    } else if (strcmp(cmd, "time") == 0 && rest != NULL) {
        drive_process(&d, (uint32_t)strtoul(rest, NULL, 10));
    } else if (strcmp(cmd, "rx") == 0 && rest != NULL) {
        uint32_t id;
        uint8_t data[8] = {0}, dlc;
        if (!parse_frame(rest, &id, data, &dlc)) {
            fail("bad rx line");
            return;
        }
        drive_rx(&d, id, 0, data, dlc);
    } else if (strcmp(cmd, "expect") == 0 && rest != NULL) {
        unsigned idx = 0, sub = 0;
        unsigned long want = 0;
        uint8_t out[4];
        uint8_t len = 0;
        unit_checks++;
        if (sscanf(rest, "%x %x %lx", &idx, &sub, &want) != 3) {
            fail("bad expect line");
            return;
        }
        uint32_t code = od_read(&d, (uint16_t)idx, (uint8_t)sub, out, &len);
        uint32_t got = (uint32_t)out[0] | ((uint32_t)out[1] << 8) | ((uint32_t)out[2] << 16) | ((uint32_t)out[3] << 24);
        if (code != 0 || got != (uint32_t)want) {
            char msg[96];
            snprintf(msg, sizeof msg, "expect %04X:%02X = %lX, got %X (abort %08X)", idx, sub, want, got, code);
            fail(msg);
        }
    } else {
        fail("unknown command");
    }
}

static void test_vectors(void)
{
    FILE *f = fopen(vectors_path, "r");
    CHECK(f != NULL);
    if (f == NULL) {
        return;
    }
    char line[256];
    line_no = 0;
    vectors_cases = 0;
    while (fgets(line, sizeof line, f) != NULL) {
        line_no++;
        char *hash = strchr(line, '#');
        if (hash != NULL) {
            *hash = '\0';
        }
        line[strcspn(line, "\r\n")] = '\0';
        command(line);
    }
    drain_check();
    fclose(f);
    CHECK(vectors_cases >= 8);
}

const unit_case vector_cases[] = {
    {"shared frame vectors", test_vectors},
    {NULL, NULL},
};

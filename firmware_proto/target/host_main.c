/*
 * The host side of the replay: the same replay.c and core, files through stdio,
 * nothing measured. Usage: replay_host SCRIPT LOG [STATS]
 * Exit status: 0 all checks passed, 1 some failed, 2 a file could not be opened.
 */
#include <stdio.h>

#include "replay.h"

static FILE *script_file;
static FILE *log_file;
static FILE *stat_file;

size_t board_read(char *buf, size_t n) { return fread(buf, 1, n, script_file); }

void board_log(const char *s, size_t n) { (void)fwrite(s, 1, n, log_file); }

void board_stat(const char *s, size_t n)
{
    if (stat_file != NULL) {
        (void)fwrite(s, 1, n, stat_file);
    }
}

void board_call_begin(void) {}

uint32_t board_call_end(uint32_t *stack_bytes)
{
    *stack_bytes = 0;
    return 0;
}

int main(int argc, char **argv)
{
    if (argc < 3 || argc > 4) {
        fprintf(stderr, "usage: %s SCRIPT LOG [STATS]\n", argv[0]);
        return 2;
    }
    script_file = fopen(argv[1], "rb");
    log_file = fopen(argv[2], "wb");
    stat_file = argc == 4 ? fopen(argv[3], "wb") : NULL;
    if (script_file == NULL || log_file == NULL || (argc == 4 && stat_file == NULL)) {
        fprintf(stderr, "%s: cannot open the script or an output file\n", argv[0]);
        return 2;
    }
    long failures = replay_run();
    int closed = fclose(log_file);
    if (stat_file != NULL) {
        closed |= fclose(stat_file);
    }
    (void)fclose(script_file);
    if (closed != 0) {
        fprintf(stderr, "%s: writing the log failed\n", argv[0]);
        return 2;
    }
    return failures == 0 ? 0 : 1;
}

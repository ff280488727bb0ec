/*
 * The replayer of the shared frame vectors (vectors/frames.txt format), built
 * twice from the same source: for the host (host_main.c, stdio) and for the
 * emulated Cortex-M4 (board_m4.c, semihosting). It runs the drive core on the
 * script and writes a log of every command and every HAL call the core made,
 * in order; the two logs are compared byte for byte.
 *
 * replay.c implements the drive's HAL (it records into a RAM buffer, flushed
 * after each command, so a measured core call never waits on I/O). A board
 * implements the functions below.
 */
#ifndef STEWART_REPLAY_H
#define STEWART_REPLAY_H

#include <stddef.h>
#include <stdint.h>

/* Up to n bytes of the script into buf; 0 at its end. */
size_t board_read(char *buf, size_t n);
/* The log that is compared between host and target. */
void board_log(const char *s, size_t n);
/* Measurements (target only; the host may drop them). */
void board_stat(const char *s, size_t n);
/* Around every core call: begin, the call, end. end returns the instructions the call
 * took (0 where nothing is measured) and the stack it used below the caller (bytes). */
void board_call_begin(void);
uint32_t board_call_end(uint32_t *stack_bytes);

/* Runs the whole script; returns the number of failed checks (tx and expect lines, and
 * lines it could not read). The stat lines, one per core call:
 *   c NAME                      a case begins
 *   i NODE INSNS STACK          drive_init
 *   p US INSNS STACK            drive_process(US)
 *   r ID DLC INSNS STACK        drive_rx of frame ID (hex) with DLC data bytes
 * INSNS = instructions executed by the call, STACK = bytes of stack it used. */
long replay_run(void);

/* v in decimal, written at the end of buf; returns where it starts (no printf on target). */
#define REPLAY_UDEC_LEN 11u
const char *replay_udec(uint32_t v, char buf[REPLAY_UDEC_LEN]);

#endif

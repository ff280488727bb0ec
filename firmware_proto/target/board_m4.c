/*
 * Cortex-M4 test board for the replay (replay.c + the drive core), run on
 * QEMU's netduinoplus2 (an STM32F405: 1 MB flash at 0x08000000, 128 KB SRAM,
 * 168 MHz). It is the board of an emulator, not of a real drive: files come and
 * go through ARM semihosting (BKPT 0xAB; QEMU: -semihosting-config
 * enable=on,target=native), and the HAL is replay.c's recorder. The command
 * line (semihosting arg=...) is: PROGRAM SCRIPT LOG STATS.
 *
 * Measuring: SysTick counts the core clock, which QEMU derives from its virtual
 * clock; with -icount shift=N every instruction advances that clock by 2^N ns, so
 * SysTick ticks count instructions. The board calibrates the ratio itself (an
 * assembler loop of known length), so nothing here assumes QEMU's clock model.
 * Each core call's stack use is measured by painting the 2 KB below its caller's
 * stack pointer and finding the lowest word the call changed.
 *
 * Integer division by zero traps (CCR.DIV_0_TRP; by default the M4 returns 0), and
 * every fault ends the run with its address. Unaligned accesses stay allowed, as on
 * the real chip: GCC emits unaligned LDR/STR for ARMv7-M itself; the ones that do
 * fault there (LDRD, LDM, STRD, STM) fault in QEMU too.
 */
#include <stdbool.h>
#include <stdint.h>
#include <string.h>

#include "replay.h"

#define REG(addr) (*(volatile uint32_t *)(addr))
#define SYST_CSR REG(0xE000E010u)
#define SYST_RVR REG(0xE000E014u)
#define SYST_CVR REG(0xE000E018u)
#define SCB_CCR REG(0xE000ED14u)
#define SCB_SHCSR REG(0xE000ED24u)
#define SCB_CFSR REG(0xE000ED28u)
#define SCB_HFSR REG(0xE000ED2Cu)
#define SCB_CPACR REG(0xE000ED88u)

#define SYST_COUNTFLAG (1u << 16)
#define SYST_MASK 0x00FFFFFFu
#define CCR_DIV_0_TRP (1u << 4)

#define SEMI_SYS_OPEN 0x01u
#define SEMI_SYS_CLOSE 0x02u
#define SEMI_SYS_WRITE0 0x04u
#define SEMI_SYS_WRITE 0x05u
#define SEMI_SYS_READ 0x06u
#define SEMI_SYS_GET_CMDLINE 0x15u
#define SEMI_SYS_EXIT_EXTENDED 0x20u
#define ADP_STOPPED_APPLICATION_EXIT 0x20026u
#define SEMI_MODE_RB 1u
#define SEMI_MODE_WB 5u

#define EXIT_FILES 2
#define EXIT_FAULT 3
#define EXIT_MEASURE 4

#define STACK_WINDOW 2048u    /* bytes painted below the caller of each core call */
#define STACK_PAINT 0xC5A5C5A5u
#define CAL_SHORT 1000u       /* calibration loops: 2 instructions per iteration */
#define CAL_LONG 11000u

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;

typedef struct m4_board {
    int script_fd;
    int log_fd;
    int stat_fd;
    uint32_t t0;              /* SysTick at the end of board_call_begin */
    uint32_t empty_ticks;     /* a begin/end pair with nothing between */
    uint32_t cal_insns;       /* instructions ... */
    uint32_t cal_ticks;       /* ... and the ticks they took */
    bool calibrated;
    uint32_t caller_sp;       /* stack pointer at the core call */
    uint32_t *paint_low;      /* lowest painted word */
    bool wrapped;             /* a measured window too long for SysTick */
} m4_board;

static m4_board board;

/* ----------------------------------------------------------- semihosting -- */

static int semihost(uint32_t op, const void *arg)
{
    register uint32_t r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return (int)r0;
}

static void say(const char *s) { (void)semihost(SEMI_SYS_WRITE0, s); }

static void say_hex(uint32_t v)
{
    char s[11] = "0x";
    for (unsigned i = 0; i < 8u; i++) {
        s[2u + i] = "0123456789ABCDEF"[(v >> (28u - 4u * i)) & 0xFu];
    }
    s[10] = '\0';
    say(s);
}

static void __attribute__((noreturn)) board_exit(int code)
{
    const uint32_t args[2] = {ADP_STOPPED_APPLICATION_EXIT, (uint32_t)code};
    for (;;) {
        (void)semihost(SEMI_SYS_EXIT_EXTENDED, args);
    }
}

static int semi_open(const char *path, uint32_t mode)
{
    const uint32_t args[3] = {(uint32_t)path, mode, (uint32_t)strlen(path)};
    return semihost(SEMI_SYS_OPEN, args);
}

static void semi_write(int fd, const char *s, size_t n)
{
    const uint32_t args[3] = {(uint32_t)fd, (uint32_t)s, (uint32_t)n};
    if (semihost(SEMI_SYS_WRITE, args) != 0) {
        say("board: semihosting write failed\n");
        board_exit(EXIT_FILES);
    }
}

size_t board_read(char *buf, size_t n)
{
    const uint32_t args[3] = {(uint32_t)board.script_fd, (uint32_t)buf, (uint32_t)n};
    int left = semihost(SEMI_SYS_READ, args); /* bytes not read */
    if (left < 0 || (size_t)left > n) {
        say("board: semihosting read failed\n");
        board_exit(EXIT_FILES);
    }
    return n - (size_t)left;
}

void board_log(const char *s, size_t n) { semi_write(board.log_fd, s, n); }

void board_stat(const char *s, size_t n) { semi_write(board.stat_fd, s, n); }

/* ------------------------------------------------------------- measuring -- */

static uint32_t read_sp(void)
{
    uint32_t sp;
    __asm__ volatile("mov %0, sp" : "=r"(sp));
    return sp;
}

/* Entered by board_call_begin with the caller's stack pointer (bl leaves sp as it was). */
__attribute__((used, noinline, noclone)) static void begin_at(uint32_t caller_sp)
{
    board.caller_sp = caller_sp;
    uintptr_t low_addr = caller_sp - STACK_WINDOW;
    if (low_addr < (uintptr_t)&_ebss) {
        low_addr = (uintptr_t)&_ebss;
    }
    uint32_t *low = (uint32_t *)low_addr;
    board.paint_low = low;
    uint32_t *top = (uint32_t *)(read_sp() - 16u); /* below this function's own frame */
    for (uint32_t *w = low; w < top; w++) {
        *w = STACK_PAINT;
    }
    (void)SYST_CSR; /* clears COUNTFLAG */
    board.t0 = SYST_CVR;
}

__attribute__((naked)) void board_call_begin(void)
{
    __asm__ volatile("mov r0, sp\n\tb.w begin_at\n");
}

static uint32_t ticks_since(uint32_t t0, uint32_t t1, uint32_t csr)
{
    uint32_t d = (t0 - t1) & SYST_MASK; /* a down counter, at most one reload */
    if ((csr & SYST_COUNTFLAG) != 0u && t1 <= t0) {
        board.wrapped = true; /* passed zero and came back below t0: a whole reload or more */
    }
    return d;
}

uint32_t board_call_end(uint32_t *stack_bytes)
{
    uint32_t t1 = SYST_CVR;
    uint32_t csr = SYST_CSR;
    uint32_t d = ticks_since(board.t0, t1, csr);
    uint32_t *w = board.paint_low;
    while (w < (uint32_t *)board.caller_sp && *w == STACK_PAINT) {
        w++;
    }
    /* The bottom word changed: the call went at least the whole window deep. */
    *stack_bytes = w == board.paint_low ? 0xFFFFFFFFu : board.caller_sp - (uint32_t)w;
    if (!board.calibrated) {
        return d;
    }
    d = d > board.empty_ticks ? d - board.empty_ticks : 0u;
    /* instructions = ticks x cal_insns / cal_ticks, rounded */
    return (uint32_t)(((uint64_t)d * board.cal_insns + board.cal_ticks / 2u) / board.cal_ticks);
}

/* Ticks over a loop of exactly 2 x n instructions (subs, bne), plus a few fixed ones. */
static uint32_t __attribute__((noinline)) loop_ticks(uint32_t n)
{
    uint32_t t0 = SYST_CVR;
    __asm__ volatile("1:\n\tsubs %0, %0, #1\n\tbne 1b\n" : "+r"(n) : : "cc");
    uint32_t t1 = SYST_CVR;
    return (t0 - t1) & SYST_MASK;
}

static void calibrate(void)
{
    SYST_RVR = SYST_MASK;
    SYST_CVR = 0u;
    SYST_CSR = 5u; /* processor clock, enabled, no interrupt */
    uint32_t a = loop_ticks(CAL_SHORT);
    uint32_t b = loop_ticks(CAL_LONG);
    board.cal_insns = 2u * (CAL_LONG - CAL_SHORT);
    board.cal_ticks = b - a;
    uint32_t stack = 0;
    board_call_begin();
    board.empty_ticks = board_call_end(&stack);
    board.calibrated = true;
}

static void stat_u32(const char *label, uint32_t v)
{
    char s[REPLAY_UDEC_LEN];
    const char *text = replay_udec(v, s);
    board_stat(label, strlen(label));
    board_stat(text, strlen(text));
}

/* ------------------------------------------------------------------ main -- */

/* The command line split at spaces: PROGRAM SCRIPT LOG STATS. */
static int split_args(char *line, char *argv[], int max)
{
    int n = 0;
    char *p = line;
    while (*p != '\0' && n < max) {
        while (*p == ' ') {
            *p++ = '\0';
        }
        if (*p == '\0') {
            break;
        }
        argv[n++] = p;
        while (*p != '\0' && *p != ' ') {
            p++;
        }
    }
    return n;
}

static char cmdline[512];

int main(void)
{
    uint32_t req[2] = {(uint32_t)cmdline, sizeof cmdline - 1u};
    char *argv[4];
    if (semihost(SEMI_SYS_GET_CMDLINE, req) != 0 || split_args(cmdline, argv, 4) != 4) {
        say("board: semihosting command line must be: PROGRAM SCRIPT LOG STATS\n");
        board_exit(EXIT_FILES);
    }
    board.script_fd = semi_open(argv[1], SEMI_MODE_RB);
    board.log_fd = semi_open(argv[2], SEMI_MODE_WB);
    board.stat_fd = semi_open(argv[3], SEMI_MODE_WB);
    if (board.script_fd < 0 || board.log_fd < 0 || board.stat_fd < 0) {
        say("board: cannot open the script or an output file\n");
        board_exit(EXIT_FILES);
    }
    calibrate();
    stat_u32("cal ", board.cal_insns);
    stat_u32(" ", board.cal_ticks);
    stat_u32(" ", board.empty_ticks);
    board_stat("\n", 1);
    long failures = replay_run();
    stat_u32("wrapped ", board.wrapped ? 1u : 0u);
    board_stat("\n", 1);
    const uint32_t fds[3] = {(uint32_t)board.script_fd, (uint32_t)board.log_fd, (uint32_t)board.stat_fd};
    for (unsigned i = 0; i < 3u; i++) {
        (void)semihost(SEMI_SYS_CLOSE, &fds[i]);
    }
    if (board.wrapped) {
        say("board: a measured call outran the SysTick range\n");
        board_exit(EXIT_MEASURE);
    }
    board_exit(failures == 0 ? 0 : 1);
}

/* --------------------------------------------------------------- startup -- */

__attribute__((used, noinline, noclone)) static void fault_report(const uint32_t *frame)
{
    uint32_t ipsr;
    __asm__ volatile("mrs %0, ipsr" : "=r"(ipsr));
    say("board: fault, exception ");
    say_hex(ipsr & 0x1FFu);
    say(" at pc ");
    say_hex(frame[6]);
    say(" CFSR ");
    say_hex(SCB_CFSR);
    say(" HFSR ");
    say_hex(SCB_HFSR);
    say("\n");
    board_exit(EXIT_FAULT);
}

__attribute__((naked)) static void fault_handler(void)
{
    __asm__ volatile("tst lr, #4\n\tite eq\n\tmrseq r0, msp\n\tmrsne r0, psp\n\tb.w fault_report\n");
}

void reset_handler(void);
void reset_handler(void)
{
#if defined(__ARM_FP)
    SCB_CPACR |= 0xFu << 20; /* CP10, CP11: the FPU, as the hard-float ABI expects */
    __asm__ volatile("dsb\n\tisb\n");
#endif
    SCB_CCR |= CCR_DIV_0_TRP;
    SCB_SHCSR |= 7u << 16; /* MemManage, BusFault, UsageFault handlers of their own */
    /* As addresses: the linker's symbols bound one region, but they are distinct objects to C. */
    const uint32_t *src = &_sidata;
    for (uintptr_t a = (uintptr_t)&_sdata; a < (uintptr_t)&_edata; a += 4u) {
        *(uint32_t *)a = *src++;
    }
    for (uintptr_t a = (uintptr_t)&_sbss; a < (uintptr_t)&_ebss; a += 4u) {
        *(uint32_t *)a = 0u;
    }
    (void)main();
    board_exit(EXIT_FAULT);
}

typedef void (*vector)(void);
__attribute__((section(".isr_vector"), used)) static const vector vectors[16] = {
    (vector)(&_estack), reset_handler, fault_handler, fault_handler, fault_handler, fault_handler,
    fault_handler, 0, 0, 0, 0, fault_handler, fault_handler, 0, fault_handler, fault_handler,
};

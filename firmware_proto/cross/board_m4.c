/*
 * Size probe for a Cortex-M4 (STM32F407-like register map): the HAL on bxCAN
 * mailbox registers, a 32-bit timer compare for the servo pulse, a quadrature
 * encoder timer for the screw, and a GPIO for the fault line, plus a main loop.
 * It links the real core into a real image so the flash/RAM figures are true;
 * clock, pin and CAN bit-timing setup of an actual board are not part of it.
 */
#include <stdint.h>

#include "drive.h"
#include "hal.h"

#define REG(addr) (*(volatile uint32_t *)(addr))
#define CAN1 0x40006400u
#define CAN_TSR REG(CAN1 + 0x008u)
#define CAN_RF0R REG(CAN1 + 0x00Cu)
#define CAN_TI0R REG(CAN1 + 0x180u)
#define CAN_TDT0R REG(CAN1 + 0x184u)
#define CAN_TDL0R REG(CAN1 + 0x188u)
#define CAN_TDH0R REG(CAN1 + 0x18Cu)
#define CAN_RI0R REG(CAN1 + 0x1B0u)
#define CAN_RDT0R REG(CAN1 + 0x1B4u)
#define CAN_RDL0R REG(CAN1 + 0x1B8u)
#define CAN_RDH0R REG(CAN1 + 0x1BCu)
#define TIM2_CCR1 REG(0x40000034u) /* 84 MHz, ARR = 20 ms */
#define TIM5_CNT REG(0x40000C24u)  /* encoder on the screw, 4096 counts/rev */
#define GPIOD_BSRR REG(0x40020C18u)
#define DWT_CYCCNT REG(0xE0001004u) /* 168 MHz core clock */

typedef struct m4_board {
    uint32_t lead_um;
} m4_board;

bool hal_can_send(void *hal, uint16_t cob_id, const uint8_t *data, uint8_t dlc)
{
    (void)hal;
    if ((CAN_TSR & (1u << 26)) == 0u) {
        return false; /* mailbox 0 busy */
    }
    uint8_t b[8] = {0};
    for (uint8_t i = 0; i < dlc && i < 8u; i++) {
        b[i] = data[i];
    }
    CAN_TDT0R = dlc;
    CAN_TDL0R = (uint32_t)b[0] | ((uint32_t)b[1] << 8) | ((uint32_t)b[2] << 16) | ((uint32_t)b[3] << 24);
    CAN_TDH0R = (uint32_t)b[4] | ((uint32_t)b[5] << 8) | ((uint32_t)b[6] << 16) | ((uint32_t)b[7] << 24);
    CAN_TI0R = ((uint32_t)cob_id << 21) | 1u;
    return true;
}

void hal_pwm_set_pulse_ns(void *hal, uint32_t pulse_ns)
{
    (void)hal;
    TIM2_CCR1 = (uint32_t)(((uint64_t)pulse_ns * 84u) / 1000u);
}

int32_t hal_position_read(void *hal)
{
    const m4_board *b = hal;
    return (int32_t)(((int64_t)(int32_t)TIM5_CNT * b->lead_um) / 4096);
}

void hal_fault_output(void *hal, bool active)
{
    (void)hal;
    GPIOD_BSRR = active ? (1u << 12) : (1u << 28);
}

static drive the_drive;
static m4_board the_board = {5000u};

int main(void)
{
    drive_init(&the_drive, &the_board, 1, 0x12345678u);
    uint32_t last = DWT_CYCCNT;
    for (;;) {
        while ((CAN_RF0R & 3u) != 0u) {
            uint32_t ri = CAN_RI0R;
            uint32_t lo = CAN_RDL0R, hi = CAN_RDH0R;
            uint8_t data[8] = {(uint8_t)lo, (uint8_t)(lo >> 8), (uint8_t)(lo >> 16), (uint8_t)(lo >> 24),
                               (uint8_t)hi, (uint8_t)(hi >> 8), (uint8_t)(hi >> 16), (uint8_t)(hi >> 24)};
            uint8_t flags = (uint8_t)(((ri & 4u) ? DRIVE_FRAME_EXT : 0u) | ((ri & 2u) ? DRIVE_FRAME_RTR : 0u));
            drive_rx(&the_drive, ri >> 21, flags, data, (uint8_t)(CAN_RDT0R & 0xFu));
            CAN_RF0R = 1u << 5; /* release FIFO 0 */
        }
        uint32_t now = DWT_CYCCNT;
        uint32_t us = (now - last) / 168u;
        if (us >= 1000u) {
            last += us * 168u;
            drive_process(&the_drive, us);
        }
    }
}

/* Minimal startup: copy .data, zero .bss, vector table with reset. */
extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;

void reset_handler(void);
void reset_handler(void)
{
    uint32_t *src = &_sidata;
    for (uint32_t *dst = &_sdata; dst < &_edata;) {
        *dst++ = *src++;
    }
    for (uint32_t *dst = &_sbss; dst < &_ebss;) {
        *dst++ = 0u;
    }
    (void)main();
    for (;;) {
    }
}

__attribute__((section(".isr_vector"), used)) static void (*const vectors[2])(void) = {
    (void (*)(void))(&_estack), reset_handler};

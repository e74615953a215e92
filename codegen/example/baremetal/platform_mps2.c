/* The example's platform on QEMU's mps2-an500 board (Cortex-M7, ARM's AN500 FPGA image):
 * SysTick at the sample rate, the CMSDK UART0 as the link, semihosting's SYS_EXIT to stop.
 * Register addresses: ARM's AN500 and CMSDK APB UART documentation, QEMU's hw/arm/mps2.c. */
#include "platform.h"

void SysTick_Handler(void);
void *_sbrk(int increment);

#define SYSCLK_HZ 25000000.0 /* the board's (and QEMU's) system clock */

#define SYST_CSR (*(volatile unsigned int *)0xE000E010u)
#define SYST_RVR (*(volatile unsigned int *)0xE000E014u)
#define SYST_CVR (*(volatile unsigned int *)0xE000E018u)
#define UART0_DATA (*(volatile unsigned int *)0x40004000u)
#define UART0_STATE (*(volatile unsigned int *)0x40004004u)
#define UART0_CTRL (*(volatile unsigned int *)0x40004008u)
#define UART0_BAUDDIV (*(volatile unsigned int *)0x40004010u)

/* Set by the SysTick interrupt, cleared by the loop: the one shared variable of the example. */
static volatile unsigned int ticks;

void SysTick_Handler(void) { ticks++; }

void platform_start(double rate_hz)
{
    UART0_BAUDDIV = 16;
    UART0_CTRL = 3; /* transmit and receive enable */
    ticks = 0;
    SYST_RVR = (unsigned int)(SYSCLK_HZ / rate_hz + 0.5) - 1u;
    SYST_CVR = 0;
    SYST_CSR = 7; /* processor clock, interrupt, enable */
}

void platform_wait_for_tick(void)
{
    while (ticks == 0) __asm__ volatile("wfi");
    ticks = 0;
}

unsigned int platform_elapsed(void) { return SYST_RVR - SYST_CVR; }

void platform_send(const void *data, unsigned long size)
{
    const unsigned char *bytes = (const unsigned char *)data;
    unsigned long i;
    for (i = 0; i < size; i++) {
        while (UART0_STATE & 1u) {
        } /* transmit buffer full */
        UART0_DATA = bytes[i];
    }
}

void platform_receive(void *data, unsigned long size)
{
    unsigned char *bytes = (unsigned char *)data;
    unsigned long i;
    for (i = 0; i < size; i++) {
        while (!(UART0_STATE & 2u)) {
        } /* receive buffer empty */
        bytes[i] = (unsigned char)UART0_DATA;
    }
}

/* The heap, as newlib's malloc would grow it: there is none. DAQP's update names malloc on paths
 * that this QP never takes (equality elimination, presolve of binaries), so the linker keeps it;
 * should anything call it, the run stops with a failure instead of allocating. */
void *_sbrk(int increment)
{
    (void)increment;
    platform_stop(3);
    return (void *)0;
}

void platform_stop(int code)
{
    /* SYS_EXIT with ADP_Stopped_ApplicationExit (0x20026) or ADP_Stopped_RunTimeErrorUnknown (0x20023). */
    register unsigned int r0 __asm__("r0") = 0x18u;
    register unsigned int r1 __asm__("r1") = code == 0 ? 0x20026u : 0x20023u;
    __asm__ volatile("bkpt 0xAB" : : "r"(r0), "r"(r1) : "memory");
    for (;;) {
    }
}

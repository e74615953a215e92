/* What the example's loop needs of its platform: a timer at the sample rate, a byte link both ways, an end. */
#ifndef PLATFORM_H
#define PLATFORM_H

/* Start the sample timer at rate_hz. */
void platform_start(double rate_hz);
/* Sleep until the next tick of the sample timer. */
void platform_wait_for_tick(void);
/* Timer counts since the latest tick (0 where there is no timer). Under QEMU with -icount shift=0,sleep=off
 * one count of the 25 MHz SysTick is 40 instructions: the step's instruction count. */
unsigned int platform_elapsed(void);
/* Send `size` bytes of `data` (the actuators' bus, here a serial port). */
void platform_send(const void *data, unsigned long size);
/* Receive `size` bytes into `data`, waiting for them (the sensors' bus, here the same serial port). */
void platform_receive(void *data, unsigned long size);
/* Stop the program with `code` (0: every step succeeded). */
void platform_stop(int code);

#endif

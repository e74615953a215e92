/* The example's platform on the host: no timer (the loop runs flat out), stdin and stdout as the link. */
#include <stdio.h>
#include <stdlib.h>

#include "platform.h"

void platform_start(double rate_hz) { (void)rate_hz; }

void platform_wait_for_tick(void) {}

unsigned int platform_elapsed(void) { return 0; }

void platform_send(const void *data, unsigned long size) { fwrite(data, 1, size, stdout); }

void platform_receive(void *data, unsigned long size)
{
    if (fread(data, 1, size, stdin) != size) platform_stop(4); /* the link closed */
}

void platform_stop(int code)
{
    fflush(stdout);
    exit(code);
}

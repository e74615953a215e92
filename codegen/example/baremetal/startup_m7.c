/* Reset and vector table for the Cortex-M7 (ARMv7-M): copy .data, zero .bss, enable the FPU, run main. */
extern unsigned int _sidata, _sdata, _edata, _sbss, _ebss, _estack;
extern int main(void);
void Reset_Handler(void);
void Default_Handler(void);
void SysTick_Handler(void);

#define CPACR (*(volatile unsigned int *)0xE000ED88u)

/* The initial stack pointer, then the handlers of the exceptions 1 to 15. */
struct vector_table {
    unsigned int *initial_sp;
    void (*handlers[15])(void);
};

__attribute__((section(".isr_vector"), used)) static const struct vector_table vectors = {
    &_estack,
    {Reset_Handler, Default_Handler, Default_Handler, Default_Handler, Default_Handler, Default_Handler, 0, 0, 0, 0,
     Default_Handler, Default_Handler, 0, Default_Handler, SysTick_Handler},
};

void Reset_Handler(void)
{
    unsigned int *src = &_sidata, *dst = &_sdata;
    while (dst < &_edata) *dst++ = *src++;
    for (dst = &_sbss; dst < &_ebss;) *dst++ = 0;
    CPACR |= 0xFu << 20; /* CP10 and CP11: full access to the FPU */
    __asm__ volatile("dsb\n\tisb");
    main();
    for (;;) {
    }
}

void Default_Handler(void)
{
    for (;;) {
    }
}

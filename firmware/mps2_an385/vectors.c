/* The Cortex-M3 vector table of a semihosted test program on mps2-an385: the initial
 * stack pointer and the reset vector, newlib's crt0 entry (_start). Nothing else: a fault
 * in a test program stops it (QEMU reports the lockup and the host's timeout ends it). */
extern void _start(void);
extern char __stack[];

__attribute__((section(".vectors"), used)) void *const tl_vectors[2] = {
    __stack, (void *)_start,
};

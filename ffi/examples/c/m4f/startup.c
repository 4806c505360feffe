/* Bare-metal start-up for the example on a Cortex-M4F (QEMU mps2-an386): the vector table,
 * the FPU switched on before any floating-point code, .bss zeroed, newlib's semihosting
 * stdio (librdimon) opened, main() run, and its return value passed to the host as the
 * exit code (semihosting SYS_EXIT_EXTENDED). .data needs no copy: it is linked at its
 * run address in RAM, where the loader puts it (link.ld). */
#include <stdint.h>

extern int main(void);
extern void initialise_monitor_handles(void);
extern uint32_t __bss_start__, __bss_end__, __stack_top;

/* The stack's free part is painted with this word (TRAJ_MEASURE builds of the example). */
#define PAINT 0x5AFEC0DEu

extern void *sbrk(int increment);

/* The lowest painted word: above newlib's heap (its stdio buffers) as it was when painted. */
static uint32_t *paint_floor;

/* Paints the free stack: from above the heap up to the current frame, minus a margin for
 * this call. */
__attribute__((noinline)) void traj_example_stack_paint(void) {
  uint32_t sp;
  __asm__ volatile("mov %0, sp" : "=r"(sp));
  paint_floor = (uint32_t *)(((uint32_t)sbrk(0) + 4096u) & ~3u);
  for (uint32_t *p = paint_floor; (uint32_t)p < sp - 256; p++) *p = PAINT;
}

/* Bytes of stack in use at the deepest point since the last paint (main's frame and the
 * start-up's included): from the lowest overwritten word to the top. */
unsigned long traj_example_stack_used(void) {
  uint32_t *p = paint_floor;
  while (p < &__stack_top && *p == PAINT) p++;
  return (unsigned long)((uint8_t *)&__stack_top - (uint8_t *)p);
}

/* Semihosting call `op` with argument block `arg` (BKPT 0xAB). */
static uint32_t semihost(uint32_t op, const void *arg) {
  register uint32_t r0 __asm__("r0") = op;
  register const void *r1 __asm__("r1") = arg;
  __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
  return r0;
}

/* Ends the run with `code` as QEMU's exit status. */
void _exit(int code) {
  const uint32_t block[2] = {0x20026 /* ADP_Stopped_ApplicationExit */, (uint32_t)code};
  semihost(0x20 /* SYS_EXIT_EXTENDED */, block);
  for (;;) {
  }
}

void reset_handler(void) {
  /* CPACR: full access to CP10 and CP11 (the FPU). */
  *(volatile uint32_t *)0xE000ED88 |= 0xFu << 20;
  __asm__ volatile("dsb\n\tisb" ::: "memory");
  for (uint32_t *p = &__bss_start__; p < &__bss_end__; p++) *p = 0;
  initialise_monitor_handles();
  _exit(main());
}

/* A fault is a bug: it ends the run with exit code 6, the firmware's code for a panic. */
static void fault_handler(void) { _exit(6); }

__attribute__((section(".vectors"), used)) static const void *const vectors[16] = {
    &__stack_top, reset_handler, fault_handler, fault_handler, fault_handler, fault_handler, fault_handler,
};

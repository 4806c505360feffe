/* load -> sample -> check -> refine through the traj C interface (include/traj.h).
 *
 * The same source runs on a host (gcc) and on a Cortex-M4F (arm-none-eabi-gcc, under QEMU
 * mps2-an386, output through semihosting). It does what the Rust firmware (firmware-demo)
 * does, with the same seed and the shipped model's f16 weights, and prints the same lines,
 * so the two can be compared bit for bit (`cargo xtask c-example`):
 *
 *   1. three unconditioned guesses (the few-step sampler, 39 evaluations each), each
 *      checked (DRN) and refined keeping its ends after uniform node times;
 *   2. three guesses for a departure on 2005-08-15 and 200 days of flight (20 evaluations
 *      each), checked (DRN, misses) and refined with their ends on Earth and Mars.
 *
 * Line formats (floating-point values also as their IEEE 754 bits, which is what is
 * compared; `checksum` is FNV-1a over the 5 x 64 values' bits):
 *   mode: <few-step | conditioned DATE TOF_DAYS>
 *   traj J: drn D bits B checksum C evaluations E
 *   guess J: earth_miss_km D bits B mars_miss_km D bits B tof_error_s D bits B
 *   refine J: STATUS iterations I initial_drn D bits B drn D bits B node 0 checksum C times T
 *   done: exit 0
 *
 * Every buffer is static: no heap is used by traj.
 *
 * Built with -DTRAJ_MEASURE (M4F only: `cargo xtask c-example --count`), each traj_* call
 * is wrapped in MEASURE: the stack is painted before it and its high-water mark printed
 * after it ("cost NAME: stack N bytes"), and traj_example_mark() is called on both sides,
 * which the instruction-counting QEMU plugin (firmware-demo/tools/insn-count.c) watches. */
#include <inttypes.h>
#include <stdio.h>
#include <string.h>

#include "traj.h"

/* A phase boundary for the instruction-counting plugin; a few instructions otherwise. */
__attribute__((noinline, used)) void traj_example_mark(void) { __asm__ volatile("" ::: "memory"); }

#ifdef TRAJ_MEASURE
/* m4f/startup.c: paint the free stack, and the bytes of it used since. */
void traj_example_stack_paint(void);
unsigned long traj_example_stack_used(void);
#define MEASURE(name, call)                                                                    \
  do {                                                                                         \
    traj_example_stack_paint();                                                                \
    traj_example_mark();                                                                       \
    s = (call);                                                                                \
    traj_example_mark();                                                                       \
    printf("cost %s: stack %lu bytes\n", name, traj_example_stack_used());                     \
  } while (0)
#else
#define MEASURE(name, call) (s = (call))
#endif

/* The weight file, embedded by weights.S (16-byte aligned). */
extern const uint8_t traj_weights[];
extern const uint8_t traj_weights_end[];

/* The firmware's seed (firmware-demo/src/config.rs) and guesses per mode. */
#define SEED UINT64_C(20260613)
#define COUNT 3

static float scratch[TRAJ_SCRATCH_LEN_NGF8];
static double work[TRAJ_WORKSPACE_LEN];
static traj_trajectory traj;

/* Printed with %llx: newlib and glibc agree on unsigned long long, not on uint64_t. */
typedef unsigned long long u64;

static u64 bits(double v) {
  uint64_t b;
  memcpy(&b, &v, sizeof b);
  return (u64)b;
}

/* FNV-1a (64-bit) over each value's bits as 8 little-endian bytes, rows t, x, y, vx, vy. */
static u64 checksum(const traj_trajectory *t) {
  const double *rows[5] = {t->t_s, t->x_km, t->y_km, t->vx_km_s, t->vy_km_s};
  uint64_t h = UINT64_C(0xCBF29CE484222325);
  for (int r = 0; r < 5; r++) {
    for (int k = 0; k < TRAJ_NODES; k++) {
      u64 b = bits(rows[r][k]);
      for (int i = 0; i < 8; i++) {
        h ^= (b >> (8 * i)) & 0xFF;
        h *= UINT64_C(0x00000100000001B3);
      }
    }
  }
  return (u64)h;
}

/* The firmware's name for a refinement status. */
static const char *status_name(traj_status s) {
  switch (s) {
  case TRAJ_OK: return "converged";
  case TRAJ_ERR_NOT_CONVERGED: return "NotConverged";
  case TRAJ_ERR_SINGULAR: return "Singular";
  default: return "Refused";
  }
}

static int fail(const char *what, traj_status s) {
  printf("failed: %s: %s (status %" PRIu32 ")\n", what, traj_error_message(s), (uint32_t)s);
  return 1;
}

static void print_refine(int j, traj_status s, const traj_refine_outcome *o, const char *times) {
  printf("refine %d: %s iterations %" PRIu32 " initial_drn %.17g bits 0x%016llx"
         " drn %.17g bits 0x%016llx node 0 checksum 0x%016llx times %s\n",
         j, status_name(s), o->iterations, o->initial_drn, bits(o->initial_drn), o->drn,
         bits(o->drn), checksum(&traj), times);
}

int main(void) {
  traj_model model;
  size_t len = (size_t)(traj_weights_end - traj_weights);
  traj_status s;
  /* The baseline: what the example itself (main's frame, start-up) holds on the stack. */
  MEASURE("(none: the example's own frame)", TRAJ_OK);
  MEASURE("traj_model_init", traj_model_init(&model, traj_weights, len));
  if (s != TRAJ_OK) return fail("weights", s);
  printf("weights: %lu bytes, crc32 0x%08" PRIx32 ", ngf %" PRIu32 ", nodes %" PRIu32
         ", train_steps %llu; traj-ffi 0x%06" PRIx32 "\n",
         (unsigned long)len, model.crc32, model.ngf, model.nodes, (u64)model.train_steps, traj_version());
  size_t need = traj_sampler_scratch_len(&model, TRAJ_METHOD_FEW_STEP);
  if (need == 0 || need > TRAJ_SCRATCH_LEN_NGF8) return fail("scratch size", TRAJ_ERR_BUFFER_TOO_SMALL);

  printf("mode: few-step\n");
  for (int j = 0; j < COUNT; j++) {
    traj_sample_stats stats;
    double drn;
    traj_refine_outcome outcome;
    MEASURE("traj_sample", traj_sample(&model, TRAJ_METHOD_FEW_STEP, SEED, (uint64_t)j, scratch, need, &traj, &stats));
    if (s != TRAJ_OK) return fail("sample", s);
    MEASURE("traj_drn", traj_drn(&traj, &drn));
    if (s != TRAJ_OK) return fail("drn", s);
    printf("traj %d: drn %.17g bits 0x%016llx checksum 0x%016llx evaluations %llu\n",
           j, drn, bits(drn), checksum(&traj), (u64)stats.evaluations);
    bool uniform;
    MEASURE("traj_make_node_times_uniform", traj_make_node_times_uniform(&traj, &uniform));
    MEASURE("traj_refine_keep_endpoints", traj_refine_keep_endpoints(&traj, work, TRAJ_WORKSPACE_LEN, &outcome));
    print_refine(j, s, &outcome, uniform ? "uniform" : "kept");
  }

  traj_condition condition;
  s = traj_mjd2000(2005, 8, 15, 0, 0, 0.0, &condition.depart_mjd2000);
  if (s != TRAJ_OK) return fail("date", s);
  condition.tof_s = 200.0 * 86400.0;
  condition.ends = 2; /* Earth at departure and Mars at arrival */
  printf("mode: conditioned 2005-08-15 200\n");
  for (int j = 0; j < COUNT; j++) {
    traj_sample_stats stats;
    double drn;
    traj_misses misses;
    traj_refine_outcome outcome;
    MEASURE("traj_sample_conditioned", traj_sample_conditioned(&model, TRAJ_METHOD_FEW_STEP, &condition, SEED,
                                                         (uint64_t)j, scratch, need, &traj, &stats));
    if (s != TRAJ_OK) return fail("sample", s);
    MEASURE("traj_drn", traj_drn(&traj, &drn));
    if (s != TRAJ_OK) return fail("drn", s);
    printf("traj %d: drn %.17g bits 0x%016llx checksum 0x%016llx evaluations %llu\n",
           j, drn, bits(drn), checksum(&traj), (u64)stats.evaluations);
    MEASURE("traj_miss_distances", traj_miss_distances(&traj, &condition, &misses));
    if (s != TRAJ_OK) return fail("misses", s);
    printf("guess %d: earth_miss_km %.17g bits 0x%016llx mars_miss_km %.17g bits 0x%016llx"
           " tof_error_s %.17g bits 0x%016llx\n",
           j, misses.earth_km, bits(misses.earth_km), misses.mars_km, bits(misses.mars_km),
           misses.tof_error_s, bits(misses.tof_error_s));
    MEASURE("traj_refine_ephemeris", traj_refine_ephemeris(&traj, condition.depart_mjd2000, condition.tof_s, work,
                                                         TRAJ_WORKSPACE_LEN, &outcome));
    print_refine(j, s, &outcome, "ephemeris");
  }
  printf("done: exit 0\n");
  return 0;
}

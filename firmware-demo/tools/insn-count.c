/*
 * insn-count: a QEMU TCG plugin (plugin API v1, QEMU 7.2) that counts every guest instruction
 * executed, exactly (an inline add per instruction, no callback), and snapshots the count each
 * time the instruction at address `mark` executes (the firmware's `traj_fw_mark`).
 *
 *   gcc -shared -fPIC -O2 -o insn-count.so insn-count.c
 *   qemu-system-arm ... -plugin ./insn-count.so,mark=0x1234 -d plugin -kernel ELF
 *
 * Prints "mark <k> <count>" for each mark passed and "total <count>" at exit (stderr, via -d
 * plugin). With `profile=FILE` it also writes "<tb address> <instructions>" per translation
 * block to FILE (counted per block entry, so a block left early by an exception counts whole:
 * good for a profile, not exact); tools/profile.py sums them per function. Debian's qemu-system-arm ships no qemu-plugin.h, so the few declarations used are
 * written out below, as in QEMU 7.2's include/qemu/qemu-plugin.h (API version 1).
 */
#include <inttypes.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef uint64_t qemu_plugin_id_t;
typedef struct qemu_info_t qemu_info_t;
struct qemu_plugin_tb;
struct qemu_plugin_insn;
enum qemu_plugin_op { QEMU_PLUGIN_INLINE_ADD_U64 };
enum qemu_plugin_cb_flags { QEMU_PLUGIN_CB_NO_REGS, QEMU_PLUGIN_CB_R_REGS, QEMU_PLUGIN_CB_RW_REGS };
typedef void (*qemu_plugin_vcpu_tb_trans_cb_t)(qemu_plugin_id_t id, struct qemu_plugin_tb *tb);
typedef void (*qemu_plugin_vcpu_udata_cb_t)(unsigned int vcpu_index, void *userdata);
typedef void (*qemu_plugin_udata_cb_t)(qemu_plugin_id_t id, void *userdata);
void qemu_plugin_register_vcpu_tb_trans_cb(qemu_plugin_id_t id, qemu_plugin_vcpu_tb_trans_cb_t cb);
size_t qemu_plugin_tb_n_insns(const struct qemu_plugin_tb *tb);
struct qemu_plugin_insn *qemu_plugin_tb_get_insn(const struct qemu_plugin_tb *tb, size_t idx);
uint64_t qemu_plugin_insn_vaddr(const struct qemu_plugin_insn *insn);
uint64_t qemu_plugin_tb_vaddr(const struct qemu_plugin_tb *tb);
void qemu_plugin_register_vcpu_tb_exec_inline(struct qemu_plugin_tb *tb, enum qemu_plugin_op op, void *ptr,
                                              uint64_t imm);
void qemu_plugin_register_vcpu_insn_exec_inline(struct qemu_plugin_insn *insn, enum qemu_plugin_op op,
                                                void *ptr, uint64_t imm);
void qemu_plugin_register_vcpu_insn_exec_cb(struct qemu_plugin_insn *insn, qemu_plugin_vcpu_udata_cb_t cb,
                                            enum qemu_plugin_cb_flags flags, void *userdata);
void qemu_plugin_register_atexit_cb(qemu_plugin_id_t id, qemu_plugin_udata_cb_t cb, void *userdata);
void qemu_plugin_outs(const char *string);

__attribute__((visibility("default"))) int qemu_plugin_version = 1;

static uint64_t count;       /* instructions executed so far (one vCPU: no race) */
static uint64_t mark_addr;   /* address of the mark instruction (0: none) */
static uint64_t marks[4096]; /* the count at each mark, in order */
static size_t n_marks;
static const char *profile_path;        /* profile=FILE, or NULL */
static struct block { uint64_t vaddr, count; } *blocks;
static size_t n_blocks;
#define MAX_BLOCKS (1u << 20)

static void on_mark(unsigned int vcpu, void *userdata) {
    (void)vcpu; (void)userdata;
    if (n_marks < sizeof marks / sizeof marks[0]) marks[n_marks++] = count;
}

static void tb_trans(qemu_plugin_id_t id, struct qemu_plugin_tb *tb) {
    (void)id;
    if (blocks && n_blocks < MAX_BLOCKS) {
        struct block *b = &blocks[n_blocks++];
        b->vaddr = qemu_plugin_tb_vaddr(tb);
        qemu_plugin_register_vcpu_tb_exec_inline(tb, QEMU_PLUGIN_INLINE_ADD_U64, &b->count,
                                                 qemu_plugin_tb_n_insns(tb));
    }
    for (size_t i = 0; i < qemu_plugin_tb_n_insns(tb); i++) {
        struct qemu_plugin_insn *insn = qemu_plugin_tb_get_insn(tb, i);
        qemu_plugin_register_vcpu_insn_exec_inline(insn, QEMU_PLUGIN_INLINE_ADD_U64, &count, 1);
        if (mark_addr && qemu_plugin_insn_vaddr(insn) == mark_addr)
            qemu_plugin_register_vcpu_insn_exec_cb(insn, on_mark, QEMU_PLUGIN_CB_NO_REGS, NULL);
    }
}

static void at_exit(qemu_plugin_id_t id, void *userdata) {
    (void)id; (void)userdata;
    char line[64];
    for (size_t k = 0; k < n_marks; k++) {
        snprintf(line, sizeof line, "mark %zu %" PRIu64 "\n", k, marks[k]);
        qemu_plugin_outs(line);
    }
    snprintf(line, sizeof line, "total %" PRIu64 "\n", count);
    qemu_plugin_outs(line);
    FILE *f = profile_path ? fopen(profile_path, "w") : NULL;
    for (size_t k = 0; f && k < n_blocks; k++)
        if (blocks[k].count) fprintf(f, "%" PRIx64 " %" PRIu64 "\n", blocks[k].vaddr, blocks[k].count);
    if (f) fclose(f);
}

__attribute__((visibility("default"))) int qemu_plugin_install(qemu_plugin_id_t id, const qemu_info_t *info,
                                                               int argc, char **argv) {
    (void)info;
    for (int i = 0; i < argc; i++)
        if (strncmp(argv[i], "mark=", 5) == 0) mark_addr = strtoull(argv[i] + 5, NULL, 0) & ~1ull;
        else if (strncmp(argv[i], "profile=", 8) == 0) profile_path = strdup(argv[i] + 8); /* argv is freed */
    /* Allocated once: records must not move, QEMU keeps pointers to their counters. */
    if (profile_path) blocks = calloc(MAX_BLOCKS, sizeof *blocks);
    qemu_plugin_register_vcpu_tb_trans_cb(id, tb_trans);
    qemu_plugin_register_atexit_cb(id, at_exit, NULL);
    return 0;
}

/* quadopt's QEMU TCG plugin: exact guest instruction counts of probe windows.
 *
 * Every translated guest instruction adds 1 to a counter (an inline add, no callback); only the
 * instructions at the two probe addresses get a callback, which snapshots the counter. A window
 * runs from the first instruction of `start` up to, not including, the first instruction of
 * `stop`, and each window's count is one line of the file `out` (in execution order), so a single
 * emulator run measures every case of a test table.
 *
 *   qemu-system-arm ... -plugin libinsn.so,start=0xADDR,stop=0xADDR,out=FILE -kernel fw.elf
 *
 * Written against the QEMU plugin API version 1 (QEMU 7.2). Debian ships no qemu-plugin.h, so the
 * few declarations used are repeated below, exactly as that header has them.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef uint64_t qemu_plugin_id_t;
typedef struct qemu_info_t qemu_info_t;
struct qemu_plugin_tb;
struct qemu_plugin_insn;
enum qemu_plugin_cb_flags { QEMU_PLUGIN_CB_NO_REGS, QEMU_PLUGIN_CB_R_REGS, QEMU_PLUGIN_CB_RW_REGS };
enum qemu_plugin_op { QEMU_PLUGIN_INLINE_ADD_U64 };
typedef void (*qemu_plugin_vcpu_udata_cb_t)(unsigned int vcpu_index, void *userdata);
typedef void (*qemu_plugin_vcpu_tb_trans_cb_t)(qemu_plugin_id_t id, struct qemu_plugin_tb *tb);
typedef void (*qemu_plugin_udata_cb_t)(qemu_plugin_id_t id, void *userdata);

void qemu_plugin_register_vcpu_tb_trans_cb(qemu_plugin_id_t id, qemu_plugin_vcpu_tb_trans_cb_t cb);
void qemu_plugin_register_vcpu_insn_exec_cb(struct qemu_plugin_insn *insn, qemu_plugin_vcpu_udata_cb_t cb,
                                            enum qemu_plugin_cb_flags flags, void *userdata);
void qemu_plugin_register_vcpu_insn_exec_inline(struct qemu_plugin_insn *insn, enum qemu_plugin_op op,
                                                void *ptr, uint64_t imm);
size_t qemu_plugin_tb_n_insns(const struct qemu_plugin_tb *tb);
struct qemu_plugin_insn *qemu_plugin_tb_get_insn(const struct qemu_plugin_tb *tb, size_t idx);
uint64_t qemu_plugin_insn_vaddr(const struct qemu_plugin_insn *insn);
void qemu_plugin_register_atexit_cb(qemu_plugin_id_t id, qemu_plugin_udata_cb_t cb, void *userdata);
void qemu_plugin_outs(const char *string);

__attribute__((visibility("default"))) int qemu_plugin_version = 1;

static uint64_t start_pc = UINT64_MAX, stop_pc = UINT64_MAX;
static uint64_t executed;          /* instructions executed so far (inline add) */
static uint64_t window_start;      /* `executed` when the open window began */
static int window_open;
static uint64_t windows, window_max;
static FILE *out;

static void at_start(unsigned int vcpu, void *ud) {
  (void)vcpu; (void)ud;
  window_start = executed;
  window_open = 1;
}

static void at_stop(unsigned int vcpu, void *ud) {
  uint64_t n;
  (void)vcpu; (void)ud;
  if (!window_open) return;
  window_open = 0;
  n = executed - window_start;
  windows++;
  if (n > window_max) window_max = n;
  if (out) fprintf(out, "%llu\n", (unsigned long long)n);
}

static void on_translate(qemu_plugin_id_t id, struct qemu_plugin_tb *tb) {
  size_t i, n = qemu_plugin_tb_n_insns(tb);
  (void)id;
  for (i = 0; i < n; i++) {
    struct qemu_plugin_insn *insn = qemu_plugin_tb_get_insn(tb, i);
    uint64_t pc = qemu_plugin_insn_vaddr(insn);
    /* both probes snapshot at the same point relative to their own instruction's add, so a
       window counts the instructions in [start, stop) whatever order QEMU runs them in */
    if (pc == start_pc) qemu_plugin_register_vcpu_insn_exec_cb(insn, at_start, QEMU_PLUGIN_CB_NO_REGS, NULL);
    if (pc == stop_pc) qemu_plugin_register_vcpu_insn_exec_cb(insn, at_stop, QEMU_PLUGIN_CB_NO_REGS, NULL);
    qemu_plugin_register_vcpu_insn_exec_inline(insn, QEMU_PLUGIN_INLINE_ADD_U64, &executed, 1);
  }
}

static void at_exit(qemu_plugin_id_t id, void *ud) {
  char line[160];
  (void)id; (void)ud;
  if (out) fclose(out);
  snprintf(line, sizeof line, "insn_windows: %llu windows, max %llu, total executed %llu\n",
           (unsigned long long)windows, (unsigned long long)window_max, (unsigned long long)executed);
  qemu_plugin_outs(line);
}

__attribute__((visibility("default")))
int qemu_plugin_install(qemu_plugin_id_t id, const qemu_info_t *info, int argc, char **argv) {
  int i;
  (void)info;
  for (i = 0; i < argc; i++) {
    /* Thumb addresses from nm carry bit 0; the instruction address does not */
    if (!strncmp(argv[i], "start=", 6)) start_pc = strtoull(argv[i] + 6, NULL, 0) & ~1ull;
    else if (!strncmp(argv[i], "stop=", 5)) stop_pc = strtoull(argv[i] + 5, NULL, 0) & ~1ull;
    else if (!strncmp(argv[i], "out=", 4)) {
      out = fopen(argv[i] + 4, "w");
      if (!out) return -1;
    } else {
      return -1; /* unknown argument: refuse to load rather than count the wrong thing */
    }
  }
  if (start_pc == UINT64_MAX || stop_pc == UINT64_MAX) return -1;
  qemu_plugin_register_vcpu_tb_trans_cb(id, on_translate);
  qemu_plugin_register_atexit_cb(id, at_exit, NULL);
  return 0;
}

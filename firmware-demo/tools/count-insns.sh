#!/usr/bin/env bash
# Counts the instructions the firmware executes under QEMU, per phase, with the insn-count
# TCG plugin (insn-count.c beside this script), and prints them with instructions per FLOP
# and the implied time on a 168 MHz Cortex-M4F at one instruction per cycle (an estimate:
# real M4F code takes more than one cycle for loads, branches and f32 divides, and flash wait
# states add more).
#
#   firmware-demo/tools/count-insns.sh [--full | --low-thrust | --low-thrust-model] [ELF]
#
# `--low-thrust` (`cargo xtask fw --count --low-thrust`) counts the low-thrust build instead (the
# `low-thrust` feature: pykep's case A solved from the stored costate guess, src/run_low_thrust.rs),
# whose two marks bracket the solve. `--low-thrust-model` counts the low-thrust model build (the
# `low-thrust-model` feature, src/run_low_thrust_model.rs): its three marks bracket the guess
# sampled from the embedded model and the solve from it.
# Builds the firmware (release; `--full`: with the `full-schedule` feature) unless an ELF is
# given, builds the plugin with gcc, runs QEMU with `-plugin insn-count.so,mark=<address of
# traj_fw_mark>`. The firmware passes its marks in a fixed order (src/run.rs): before the score
# probe, after it, then per trajectory before sampling, after sampling, after the DRN, before
# the refinement and after it, and once at the end. The evaluations per trajectory follow src/config.rs's sampler: 39
# (few-step) or 1,736 (full) for the shipped weights' 347 levels, and 20 or 3,471 in the conditioned mode
# (TRAJ_DEPART and TRAJ_TOF_DAYS set: `cargo xtask fw --count --depart D --tof-days T`; the
# few-step sampler holds the ends with the end shift, the full schedule with guidance, which adds
# one evaluation per evaluation); pass EVALS=N to override. TRAJ_WEIGHTS=FILE.trajw embeds other
# weights (`cargo xtask fw --count --weights FILE`, which also sets FLOPS for their network).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
fw="$(dirname "$here")"
full=0
lowthrust=0
if [[ "${1:-}" == "--full" ]]; then full=1; shift; fi
lowthrustmodel=0
if [[ "${1:-}" == "--low-thrust" ]]; then lowthrust=1; shift; fi
if [[ "${1:-}" == "--low-thrust-model" ]]; then lowthrustmodel=1; shift; fi
elf="${1:-}"
if [[ -z "$elf" ]]; then
    features=()
    if [[ $full == 1 ]]; then features=(--features full-schedule); fi
    if [[ $lowthrust == 1 ]]; then features=(--features low-thrust); fi
    if [[ $lowthrustmodel == 1 ]]; then features=(--features low-thrust-model); fi
    (cd "$fw" && cargo build --release "${features[@]}")
    elf="$fw/target/thumbv7em-none-eabihf/release/firmware-demo"
fi
if [[ -n "${TRAJ_DEPART:-}${TRAJ_TOF_DAYS:-}" ]]; then
    evals="${EVALS:-$([[ $full == 1 ]] && echo 3471 || echo 20)}"
else
    evals="${EVALS:-$([[ $full == 1 ]] && echo 1736 || echo 39)}"
fi
# Dense FLOPs of one forward (multiply-adds x 2), Ncsnv2::dense_flops(ngf, n) of the embedded
# network: `cargo xtask fw --count` passes FLOPS from the weights' header; the default is the
# shipped model's (ngf 8, 64 nodes).
flops="${FLOPS:-29073408}"
mhz=168

llvm_bin="$(dirname "$(ls ~/.rustup/toolchains/*/lib/rustlib/*/bin/llvm-nm | head -1)")"
mark="$("$llvm_bin/llvm-nm" "$elf" | awk '$3 == "traj_fw_mark" { print $1 }')"
if [[ -z "$mark" ]]; then echo "count-insns: no traj_fw_mark symbol in $elf" >&2; exit 1; fi
plugin="$fw/target/insn-count.so"
mkdir -p "$fw/target"
gcc -shared -fPIC -O2 -Wall -o "$plugin" "$here/insn-count.c"

log="$(mktemp)"; out="$(mktemp)"
trap 'rm -f "$log" "$out"' EXIT
set +e
qemu-system-arm -machine mps2-an386 -cpu cortex-m4 -nographic -monitor none -serial none \
    -semihosting-config enable=on,target=native -plugin "$plugin,mark=0x$mark" -d plugin \
    -kernel "$elf" > "$out" 2> "$log"
rc=$?
set -e
echo "qemu exit code $rc ($(qemu-system-arm --version | head -1))"
if command -v defmt-print > /dev/null; then defmt-print -e "$elf" < "$out" | sed 's/^/  log: /'; fi
if [[ $lowthrustmodel == 1 ]]; then
    awk -v mhz="$mhz" '
        $1 == "mark" { m[$2] = $3; n = $2 + 1 }
        $1 == "total" { total = $2 }
        END {
            if (n != 3) { print "count-insns: the low-thrust model build passes 3 marks, not " n; exit 1 }
            printf "%-44s %15s\n", "phase", "instructions"
            printf "%-44s %15.0f\n", "boot, stack paint, weights checked, request", m[0]
            printf "%-44s %15.0f\n", "guess (few-step, 94 evaluations)", m[1] - m[0]
            printf "%-44s %15.0f  (see its low-thrust log line for the counts)\n", "solve from the guess (solve_from, eps 0.1)", m[2] - m[1]
            printf "%-44s %15.0f\n", "stack scan, solution logged, exit", total - m[2]
            printf "%-44s %15.0f\n", "total", total
            printf "at %d MHz, 1 instruction/cycle (estimate): guess %.2f s, solve %.2f s\n", mhz, (m[1] - m[0]) / (mhz * 1e6), (m[2] - m[1]) / (mhz * 1e6)
        }' "$log"
    exit $rc
elif [[ $lowthrust == 1 ]]; then
    awk -v mhz="$mhz" '
        $1 == "mark" { m[$2] = $3; n = $2 + 1 }
        $1 == "total" { total = $2 }
        END {
            if (n != 2) { print "count-insns: the low-thrust build passes 2 marks, not " n; exit 1 }
            printf "%-44s %15s\n", "phase", "instructions"
            printf "%-44s %15.0f\n", "boot, stack paint, request and guess logged", m[0]
            printf "%-44s %15.0f  (see its low-thrust log line for the counts)\n", "low-thrust solve (case A, solve_from)", m[1] - m[0]
            printf "%-44s %15.0f\n", "stack scan, solution logged, exit", total - m[1]
            printf "%-44s %15.0f\n", "total", total
            printf "at %d MHz, 1 instruction/cycle (estimate): solve %.2f s\n", mhz, (m[1] - m[0]) / (mhz * 1e6)
        }' "$log"
    exit $rc
fi
awk -v evals="$evals" -v flops="$flops" -v mhz="$mhz" '
    $1 == "mark" { m[$2] = $3; n = $2 + 1 }
    $1 == "total" { total = $2 }
    END {
        if (n < 3) { print "count-insns: too few marks (" n ")"; exit 1 }
        printf "%-44s %15s\n", "phase", "instructions"
        printf "%-44s %15.0f\n", "boot, weights check (CRC), network set-up", m[0]
        printf "%-44s %15.0f\n", "one score evaluation (the probe forward)", m[1] - m[0]
        k = 0
        for (i = 2; i + 4 < n; i += 5) {
            s = m[i + 1] - m[i]; d = m[i + 2] - m[i + 1]; r = m[i + 4] - m[i + 3]
            printf "%-44s %15.0f  (%d evaluations, %.0f per evaluation)\n", "trajectory " k ": sample", s, evals, s / evals
            printf "%-44s %15.0f\n", "trajectory " k ": unscale + RK8 DRN", d
            printf "%-44s %15.0f  (see its refine log line for the iterations)\n", "trajectory " k ": refinement (corrector)", r
            k++
        }
        printf "%-44s %15.0f\n", "total", total
        f = m[1] - m[0]
        printf "instructions per FLOP (forward): %.4f  (%d dense FLOP per forward)\n", f / flops, flops
        printf "at %d MHz, 1 instruction/cycle (estimate): forward %.3f s, sample of %d evaluations %.1f s\n", mhz, f / (mhz * 1e6), evals, (m[3] - m[2]) / (mhz * 1e6)
        printf "full sample of the shipped schedule (1,736 evaluations) at that rate: %.0f s (from the per-evaluation count of trajectory 0)\n", (m[3] - m[2]) / evals * 1736 / (mhz * 1e6)
    }' "$log"
exit $rc

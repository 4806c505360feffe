#!/usr/bin/env python3
"""Cycle estimate of the firmware's hottest loop with llvm-mca's Cortex-M4 model.

    tools/mca.py ELF PROFILE

PROFILE is insn-count's per-block profile (`profile=FILE`, see count-insns.sh). The loop is
taken from the block with the most instructions executed: its instructions up to the first
branch back to (or before) its start, disassembled with the llvm-tools `llvm-objdump`, turned
back into assembly (branch targets become labels) and run through
`llvm-mca -mtriple=thumbv7em-none-eabihf -mcpu=cortex-m4` for 100 iterations. Prints the
loop, how many of its instructions are multiply-accumulates, and llvm-mca's summary: cycles
per iteration beside instructions per iteration. (QEMU counts instructions; the M4's
VMLA.F32 takes 3 cycles and its loads 1 to 2, so the cycle count is the one a real part pays,
before flash wait states.)
"""
import glob
import os
import re
import shutil
import subprocess
import sys


def main():
    elf, profile = sys.argv[1], sys.argv[2]
    od = sorted(glob.glob(os.path.expanduser("~/.rustup/toolchains/*/lib/rustlib/*/bin/llvm-objdump")))[0]
    mca = shutil.which("llvm-mca") or shutil.which("llvm-mca-14")
    if mca is None:
        sys.exit("mca.py: llvm-mca not found (Debian: apt-get install llvm)")
    hot = max(((int(c), int(a, 16)) for a, c in (l.split() for l in open(profile))))[1]
    def disassemble(start, stop):
        txt = subprocess.run(
            [od, "-d", "--no-show-raw-insn", f"--start-address={start}", f"--stop-address={stop}", elf],
            capture_output=True, text=True, check=True,
        ).stdout
        for line in txt.splitlines():
            m = re.match(r"\s*([0-9a-f]+):\s+(\S+)\s*(.*)", line)
            if m:
                yield int(m.group(1), 16), m.group(2), re.sub(r"\s*@.*$", "", m.group(3))

    # The first branch back to (or before) the hottest block closes the loop; the loop runs
    # from that branch's target to it.
    head = end = None
    for addr, op, args in disassemble(hot, hot + 4096):
        target = re.match(r"0x([0-9a-f]+)", args)
        if op.startswith("b") and target and int(target.group(1), 16) <= hot:
            head, end = int(target.group(1), 16), addr
            break
    if head is None:
        sys.exit("mca.py: no backward branch within 4 KiB of the hottest block")
    loop = []
    for addr, op, args in disassemble(head, end + 1):
        target = re.match(r"0x([0-9a-f]+)", args)
        if op.startswith("b") and target:
            args = ".Lloop" if addr == end else ".Lout"
        loop.append(f"{op} {args}".strip())
    asm = ".syntax unified\n.thumb\n.Lloop:\n" + "\n".join("  " + l for l in loop) + "\n.Lout:\n"
    print(f"hottest loop {head:#x}..{end:#x} (hottest block {hot:#x}): {len(loop)} instructions, "
          f"{sum(1 for l in loop if l.startswith('vmla'))} of them VMLA.F32")
    out = subprocess.run(
        [mca, "-mtriple=thumbv7em-none-eabihf", "-mcpu=cortex-m4", "-iterations=100"],
        input=asm, capture_output=True, text=True,
    )
    if out.returncode != 0:
        sys.exit(f"mca.py: llvm-mca failed:\n{out.stderr}")
    for line in out.stdout.splitlines()[:12]:
        print(line)


if __name__ == "__main__":
    main()

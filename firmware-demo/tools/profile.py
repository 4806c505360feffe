#!/usr/bin/env python3
"""Sums insn-count's per-block profile (`profile=FILE`) per function of the firmware ELF.

    tools/profile.py ELF PROFILE [TOP]

Functions come from `llvm-nm -n --demangle` (the llvm-tools component); a block is credited to
the function whose symbol starts at or before the block's address. Prints the TOP (default 15)
functions by instructions, with their share of the total.
"""
import bisect
import glob
import subprocess
import sys
from collections import Counter


def main():
    elf, profile = sys.argv[1], sys.argv[2]
    top = int(sys.argv[3]) if len(sys.argv) > 3 else 15
    nm = sorted(glob.glob(f"{__import__('os').path.expanduser('~')}/.rustup/toolchains/*/lib/rustlib/*/bin/llvm-nm"))[0]
    syms = []
    for line in subprocess.run([nm, "-n", "--demangle", elf], capture_output=True, text=True, check=True).stdout.splitlines():
        parts = line.split(None, 2)
        if len(parts) == 3 and parts[1] in "tT":
            syms.append((int(parts[0], 16) & ~1, parts[2]))
    starts = [a for a, _ in syms]
    per_fn = Counter()
    total = 0
    with open(profile) as f:
        for line in f:
            addr, count = line.split()
            addr, count = int(addr, 16), int(count)
            i = bisect.bisect_right(starts, addr) - 1
            per_fn[syms[i][1] if i >= 0 else "?"] += count
            total += count
    print(f"{'instructions':>14} {'share':>6}  function")
    for name, count in per_fn.most_common(top):
        print(f"{count:>14} {100 * count / total:5.1f}%  {name[:110]}")
    print(f"{total:>14} 100.0%  total (per-block counts)")


if __name__ == "__main__":
    main()

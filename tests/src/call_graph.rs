//! The firmware's call graph, read from its disassembly: which functions can reach a panic,
//! and a static bound on the stack.
//!
//! `llvm-objdump -d` (rustup's `llvm-tools` component) disassembles the linked ELF. Each
//! function's frame is the sum of its stack-pointer decrements (`push`, `vpush`,
//! `str rX, [sp, #-4]!`, `sub sp, #imm`), an upper bound whatever the path through it; its
//! callees are the targets of `bl`/`blx` and of branches to another function's first
//! instruction (tail calls). Indirect calls (`blx rN`) are counted, not followed: a bound is
//! only reported for a part of the graph without them.
//!
//! Written here rather than taken from `cargo-call-stack`, which needs a pinned nightly and
//! LLVM IR; the firmware's Thumb-2 prologues are few enough to read directly, and the test
//! that uses this module checks the bound against the stack high-water measured under QEMU.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The functions every panic goes through: a call to one of them is a panic site.
pub const PANIC_ENTRIES: [&str; 9] = [
    "core::panicking::panic",
    "core::panicking::panic_fmt",
    "core::panicking::panic_bounds_check",
    "core::panicking::panic_const",
    "core::slice::index::slice_index_fail",
    "core::slice::copy_from_slice_impl::len_mismatch_fail",
    "core::option::unwrap_failed",
    "core::result::unwrap_failed",
    "__rustc::rust_begin_unwind",
];

/// Whether `name` is one of [`PANIC_ENTRIES`] (or a monomorphised `panic_const_*`).
pub fn is_panic_entry(name: &str) -> bool {
    PANIC_ENTRIES
        .iter()
        .any(|p| name == *p || name.starts_with(&format!("{p}_")))
}

/// One function of the disassembly.
#[derive(Debug, Default, Clone)]
pub struct Function {
    /// Bytes its stack-pointer decrements add up to.
    pub frame_bytes: u64,
    /// Functions it calls or tail-calls, by name.
    pub calls: BTreeMap<String, usize>,
    /// `blx rN` instructions.
    pub indirect_calls: usize,
}

/// Every function of the ELF, by symbol (the demangler's name with its hash, so that the
/// copies of a generic function stay apart in the call graph; [`readable`] names them for
/// people).
#[derive(Debug, Default)]
pub struct Program {
    /// The functions.
    pub functions: BTreeMap<String, Function>,
}

/// `llvm-objdump` of the active toolchain (`rustup component add llvm-tools`), if present.
pub fn llvm_objdump() -> Option<PathBuf> {
    let sysroot = Command::new("rustc").args(["--print", "sysroot"]).output().ok()?;
    let vv = Command::new("rustc").arg("-vV").output().ok()?;
    let host = String::from_utf8_lossy(&vv.stdout)
        .lines()
        .find_map(|l| l.strip_prefix("host: ").map(str::to_string))?;
    let path = PathBuf::from(String::from_utf8_lossy(&sysroot.stdout).trim())
        .join("lib/rustlib")
        .join(host)
        .join("bin/llvm-objdump");
    path.is_file().then_some(path)
}

/// Disassembles `elf` with `objdump` into a [`Program`].
pub fn read(objdump: &Path, elf: &Path) -> Program {
    let out = Command::new(objdump)
        .args(["-d", "--demangle", "--no-show-raw-insn"])
        .arg(elf)
        .output()
        .expect("run llvm-objdump");
    assert!(
        out.status.success(),
        "llvm-objdump: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    parse(&String::from_utf8_lossy(&out.stdout))
}

/// A symbol as people read it: legacy-mangling escapes undone, the `::h<16 hex>` hash dropped.
pub fn readable(symbol: &str) -> String {
    let mut s = symbol.to_string();
    for (from, to) in [
        ("_$LT$", "<"),
        ("$LT$", "<"),
        ("$GT$", ">"),
        ("$RF$", "&"),
        ("$u20$", " "),
        ("$u7b$", "{"),
        ("$u7d$", "}"),
        ("$C$", ","),
        ("..", "::"),
        ("::_{", "::{"),
    ] {
        s = s.replace(from, to);
    }
    if let Some(i) = s.rfind("::h")
        && s[i + 3..].len() == 16
        && s[i + 3..].bytes().all(|b| b.is_ascii_hexdigit())
    {
        s.truncate(i);
    }
    s
}

/// Bytes a register list `{r4, r5, lr}` or `{d8, d9}` or `{d8-d15}` takes on the stack.
fn list_bytes(list: &str) -> u64 {
    let inner = list.trim().trim_start_matches('{').trim_end_matches('}');
    inner
        .split(',')
        .map(str::trim)
        .filter(|r| !r.is_empty())
        .map(|r| {
            let size = if r.starts_with('d') { 8 } else { 4 };
            match r.split_once('-') {
                Some((a, b)) => {
                    let n = |x: &str| {
                        x.trim_start_matches(|c: char| c.is_ascii_alphabetic())
                            .parse::<u64>()
                            .unwrap_or(0)
                    };
                    size * (n(b) - n(a) + 1)
                }
                None => size,
            }
        })
        .sum()
}

/// The stack bytes one instruction (`mnemonic`, `operands`) allocates.
fn sp_decrement(mnemonic: &str, operands: &str) -> u64 {
    let imm = |s: &str| {
        let t = s.trim().trim_start_matches('#');
        if let Some(h) = t.strip_prefix("0x") {
            u64::from_str_radix(h, 16).ok()
        } else {
            t.parse().ok()
        }
    };
    match mnemonic {
        "push" | "push.w" | "vpush" => list_bytes(operands),
        "stmdb" | "stmdb.w" | "vstmdb" => match operands.trim_start().strip_prefix("sp!,") {
            Some(list) => list_bytes(list),
            None => 0,
        },
        "sub" | "sub.w" | "subw" => {
            let parts: Vec<&str> = operands.split(',').map(str::trim).collect();
            match parts.as_slice() {
                ["sp", x] | ["sp", "sp", x] => imm(x).unwrap_or(0),
                _ => 0,
            }
        }
        "str" | "str.w" | "vstr" | "strd" => {
            // `str r11, [sp, #-4]!`: a push of one register.
            match operands.split_once("[sp, #-") {
                Some((_, rest)) if rest.trim_end().ends_with("]!") => {
                    imm(rest.trim_end().trim_end_matches("]!")).unwrap_or(0)
                }
                _ => 0,
            }
        }
        _ => 0,
    }
}

/// Parses `llvm-objdump -d --demangle --no-show-raw-insn` output.
pub fn parse(text: &str) -> Program {
    // First pass: function start addresses.
    let mut starts: HashMap<u64, String> = HashMap::new();
    for line in text.lines() {
        if let Some((addr, name)) = header(line) {
            starts.insert(addr, name.to_string());
        }
    }
    let mut program = Program::default();
    let mut current: Option<(String, Function)> = None;
    let flush = |current: &mut Option<(String, Function)>, program: &mut Program| {
        if let Some((name, f)) = current.take() {
            let e = program.functions.entry(name).or_default();
            e.frame_bytes = e.frame_bytes.max(f.frame_bytes);
            e.indirect_calls += f.indirect_calls;
            for (c, k) in f.calls {
                *e.calls.entry(c).or_default() += k;
            }
        }
    };
    for line in text.lines() {
        if let Some((_, name)) = header(line) {
            flush(&mut current, &mut program);
            current = Some((name.to_string(), Function::default()));
            continue;
        }
        let Some((name, f)) = current.as_mut() else { continue };
        // "    41a:      \tbl\t0x5986 <_defmt_timestamp> @ imm = #0x5582"
        let mut fields = line.split('\t');
        let (Some(_), Some(mnemonic)) = (fields.next(), fields.next()) else {
            continue;
        };
        let operands = fields.next().unwrap_or("");
        let mnemonic = mnemonic.trim();
        f.frame_bytes += sp_decrement(mnemonic, operands.split(" @").next().unwrap_or(""));
        if mnemonic == "blx" && operands.trim_start().starts_with('r') {
            f.indirect_calls += 1;
            continue;
        }
        let is_branch = mnemonic.starts_with('b') && !mnemonic.starts_with("bic") && !mnemonic.starts_with("bfi");
        if !is_branch {
            continue;
        }
        let Some(target) = operands.split_whitespace().next().and_then(|t| t.strip_prefix("0x")) else {
            continue;
        };
        let Ok(addr) = u64::from_str_radix(target, 16) else {
            continue;
        };
        if let Some(callee) = starts.get(&addr)
            && callee != name
        {
            *f.calls.entry(callee.clone()).or_default() += 1;
        }
    }
    flush(&mut current, &mut program);
    program
}

/// `"00000458 <name>:"` -> (0x458, name).
fn header(line: &str) -> Option<(u64, &str)> {
    let (addr, rest) = line.split_once(' ')?;
    let name = rest.strip_prefix('<')?.strip_suffix(">:")?;
    Some((u64::from_str_radix(addr, 16).ok()?, name))
}

impl Program {
    /// Each function outside the panic machinery that calls into it directly, by
    /// [`readable`] name (a generic function's copies together), with its number of such calls
    /// per panic entry.
    pub fn panic_sites(&self) -> BTreeMap<String, BTreeMap<String, usize>> {
        let mut sites: BTreeMap<String, BTreeMap<String, usize>> = BTreeMap::new();
        for (name, f) in &self.functions {
            if self.is_panic_machinery(name) {
                continue;
            }
            for (callee, &k) in &f.calls {
                if is_panic_entry(&readable(callee)) {
                    *sites
                        .entry(readable(name))
                        .or_default()
                        .entry(readable(callee))
                        .or_default() += k;
                }
            }
        }
        sites
    }

    /// A panic entry, or a function only ever called from one (the handler's formatting
    /// helpers).
    pub fn is_panic_machinery(&self, name: &str) -> bool {
        if is_panic_entry(&readable(name)) {
            return true;
        }
        let callers: Vec<&String> = self
            .functions
            .iter()
            .filter(|(_, f)| f.calls.contains_key(name))
            .map(|(n, _)| n)
            .collect();
        !callers.is_empty() && callers.iter().all(|c| is_panic_entry(&readable(c)))
    }

    /// The largest stack from `root` down any call chain, not following calls into
    /// `excluded` functions: bytes and the chain. `Err` names a recursion or an indirect call.
    pub fn stack_bound(&self, root: &str, excluded: &dyn Fn(&str) -> bool) -> Result<(u64, Vec<String>), String> {
        let mut memo: HashMap<String, (u64, Vec<String>)> = HashMap::new();
        let mut path: Vec<String> = Vec::new();
        self.deepest(root, excluded, &mut memo, &mut path)
    }

    fn deepest(
        &self,
        name: &str,
        excluded: &dyn Fn(&str) -> bool,
        memo: &mut HashMap<String, (u64, Vec<String>)>,
        path: &mut Vec<String>,
    ) -> Result<(u64, Vec<String>), String> {
        if let Some(r) = memo.get(name) {
            return Ok(r.clone());
        }
        if path.iter().any(|p| p == name) {
            return Err(format!("recursion: {} -> {name}", path.join(" -> ")));
        }
        let f = self
            .functions
            .get(name)
            .ok_or_else(|| format!("no function {name:?}"))?;
        if f.indirect_calls > 0 {
            return Err(format!(
                "{name} makes {} indirect calls (via {})",
                f.indirect_calls,
                path.join(" -> ")
            ));
        }
        path.push(name.to_string());
        let mut best = (0u64, Vec::new());
        for callee in f.calls.keys().filter(|c| !excluded(c)) {
            let r = self.deepest(callee, excluded, memo, path)?;
            if r.0 > best.0 {
                best = r;
            }
        }
        path.pop();
        let mut chain = vec![name.to_string()];
        chain.extend(best.1);
        let r = (f.frame_bytes + best.0, chain);
        memo.insert(name.to_string(), r.clone());
        Ok(r)
    }
}

/// The RAM goal of docs/firmware.md, bytes: statics plus stack.
pub const RAM_GOAL_BYTES: u64 = 128_000;

/// The largest block of SRAM of the STM32F427/429/437/439, bytes: SRAM1 + SRAM2 + SRAM3 =
/// 112 + 16 + 64 KiB (ST's reference manual RM0090), the RAM budget of a build with model
/// size 2 for such a 2 MiB-flash part.
pub const RAM_STM32F42X_BYTES: u64 = 192 * 1024;

/// Bytes of RAM the ELF's statics take (`.data`, `.bss`, `.uninit`), from `llvm-size` beside
/// `objdump`.
pub fn statics_bytes(objdump: &Path, elf: &Path) -> u64 {
    let out = Command::new(objdump.with_file_name("llvm-size"))
        .arg("-A")
        .arg(elf)
        .output()
        .expect("run llvm-size");
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            match f.as_slice() {
                [".data" | ".bss" | ".uninit", size, ..] => size.parse::<u64>().ok(),
                _ => None,
            }
        })
        .sum()
}

/// The run's stack high-water mark from the firmware's log line `stack: high-water N bytes of
/// ...`.
pub fn logged_high_water(lines: &[String]) -> Option<u64> {
    lines
        .iter()
        .find_map(|l| l.strip_prefix("stack: high-water ")?.split(' ').next()?.parse().ok())
}

/// Checks the firmware `elf` whose run logged `lines`: the static stack bound (the deepest
/// chain from the reset handler, panic paths left out: the listed sites cannot be reached, and
/// the handler's formatting makes indirect calls a static bound cannot follow) covers the
/// measured high-water mark, and statics plus bound fit `ram_goal_bytes` ([`RAM_GOAL_BYTES`]
/// for the shipped model). Prints the figures; `build` names the build in them.
pub fn check_stack_bound(objdump: &Path, elf: &Path, lines: &[String], build: &str, ram_goal_bytes: u64) {
    let program = read(objdump, elf);
    let root = if program.functions.contains_key("Reset") {
        "Reset"
    } else {
        "__stext"
    };
    let (bound, chain) = program
        .stack_bound(root, &|f| program.is_panic_machinery(f))
        .unwrap_or_else(|e| panic!("{build}: no static stack bound: {e}"));
    let statics = statics_bytes(objdump, elf);
    let measured = logged_high_water(lines).unwrap_or_else(|| panic!("{build}: no high-water line"));
    println!(
        "{build}: static stack bound {bound} B (measured high-water {measured} B), statics {statics} B, total {} B; deepest chain: {}",
        statics + bound,
        chain.iter().map(|f| readable(f)).collect::<Vec<_>>().join(" -> ")
    );
    assert!(
        bound >= measured,
        "{build}: the static bound {bound} B is below the measured {measured} B"
    );
    assert!(
        statics + bound <= ram_goal_bytes,
        "{build}: statics {statics} B + stack bound {bound} B exceed the {ram_goal_bytes} B goal"
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_calls_and_names_are_read_from_a_listing() {
        let text = "\
00000100 <main>:
     100:      \tpush\t{r4, r5, r7, lr}
     102:      \tvpush\t{d8, d9}
     106:      \tsub\tsp, #0x10
     108:      \tbl\t0x200 <_$LT$a..B$u20$as$u20$c..D$GT$::f::h0123456789abcdef> @ imm = #0xf4
     10c:      \tb.w\t0x300 <core::panicking::panic_bounds_check> @ imm = #0x1f0
     110:      \tbne\t0x104 <main+0x4>

00000200 <_$LT$a..B$u20$as$u20$c..D$GT$::f::h0123456789abcdef>:
     200:      \tstr\tr11, [sp, #-4]!
     204:      \tsub.w\tsp, sp, #0x1160
     208:      \tblx\tr3

00000300 <core::panicking::panic_bounds_check>:
     300:      \tpush\t{r7, lr}
";
        let p = parse(text);
        let main = &p.functions["main"];
        assert_eq!(main.frame_bytes, 16 + 16 + 16);
        assert_eq!(main.calls.len(), 2, "{:?}", main.calls);
        let f = &p.functions["_$LT$a..B$u20$as$u20$c..D$GT$::f::h0123456789abcdef"];
        assert_eq!(
            readable("_$LT$a..B$u20$as$u20$c..D$GT$::f::h0123456789abcdef"),
            "<a::B as c::D>::f"
        );
        assert_eq!(f.frame_bytes, 4 + 0x1160);
        assert_eq!(f.indirect_calls, 1);
        let sites = p.panic_sites();
        assert_eq!(sites["main"]["core::panicking::panic_bounds_check"], 1);
        assert!(
            p.stack_bound("main", &|_| false).is_err(),
            "the indirect call must stop the bound"
        );
        assert_eq!(list_bytes("{d8-d15}"), 64);
    }
}

//! The guide cannot drift from the tool: every `traj` command in a code block of README.md,
//! docs/ and the model cards is read out, and
//!
//! - a synopsis (a line with `[...]`, `|` or a placeholder such as `FILE.npy`, `N`,
//!   `YYYY-MM-DD`) is listed, not run;
//! - every concrete command must parse with the command line's own parser, so a renamed or
//!   removed flag fails here;
//! - the quick ones ([`QUICK`]) are run in a scratch folder that links the checkout's
//!   `examples/`, `configs/` and `models/` and has the folders the docs `mkdir -p`, and must
//!   succeed;
//! - the long ones (training, full samples, datasets built from long runs) are named in
//!   [`LONG`] and skipped, and a concrete command in neither list fails the test, so a new
//!   command in the docs is classified when it is written.

use std::path::{Path, PathBuf};
use std::process::Command;

use clap::Parser;

/// Concrete commands that run in seconds: run, and must succeed.
const QUICK: &[&str] = &[
    "traj generate --depart 2005-08-15 --tof-days 200 --refine",
    "traj low-thrust solve examples/low-thrust/case-a.json --starts 8",
    "traj low-thrust generate --depart 2005-06-21 --tof-days 400 --refine",
    "traj low-thrust generate --depart 2005-06-21 --tof-days 400 --count 8 --refine --out runs/lt-generate",
    "traj porkchop",
    "traj ephem --body earth",
    "traj info",
    "traj dataset --nodes 16 --out runs/dataset-16",
    "traj dataset --nodes 64 --out runs/dataset-64",
    "traj sample --sampler few-step --count 1000 --out runs/few.npy",
    "traj generate --weights models/ncsnv2-ngf16-n64/ncsnv2-ngf16-n64-f32.trajw --depart 2005-08-15 --tof-days 200 --refine",
    "traj sample --run models/ncsnv2-ngf8-n64 --engine tch --count 1 --seed 7 --noise portable --snapshots runs/eval/snapshots.npy --snapshot-every 20 --out runs/eval/snapshot-sample.npy",
];

/// Concrete commands that take minutes to hours, or read the outputs of such a command:
/// parsed, not run.
const LONG: &[&str] = &[
    "traj sample --count 1000 --seed 7 --out runs/samples.npy",
    "traj refine --samples runs/samples.npy",
    "traj refine --samples runs/samples.npy --depart 2005-08-15 --tof-days 200",
    "traj train --resume runs/train-64",
    "traj train --config configs/default.toml --out runs/train-64 --steps 20000 --lr 1e-3 --lr-schedule cosine --warmup-steps 200",
    "traj train --config configs/fine-tune-sigma-0.002.toml --init-from runs/train-64 --steps 1500",
    "traj train --config configs/fine-tune-sigma-0.002.toml --init-from runs/ft-sl002-pilot --steps 11000 --stop-at 5558 --out runs/ft-sl002",
    "traj train --resume runs/ft-sl002 --steps 9500",
    "traj train --config configs/fine-tune-sigma-0.002.toml --init-from runs/ft-sl002 --lr 2e-4 --steps 16000 --out runs/ft-sl002-long",
    "traj train --resume runs/ft-sl002-long --steps 22000",
    "traj train --config configs/fine-tune-sigma-0.001.toml --init-from runs/ft-sl002-long --init-adam --steps 10000 --out runs/ft-sl001",
    "traj train --config configs/scratch-n16-ngf8.toml --out runs/scratch-n16-ngf8",
    "traj train --config configs/scratch-n16-ngf8.toml --ngf 16 --out runs/scratch-n16-ngf16",
    "traj sample --run runs/scratch-n16-ngf8 --engine batch --count 1000 --seed 7 --threads 2 --out S.npy",
    "traj evaluate --samples S.npy --dataset runs/dataset-16",
    "traj low-thrust dataset --out runs/low-thrust-dataset",
    "traj low-thrust dataset",
    "traj train --config configs/low-thrust-ngf8-n32.toml --out runs/low-thrust-ngf8-n32",
    "traj export --run runs/low-thrust-ngf8-n32 --format flat --dtype f32 --out low-thrust-ngf8-n32-f32.trajw",
    "traj low-thrust benchmark --weights models/low-thrust-ngf8-n32/low-thrust-ngf8-n32-f32.trajw",
    "traj --json low-thrust benchmark --weights models/low-thrust-ngf8-n32/low-thrust-ngf8-n32-f32.trajw",
    "traj train-and-export --family low-thrust",
    "traj train --config configs/fine-tune-sigma-0.002.toml --init-from runs/train-64 --steps 1500 --focus-min-level 240 --focus-fraction 0.5 --out runs/ft-sl002-pilot",
    "traj train --config configs/scratch-sigma-0.001-curriculum-focus-40k.toml --ngf 16 --out runs/scratch-ngf16",
    "traj sample --run runs/scratch-ngf16 --engine batch --count 1000 --seed 7 --threads 2 --out S.npy",
    "traj evaluate --samples S.npy --dataset runs/dataset-64",
    "traj sample --engine core --count 1000 --seed 7 --threads 2 --out runs/eval/samples-f32.npy",
    "traj evaluate --samples runs/eval/samples-f32.npy --dataset runs/dataset-64 --snapshots runs/eval/snapshots.npy --out runs/eval/evaluation --model \"ncsnv2-ngf8-n64, annealed Langevin, 1,736 evaluations\"",
    "traj sample --count 100 --seed 7 --out runs/samples.npy",
    "traj sample --weights models/ncsnv2-ngf8-n64/ncsnv2-ngf8-n64-f16.trajw --count 100 --out runs/samples-f16.npy",
    "traj sample --run models/ncsnv2-ngf16-n64 --engine batch --count 1000 --seed 7 --threads 2 --out runs/size2.npy",
    "traj sample --run models/ncsnv2-ngf16-n64 --engine tch --count 1 --seed 7 --noise portable --snapshots runs/size2-snapshots.npy --snapshot-every 20 --out runs/size2-snapshot-sample.npy",
    "traj evaluate --samples runs/size2.npy --dataset runs/dataset-64 --snapshots runs/size2-snapshots.npy --out runs/size2-evaluation --model \"ncsnv2-ngf16-n64, annealed Langevin, 1,736 evaluations\"",
    "traj sample --run models/ncsnv2-ngf16-n64 --count 100 --seed 7 --out runs/samples.npy",
    "traj sample --weights models/ncsnv2-ngf16-n64/ncsnv2-ngf16-n64-f32.trajw --sampler few-step --count 1000 --out runs/few.npy",
];

/// The files whose code blocks are read.
fn doc_files(root: &Path) -> Vec<PathBuf> {
    let mut files = vec![root.join("README.md")];
    let mut docs: Vec<PathBuf> = std::fs::read_dir(root.join("docs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "md"))
        .collect();
    docs.sort();
    files.extend(docs);
    for m in ["ncsnv2-ngf8-n64", "ncsnv2-ngf16-n64", "low-thrust-ngf8-n32"] {
        files.push(root.join("models").join(m).join("README.md"));
    }
    files
}

/// The `traj` commands in the code blocks (indented by four spaces, or fenced) of `text`,
/// `cargo xtask traj` read as `traj`, continuation lines joined and `# comments` dropped.
fn commands(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut fenced = false;
    let mut pending = String::new();
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        let code = fenced || line.starts_with("    ");
        if !code {
            pending.clear();
            continue;
        }
        let mut l = line.trim().to_string();
        if let Some(i) = l.find(" #") {
            l.truncate(i);
        }
        let l = l.trim_end().to_string();
        if !pending.is_empty() {
            pending.push(' ');
            pending.push_str(l.trim_end_matches('\\').trim());
            if !l.ends_with('\\') {
                out.push(std::mem::take(&mut pending));
            }
            continue;
        }
        let l = l.strip_prefix("cargo xtask ").unwrap_or(&l).to_string();
        if !l.starts_with("traj ") || l.starts_with("traj 0:") {
            continue;
        }
        if let Some(head) = l.strip_suffix('\\') {
            pending = head.trim().to_string();
        } else {
            out.push(l);
        }
    }
    out.into_iter()
        .map(|c| c.split_whitespace().collect::<Vec<_>>().join(" "))
        .collect()
}

/// `cmd` split as a POSIX shell splits a simple command line: on blanks, with `"..."` and
/// `'...'` kept as one word.
fn words(cmd: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut word = String::new();
    let mut quote: Option<char> = None;
    let mut started = false;
    for ch in cmd.chars() {
        match (quote, ch) {
            (Some(q), c) if c == q => quote = None,
            (Some(_), c) => word.push(c),
            (None, '"' | '\'') => {
                quote = Some(ch);
                started = true;
            }
            (None, c) if c.is_whitespace() => {
                if started || !word.is_empty() {
                    out.push(std::mem::take(&mut word));
                }
                started = false;
            }
            (None, c) => word.push(c),
        }
    }
    if started || !word.is_empty() {
        out.push(word);
    }
    out
}

/// A synopsis rather than a command: options in brackets, alternatives, or placeholders.
fn is_synopsis(cmd: &str) -> bool {
    cmd.contains('[')
        || cmd.contains('|')
        || cmd.contains("...")
        || cmd.split_whitespace().any(|w| {
            let w = w.trim_matches(|c| c == ',' || c == '(' || c == ')');
            w.contains("YYYY")
                || (!w.is_empty()
                    && w.chars().next().is_some_and(|c| c.is_ascii_uppercase())
                    && w.chars()
                        .all(|c| c.is_ascii_uppercase() || c.is_ascii_digit() || "_.,-/".contains(c))
                    && w != "S.npy")
                || ["FILE.npy", "FILE.trajw", "MODEL.trajw", "PROBLEM.json", "FILE.toml"]
                    .iter()
                    .any(|p| w.ends_with(p))
        })
}

#[test]
fn every_traj_command_in_the_docs_parses_and_the_quick_ones_run() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let mut concrete = Vec::new();
    let mut synopses = 0;
    // Folders the docs create with `mkdir -p` before their commands.
    let mut folders = Vec::new();
    for f in doc_files(root) {
        let text = std::fs::read_to_string(&f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        folders.extend(
            text.lines()
                .filter_map(|l| l.trim().strip_prefix("mkdir -p ").map(str::to_owned)),
        );
        for c in commands(&text) {
            if is_synopsis(&c) {
                synopses += 1;
            } else {
                concrete.push((f.strip_prefix(root).unwrap().display().to_string(), c));
            }
        }
    }
    assert!(
        concrete.len() >= 20 && synopses >= 10,
        "{} commands, {synopses} synopses",
        concrete.len()
    );
    // Every concrete command parses.
    for (file, c) in &concrete {
        if let Err(e) = traj_host::cli::Cli::try_parse_from(words(c)) {
            panic!("{file}: `{c}` does not parse:\n{e}");
        }
    }
    // Every concrete command is classified.
    let unlisted: Vec<_> = concrete
        .iter()
        .filter(|(_, c)| !QUICK.contains(&c.as_str()) && !LONG.contains(&c.as_str()))
        .collect();
    assert!(unlisted.is_empty(), "put these in QUICK or LONG: {unlisted:#?}");
    // The quick ones run, in a scratch folder that sees the checkout's inputs.
    let scratch = std::env::temp_dir().join(format!("traj-doc-commands-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&scratch);
    std::fs::create_dir_all(&scratch).unwrap();
    for d in ["examples", "configs", "models", "tests"] {
        std::os::unix::fs::symlink(root.join(d), scratch.join(d)).unwrap();
    }
    for d in &folders {
        std::fs::create_dir_all(scratch.join(d)).unwrap();
    }
    let mut ran = 0;
    for q in QUICK {
        let Some((file, _)) = concrete.iter().find(|(_, c)| c == q) else {
            continue;
        };
        let o = Command::new(env!("CARGO_BIN_EXE_traj"))
            .args(&words(q)[1..])
            .current_dir(&scratch)
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "{file}: `{q}` failed:\n{}",
            String::from_utf8_lossy(&o.stderr)
        );
        ran += 1;
    }
    assert!(ran >= 5, "{ran} quick commands ran");
    eprintln!(
        "{} commands in the docs: {ran} run, {} parsed and skipped as long ({LONG:#?}), {synopses} synopses",
        concrete.len(),
        concrete.len() - ran
    );
    std::fs::remove_dir_all(&scratch).ok();
}

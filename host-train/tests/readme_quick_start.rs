//! The README's quick start, run exactly as written, so that the README cannot drift from
//! the tool: the command under "## Quick start" (`cargo xtask traj ARGS` is the `traj`
//! binary with ARGS), in an empty working directory, must succeed, write every file the
//! README's table lists into the folder it names, and refine every guess into a converged
//! transfer on the Lambert arc of the requested ends, as the README says.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

/// The quick start as the README states it: the `traj` arguments, the output folder and the
/// files the table lists.
struct QuickStart {
    args: Vec<String>,
    folder: String,
    files: Vec<String>,
}

fn readme_quick_start() -> QuickStart {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../README.md");
    let text = std::fs::read_to_string(&path).expect("README.md");
    let section = text
        .split("\n## Quick start")
        .nth(1)
        .expect("a '## Quick start' section");
    let section = section.split("\n## ").next().unwrap();
    let command = section
        .lines()
        .find_map(|l| l.trim().strip_prefix("cargo xtask traj "))
        .expect("a `cargo xtask traj ...` command in the quick start");
    let folder = section
        .split("It writes `")
        .nth(1)
        .and_then(|s| s.split('`').next())
        .expect("'It writes `FOLDER`' in the quick start")
        .trim_end_matches('/')
        .to_owned();
    let files = section
        .lines()
        .filter_map(|l| l.strip_prefix("| `")?.split('`').next().map(str::to_owned))
        .collect::<Vec<_>>();
    QuickStart {
        args: command.split_whitespace().map(str::to_owned).collect(),
        folder,
        files,
    }
}

#[test]
fn the_readme_quick_start_works_as_written() {
    let qs = readme_quick_start();
    assert!(qs.args.first().is_some_and(|a| a == "generate"), "{:?}", qs.args);
    assert!(qs.files.len() >= 4, "the table lists {:?}", qs.files);
    let cwd: PathBuf = std::env::temp_dir().join(format!("traj-quick-start-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&cwd);
    std::fs::create_dir_all(&cwd).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_traj"))
        .args(&qs.args)
        .current_dir(&cwd)
        .output()
        .expect("run traj");
    assert!(
        out.status.success(),
        "{:?}: {}",
        qs.args,
        String::from_utf8_lossy(&out.stderr)
    );
    let folder = cwd.join(&qs.folder);
    for f in &qs.files {
        let p = folder.join(f);
        assert!(
            p.metadata().is_ok_and(|m| m.len() > 0),
            "{} missing or empty",
            p.display()
        );
    }
    let report: Value = serde_json::from_slice(&std::fs::read(folder.join("generate.json")).unwrap()).unwrap();
    let count = report["count"].as_u64().unwrap();
    let refined = &report["summary"]["refined"];
    assert_eq!(refined["converged"].as_u64(), Some(count), "{refined}");
    assert_eq!(refined["lambert_agree_1e-6"].as_u64(), Some(count), "{refined}");
    // The shipped model, the README's default, made them.
    assert!(
        report["weights"]
            .as_str()
            .is_some_and(|w| w.ends_with(&format!("{}-f32.trajw", traj_models::NAME))),
        "{}",
        report["weights"]
    );
    std::fs::remove_dir_all(&cwd).ok();
}

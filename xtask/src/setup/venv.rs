//! The project-local Python venv (`<repo>/.venv`) with the PyTorch that tch 0.26 expects.
//!
//! "Already installed" is decided without importing torch (which takes seconds): the venv's
//! `bin/python` exists and `site-packages/torch/version.py` says `__version__ = '2.13.0...'`
//! (a local suffix such as `+cu130` is fine; torch-sys compares the part before `+`).

use std::path::Path;
use std::process::Command;

use crate::{paths, proc};

/// The PyTorch version tch 0.26 is built for (torch-sys checks it).
pub const TORCH_VERSION: &str = "2.13.0";

/// Makes sure the venv exists and holds `torch==TORCH_VERSION`; says what it did.
pub fn ensure() -> Result<String, String> {
    let venv = paths::venv();
    let python = venv.join("bin").join("python");
    let mut did = Vec::new();
    if !python.exists() {
        let base = base_python()?;
        proc::run(Command::new(&base).args(["-m", "venv"]).arg(&venv))?;
        did.push(format!("created {} with {base}", venv.display()));
    }
    match installed_torch_version() {
        Some(v) if version_matches(&v) => {}
        found => {
            let why = match found {
                Some(v) => format!("torch {v} found, {TORCH_VERSION} wanted"),
                None => "torch not installed".to_owned(),
            };
            eprintln!("xtask:   {why}: installing torch=={TORCH_VERSION} (about 70 s, 4.7 GB)");
            proc::run(
                Command::new(&python)
                    .args(["-m", "pip", "install", "--disable-pip-version-check"])
                    .arg(format!("torch=={TORCH_VERSION}")),
            )?;
            let now = installed_torch_version().ok_or("pip finished but torch/version.py is still missing")?;
            if !version_matches(&now) {
                return Err(format!("pip installed torch {now}, {TORCH_VERSION} wanted"));
            }
            did.push(format!("installed torch {now}"));
        }
    }
    for (package, folder) in EXTRA_PACKAGES {
        let present = paths::venv_site_packages().is_some_and(|site| site.join(folder).is_dir());
        if !present {
            eprintln!("xtask:   {package} not installed: installing it into the venv");
            proc::run(Command::new(&python).args(["-m", "pip", "install", "--disable-pip-version-check", package]))?;
            did.push(format!("installed {package}"));
        }
    }
    if did.is_empty() {
        let v = installed_torch_version().unwrap_or_default();
        return Ok(format!("present (torch {v})"));
    }
    Ok(did.join(", "))
}

/// Python packages the tests use besides torch, with the site-packages folder that shows
/// each is installed: numpy reads and writes the .npy files in the cross-checks; onnx
/// (`onnx.checker`) and onnxruntime check the exported ONNX model.
const EXTRA_PACKAGES: [(&str, &str); 3] = [("numpy", "numpy"), ("onnx", "onnx"), ("onnxruntime", "onnxruntime")];

/// The Python to create the venv with: `python3` from `PATH`.
fn base_python() -> Result<String, String> {
    if paths::on_path("python3") {
        Ok("python3".to_owned())
    } else {
        Err("python3 is not on PATH (install Python 3.11 with pip and venv, e.g. \
             `apt-get install -y python3 python3-venv python3-pip`)"
            .to_owned())
    }
}

/// `__version__` of the venv's torch, read from `torch/version.py` (torch is not imported).
pub fn installed_torch_version() -> Option<String> {
    let site = paths::venv_site_packages()?;
    read_version_py(&site.join("torch").join("version.py"))
}

fn read_version_py(path: &Path) -> Option<String> {
    parse_version_py(&std::fs::read_to_string(path).ok()?)
}

/// The value of the `__version__ = '...'` line of a `version.py`.
pub fn parse_version_py(text: &str) -> Option<String> {
    text.lines().find_map(|line| {
        let rest = line.trim().strip_prefix("__version__")?.trim_start();
        let value = rest.strip_prefix('=')?.trim();
        Some(value.trim_matches(|c| c == '\'' || c == '"').to_owned())
    })
}

/// Whether `version` is [`TORCH_VERSION`], with or without a `+local` suffix.
pub fn version_matches(version: &str) -> bool {
    version.split('+').next() == Some(TORCH_VERSION)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_torch_version_py() {
        let text = "from typing import Optional\n\n__all__ = ['__version__']\n\
                    __version__ = '2.13.0+cu130'\ndebug = False\n";
        assert_eq!(parse_version_py(text).as_deref(), Some("2.13.0+cu130"));
        assert_eq!(parse_version_py("x = 1\n"), None);
    }

    #[test]
    fn version_match_ignores_local_suffix_only() {
        assert!(version_matches("2.13.0"));
        assert!(version_matches("2.13.0+cpu"));
        assert!(!version_matches("2.13.1"));
        assert!(!version_matches("2.12.0+cu126"));
    }
}

//! Where things are, all relative to the repository root (the parent of `xtask/`).

use std::path::{Path, PathBuf};

/// The repository root: the folder holding the workspace's `Cargo.toml`.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("xtask lives one level below the repository root")
        .to_path_buf()
}

/// The project-local Python virtual environment, `<repo>/.venv`.
pub fn venv() -> PathBuf {
    repo_root().join(".venv")
}

/// The firmware workspace, `<repo>/firmware-demo` (its own cargo workspace).
pub fn firmware() -> PathBuf {
    repo_root().join("firmware-demo")
}

/// The first `site-packages` folder of the venv (`.venv/lib/python3*/site-packages`), if any.
pub fn venv_site_packages() -> Option<PathBuf> {
    let lib = venv().join("lib");
    let mut candidates: Vec<PathBuf> = std::fs::read_dir(&lib)
        .ok()?
        .filter_map(|entry| entry.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("python3"))
        })
        .map(|p| p.join("site-packages"))
        .filter(|p| p.is_dir())
        .collect();
    candidates.sort();
    candidates.pop()
}

/// Whether an executable named `name` is on `PATH`.
pub fn on_path(name: &str) -> bool {
    find_on_path(name).is_some()
}

/// The first `PATH` entry holding an executable file named `name`.
pub fn find_on_path(name: &str) -> Option<PathBuf> {
    use std::os::unix::fs::PermissionsExt;
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path).map(|dir| dir.join(name)).find(|p| {
        p.metadata()
            .is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
    })
}

//! An installed `traj` stands alone: the shipped models are built into the binary, so with the
//! checkout's `models/` and `configs/` hidden (an empty tmpfs mounted over each in a private
//! mount namespace, `unshare --user --map-root-user --mount`) and the working directory
//! elsewhere, `traj generate --refine` and `traj low-thrust generate` still run on the shipped
//! models and name them.

use std::path::Path;
use std::process::Command;

#[test]
fn traj_runs_with_the_checkouts_models_hidden() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let out = std::env::temp_dir().join(format!("traj-standalone-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    std::fs::create_dir_all(&out).unwrap();
    let traj = env!("CARGO_BIN_EXE_traj");
    let script = format!(
        "mount -t tmpfs none '{models}' && mount -t tmpfs none '{configs}' && test -z \"$(ls '{models}')\" && cd '{out}' && \
         '{traj}' --json generate --depart 2005-08-15 --tof-days 200 --count 2 --refine --out '{out}/ballistic' > ballistic.json && \
         '{traj}' --json low-thrust generate --depart 2005-06-21 --tof-days 400 --count 1 > low-thrust.json",
        models = root.join("models").display(),
        configs = root.join("configs").display(),
        out = out.display(),
    );
    let o = Command::new("unshare")
        .args(["--user", "--map-root-user", "--mount", "sh", "-c", &script])
        .output()
        .expect("unshare (util-linux) runs");
    assert!(
        o.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let read = |f: &str| -> serde_json::Value { serde_json::from_slice(&std::fs::read(out.join(f)).unwrap()).unwrap() };
    let ballistic = read("ballistic.json");
    assert_eq!(ballistic["weights"], traj_models::F32_REPO_PATH);
    assert_eq!(ballistic["summary"]["refined"]["converged"], 2, "{ballistic}");
    let low_thrust = read("low-thrust.json");
    assert_eq!(low_thrust["weights"], traj_models::low_thrust::F32_REPO_PATH);
    assert_eq!(low_thrust["guesses"].as_array().unwrap().len(), 1);
    // The models are where they were outside the namespace.
    assert!(Path::new(traj_models::F32_TRAJW).is_file());
    std::fs::remove_dir_all(&out).ok();
}

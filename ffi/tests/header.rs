//! `include/traj.h` is what cbindgen generates from `src/lib.rs` today. Run with
//! `TRAJ_BLESS_HEADER=1` to rewrite it after changing the interface.

use std::path::Path;

#[test]
fn the_committed_header_is_up_to_date() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config = cbindgen::Config::from_file(dir.join("cbindgen.toml")).expect("read cbindgen.toml");
    let mut generated = Vec::new();
    cbindgen::Builder::new()
        .with_crate(dir)
        .with_config(config)
        .generate()
        .expect("cbindgen generates the header")
        .write(&mut generated);
    let generated = String::from_utf8(generated).expect("the header is UTF-8");
    let path = dir.join("include/traj.h");
    if std::env::var_os("TRAJ_BLESS_HEADER").is_some() {
        std::fs::write(&path, &generated).expect("write include/traj.h");
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        committed == generated,
        "include/traj.h is stale: regenerate it with `TRAJ_BLESS_HEADER=1 cargo test --manifest-path ffi/Cargo.toml --test header`"
    );
}

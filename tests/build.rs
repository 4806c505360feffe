//! Gives the test binaries an rpath to libtorch, as `host-train/build.rs` does for `traj`:
//! these tests link `traj-host`, and so libtorch, through the library.
fn main() {
    println!("cargo:rerun-if-env-changed=DEP_TCH_LIBTORCH_LIB");
    if let Ok(dir) = std::env::var("DEP_TCH_LIBTORCH_LIB") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
}

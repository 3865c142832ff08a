//! Puts memory.x where the linker finds it and links with cortex-m-rt's link.x (here rather
//! than in .cargo/config.toml, so `--manifest-path` builds from anywhere work too); rebuilds
//! when `SMH_HSE_HZ` (the board's crystal, read by `option_env!` in main.rs) changes.
use std::{env, fs, path::PathBuf};

fn main() {
    let out = PathBuf::from(env::var_os("OUT_DIR").expect("OUT_DIR"));
    fs::copy("memory.x", out.join("memory.x")).expect("copy memory.x");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-env-changed=SMH_HSE_HZ");
    if env::var("TARGET").is_ok_and(|t| t.starts_with("thumb")) {
        println!("cargo:rustc-link-arg-bins=-Tlink.x");
    }
}

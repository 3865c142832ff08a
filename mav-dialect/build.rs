//! Generates the `smh` dialect module from `message_definitions/smh.xml` with mavlink-bindgen.
//!
//! mavlink-bindgen resolves `<include>`s relative to the top XML file's folder, so
//! `common.xml`, `standard.xml` and `minimal.xml` sit beside `smh.xml`.

use std::env;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use mavlink_bindgen::XmlDefinitions;

fn main() -> ExitCode {
    let manifest_dir = PathBuf::from(env::var("CARGO_MANIFEST_DIR").expect("CARGO_MANIFEST_DIR"));
    let out_dir = PathBuf::from(env::var("OUT_DIR").expect("OUT_DIR"));
    let defs = manifest_dir.join("message_definitions");
    let top = defs.join("smh.xml");

    let generated = match mavlink_bindgen::generate(XmlDefinitions::Files(vec![&top]), &out_dir) {
        Ok(g) => g,
        Err(e) => {
            eprintln!("mavlink-bindgen failed on {}: {e}", top.display());
            return ExitCode::FAILURE;
        }
    };
    assert!(
        generated.bindings.iter().any(|b| b.module_name == "smh"),
        "mavlink-bindgen did not produce the smh module"
    );

    // The generated mod.rs puts each module behind a `dialect-<name>` feature; this crate has
    // exactly one dialect, always on, so declare the module ourselves.
    let module_decl = "#[allow(non_camel_case_types)]\n\
        #[allow(non_snake_case)]\n\
        #[allow(clippy::all)]\n\
        #[allow(missing_docs)]\n\
        pub mod smh;\n";
    fs::write(out_dir.join("smh_mod.rs"), module_decl).expect("write smh_mod.rs");

    // Rebuild when any definition file changes (mavlink-bindgen only reports the top file,
    // not the included ones).
    println!("cargo:rerun-if-changed=build.rs");
    rerun_for_xml_in(&defs);
    ExitCode::SUCCESS
}

fn rerun_for_xml_in(dir: &Path) {
    println!("cargo:rerun-if-changed={}", dir.display());
    if let Ok(entries) = fs::read_dir(dir) {
        for entry in entries.flatten() {
            let path = entry.path();
            if path.extension().is_some_and(|e| e == "xml") {
                println!("cargo:rerun-if-changed={}", path.display());
            }
        }
    }
}

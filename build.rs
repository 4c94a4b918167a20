//! Tells the tests whether the real R2R-CE data is at hand (`$VTI_R2R_CE_DIR`, else
//! `../shared/data/r2r-ce` beside the checkout): the test that needs it is compiled as ignored,
//! with the reason, when it is not. Nothing of the library or the binary depends on it.

use std::path::PathBuf;

fn main() {
    println!("cargo::rustc-check-cfg=cfg(r2r_ce_data)");
    println!("cargo::rerun-if-changed=build.rs");
    println!("cargo::rerun-if-env-changed=VTI_R2R_CE_DIR");
    let dir = match std::env::var_os("VTI_R2R_CE_DIR") {
        Some(d) => PathBuf::from(d),
        None => PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR").unwrap_or_default())
            .join("../shared/data/r2r-ce"),
    };
    if dir.join("val_seen_gt.json.gz").is_file() {
        println!("cargo::rustc-cfg=r2r_ce_data");
    }
}

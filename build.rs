//! Tells the tests whether the real R2R-CE data is at hand (`$VTI_R2R_CE_DIR`, else
//! `../shared/data/r2r-ce` beside the checkout), and the real sequences with ground truth
//! (`$VTI_REAL_DIR`, else `../shared/data/real`): the tests that need them are compiled as
//! ignored, with the reason, when they are not. Nothing of the library or the binary depends on
//! them.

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
    println!("cargo::rustc-check-cfg=cfg(real_data)");
    println!("cargo::rerun-if-env-changed=VTI_REAL_DIR");
    let real = match std::env::var_os("VTI_REAL_DIR") {
        Some(d) => PathBuf::from(d),
        None => PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR").unwrap_or_default())
            .join("../shared/data/real"),
    };
    if real.join("7scenes-tsdf-fusion-1000/groundtruth.csv").is_file() {
        println!("cargo::rustc-cfg=real_data");
    }
}

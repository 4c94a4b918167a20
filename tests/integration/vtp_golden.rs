//! Golden images of the visual trajectory prompts: a fixed scene drawn by `vti::vtp` must match
//! `tests/fixtures/vtp/*.png` within a small tolerance. `VTI_BLESS=1 cargo test --test integration
//! vtp_golden` rewrites them after a deliberate change; look at them before committing.
//!
//! `opencv_authors_*.png` are the same scene as OpenCV drew it, before vti drew with its own
//! rasteriser (`vti::vtp::raster`): the prompts must still look as they did then.

use std::path::PathBuf;

use vti::geometry::{Camera, Pose};
use vti::vtp::draw::{Cue, draw};
use vti::vtp::ribbon::{Preset, centreline};

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/vtp")
        .join(name)
}

/// A grey 256x384 view with a route that bears left, a turn arrow and a goal flag.
fn scene(preset: Preset) -> (Vec<u8>, Vec<u8>) {
    let (w, h) = (256, 384);
    let camera = Camera::from_hfov(w, h, 90.0).unwrap();
    let pose = Pose::from_yaw([0.0, 1.25, 0.0], 0.0);
    let route: Vec<[f64; 3]> = (0..16)
        .map(|i| {
            let s = 0.25 * i as f64;
            [-(s - 1.5).max(0.0) * 0.6, 0.0, -s]
        })
        .collect();
    let line = centreline(&camera, &pose, None, &route, preset).unwrap();
    let frame: Vec<u8> = (0..w * h)
        .flat_map(|i| [110, 115, (120 + (i / w) / 8) as u8])
        .collect();
    let cues = [
        Cue::Ribbon(line),
        Cue::Arrow {
            left: true,
            degrees: 60,
        },
        Cue::Marker([70.0, 170.0]),
    ];
    draw(&frame, w, h, &cues).unwrap()
}

fn check(name: &str, got: &[u8], w: u32, h: u32, max_mean: f64) {
    let path = fixture(name);
    if std::env::var_os("VTI_BLESS").is_some() && !name.starts_with("opencv_") {
        image::RgbImage::from_raw(w, h, got.to_vec())
            .unwrap()
            .save(&path)
            .unwrap();
    }
    let want = image::open(&path)
        .unwrap_or_else(|e| panic!("{}: {e} (VTI_BLESS=1 writes it)", path.display()))
        .into_rgb8();
    assert_eq!(want.dimensions(), (w, h), "{name}");
    let diff: f64 = want
        .as_raw()
        .iter()
        .zip(got)
        .map(|(a, b)| (*a as f64 - *b as f64).abs())
        .sum();
    let mean = diff / got.len() as f64;
    assert!(
        mean <= max_mean,
        "{name}: mean difference {mean:.3} per channel"
    );
}

#[test]
fn the_prompts_match_their_golden_images() {
    for (preset, tag) in [(Preset::Reference, "authors"), (Preset::Paper, "paper")] {
        let (overlay, mask) = scene(preset);
        check(&format!("{tag}_overlay.png"), &overlay, 256, 384, 0.5);
        // Masks are binary and drawn without anti-aliasing: allow 0.2% of values to differ.
        check(&format!("{tag}_mask.png"), &mask, 256, 384, 0.002 * 255.0);
    }
}

#[test]
fn the_prompts_look_as_opencv_drew_them() {
    let (overlay, mask) = scene(Preset::Reference);
    // Within a few levels on average: the ribbon's and the arrow's anti-aliased edges and the
    // label's letters (OpenCV's Hershey font there, vti's stroke font here) differ a little.
    check("opencv_authors_overlay.png", &overlay, 256, 384, 3.0);
    // The masks' shapes: at most 1% of values differ.
    check("opencv_authors_mask.png", &mask, 256, 384, 0.01 * 255.0);
}

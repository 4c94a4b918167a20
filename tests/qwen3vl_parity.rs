//! Parity of vti's Qwen3-VL with the reference implementation: a tiny random checkpoint and the
//! reference's intermediate results, written by scripts/make_qwen3vl_fixtures.py with
//! `transformers` (f32, eager attention).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use vti::vlm::{Image, Qwen3Vl, VlmError};

const TOLERANCE: f32 = 1e-4;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/qwen3vl")
}

fn cases() -> HashMap<String, Tensor> {
    candle_core::safetensors::load(fixtures().join("cases.safetensors"), &Device::Cpu).unwrap()
}

fn model() -> Qwen3Vl {
    Qwen3Vl::load(&fixtures().join("model"), DType::F32, &Device::Cpu).unwrap()
}

fn max_diff(a: &Tensor, b: &Tensor) -> f32 {
    assert_eq!(a.dims(), b.dims());
    (a - b).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap()
}

fn assert_close(name: &str, got: &Tensor, want: &Tensor) {
    let d = max_diff(got, want);
    assert!(d < TOLERANCE, "{name}: max difference {d}");
}

fn ints(t: &Tensor) -> Vec<i64> {
    t.flatten_all().unwrap().to_vec1::<i64>().unwrap()
}

/// The case's token ids and images.
fn inputs(c: &HashMap<String, Tensor>, case: &str) -> (Vec<u32>, Vec<Image>) {
    let ids = ints(&c[&format!("{case}.input_ids")]).into_iter().map(|t| t as u32).collect();
    let grids = ints(&c[&format!("{case}.grid_thw")]);
    let pixels = &c[&format!("{case}.pixel_values")];
    let mut start = 0;
    let images = grids
        .chunks(3)
        .map(|g| {
            let grid = [g[0] as usize, g[1] as usize, g[2] as usize];
            let n = grid[0] * grid[1] * grid[2];
            let image = Image {
                pixel_values: pixels.narrow(0, start, n).unwrap(),
                grid,
            };
            start += n;
            image
        })
        .collect();
    (ids, images)
}

fn argmax(logits: &Tensor) -> u32 {
    logits.flatten_all().unwrap().argmax(0).unwrap().to_scalar::<u32>().unwrap()
}

fn check_case(m: &mut Qwen3Vl, c: &HashMap<String, Tensor>, case: &str) {
    let (ids, images) = inputs(c, case);
    let out = m.encode_images(&images, &mut |_, x| Ok(x)).unwrap().unwrap();
    assert_close(&format!("{case} embedding"), &out.embedded, &c[&format!("{case}.vision.embed")]);
    assert_close(&format!("{case} merged"), &out.merged, &c[&format!("{case}.vision.merged")]);
    assert_eq!(out.deepstack.len(), 2);
    for (k, d) in out.deepstack.iter().enumerate() {
        assert_close(&format!("{case} deepstack {k}"), d, &c[&format!("{case}.vision.deepstack.{k}")]);
    }
    let grids: Vec<_> = images.iter().map(|i| i.grid).collect();
    let (positions, delta) = m.positions(&ids, &grids).unwrap();
    let want = ints(&c[&format!("{case}.position_ids")]);
    let n = ids.len();
    for (i, p) in positions.iter().enumerate() {
        assert_eq!(*p, [want[i], want[n + i], want[2 * n + i]], "{case} position {i}");
    }
    assert_eq!(delta, ints(&c[&format!("{case}.rope_delta")])[0]);
    let logits = m.prefill(&ids, &images, &mut |_, x| Ok(x), true).unwrap();
    assert_close(&format!("{case} logits"), &logits, &c[&format!("{case}.logits")]);
    // Greedy decoding from the last prompt token gives the reference's tokens.
    let want: Vec<u32> = ints(&c[&format!("{case}.generated")]).into_iter().map(|t| t as u32).collect();
    let mut token = argmax(&m.prefill(&ids, &images, &mut |_, x| Ok(x), false).unwrap());
    let mut got = vec![token];
    while got.len() < want.len() {
        token = argmax(&m.step(token).unwrap());
        got.push(token);
    }
    assert_eq!(got, want, "{case} greedy tokens");
}

#[test]
fn a_single_image_prompt_matches_the_reference() {
    check_case(&mut model(), &cases(), "single");
}

#[test]
fn a_prompt_of_images_of_three_sizes_matches_the_reference() {
    check_case(&mut model(), &cases(), "multi");
}

#[test]
fn prompts_that_do_not_fit_their_images_are_errors() {
    let c = cases();
    let mut m = model();
    let (mut ids, images) = inputs(&c, "multi");
    let err = m.prefill(&ids, &images[..2], &mut |_, x| Ok(x), false).unwrap_err();
    assert!(matches!(err, VlmError::Input(_)) && err.to_string().contains("more image placeholders"), "{err}");
    let first = ids.iter().position(|&t| t == 1000).unwrap();
    ids.remove(first);
    let err = m.prefill(&ids, &images, &mut |_, x| Ok(x), false).unwrap_err().to_string();
    assert!(err.contains("placeholders"), "{err}");
    let err = m.prefill(&[5000], &[], &mut |_, x| Ok(x), false).unwrap_err().to_string();
    assert!(err.contains("token 5000 is outside the vocabulary"), "{err}");
}

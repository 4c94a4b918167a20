//! Parity of vti's Qwen3-VL with the reference implementation: a tiny random checkpoint and the
//! reference's intermediate results, written by scripts/fixtures/make_qwen3vl_fixtures.py with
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
    (a - b)
        .unwrap()
        .abs()
        .unwrap()
        .flatten_all()
        .unwrap()
        .max(0)
        .unwrap()
        .to_scalar::<f32>()
        .unwrap()
}

fn assert_close(name: &str, got: &Tensor, want: &Tensor) {
    let d = max_diff(got, want);
    assert!(d < TOLERANCE, "{name}: max difference {d}");
}

fn ints(t: &Tensor) -> Vec<i64> {
    t.flatten_all().unwrap().to_vec1::<i64>().unwrap()
}

/// Token ids stored as i64.
fn token_ids(t: &Tensor) -> Vec<u32> {
    ints(t).into_iter().map(|t| t as u32).collect()
}

/// `n` greedy tokens after the prompt, the vision tower hooked by `after_block`.
fn greedy(
    m: &mut Qwen3Vl,
    ids: &[u32],
    images: &[Image],
    after_block: &mut dyn FnMut(usize, Tensor) -> candle_core::Result<Tensor>,
    n: usize,
) -> Vec<u32> {
    let mut token = argmax(&m.prefill(ids, images, after_block, false).unwrap());
    let mut got = vec![token];
    while got.len() < n {
        token = argmax(&m.step(token).unwrap());
        got.push(token);
    }
    got
}

/// The case's token ids and images.
fn inputs(c: &HashMap<String, Tensor>, case: &str) -> (Vec<u32>, Vec<Image>) {
    let ids = token_ids(&c[&format!("{case}.input_ids")]);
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
    logits
        .flatten_all()
        .unwrap()
        .argmax(0)
        .unwrap()
        .to_scalar::<u32>()
        .unwrap()
}

fn check_case(m: &mut Qwen3Vl, c: &HashMap<String, Tensor>, case: &str) {
    let (ids, images) = inputs(c, case);
    let out = m
        .encode_images(&images, &mut |_, x| Ok(x))
        .unwrap()
        .unwrap();
    assert_close(
        &format!("{case} embedding"),
        &out.embedded,
        &c[&format!("{case}.vision.embed")],
    );
    assert_close(
        &format!("{case} merged"),
        &out.merged,
        &c[&format!("{case}.vision.merged")],
    );
    assert_eq!(out.deepstack.len(), 2);
    for (k, d) in out.deepstack.iter().enumerate() {
        assert_close(
            &format!("{case} deepstack {k}"),
            d,
            &c[&format!("{case}.vision.deepstack.{k}")],
        );
    }
    let grids: Vec<_> = images.iter().map(|i| i.grid).collect();
    let (positions, delta) = m.positions(&ids, &grids).unwrap();
    let want = ints(&c[&format!("{case}.position_ids")]);
    let n = ids.len();
    for (i, p) in positions.iter().enumerate() {
        assert_eq!(
            *p,
            [want[i], want[n + i], want[2 * n + i]],
            "{case} position {i}"
        );
    }
    assert_eq!(delta, ints(&c[&format!("{case}.rope_delta")])[0]);
    let logits = m.prefill(&ids, &images, &mut |_, x| Ok(x), true).unwrap();
    assert_close(
        &format!("{case} logits"),
        &logits,
        &c[&format!("{case}.logits")],
    );
    // Greedy decoding from the last prompt token gives the reference's tokens.
    let want = token_ids(&c[&format!("{case}.generated")]);
    let got = greedy(m, &ids, &images, &mut |_, x| Ok(x), want.len());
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
    let err = m
        .prefill(&ids, &images[..2], &mut |_, x| Ok(x), false)
        .unwrap_err();
    assert!(
        matches!(err, VlmError::Input(_)) && err.to_string().contains("more image placeholders"),
        "{err}"
    );
    let first = ids.iter().position(|&t| t == 1000).unwrap();
    ids.remove(first);
    let err = m
        .prefill(&ids, &images, &mut |_, x| Ok(x), false)
        .unwrap_err()
        .to_string();
    assert!(err.contains("placeholders"), "{err}");
    let err = m
        .prefill(&[5000], &[], &mut |_, x| Ok(x), false)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("token 5000 is outside the vocabulary"),
        "{err}"
    );
}

/// The VTP encoder and modulator against a PyTorch module built to the authors' spec, loaded from
/// `.pt` files, hooked after block 1 of the tiny tower (the authors' block 7 of 27).
#[test]
fn vtmod_matches_the_reference_module() {
    use vti::vlm::vtmod::{Order, VpEncoder, VtMod};
    let c = cases();
    let mut m = model();
    let dir = fixtures().join("vtmod");
    let vt = VtMod::load(&dir, 32, 4, DType::F32, &Device::Cpu).unwrap();
    assert_eq!(vt.adapters.iter().map(|a| a.0).collect::<Vec<_>>(), [1]);
    assert_eq!(vt.order, Order::Reference);
    let (ids, images) = inputs(&c, "multi");
    let grids: Vec<_> = images.iter().map(|i| i.grid).collect();
    let masks: Vec<Tensor> = (0..3)
        .map(|i| c[&format!("vtmod.masks.{i}")].clone())
        .collect();
    let features = vt.features(&masks, &grids, 2).unwrap();
    assert_close("vtmod features", &features, &c["vtmod.features"]);
    let out = m
        .encode_images(&images, &mut vt.hook(&features))
        .unwrap()
        .unwrap();
    assert_close("vtmod merged", &out.merged, &c["vtmod.vision.merged"]);
    for k in 0..2 {
        assert_close(
            "vtmod deepstack",
            &out.deepstack[k],
            &c[&format!("vtmod.vision.deepstack.{k}")],
        );
    }
    let logits = m
        .prefill(&ids, &images, &mut vt.hook(&features), true)
        .unwrap();
    assert_close("vtmod logits", &logits, &c["vtmod.logits"]);
    let want = token_ids(&c["vtmod.generated"]);
    let got = greedy(&mut m, &ids, &images, &mut vt.hook(&features), want.len());
    assert_eq!(got, want, "vtmod greedy tokens");
    // The authors save bf16 weights; those load too and give nearly the same features.
    let vb =
        candle_nn::VarBuilder::from_pth(dir.join("vp_encoder.bf16.pt"), DType::F32, &Device::Cpu)
            .unwrap();
    let bf16 = VpEncoder::load(vb)
        .unwrap()
        .forward(&masks[0], grids[0])
        .unwrap();
    let f32_ = vt.encoder.forward(&masks[0], grids[0]).unwrap();
    let d = max_diff(&bf16, &f32_);
    assert!(d > 0.0 && d < 0.05, "bf16 weights: {d}");
}

/// The aligned order gives each token its own patch's feature: a permutation of the reference
/// order within each 2×2 window.
#[test]
fn the_aligned_order_puts_each_patch_feature_on_its_token() {
    use vti::vlm::vtmod::{Order, VtMod};
    let c = cases();
    let mut vt = VtMod::load(&fixtures().join("vtmod"), 32, 4, DType::F32, &Device::Cpu).unwrap();
    let mask = c["vtmod.masks.0"].clone();
    let reference = vt
        .features(std::slice::from_ref(&mask), &[[1, 6, 8]], 2)
        .unwrap();
    vt.order = Order::Paper;
    let aligned = vt.features(&[mask], &[[1, 6, 8]], 2).unwrap();
    let row = |t: &Tensor, i: usize| t.get(i).unwrap();
    // Token 2 is patch (1, 0): raster row 8; token 4 is patch (0, 2): raster row 2.
    assert_eq!(max_diff(&row(&aligned, 2), &row(&reference, 8)), 0.0);
    assert_eq!(max_diff(&row(&aligned, 4), &row(&reference, 2)), 0.0);
    assert_eq!(max_diff(&row(&aligned, 0), &row(&reference, 0)), 0.0);
    assert!(max_diff(&aligned, &reference) > 0.0);
}

#[test]
fn broken_checkpoints_name_the_tensor_or_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let src = fixtures().join("model");
    let weights =
        candle_core::safetensors::load(src.join("model.safetensors"), &Device::Cpu).unwrap();
    let config = std::fs::read_to_string(src.join("config.json")).unwrap();
    let try_load = |tensors: &HashMap<String, Tensor>, config: &str| -> String {
        let d = dir.path();
        std::fs::write(d.join("config.json"), config).unwrap();
        candle_core::safetensors::save(tensors, d.join("model.safetensors")).unwrap();
        match Qwen3Vl::load(d, DType::F32, &Device::Cpu) {
            Ok(_) => String::new(),
            Err(e) => e.to_string(),
        }
    };
    assert_eq!(try_load(&weights, &config), "", "the copy loads");
    let mut missing = weights.clone();
    missing.remove("model.visual.blocks.2.attn.qkv.weight");
    let err = try_load(&missing, &config);
    assert!(
        err.contains("model.visual.blocks.2.attn.qkv.weight"),
        "{err}"
    );
    let mut wrong = weights.clone();
    wrong.insert(
        "model.language_model.norm.weight".into(),
        Tensor::ones(63, DType::F32, &Device::Cpu).unwrap(),
    );
    let err = try_load(&wrong, &config);
    assert!(
        err.contains("model.language_model.norm.weight") && err.contains("shape"),
        "{err}"
    );
    let err = try_load(
        &weights,
        &config.replace("\"num_hidden_layers\": 3", "\"num_hidden_layers\": 4"),
    );
    assert!(err.contains("model.language_model.layers.3"), "{err}");
    let err = try_load(
        &weights,
        &config.replace(
            "\"mrope_section\": [\n        4,",
            "\"mrope_section\": [\n        5,",
        ),
    );
    assert!(
        err.contains("config.json") && err.contains("mrope_section"),
        "{err}"
    );
    let err = try_load(&weights, "{");
    assert!(err.contains("config.json"), "{err}");
}

fn rgb(t: &Tensor) -> image::RgbImage {
    let (h, w, _) = t.dims3().unwrap();
    image::RgbImage::from_raw(
        w as u32,
        h as u32,
        t.flatten_all().unwrap().to_vec1::<u8>().unwrap(),
    )
    .unwrap()
}

#[test]
fn images_are_processed_as_the_reference_processor_does() {
    use vti::vlm::processor::ImageProcessor;
    let c = cases();
    let m = model();
    let p = ImageProcessor::for_checkpoint(&fixtures().join("model"), &m.config().vision_config)
        .unwrap();
    assert_eq!((p.min_pixels, p.max_pixels), (1024, 6000));
    // Sizes within the limits are kept: the patches are exactly the reference's.
    let (_, images) = inputs(&c, "multi");
    for (i, want) in images.iter().enumerate() {
        let got = p
            .process(&rgb(&c[&format!("multi.image.{i}")]), &Device::Cpu)
            .unwrap();
        assert_eq!(got.grid, want.grid);
        assert_eq!(
            max_diff(&got.pixel_values, &want.pixel_values),
            0.0,
            "image {i}"
        );
    }
    // Too many pixels: resized as transformers' PIL processor does, to the same values.
    let got = p.process(&rgb(&c["resize.image"]), &Device::Cpu).unwrap();
    let grid = ints(&c["resize.grid_thw"]);
    assert_eq!(got.grid.map(|g| g as i64).to_vec(), grid);
    let d = max_diff(&got.pixel_values, &c["resize.pixel_values"]);
    assert!(d < 1e-5, "resized pixel values differ by {d}");
    // A wrong processor file names itself.
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("preprocessor_config.json"),
        r#"{"patch_size": 14}"#,
    )
    .unwrap();
    let err = ImageProcessor::for_checkpoint(dir.path(), &m.config().vision_config)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("preprocessor_config.json") && err.contains("14"),
        "{err}"
    );
}

#[test]
fn the_tokenizer_gives_the_reference_ids() {
    use vti::vlm::prompt::Tokenizer;
    let c = cases();
    let m = model();
    let tok = Tokenizer::for_checkpoint(&fixtures().join("model"), m.config()).unwrap();
    let sentences: Vec<String> = serde_json::from_str(
        &std::fs::read_to_string(fixtures().join("tokenizer_cases.json")).unwrap(),
    )
    .unwrap();
    for (i, s) in sentences.iter().enumerate() {
        let want = token_ids(&c[&format!("text.{i}")]);
        assert_eq!(tok.encode(s).unwrap(), want, "sentence {i}");
    }
    assert_eq!(tok.stop, [1004, 1006]);
    assert_eq!(
        tok.decode(&tok.encode(&sentences[2]).unwrap()).unwrap(),
        "Exit the bedroom, turn RIGHT; wait by the 2nd door (near the plant)!"
    );
    // A tokenizer whose special tokens disagree with config.json is refused.
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(
        fixtures().join("model/tokenizer.json"),
        dir.path().join("tokenizer.json"),
    )
    .unwrap();
    let mut config = m.config().clone();
    config.image_token_id = 999;
    let err = Tokenizer::for_checkpoint(dir.path(), &config)
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("<|image_pad|> is token 1000") && err.contains("999"),
        "{err}"
    );
}

/// Every weight gets a gradient through the whole model (vision tower, DeepStack, decoder), so
/// the same code can be trained: no op on the way lacks a backward pass.
#[test]
fn gradients_reach_every_weight() {
    let c = cases();
    let config = vti::vlm::Config::from_file(&fixtures().join("model/config.json")).unwrap();
    let mut map = candle_nn::VarMap::new();
    let vb = candle_nn::VarBuilder::from_varmap(&map, DType::F32, &Device::Cpu);
    let mut m = Qwen3Vl::from_var_builder(vb, config).unwrap();
    map.load(fixtures().join("model/model.safetensors"))
        .unwrap();
    let (ids, images) = inputs(&c, "multi");
    let logits = m.prefill(&ids, &images, &mut |_, x| Ok(x), true).unwrap();
    assert_close("trainable logits", &logits, &c["multi.logits"]);
    let loss = logits.sqr().unwrap().mean_all().unwrap();
    let grads = loss.backward().unwrap();
    let data = map.data().lock().unwrap();
    assert_eq!(data.len(), 105);
    for (name, var) in data.iter() {
        let g = grads
            .get(var.as_tensor())
            .unwrap_or_else(|| panic!("{name} has no gradient"));
        let norm = g
            .sqr()
            .unwrap()
            .sum_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!(norm > 0.0, "{name} has a zero gradient");
    }
}

#[test]
fn prompts_beyond_the_position_limit_are_refused() {
    use vti::vlm::generate::{Sampling, generate};
    let mut m = model();
    let ids = vec![7u32; 4000];
    let err = generate(
        &mut m,
        &ids,
        &[],
        &mut |_, x| Ok(x),
        &Sampling::default(),
        &[],
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("max_position_embeddings of 4096"), "{err}");
}

/// scripts/test.sh runs these tests twice: with vti's own CPU kernels, and with
/// `VTI_PLAIN_OPS=1`, through the plain candle ops that CUDA runs. This says which run it is,
/// so that a misspelt switch cannot leave the second run on the first's path.
#[test]
fn the_plain_ops_switch_is_read_from_the_environment() {
    let asked = std::env::var("VTI_PLAIN_OPS").is_ok_and(|v| v == "1");
    assert_eq!(vti::vlm::fast_paths::plain_ops(), asked);
    assert_eq!(vti::vlm::fast_paths::own_kernels(&Device::Cpu), !asked);
}

/// bfloat16 weights and activations, as on a GPU: the same model to bf16's precision.
#[test]
fn bf16_follows_f32() {
    let c = cases();
    let mut m = Qwen3Vl::load(&fixtures().join("model"), DType::BF16, &Device::Cpu).unwrap();
    let (ids, images) = inputs(&c, "single");
    let logits = m.prefill(&ids, &images, &mut |_, x| Ok(x), true).unwrap();
    assert_eq!(logits.dtype(), DType::F32);
    let want = &c["single.logits"];
    let mean = (&logits - want)
        .unwrap()
        .abs()
        .unwrap()
        .mean_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    let scale = want
        .abs()
        .unwrap()
        .mean_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    assert!(
        mean > 0.0 && mean < 0.05 * scale,
        "mean difference {mean} for logits of mean size {scale}"
    );
}

/// Checkpoints as the Hub has them for the bigger models (several shards) and for the 2B and 4B
/// ones (the head tied to the embedding, no `lm_head.weight`).
#[test]
fn sharded_and_tied_checkpoints_load() {
    let c = cases();
    let (ids, images) = inputs(&c, "single");
    let src = fixtures().join("model");
    let weights =
        candle_core::safetensors::load(src.join("model.safetensors"), &Device::Cpu).unwrap();
    let config = std::fs::read_to_string(src.join("config.json")).unwrap();
    let logits = |dir: &Path| {
        let mut m = Qwen3Vl::load(dir, DType::F32, &Device::Cpu).unwrap();
        m.prefill(&ids, &images, &mut |_, x| Ok(x), true).unwrap()
    };
    let sharded = tempfile::tempdir().unwrap();
    std::fs::write(sharded.path().join("config.json"), &config).unwrap();
    let (a, b): (HashMap<_, _>, HashMap<_, _>) = weights
        .iter()
        .map(|(k, v)| (k.clone(), v.clone()))
        .partition(|(k, _)| k.contains("visual"));
    candle_core::safetensors::save(&a, sharded.path().join("model-00001-of-00002.safetensors"))
        .unwrap();
    candle_core::safetensors::save(&b, sharded.path().join("model-00002-of-00002.safetensors"))
        .unwrap();
    assert_close("sharded", &logits(sharded.path()), &c["single.logits"]);

    // Tied: the head is the embedding, the same as an untied head that copies it.
    let tied = tempfile::tempdir().unwrap();
    let copy = tempfile::tempdir().unwrap();
    let embed = weights["model.language_model.embed_tokens.weight"].clone();
    let mut without = weights.clone();
    without.remove("lm_head.weight");
    std::fs::write(
        tied.path().join("config.json"),
        config.replace(
            "\"tie_word_embeddings\": false",
            "\"tie_word_embeddings\": true",
        ),
    )
    .unwrap();
    candle_core::safetensors::save(&without, tied.path().join("model.safetensors")).unwrap();
    let mut with_copy = weights.clone();
    with_copy.insert("lm_head.weight".into(), embed);
    std::fs::write(copy.path().join("config.json"), &config).unwrap();
    candle_core::safetensors::save(&with_copy, copy.path().join("model.safetensors")).unwrap();
    let (t, u) = (logits(tied.path()), logits(copy.path()));
    assert_eq!(max_diff(&t, &u), 0.0);
    assert!(max_diff(&t, &c["single.logits"]) > 0.01);
}

/// On a GPU: the same results as the reference in f32, and bf16 close to them. Listed as ignored
/// in the test command's CUDA build, which runs on machines without a GPU; on one, run
/// `cargo test --features cuda --test qwen3vl_parity -- --ignored`. The GPU bundle's check
/// (scripts/gpu/check.sh, parts 1 and 2) covers the same ground where there is no cargo.
#[cfg(feature = "cuda")]
#[test]
#[ignore = "needs an NVIDIA GPU"]
fn cuda_matches_the_reference() {
    let c = cases();
    let device = Device::new_cuda(0).unwrap();
    for (dtype, tolerance) in [(DType::F32, 1e-3f32), (DType::BF16, 0.25)] {
        let mut m = Qwen3Vl::load(&fixtures().join("model"), dtype, &device).unwrap();
        let (ids, images) = inputs(&c, "multi");
        let images: Vec<Image> = images
            .into_iter()
            .map(|i| Image {
                pixel_values: i.pixel_values.to_device(&device).unwrap(),
                grid: i.grid,
            })
            .collect();
        let logits = m
            .prefill(&ids, &images, &mut |_, x| Ok(x), true)
            .unwrap()
            .to_device(&Device::Cpu)
            .unwrap();
        let d = max_diff(&logits, &c["multi.logits"]);
        assert!(d < tolerance, "{dtype:?}: max difference {d}");
    }
}

#[path = "qwen3vl_parity/matrix.rs"]
mod matrix;

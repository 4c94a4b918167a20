//! The parity matrix: checkpoints of several configurations written by transformers' own
//! `save_pretrained` with its processor files, keyframes given to vti as a record, and what
//! transformers computes for vti's prompt layout (scripts/fixtures/make_qwen3vl_matrix.py).
//! vti's prompt ids, pixel values, prompt logits, greedy tokens and the logits of every
//! decoding step must all agree, with VTMod and without.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};

use super::{argmax, max_diff};
use vti::model_inputs::{Layout, prepare};
use vti::record::{Event, EventKind, Keyframe, Record};
use vti::vlm::Image;
use vti::vlm::checkpoint::{Checkpoint, UseVtmod};
use vti::vlm::vtmod::Order;

const CASES: [&str; 3] = [
    "p16_table8_tap_last",
    "p8_table20_tied_sharded",
    "p14_taps_over_layers",
];
/// Logits are O(1) here; transformers and vti add the same terms in other orders.
const LOGIT_TOLERANCE: f32 = 2e-4;

fn case_dir(case: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/qwen3vl_matrix")
        .join(case)
}

struct Expected {
    t: HashMap<String, Tensor>,
}

impl Expected {
    fn load(case: &str) -> Expected {
        let t = candle_core::safetensors::load(
            case_dir(case).join("expected.safetensors"),
            &Device::Cpu,
        )
        .unwrap();
        Expected { t }
    }
    fn get(&self, k: &str) -> &Tensor {
        self.t
            .get(k)
            .unwrap_or_else(|| panic!("no {k} in the fixture"))
    }
    fn ints(&self, k: &str) -> Vec<i64> {
        self.get(k).flatten_all().unwrap().to_vec1::<i64>().unwrap()
    }
}

/// The case's keyframes as a record: frame i is `images/i.png`, its mask `masks/i.png`, and
/// between frames the case's actions.
fn record(case: &str) -> Record {
    let dir = case_dir(case);
    let spec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("case.json")).unwrap()).unwrap();
    let actions: Vec<String> = spec["actions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a.as_str().unwrap().to_string())
        .collect();
    let mut r = Record::new(case);
    r.events = Some(
        actions
            .iter()
            .enumerate()
            .map(|(i, text)| Event {
                kind: EventKind::Forward,
                count: 1,
                start_step: i,
                end_step: i,
                forward_m: 1.0,
                turn_deg: 0.0,
                text: text.clone(),
                rise_m: None,
                parts: None,
            })
            .collect(),
    );
    r.keyframes = Some(
        (0..=actions.len())
            .map(|i| {
                let mut k = Keyframe::new(i, i.checked_sub(1));
                k.overlay = Some(dir.join(format!("images/{i}.png")).display().to_string());
                k.mask = Some(dir.join(format!("masks/{i}.png")).display().to_string());
                k
            })
            .collect(),
    );
    r
}

fn prompt(case: &str) -> String {
    let spec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(case_dir(case).join("case.json")).unwrap())
            .unwrap();
    spec["prompt"].as_str().unwrap().to_string()
}

/// The prompt's logits at `at`, then `n` greedy tokens with the logits that chose each.
fn run(
    ckpt: &mut Checkpoint,
    ids: &[u32],
    images: &[Image],
    features: Option<&Tensor>,
    at: &[i64],
    n: usize,
) -> (Tensor, Vec<u32>, Tensor) {
    let Checkpoint { model, vtmod, .. } = ckpt;
    let mut plain = |_: usize, x: Tensor| Ok(x);
    let mut hooked;
    let hook: &mut dyn FnMut(usize, Tensor) -> candle_core::Result<Tensor> =
        match (vtmod.as_ref(), features) {
            (Some(vt), Some(f)) => {
                hooked = vt.hook(f);
                &mut hooked
            }
            _ => &mut plain,
        };
    let all = model.prefill(ids, images, hook, true).unwrap();
    let idx = Tensor::new(
        at.iter().map(|&i| i as u32).collect::<Vec<_>>(),
        &Device::Cpu,
    )
    .unwrap();
    let picked = all.index_select(&idx, 0).unwrap();
    let mut row = all.narrow(0, ids.len() - 1, 1).unwrap();
    let (mut tokens, mut rows) = (Vec::new(), Vec::new());
    while tokens.len() < n {
        let t = argmax(&row);
        tokens.push(t);
        rows.push(row.squeeze(0).unwrap());
        if tokens.len() < n {
            row = model.step(t).unwrap();
        }
    }
    (picked, tokens, Tensor::stack(&rows, 0).unwrap())
}

fn check(case: &str) {
    let want = Expected::load(case);
    let mut ckpt = Checkpoint::load(
        &case_dir(case).join("model"),
        DType::F32,
        &Device::Cpu,
        UseVtmod::On,
        Order::Reference,
    )
    .unwrap_or_else(|e| panic!("{case}: {e}"));
    let r = record(case);
    let work = case_dir(case);
    let p = prepare(&ckpt, &r, &prompt(case), Layout::default(), &work).unwrap();
    let want_ids: Vec<u32> = want.ints("input_ids").iter().map(|&i| i as u32).collect();
    assert_eq!(p.ids, want_ids, "{case}: the prompt's token ids");
    let grids: Vec<i64> = p
        .images
        .iter()
        .flat_map(|i| i.grid.map(|g| g as i64))
        .collect();
    assert_eq!(grids, want.ints("grid_thw"), "{case}: the grids");

    // The processor's pixel values, resized or not: equal but for float rounding.
    let pixels = Tensor::cat(
        &p.images.iter().map(|i| &i.pixel_values).collect::<Vec<_>>(),
        0,
    )
    .unwrap();
    let rows = want.get("pixel_index").to_dtype(DType::U32).unwrap();
    let ours = pixels.index_select(&rows, 0).unwrap();
    let d = max_diff(&ours, want.get("pixel_rows"));
    assert!(d < 1e-5, "{case}: pixel values differ by {d}");

    let at = want.ints("logits_at");
    let n = want.ints("generated").len();
    let features = p.features(&ckpt).unwrap();
    for (prefix, features) in [("", None), ("vtmod.", features.as_ref())] {
        let (logits, tokens, steps) = run(&mut ckpt, &p.ids, &p.images, features, &at, n);
        let d = max_diff(&logits, want.get(&format!("{prefix}logits")));
        assert!(d < LOGIT_TOLERANCE, "{case} {prefix}logits differ by {d}");
        let d = max_diff(&steps, want.get(&format!("{prefix}step_logits")));
        assert!(
            d < LOGIT_TOLERANCE,
            "{case} {prefix}step logits differ by {d}"
        );
        let want_tokens: Vec<u32> = want
            .ints(&format!("{prefix}generated"))
            .iter()
            .map(|&i| i as u32)
            .collect();
        assert_eq!(tokens, want_tokens, "{case} {prefix}greedy tokens");
    }
}

#[test]
fn patch16_with_a_small_table_and_a_tap_on_the_last_block() {
    check(CASES[0]);
}

#[test]
fn patch8_tied_sharded_with_a_large_table_and_resized_frames() {
    check(CASES[1]);
}

#[test]
fn patch14_with_more_taps_than_text_layers() {
    check(CASES[2]);
}

/// The gradients of one SFT batch, VTMod's included, against transformers with the authors'
/// VTMod module (scripts/fixtures/make_sft_gradients.py): two samples sharing a prompt, the
/// token-mean loss over their answers, accumulated sample by sample.
#[test]
fn sft_gradients_match_the_reference() {
    use vti::train::data::{Target, samples};
    use vti::train::model::{Freeze, TrainModel, VtmodStart};
    use vti::train::optim::Accumulated;
    use vti::train::sft::{SftOptions, optimiser, sample_backward};
    let case = CASES[1];
    let want = candle_core::safetensors::load(
        case_dir(case).join("sft_gradients.safetensors"),
        &Device::Cpu,
    )
    .unwrap();
    let mut model = TrainModel::load(
        &case_dir(case).join("model"),
        DType::F32,
        &Device::Cpu,
        &VtmodStart::Checkpoint,
        Order::Reference,
        Freeze::default(),
    )
    .unwrap();
    let mut r = record(case);
    r.references = vec![
        "Walk past the sofa and stop at the top of the stairs.".into(),
        "Exit the bedroom, turn right and wait by the second door.".into(),
    ];
    let p = prompt(case);
    let batch = samples(
        &model.checkpoint,
        &r,
        Target::References,
        Layout::default(),
        &|_| p.clone(),
        &case_dir(case),
    )
    .unwrap();
    assert_eq!(batch.len(), 2);
    let prompt_len = want["prompt_len"].to_vec1::<i64>().unwrap()[0] as usize;
    for (i, s) in batch.iter().enumerate() {
        let ids: Vec<u32> = want[&format!("ids.{i}")]
            .to_vec1::<i64>()
            .unwrap()
            .iter()
            .map(|&t| t as u32)
            .collect();
        assert_eq!(s.ids, ids, "sample {i}: the ids of prompt and answer");
        assert_eq!(s.prompt_len, prompt_len);
    }
    let opt = optimiser(&model, &SftOptions::default()).unwrap();
    let tokens: usize = batch.iter().map(|s| s.answer_len()).sum();
    // Both backward passes: through the whole graph, and block by block with recomputation.
    for recompute in [false, true] {
        let mut acc = Accumulated::new(opt.params.len());
        let mut loss = 0.0;
        for s in &batch {
            let (m, p) = (&mut model, &opt.params);
            loss += sample_backward(m, s, tokens as f64, p, &mut acc, recompute).unwrap();
        }
        let want_loss = want["loss"].to_vec1::<f32>().unwrap()[0] as f64;
        assert!(
            (loss - want_loss).abs() < 1e-4,
            "recompute {recompute}: loss {loss} vs {want_loss}"
        );
        let mut compared = 0;
        let mut worst = (0f32, String::new());
        for (p, g) in opt.params.iter().zip(&acc.grads) {
            let reference = want
                .get(&format!("grad.{}", p.name))
                .unwrap_or_else(|| panic!("the reference has no gradient for {}", p.name));
            let g = g
                .as_ref()
                .unwrap_or_else(|| panic!("recompute {recompute}: {} got no gradient", p.name));
            let scale = reference
                .abs()
                .unwrap()
                .max_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap()
                .max(1e-6);
            let rel = max_diff(g, reference) / scale;
            if rel > worst.0 {
                worst = (rel, p.name.clone());
            }
            compared += 1;
        }
        assert_eq!(
            compared,
            want.keys().filter(|k| k.starts_with("grad.")).count(),
            "every parameter"
        );
        // f32 on both sides: most tensors agree to 1e-4 of their largest element, the patch
        // embedding (a sum over every patch) to 9e-4. Dropping the causal mask moves the loss
        // by 0.04.
        assert!(
            worst.0 < 2e-3,
            "recompute {recompute}: {}: relative gradient difference {}",
            worst.1,
            worst.0
        );
    }
}

/// The authors' `save_pretrained` also writes VTMod's tensors into the safetensors
/// (`_vp_encoder.*`, `model.visual._vp_adapters.*`): such a checkpoint loads, for the speaker and
/// the trainer, and the `.pt` files stay what VTMod is read from.
#[test]
fn checkpoints_of_the_authors_trainer_load() {
    use vti::train::model::{Freeze, TrainModel, VtmodStart};
    let case = CASES[0];
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for f in std::fs::read_dir(case_dir(case).join("model"))
        .unwrap()
        .flatten()
    {
        std::fs::copy(f.path(), d.join(f.file_name())).unwrap();
    }
    let mut tensors =
        candle_core::safetensors::load(d.join("model.safetensors"), &Device::Cpu).unwrap();
    let extra = Tensor::ones(7, DType::F32, &Device::Cpu).unwrap();
    tensors.insert("_vp_encoder.features.0.bias".into(), extra.clone());
    tensors.insert("model.visual._vp_adapters.7.gate".into(), extra);
    candle_core::safetensors::save(&tensors, d.join("model.safetensors")).unwrap();
    let want = Expected::load(case);
    let mut ckpt =
        Checkpoint::load(d, DType::F32, &Device::Cpu, UseVtmod::On, Order::Reference).unwrap();
    let r = record(case);
    let p = prepare(&ckpt, &r, &prompt(case), Layout::default(), &case_dir(case)).unwrap();
    let f = p.features(&ckpt).unwrap();
    let at = want.ints("logits_at");
    let (logits, _, _) = run(&mut ckpt, &p.ids, &p.images, f.as_ref(), &at, 1);
    assert!(max_diff(&logits, want.get("vtmod.logits")) < LOGIT_TOLERANCE);
    TrainModel::load(
        d,
        DType::F32,
        &Device::Cpu,
        &VtmodStart::Checkpoint,
        Order::Reference,
        Freeze::default(),
    )
    .unwrap();
}

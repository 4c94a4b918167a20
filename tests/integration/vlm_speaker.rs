//! `vti describe --speaker vlm` end to end with the tiny random checkpoint of
//! tests/fixtures/qwen3vl on keyframes rendered by `vti render` (its words mean nothing; what is
//! checked is that the right inputs reach the model, deterministically).

use std::path::{Path, PathBuf};

use crate::common::{rendered_tour, tiny_checkpoint, vti};
use serde_json::Value;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/qwen3vl")
}

/// A rendered synthetic tour in `dir` (work directory `w`), and a checkpoint folder with VTMod.
fn setup(dir: &Path) -> (String, PathBuf) {
    (
        rendered_tour(dir, "1,1,1,1,2,2,2,1,1,1,3,1,1"),
        tiny_checkpoint(dir),
    )
}

fn describe(dir: &Path, records: &str, extra: &[&str]) -> Value {
    let mut args = vec![
        "--workdir",
        "w",
        "describe",
        "--speaker",
        "vlm",
        "--format",
        "jsonl",
        "--max-new-tokens",
        "12",
    ];
    args.extend_from_slice(extra);
    vti(&args, records.as_bytes(), dir).ok().records().remove(0)
}

#[test]
fn the_model_reads_the_rendered_keyframes_and_its_options_matter() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (records, ckpt) = setup(d);
    let ckpt = ckpt.to_str().unwrap();
    let base = describe(d, &records, &["--model", ckpt]);
    let text = |r: &Value| r["instruction"].as_str().unwrap().to_string();
    assert!(!text(&base).is_empty());
    assert_eq!(base["speaker"]["kind"], "vlm");
    assert_eq!(base["speaker"]["vtmod"], true);
    assert_eq!(base["speaker"]["frames"], "overlay");
    // Deterministic, and options that change the text do.
    assert_eq!(
        text(&describe(d, &records, &["--model", ckpt])),
        text(&base)
    );
    let variants = [
        vec!["--max-pixels", "1024"],
        vec!["--vtmod", "off"],
        vec!["--style", "rxr"],
        vec!["--temperature", "1", "--seed", "3"],
    ];
    for v in &variants {
        let args: Vec<&str> = [&["--model", ckpt][..], v].concat();
        assert_ne!(text(&describe(d, &records, &args)), text(&base), "{v:?}");
    }
    let sampled = |seed: &str| {
        text(&describe(
            d,
            &records,
            &["--model", ckpt, "--temperature", "1", "--seed", seed],
        ))
    };
    assert_eq!(sampled("3"), sampled("3"));
    assert_ne!(sampled("3"), sampled("4"));
    // Several trajectories in one run: each is described as it would be alone.
    let two = format!(
        "{}\n{}\n",
        records.trim_end(),
        records.trim_end().replace("\"id\":\"t\"", "\"id\":\"t2\"")
    );
    let args = [
        "--workdir",
        "w",
        "describe",
        "--speaker",
        "vlm",
        "--model",
        ckpt,
        "--max-new-tokens",
        "12",
        "--temperature",
        "1",
        "--seed",
        "3",
    ];
    let both: Vec<String> = vti(&args, two.as_bytes(), d)
        .ok()
        .stdout()
        .lines()
        .map(String::from)
        .collect();
    assert_eq!(both, [sampled("3"), sampled("3")]);
    // A prompt from a file replaces vti's.
    std::fs::write(d.join("p.txt"), "Describe the walk.\n").unwrap();
    assert_ne!(
        text(&describe(
            d,
            &records,
            &["--model", ckpt, "--prompt-file", "p.txt"]
        )),
        text(&base)
    );
    // Without VTMod weights, auto means off; on is then an error.
    let plain = fixtures().join("model");
    let plain = plain.to_str().unwrap();
    let off = describe(d, &records, &["--model", plain]);
    assert_eq!(off["speaker"]["vtmod"], false);
    assert_eq!(
        text(&off),
        text(&describe(d, &records, &["--model", ckpt, "--vtmod", "off"]))
    );
    let err = vti(
        &[
            "--workdir",
            "w",
            "describe",
            "--speaker",
            "vlm",
            "--model",
            plain,
            "--vtmod",
            "on",
        ],
        records.as_bytes(),
        d,
    )
    .fails();
    assert!(err.stderr().contains("vp_encoder.pt"), "{}", err.stderr());
}

#[test]
fn bad_model_arguments_are_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (records, ckpt) = setup(d);
    let run = |args: &[&str]| {
        vti(
            &[&["--workdir", "w", "describe", "--speaker", "vlm"], args].concat(),
            records.as_bytes(),
            d,
        )
        .fails()
        .stderr()
    };
    assert!(run(&[]).contains("--model"));
    assert!(run(&["--model", "nowhere"]).contains("nowhere"));
    let c = ckpt.to_str().unwrap();
    assert!(run(&["--model", c, "--top-p", "0"]).contains("--top-p"));
    assert!(run(&["--model", c, "--max-pixels", "100"]).contains("--max-pixels"));
    assert!(run(&["--model", c, "--prompt-file", "missing.txt"]).contains("missing.txt"));
    #[cfg(not(feature = "cuda"))]
    assert!(run(&["--model", c, "--device", "cuda"]).contains("CUDA"));
    std::fs::remove_file(ckpt.join("tokenizer.json")).unwrap();
    assert!(run(&["--model", c]).contains("tokenizer.json"));
    // Records without rendered keyframes.
    let bare = vti(
        &[
            "synth",
            "--size",
            "64x96",
            "--fps",
            "2",
            "--actions",
            "1,1,2,1",
            "b.mp4",
        ],
        b"",
        d,
    )
    .ok();
    let err = vti(
        &[
            "describe",
            "--speaker",
            "vlm",
            "--model",
            fixtures().join("model").to_str().unwrap(),
        ],
        bare.stdout().as_bytes(),
        d,
    )
    .fails()
    .stderr();
    assert!(
        err.contains("overlay") || err.contains("keyframes"),
        "{err}"
    );
}

/// The frames and masks the model is given: overlays or clean frames (panoramas with their side
/// views), masks through VTMod in either token order.
#[test]
fn the_model_is_given_the_chosen_frames_and_masks() {
    use candle_core::{DType, Device};
    use vti::model_inputs::Frames;
    use vti::speaker::vlm::{UseVtmod, VlmOptions, VlmSpeaker};
    use vti::vlm::processor::ImageProcessor;
    use vti::vlm::vtmod::Order;
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (records, ckpt) = setup(d);
    let record: vti::record::Record =
        serde_json::from_str(records.lines().next().unwrap()).unwrap();
    let work = d.join("w");
    let load = |frames, order| {
        VlmSpeaker::load(
            &ckpt,
            VlmOptions {
                layout: vti::model_inputs::Layout {
                    frames,
                    action_text: true,
                },
                order,
                vtmod: UseVtmod::Auto,
                dtype: DType::F32,
                ..VlmOptions::default()
            },
        )
        .unwrap()
    };
    let overlay_speaker = load(Frames::Overlay, Order::Reference);
    let overlay = overlay_speaker.prepare(&record, "p", &work).unwrap();
    let clean = load(Frames::Clean, Order::Reference)
        .prepare(&record, "p", &work)
        .unwrap();
    let aligned_speaker = load(Frames::Overlay, Order::Paper);
    let aligned = aligned_speaker.prepare(&record, "p", &work).unwrap();
    let vision = serde_json::from_str::<vti::vlm::Config>(
        &std::fs::read_to_string(ckpt.join("config.json")).unwrap(),
    )
    .unwrap()
    .vision_config;
    let proc = ImageProcessor::for_checkpoint(&ckpt, &vision).unwrap();
    let kf = &record.keyframes.as_ref().unwrap()[1];
    let path = |p: &Option<String>| vti::workdir::resolve(&work, p.as_deref().unwrap());
    let open = |p: PathBuf| image::open(p).unwrap().into_rgb8();
    let diff = |a: &candle_core::Tensor, b: &candle_core::Tensor| {
        (a - b)
            .unwrap()
            .abs()
            .unwrap()
            .sum_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap()
    };
    let want_overlay = proc
        .process(&open(path(&kf.overlay)), &Device::Cpu)
        .unwrap();
    assert_eq!(
        diff(&overlay.images[1].pixel_values, &want_overlay.pixel_values),
        0.0
    );
    // The clean panorama is left | image | right.
    let (l, c, r) = (
        open(path(&kf.left)),
        open(path(&kf.image)),
        open(path(&kf.right)),
    );
    let mut pano = image::RgbImage::new(3 * c.width(), c.height());
    for (k, p) in [&l, &c, &r].iter().enumerate() {
        image::imageops::replace(&mut pano, *p, (k as u32 * c.width()) as i64, 0);
    }
    let want_clean = proc.process(&pano, &Device::Cpu).unwrap();
    assert_eq!(
        diff(&clean.images[1].pixel_values, &want_clean.pixel_values),
        0.0
    );
    assert!(
        diff(
            &clean.images[1].pixel_values,
            &overlay.images[1].pixel_values
        ) > 0.0
    );
    // Same prompt ids; mask features in both orders hold the same values, differently placed.
    assert_eq!(overlay.ids, clean.ids);
    let f = overlay
        .features(&overlay_speaker.checkpoint)
        .unwrap()
        .unwrap();
    let g = aligned
        .features(&aligned_speaker.checkpoint)
        .unwrap()
        .unwrap();
    assert!(diff(&f, &g) > 0.0);
    let total = |t: &candle_core::Tensor| t.sum_all().unwrap().to_scalar::<f32>().unwrap();
    assert!((total(&f) - total(&g)).abs() < 1e-2 * total(&f).abs().max(1.0));
}

#[test]
fn vti_video_takes_the_model_too() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    vti(
        &[
            "synth",
            "--size",
            "160x120",
            "--fps",
            "5",
            "--actions",
            "1,1,1,1,2,2,2,1,1",
            "t.mp4",
        ],
        b"",
        d,
    )
    .ok();
    let model = fixtures().join("model");
    let args = [
        "video",
        "--speaker",
        "vlm",
        "--model",
        model.to_str().unwrap(),
        "--max-new-tokens",
        "6",
        "--format",
        "jsonl",
        "t.mp4",
    ];
    let r = vti(&args, b"", d).ok().records().remove(0);
    assert_eq!(r["speaker"]["kind"], "vlm");
    assert!(!r["instruction"].as_str().unwrap().is_empty());
    let again = vti(&args, b"", d).ok().records().remove(0);
    assert_eq!(again["instruction"], r["instruction"]);
}

/// `--batch-size` decodes records together and gives each the text it gets alone, whatever the
/// batch (prompts of different lengths, passes of 8 and a remainder); a record that cannot be
/// described is reported and the rest of its batch goes on.
#[test]
fn batches_give_the_texts_of_one_record_at_a_time() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (records, ckpt) = setup(d);
    let ckpt = ckpt.to_str().unwrap();
    let tour: Value = serde_json::from_str(records.lines().next().unwrap()).unwrap();
    let frames = tour["keyframes"].as_array().unwrap().len();
    let mut lines = Vec::new();
    for i in 0..11 {
        let mut r = tour.clone();
        r["id"] = format!("t{i}").into();
        // Each record its own number of frames, so that the prompts differ in length.
        r["keyframes"] = tour["keyframes"].as_array().unwrap()[..1 + i % frames]
            .to_vec()
            .into();
        if i == 5 {
            r["keyframes"] = Value::Array(Vec::new());
        }
        lines.push(r.to_string());
    }
    let input = lines.join("\n") + "\n";
    let run = |batch: &str| {
        let args = [
            "--workdir",
            "w",
            "describe",
            "--speaker",
            "vlm",
            "--model",
            ckpt,
            "--max-new-tokens",
            "10",
            "--temperature",
            "1",
            "--seed",
            "3",
            "--batch-size",
            batch,
        ];
        let out = vti(&args, input.as_bytes(), d);
        assert!(!out.out.status.success());
        let said = out.stderr();
        assert!(said.contains("record t5: has no keyframes"), "{said}");
        assert!(said.contains("1 of 11 records failed"), "{said}");
        assert!(!said.contains("panicked"), "{said}");
        out.stdout()
    };
    let alone = run("1");
    assert_eq!(alone.lines().count(), 10, "{alone}");
    let distinct: std::collections::HashSet<&str> = alone.lines().collect();
    assert!(distinct.len() > 3, "the records should differ: {alone}");
    for batch in ["8", "4", "16"] {
        assert_eq!(run(batch), alone, "--batch-size {batch}");
    }
}

/// VT-GRPO's rollouts: a group of sampled answers to one prompt, read once. Answer `i` is what
/// the prompt read alone and decoded from sampler stream `i` gives (sharing the prefill changes
/// nothing), the same seed gives the same group, and the answers differ from one another.
#[test]
fn rollouts_read_the_prompt_once_and_give_each_answer_its_own() {
    use vti::speaker::vlm::{VlmOptions, VlmSpeaker};
    use vti::vlm::generate::{self, Sampling};
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (records, ckpt) = setup(d);
    let record: vti::record::Record =
        serde_json::from_str(records.lines().next().unwrap()).unwrap();
    let mut speaker = VlmSpeaker::load(&ckpt, VlmOptions::default()).unwrap();
    let p = speaker.prepare(&record, "p", &d.join("w")).unwrap();
    let features = p.features(&speaker.checkpoint).unwrap().unwrap();
    let ckpt = &mut speaker.checkpoint;
    let (vtmod, model) = (ckpt.vtmod.as_ref().unwrap(), &mut ckpt.model);
    let stop = ckpt.tokenizer.stop.clone();
    let sampling = Sampling {
        temperature: 1.0,
        top_p: 0.9,
        seed: 11,
        max_new_tokens: 12,
        min_new_tokens: 0,
    };
    let mut hook = vtmod.hook(&features);
    let mut groups = Vec::new();
    for _ in 0..2 {
        let g =
            generate::rollouts(model, &p.ids, &p.images, &mut hook, &sampling, &stop, 4).unwrap();
        groups.push(g.into_iter().map(|g| g.tokens).collect::<Vec<_>>());
    }
    let answers = &groups[0];
    assert_eq!(answers.len(), 4);
    assert_eq!(&groups[1], answers, "same seed, same group");
    let distinct: std::collections::HashSet<_> = answers.iter().collect();
    assert!(distinct.len() > 1, "the answers should differ: {answers:?}");
    // Alone: prefill, then the answer of stream i is the i-th of a fork of it.
    for (i, want) in answers.iter().enumerate() {
        let alone = generate::prefill(model, &p.ids, &p.images, &mut hook, &sampling).unwrap();
        let mut forks = alone.fork(i + 1).unwrap();
        let mine = forks.pop().unwrap();
        let got = generate::decode(model, vec![mine], &sampling, &stop).unwrap();
        assert_eq!(&got[0].tokens, want, "answer {i}");
    }
}

/// The log-probabilities decoding gives its tokens (VT-GRPO's "old" policy) are those the
/// training pass computes for the same tokens: the fused inference kernels and the
/// differentiable ops agree, VTMod included.
#[test]
fn decoding_and_training_give_the_same_token_logprobs() {
    use vti::model_inputs::{Layout, prepare};
    use vti::train::data::Sample;
    use vti::train::model::{Freeze, TrainModel, VtmodStart};
    use vti::vlm::generate::{self, Sampling};
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (records, ckpt) = setup(d);
    let record: vti::record::Record =
        serde_json::from_str(records.lines().next().unwrap()).unwrap();
    let mut model = TrainModel::load(
        &ckpt,
        candle_core::DType::F32,
        &candle_core::Device::Cpu,
        &VtmodStart::Checkpoint,
        vti::vlm::vtmod::Order::Reference,
        Freeze::default(),
    )
    .unwrap();
    let p = prepare(
        &model.checkpoint,
        &record,
        "p",
        Layout::default(),
        &d.join("w"),
    )
    .unwrap();
    let features = p.features(&model.checkpoint).unwrap().unwrap();
    let sampling = Sampling {
        temperature: 1.0,
        max_new_tokens: 10,
        min_new_tokens: 10,
        seed: 5,
        ..Sampling::default()
    };
    let answer = {
        let ckpt = &mut model.checkpoint;
        let stop = ckpt.tokenizer.stop.clone();
        let hook = &mut ckpt.vtmod.as_ref().unwrap().hook(&features);
        generate::generate(&mut ckpt.model, &p.ids, &p.images, hook, &sampling, &stop).unwrap()
    };
    assert_eq!(answer.logprobs.len(), 10);
    assert!(answer.logprobs.iter().all(|&l| l < 0.0 && l.is_finite()));
    let sample = Sample {
        id: "t".into(),
        ids: [p.ids.clone(), answer.tokens.clone()].concat(),
        prompt_len: p.ids.len(),
        images: p.images.clone(),
        masks: p.masks.clone(),
    };
    let trained: Vec<f32> = vti::train::sft::sample_logprobs(&mut model, &sample)
        .unwrap()
        .to_vec1()
        .unwrap();
    for (i, (a, b)) in answer.logprobs.iter().zip(&trained).enumerate() {
        assert!(
            (a - b).abs() < 1e-4,
            "token {i}: decoding {a}, training {b}"
        );
    }
}

/// VT-GRPO's update backpropagates completion by completion, the gate-contrastive term carried
/// by the best and the worst: its gradient is that of the whole objective in one graph, and its
/// loss and KL are the objective's.
#[test]
fn the_grpo_update_has_the_gradient_of_the_whole_objective() {
    use vti::model_inputs::{Layout, prepare};
    use vti::train::grpo::Reference;
    use vti::train::model::{Freeze, TrainModel, VtmodStart};
    use vti::train::objective::{self, Objective};
    use vti::train::optim::Accumulated;
    use vti::train::sft::{SftOptions, optimiser, sample_logprobs};
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (records, ckpt) = setup(d);
    let record: vti::record::Record =
        serde_json::from_str(records.lines().next().unwrap()).unwrap();
    let load = |vtmod: &VtmodStart, freeze: Freeze| {
        let (f32, cpu) = (candle_core::DType::F32, candle_core::Device::Cpu);
        TrainModel::load(
            &ckpt,
            f32,
            &cpu,
            vtmod,
            vti::vlm::vtmod::Order::Reference,
            freeze,
        )
        .unwrap()
    };
    let mut policy = load(&VtmodStart::Checkpoint, Freeze::default());
    // A reference without VTMod, so that the KL term is not zero.
    let all = Freeze {
        vit: true,
        llm: true,
        vtmod: true,
        vtmod_but_gates: false,
    };
    let mut reference = Reference::Copy(Box::new(load(&VtmodStart::Off, all)));
    let prompt = prepare(
        &policy.checkpoint,
        &record,
        "p",
        Layout::default(),
        &d.join("w"),
    )
    .unwrap();
    let texts: Vec<String> = [
        "walk forward and stop",
        "turn left",
        "go up the stairs, then stop",
        "stop",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let rewards = [0.1, 0.5, 0.3, 0.9];
    let o = Objective::paper();
    let samples = vti::train::grpo::answered(&policy, &prompt, &texts).unwrap();
    let params = optimiser(&policy, &SftOptions::default()).unwrap().params;
    let mut acc = Accumulated::new(params.len());
    let group = vti::train::grpo::Group {
        samples: &samples,
        rewards: &rewards,
    };
    let got = vti::train::grpo::backward(
        &mut policy,
        &mut reference,
        group,
        &o,
        2.0,
        &params,
        &mut acc,
    )
    .unwrap();
    assert!(
        got.applied && got.kl.abs() > 1e-6 && got.clipped == 0.0,
        "{got:?}"
    );

    let adv = objective::advantages(&rewards);
    let mut lps = Vec::new();
    let mut group: Option<candle_core::Tensor> = None;
    for (s, a) in samples.iter().zip(&adv) {
        let lp = sample_logprobs(&mut policy, s).unwrap();
        let r = reference
            .logprobs(&mut policy, std::slice::from_ref(s))
            .unwrap()
            .remove(0);
        let l = objective::completion_loss(&lp, &lp.detach(), &r, *a, &o).unwrap();
        group = Some(match group {
            None => l,
            Some(g) => (g + l).unwrap(),
        });
        lps.push(lp);
    }
    let group = (group.unwrap() / samples.len() as f64).unwrap();
    let (best, worst) = objective::best_and_worst(&rewards).unwrap();
    let gc = objective::gate_contrastive(
        &lps[best].mean_all().unwrap(),
        &lps[worst].mean_all().unwrap(),
        o.tau,
    )
    .unwrap();
    let total = (group + (gc * o.alpha).unwrap()).unwrap();
    let value = total.to_scalar::<f32>().unwrap() as f64;
    assert!(
        (got.loss - value).abs() < 1e-5 * value.abs().max(1.0),
        "{} vs {value}",
        got.loss
    );
    let grads = (total / 2.0).unwrap().backward().unwrap();
    let mut compared = 0;
    for (p, mine) in params.iter().zip(&acc.grads) {
        let Some(want) = grads.get(p.var.as_tensor()) else {
            assert!(mine.is_none(), "{}", p.name);
            continue;
        };
        let mine = mine
            .as_ref()
            .unwrap_or_else(|| panic!("{}: no gradient", p.name));
        let scale = crate::common::max_abs(want).max(1e-6);
        let diff = crate::common::max_abs(&mine.sub(want).unwrap());
        assert!(diff <= 1e-3 * scale, "{}: {diff} against {scale}", p.name);
        compared += 1;
    }
    assert!(compared > 10, "{compared} parameters compared");
}

/// A LoRA run's reference is the policy with its adapters off and VTMod as it started: once the
/// adapters and the gate have moved, it still gives the starting model's log-probabilities (a
/// frozen copy's), and the policy is itself again afterwards.
#[test]
fn the_reference_of_a_lora_run_is_the_starting_model() {
    use vti::model_inputs::{Layout, prepare};
    use vti::train::grpo::{Reference, answered, grpo_freeze};
    use vti::train::lora::LoraSpec;
    use vti::train::model::{Freeze, TrainModel, VtmodStart};
    use vti::train::sft::sample_logprobs;
    use vti::vlm::vtmod::{Order, VtMod};
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (records, ckpt) = setup(d);
    let record: vti::record::Record =
        serde_json::from_str(records.lines().next().unwrap()).unwrap();
    let (f32, cpu) = (candle_core::DType::F32, candle_core::Device::Cpu);
    let load = |freeze: Freeze| {
        TrainModel::load(
            &ckpt,
            f32,
            &cpu,
            &VtmodStart::Checkpoint,
            Order::Reference,
            freeze,
        )
        .unwrap()
    };
    let mut policy = load(grpo_freeze(true));
    let spec = LoraSpec {
        rank: 2,
        alpha: 4.0,
        targets: vec!["q_proj".into(), "down_proj".into()],
    };
    policy.attach_lora(spec, 1).unwrap();
    // Move every adapter and the gate.
    for (name, var, _) in policy.trainable() {
        let t = var.as_tensor();
        let moved = if name.ends_with("gate") {
            (t * 3.0).unwrap()
        } else {
            (t + 0.05).unwrap()
        };
        var.set(&moved).unwrap();
    }
    let frozen = Freeze {
        vit: true,
        llm: true,
        vtmod: true,
        vtmod_but_gates: false,
    };
    let mut copy = Reference::Copy(Box::new(load(frozen)));
    let c = policy.checkpoint.model.config().vision_config.clone();
    let mut vt = VtMod::load(&ckpt, c.hidden_size, c.depth, f32, &cpu).unwrap();
    vt.order = Order::Reference;
    let mut base = Reference::Base { vtmod: Some(vt) };
    let prompt = prepare(
        &policy.checkpoint,
        &record,
        "p",
        Layout::default(),
        &d.join("w"),
    )
    .unwrap();
    let texts = vec!["walk forward and stop".to_string(), "turn left".to_string()];
    let samples = answered(&policy, &prompt, &texts).unwrap();
    let own: Vec<_> = samples
        .iter()
        .map(|s| sample_logprobs(&mut policy, s).unwrap())
        .collect();
    let want = copy.logprobs(&mut policy, &samples).unwrap();
    let got = base.logprobs(&mut policy, &samples).unwrap();
    for ((g, w), o) in got.iter().zip(&want).zip(&own) {
        let diff = crate::common::max_abs(&(g - w).unwrap());
        assert!(diff < 1e-5, "{diff}");
        assert!(crate::common::max_abs(&(o - w).unwrap()) > 1e-3);
    }
    let again = sample_logprobs(&mut policy, &samples[0]).unwrap();
    assert_eq!(crate::common::max_abs(&(again - &own[0]).unwrap()), 0.0);
}

/// Keyframes without `event` (records written by hand, by other tools or by an older vti) get
/// their events from the layout's rule: the model is shown the same action texts, `vti render`
/// draws the same masks, `vti describe` and `vti train sft` write what they write for the
/// record with the fields. Keyframes that do not fit the events are a one-line error.
#[test]
fn keyframes_without_event_are_shown_their_action_texts() {
    use vti::model_inputs::{Layout, Shown, shown};
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (records, ckpt) = setup(d);
    let full: Value = serde_json::from_str(records.trim()).unwrap();
    let mut bare = full.clone();
    for k in bare["keyframes"].as_array_mut().unwrap() {
        k.as_object_mut().unwrap().remove("event");
    }
    bare["id"] = "bare".into();
    let as_record = |v: &Value| serde_json::from_value::<vti::record::Record>(v.clone()).unwrap();
    let texts = |v: &Value| -> Vec<String> {
        shown(&as_record(v), "p", Layout::default(), true, &d.join("w"))
            .unwrap()
            .into_iter()
            .filter_map(|s| match s {
                Shown::Text(t) => Some(t),
                Shown::Frame { .. } => None,
            })
            .collect()
    };
    let want = texts(&full);
    assert!(want.len() > 2 && want[1].starts_with("[Action 1: ") && !want[1].ends_with(": ]"));
    assert_eq!(texts(&bare), want);

    // The same masks from vti render, and the same instruction from the model.
    let rendered = vti(
        &["--workdir", "w", "render", "--views", "v"],
        format!("{bare}\n").as_bytes(),
        d,
    )
    .ok()
    .records()
    .remove(0);
    for (a, b) in rendered["keyframes"]
        .as_array()
        .unwrap()
        .iter()
        .zip(full["keyframes"].as_array().unwrap())
    {
        let read =
            |v: &Value| std::fs::read(d.join("w").join(v["mask"].as_str().unwrap())).unwrap();
        assert!(read(a) == read(b), "{} and {} differ", a["mask"], b["mask"]);
    }
    let model = ["--model", ckpt.to_str().unwrap()];
    let with = describe(d, &format!("{full}\n"), &model);
    let without = describe(d, &format!("{rendered}\n"), &model);
    assert_eq!(with["instruction"], without["instruction"]);

    // One keyframe too many for the events: refused, in one line, by each command.
    let mut misfit = bare.clone();
    let extra = misfit["keyframes"][1].clone();
    misfit["keyframes"].as_array_mut().unwrap().push(extra);
    misfit["instruction"] = "Walk ahead and stop.".into();
    let line = format!("{misfit}\n");
    let fail = |args: &[&str]| {
        let err = vti(args, line.as_bytes(), d).fails().stderr();
        assert!(err.contains("do not fit its"), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
    };
    let ckpt = ckpt.to_str().unwrap();
    fail(&[
        "--workdir",
        "w",
        "describe",
        "--speaker",
        "vlm",
        "--model",
        ckpt,
    ]);
    fail(&["--workdir", "w", "render", "--views", "v"]);
    let sft = [
        "--workdir",
        "w",
        "train",
        "sft",
        "--model",
        ckpt,
        "--out",
        "runs",
    ];
    fail(&[&sft[..], &["--batch", "1", "--epochs", "1"]].concat());
}

/// `--logprobs` puts each generated token's log-probability in the record's `speaker` field:
/// one per token of the fixed-length answer, each a log-probability, the same whether records
/// are decoded alone or together, and absent without the flag.
#[test]
fn logprobs_are_given_per_token_when_asked_for() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (records, ckpt) = setup(d);
    let ckpt = ckpt.to_str().unwrap();
    let two = format!("{records}{}", records.replace("\"id\":\"", "\"id\":\"again-"));
    let run = |batch: &str| {
        let args = [
            "--workdir", "w", "describe", "--speaker", "vlm", "--model", ckpt, "--format", "jsonl",
            "--max-new-tokens", "9", "--min-new-tokens", "9", "--logprobs", "--batch-size", batch,
        ];
        vti(&args, two.as_bytes(), d).ok().records()
    };
    let alone = run("1");
    assert_eq!(alone.len(), 2);
    for r in &alone {
        let lp = r["speaker"]["logprobs"].as_array().unwrap();
        assert_eq!(lp.len(), 9, "{r}");
        assert!(lp.iter().all(|v| v.as_f64().unwrap() <= 0.0 && v.as_f64().unwrap() > -50.0), "{lp:?}");
    }
    assert_eq!(alone[0]["speaker"]["logprobs"], alone[1]["speaker"]["logprobs"]);
    let together = run("2");
    for (a, b) in alone.iter().zip(&together) {
        let (a, b) = (a["speaker"]["logprobs"].as_array().unwrap(), b["speaker"]["logprobs"].as_array().unwrap());
        for (x, y) in a.iter().zip(b) {
            assert!((x.as_f64().unwrap() - y.as_f64().unwrap()).abs() < 1e-4, "{x} {y}");
        }
    }
    let plain = describe(d, &records, &["--model", ckpt]);
    assert!(plain["speaker"].get("logprobs").is_none(), "{plain}");
}

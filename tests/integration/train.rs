//! `vti train init` and `vti train sft` through the binary: a tiny model learns synthetic tours
//! to their exact text, its checkpoint has the layout the speaker reads, an interrupted run
//! resumed gives the weights of one never stopped, and bad inputs are one-line errors.

use std::path::Path;

use crate::common::vti;

/// A small Qwen3-VL configuration (16-pixel patches as the released models).
const CONFIG: &str = r#"{
  "architectures": ["Qwen3VLForConditionalGeneration"], "model_type": "qwen3_vl",
  "image_token_id": 0, "video_token_id": 0, "vision_start_token_id": 0, "vision_end_token_id": 0,
  "tie_word_embeddings": false,
  "text_config": {"head_dim": 16, "hidden_act": "silu", "hidden_size": 64,
    "initializer_range": 0.02, "intermediate_size": 96, "max_position_embeddings": 4096,
    "num_attention_heads": 4, "num_hidden_layers": 2, "num_key_value_heads": 2,
    "rms_norm_eps": 1e-6, "vocab_size": 64,
    "rope_parameters": {"mrope_interleaved": true, "mrope_section": [4, 2, 2],
      "rope_type": "default", "rope_theta": 5000000}},
  "vision_config": {"deepstack_visual_indexes": [0, 1], "depth": 2,
    "hidden_act": "gelu_pytorch_tanh", "hidden_size": 32, "intermediate_size": 48,
    "num_heads": 2, "num_position_embeddings": 16, "out_hidden_size": 64, "patch_size": 16,
    "spatial_merge_size": 2, "temporal_patch_size": 2}
}"#;

/// Two short synthetic tours (a left turn, a right turn) through keyframes and render, their
/// targets written by the built-in speaker from the true actions: the records, in `dir`.
pub(crate) fn tours(dir: &Path) -> String {
    let mut out = String::new();
    for (i, actions) in ["1,1,1,2,2,2,1,1", "1,1,3,3,3,1,1,1,1"].iter().enumerate() {
        let (video, views) = (format!("t{i}.mp4"), format!("v{i}"));
        let truth = vti(
            &[
                "synth",
                "--seed",
                &(i + 1).to_string(),
                "--rooms",
                "2",
                "--size",
                "48x32",
                "--fps",
                "2",
                "--actions",
                actions,
                "--views",
                &views,
                &video,
            ],
            b"",
            dir,
        )
        .ok();
        let kf = vti(&["keyframes"], truth.stdout().as_bytes(), dir).ok();
        let rendered = vti(
            &["--workdir", "w", "render", "--views", &views],
            kf.stdout().as_bytes(),
            dir,
        )
        .ok();
        let described = vti(
            &[
                "--workdir",
                "w",
                "describe",
                "--speaker",
                "builtin",
                "--format",
                "jsonl",
            ],
            rendered.stdout().as_bytes(),
            dir,
        )
        .ok();
        out.push_str(&described.stdout());
    }
    std::fs::write(dir.join("tours.jsonl"), &out).unwrap();
    std::fs::write(dir.join("prompt.txt"), "Describe the route.\n").unwrap();
    std::fs::write(dir.join("config.json"), CONFIG).unwrap();
    vti(
        &[
            "train",
            "init",
            "--config",
            "config.json",
            "--train-tokenizer",
            "tours.jsonl",
            "--vocab",
            "300",
            "--min-pixels",
            "1024",
            "--seed",
            "3",
            "--out",
            "tiny",
        ],
        b"",
        dir,
    )
    .ok();
    out
}

/// `vti train sft` on the tours with the tests' recipe.
const SFT: [&str; 15] = [
    "--workdir",
    "w",
    "train",
    "sft",
    "tours.jsonl",
    "--batch",
    "2",
    "--lr",
    "3e-3",
    "--vtmod-lr",
    "3e-3",
    "--warmup-ratio",
    "0.05",
    "--prompt-file",
    "prompt.txt",
];

pub(crate) fn sft(dir: &Path, extra: &[&str]) -> crate::common::Run {
    let mut args = SFT.to_vec();
    args.extend_from_slice(extra);
    vti(&args, b"", dir)
}

#[test]
fn a_tiny_model_learns_tours_to_their_exact_text_and_the_speaker_reads_its_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let records = tours(d);
    let targets: Vec<String> = records
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["instruction"]
                .as_str()
                .unwrap()
                .to_string()
        })
        .collect();
    assert_ne!(targets[0], targets[1]);
    // The untrained model says something else.
    let before = vti(
        &[
            "--workdir",
            "w",
            "describe",
            "--speaker",
            "vlm",
            "--model",
            "tiny",
            "--prompt-file",
            "prompt.txt",
            "--max-new-tokens",
            "20",
            "tours.jsonl",
        ],
        b"",
        d,
    )
    .ok();
    assert_ne!(before.stdout().lines().next().unwrap(), targets[0]);
    sft(
        d,
        &[
            "--model",
            "tiny",
            "--out",
            "run",
            "--epochs",
            "100",
            "--save-every",
            "0",
            "--eval",
            "tours.jsonl",
            "--eval-every",
            "50",
        ],
    )
    .ok();
    let final_dir = d.join("run/final");
    for f in [
        "model.safetensors",
        "config.json",
        "tokenizer.json",
        "chat_template.jinja",
        "preprocessor_config.json",
        "vp_encoder.pt",
        "vp_adapters.pt",
        "trainer_state.json",
        "loss.png",
        "training_state/optimizer.safetensors",
    ] {
        assert!(final_dir.join(f).is_file(), "{f} is missing");
    }
    let png = std::fs::read(final_dir.join("loss.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG"));
    let log: Vec<serde_json::Value> = std::fs::read_to_string(d.join("run/log.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(log.len(), 100);
    let loss = |i: usize| log[i]["loss"].as_f64().unwrap();
    assert!(loss(99) < 0.2 * loss(0), "loss {} → {}", loss(0), loss(99));
    for key in [
        "lr",
        "grad_norm",
        "tokens_per_s",
        "rss_bytes",
        "peak_rss_bytes",
    ] {
        assert!(log[50][key].is_number(), "{key}");
    }
    // The held-out set (here the training tours) is decoded at steps 50 and 100 only.
    let evals: Vec<usize> = (0..100).filter(|&i| log[i].get("eval").is_some()).collect();
    assert_eq!(evals, [49, 99]);
    let bleu4 = log[99]["eval"]["bleu4"].as_f64().unwrap();
    assert!(bleu4 > 0.99, "BLEU-4 {bleu4}");
    let after = vti(
        &[
            "--workdir",
            "w",
            "describe",
            "--speaker",
            "vlm",
            "--model",
            "run/final",
            "--prompt-file",
            "prompt.txt",
            "tours.jsonl",
        ],
        b"",
        d,
    )
    .ok();
    assert_eq!(after.stdout().lines().collect::<Vec<_>>(), targets);
}

/// Weights, VTMod and optimiser of the final checkpoint, as bytes.
fn weights(dir: &Path) -> Vec<Vec<u8>> {
    [
        "model.safetensors",
        "vp_encoder.pt",
        "vp_adapters.pt",
        "training_state/optimizer.safetensors",
    ]
    .iter()
    .map(|f| std::fs::read(dir.join(f)).unwrap())
    .collect()
}

#[test]
fn a_run_killed_and_resumed_ends_with_the_weights_of_one_never_stopped() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    tours(d);
    let recipe = ["--epochs", "4", "--save-every", "1"];
    let mut whole = vec!["--model", "tiny", "--out", "whole"];
    whole.extend_from_slice(&recipe);
    sft(d, &whole).ok();
    // Killed once its second checkpoint is written, wherever it is then.
    let mut args = SFT.to_vec();
    args.extend_from_slice(&["--model", "tiny", "--out", "cut"]);
    args.extend_from_slice(&recipe);
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_vti"))
        .args(&args)
        .current_dir(d)
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(300);
    while !d.join("cut/checkpoint-2/trainer_state.json").is_file() {
        assert!(
            std::time::Instant::now() < deadline,
            "no checkpoint appeared"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let last = (1..=4)
        .rev()
        .map(|s| d.join(format!("cut/checkpoint-{s}")))
        .find(|p| p.join("trainer_state.json").is_file())
        .unwrap();
    let resumed = format!("{}", last.strip_prefix(d).unwrap().display());
    let err = sft(d, &["--resume", &resumed, "--model", "tiny", "--out", "x"])
        .fails()
        .stderr();
    assert!(err.contains("only for a LoRA run"), "{err}");
    sft(d, &["--resume", &resumed, "--out", "cut"]).ok();
    assert!(
        weights(&d.join("whole/final")) == weights(&d.join("cut/final")),
        "resumed from {resumed}"
    );
    // The log of the resumed run has every step once.
    let steps: Vec<u64> = std::fs::read_to_string(d.join("cut/log.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["step"]
                .as_u64()
                .unwrap()
        })
        .collect();
    assert_eq!(steps, [1, 2, 3, 4]);
}

#[test]
fn unusable_data_and_checkpoints_are_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let records = tours(d);
    let first: serde_json::Value = serde_json::from_str(records.lines().next().unwrap()).unwrap();
    let mut no_keyframes = first.clone();
    no_keyframes.as_object_mut().unwrap().remove("keyframes");
    let mut no_target = first.clone();
    no_target.as_object_mut().unwrap().remove("instruction");
    for (name, record, want) in [
        ("a.jsonl", no_keyframes, "keyframes"),
        ("b.jsonl", no_target, "no target"),
    ] {
        std::fs::write(d.join(name), format!("{record}\n")).unwrap();
        let err = vti(
            &[
                "--workdir",
                "w",
                "train",
                "sft",
                name,
                "--model",
                "tiny",
                "--out",
                "x",
            ],
            b"",
            d,
        )
        .fails()
        .stderr();
        assert!(err.contains(want) && err.contains("t0"), "{err}");
    }
    // A config that does not fit the weights names the tensor.
    let bad = d.join("bad");
    std::fs::create_dir(&bad).unwrap();
    for f in std::fs::read_dir(d.join("tiny")).unwrap().flatten() {
        std::fs::copy(f.path(), bad.join(f.file_name())).unwrap();
    }
    let config = std::fs::read_to_string(bad.join("config.json")).unwrap();
    std::fs::write(
        bad.join("config.json"),
        config.replace("\"intermediate_size\": 96", "\"intermediate_size\": 80"),
    )
    .unwrap();
    let err = vti(
        &[
            "--workdir",
            "w",
            "train",
            "sft",
            "tours.jsonl",
            "--model",
            "bad",
            "--out",
            "x",
        ],
        b"",
        d,
    )
    .fails()
    .stderr();
    assert!(err.contains("mlp") && err.contains("shape"), "{err}");
    // Nothing trains when everything is frozen.
    let err = vti(
        &[
            "--workdir",
            "w",
            "train",
            "sft",
            "tours.jsonl",
            "--model",
            "tiny",
            "--out",
            "x",
            "--freeze",
            "vit,llm,vtmod",
        ],
        b"",
        d,
    )
    .fails()
    .stderr();
    assert!(err.contains("frozen"), "{err}");
    assert!(!d.join("x/final").exists());
}

/// Records written in the authors' layout and read back give the model the same samples: the
/// same prompt (events, texts) and the same frames and masks, with the instruction as the
/// reference that training takes.
#[test]
fn the_authors_layout_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let records = tours(d);
    vti(
        &[
            "--workdir",
            "w",
            "dataset",
            "export",
            "authors",
            "--out",
            "authors",
            "tours.jsonl",
        ],
        b"",
        d,
    )
    .ok();
    let sample: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(d.join("authors/episode_t0/sample.json")).unwrap(),
    )
    .unwrap();
    for key in [
        "actions",
        "action_events",
        "action_events_text",
        "frames",
        "clean_frames",
        "vp_masks",
    ] {
        assert!(sample[key].is_array(), "{key}");
    }
    assert_eq!(sample["vp_mask_schema"], "C0=ribbon,C1=arrow,C2=endpoint");
    let imported = vti(&["dataset", "import", "authors", "authors"], b"", d).ok();
    std::fs::write(d.join("imported.jsonl"), imported.stdout()).unwrap();
    let before: Vec<serde_json::Value> = records
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let after = imported.records();
    assert_eq!(after.len(), before.len());
    for (a, b) in after.iter().zip(&before) {
        assert_eq!(a["references"][0], b["instruction"]);
        let texts = |r: &serde_json::Value| -> Vec<String> {
            r["events"]
                .as_array()
                .unwrap()
                .iter()
                .map(|e| e["text"].as_str().unwrap().to_string())
                .collect()
        };
        assert_eq!(texts(a), texts(b));
        let (ka, kb) = (
            a["keyframes"].as_array().unwrap(),
            b["keyframes"].as_array().unwrap(),
        );
        assert_eq!(ka.len(), kb.len());
        for (x, y) in ka.iter().zip(kb) {
            for field in ["overlay", "mask"] {
                let img = |p: &str| image::open(d.join("w").join(p)).unwrap().to_rgb8();
                assert!(
                    img(x[field].as_str().unwrap()) == img(y[field].as_str().unwrap()),
                    "{field}"
                );
            }
        }
    }
    let describe = |file: &str| {
        vti(
            &[
                "--workdir",
                "w",
                "describe",
                "--speaker",
                "vlm",
                "--model",
                "tiny",
                "--prompt-file",
                "prompt.txt",
                "--max-new-tokens",
                "16",
                file,
            ],
            b"",
            d,
        )
        .ok()
        .stdout()
    };
    assert_eq!(describe("imported.jsonl"), describe("tours.jsonl"));
    // And vti trains on them: the references are the targets.
    vti(
        &[
            "--workdir",
            "w",
            "train",
            "sft",
            "imported.jsonl",
            "--model",
            "tiny",
            "--out",
            "r",
            "--epochs",
            "1",
            "--batch",
            "2",
            "--prompt-file",
            "prompt.txt",
        ],
        b"",
        d,
    )
    .ok();
}

/// LoRA on the frozen decoder: only the adapted weights change, the checkpoint holds them merged
/// (W + alpha/r·B·A, which the speaker reads and gives what the model said in training) and the
/// adapters under PEFT's names.
#[test]
fn lora_trains_adapters_and_exports_them_merged_and_as_peft_writes_them() {
    use candle_core::{DType, Device, Tensor};
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    tours(d);
    sft(
        d,
        &[
            "--model",
            "tiny",
            "--out",
            "lora",
            "--epochs",
            "8",
            "--save-every",
            "0",
            "--lora-rank",
            "4",
            "--freeze",
            "vit,vtmod",
            "--eval",
            "tours.jsonl",
            "--eval-every",
            "1000",
        ],
    )
    .ok();
    let load = |p: &str| candle_core::safetensors::load(d.join(p), &Device::Cpu).unwrap();
    let (before, after) = (
        load("tiny/model.safetensors"),
        load("lora/final/model.safetensors"),
    );
    let adapters = load("lora/final/adapter/adapter_model.safetensors");
    let config: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(d.join("lora/final/adapter/adapter_config.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(
        (config["r"].as_u64(), config["lora_alpha"].as_f64()),
        (Some(4), Some(8.0))
    );
    assert_eq!(
        adapters.len(),
        2 * 7 * 2,
        "A and B of 7 layers in each of 2 decoder layers"
    );
    let diff = |a: &Tensor, b: &Tensor| crate::common::max_abs(&(a - b).unwrap());
    let mut changed = 0;
    for (name, w) in &before {
        let module = name.strip_suffix(".weight").unwrap_or(name);
        let a = adapters.get(&format!("base_model.model.{module}.lora_A.weight"));
        let b = adapters.get(&format!("base_model.model.{module}.lora_B.weight"));
        match (a, b) {
            (Some(a), Some(b)) => {
                let want = (w + (b.matmul(a).unwrap() * 2.0).unwrap()).unwrap();
                assert!(diff(&after[name], &want) < 1e-6, "{name} is not W + 2·B·A");
                changed += usize::from(diff(&after[name], w) > 0.0);
            }
            _ => assert_eq!(diff(&after[name], w), 0.0, "{name} changed"),
        }
    }
    assert!(changed > 0, "no adapted weight moved");
    assert_eq!(after.values().next().unwrap().dtype(), DType::F32);
    let log = std::fs::read_to_string(d.join("lora/log.jsonl")).unwrap();
    let last: serde_json::Value = serde_json::from_str(log.lines().last().unwrap()).unwrap();
    let said = last["eval"]["example"].as_str().unwrap().to_string();
    let merged = vti(
        &[
            "--workdir",
            "w",
            "describe",
            "--speaker",
            "vlm",
            "--model",
            "lora/final",
            "--prompt-file",
            "prompt.txt",
            "tours.jsonl",
        ],
        b"",
        d,
    )
    .ok();
    assert_eq!(merged.stdout().lines().next().unwrap(), said);
}

/// The per-step losses and gradient norms of a log.
fn logged(path: &Path) -> Vec<(f64, f64)> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            (
                v["loss"].as_f64().unwrap(),
                v["grad_norm"].as_f64().unwrap(),
            )
        })
        .collect()
}

#[test]
fn recomputing_activations_trains_as_keeping_them() {
    use candle_core::Device;
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    tours(d);
    let recipe = ["--model", "tiny", "--epochs", "2", "--save-every", "0"];
    let mut kept = recipe.to_vec();
    kept.extend_from_slice(&["--out", "kept"]);
    sft(d, &kept).ok();
    let mut again = recipe.to_vec();
    again.extend_from_slice(&["--out", "again", "--recompute"]);
    sft(d, &again).ok();
    // And LoRA on the frozen decoder, whose layers pass gradients through frozen weights.
    let lora = ["--lora-rank", "4", "--freeze", "vit"];
    let mut kept_lora = recipe.to_vec();
    kept_lora.extend_from_slice(&["--out", "kept-lora"]);
    kept_lora.extend_from_slice(&lora);
    sft(d, &kept_lora).ok();
    let mut again_lora = recipe.to_vec();
    again_lora.extend_from_slice(&["--out", "again-lora", "--recompute"]);
    again_lora.extend_from_slice(&lora);
    sft(d, &again_lora).ok();
    for (x, y) in [("kept", "again"), ("kept-lora", "again-lora")] {
        let a = logged(&d.join(x).join("log.jsonl"));
        let b = logged(&d.join(y).join("log.jsonl"));
        assert_eq!(a.len(), b.len());
        for (step, (p, q)) in a.iter().zip(&b).enumerate() {
            let close = |u: f64, v: f64| (u - v).abs() <= 1e-5 * u.abs().max(1.0);
            assert!(
                close(p.0, q.0) && close(p.1, q.1),
                "{x}, step {}: {p:?} vs {q:?}",
                step + 1
            );
        }
    }
    let load = |p: &str| candle_core::safetensors::load(d.join(p), &Device::Cpu).unwrap();
    for file in ["model.safetensors"] {
        let (x, y) = (
            load(&format!("kept/final/{file}")),
            load(&format!("again/final/{file}")),
        );
        for (name, t) in &x {
            let d = crate::common::max_abs(&(t - &y[name]).unwrap());
            assert!(d < 1e-4, "{name} differs by {d}");
        }
    }
}

#[test]
fn a_lora_run_resumed_ends_as_one_never_stopped_even_when_its_base_moved() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    tours(d);
    let recipe = [
        "--epochs",
        "4",
        "--lora-rank",
        "4",
        "--freeze",
        "vit",
        "--save-every",
        "0",
    ];
    let mut whole = vec!["--model", "tiny", "--out", "whole"];
    whole.extend_from_slice(&recipe);
    sft(d, &whole).ok();
    let mut cut = vec!["--model", "tiny", "--out", "cut", "--max-steps", "2"];
    cut.extend_from_slice(&recipe);
    sft(d, &cut).ok();
    // The checkpoint names its base model; once that moves, resuming says where to point.
    std::fs::rename(d.join("tiny"), d.join("moved")).unwrap();
    let err = sft(d, &["--resume", "cut/final", "--out", "resumed"])
        .fails()
        .stderr();
    assert!(
        err.contains("base model") && err.contains("--model"),
        "{err}"
    );
    let err = sft(
        d,
        &[
            "--resume",
            "cut/final",
            "--out",
            "resumed",
            "--lora-rank",
            "8",
        ],
    )
    .fails()
    .stderr();
    assert!(err.contains("keeps the adapters"), "{err}");
    sft(
        d,
        &[
            "--resume",
            "cut/final",
            "--model",
            "moved",
            "--out",
            "resumed",
        ],
    )
    .ok();
    let files = |run: &str| {
        [
            "model.safetensors",
            "adapter/adapter_model.safetensors",
            "vp_encoder.pt",
            "training_state/optimizer.safetensors",
        ]
        .map(|f| std::fs::read(d.join(run).join("final").join(f)).unwrap())
    };
    let (w, c) = (files("whole"), files("resumed"));
    let same: Vec<bool> = w.iter().zip(&c).map(|(a, b)| a == b).collect();
    assert!(
        same.iter().all(|&s| s),
        "the resumed run ended elsewhere: {same:?}"
    );
}

//! `vti train grpo` through the binary, after a short `vti train sft` of the tiny model on two
//! synthetic tours: what trains and what stays frozen, the checkpoints and the log, a resumed
//! run ending as one never stopped, the KL early stop, LoRA in bf16, and bad inputs as one-line
//! errors.

use std::collections::HashMap;
use std::path::Path;

use candle_core::Tensor;

use crate::common::vti;
use crate::train::{sft, tours};

/// The tours and a model trained on them for a few steps, with a new VTMod, in `dir/sft/final`.
fn start(dir: &Path) {
    tours(dir);
    sft(
        dir,
        &[
            "--model",
            "tiny",
            "--out",
            "sft",
            "--epochs",
            "20",
            "--save-every",
            "0",
        ],
    )
    .ok();
}

/// `vti train grpo` on the tours with a recipe that moves a tiny model in a few steps.
fn grpo(dir: &Path, extra: &[&str]) -> crate::common::Run {
    let mut args = vec![
        "--workdir",
        "w",
        "train",
        "grpo",
        "tours.jsonl",
        "--batch",
        "2",
        "--group",
        "4",
        "--lr",
        "1e-3",
        "--max-new-tokens",
        "16",
        "--temperature",
        "1",
        "--best-window",
        "2",
        "--warmup-ratio",
        "0",
        "--prompt-file",
        "prompt.txt",
    ];
    args.extend_from_slice(extra);
    vti(&args, b"", dir)
}

/// Every tensor of a checkpoint's weights and VTMod files, by name (VTMod's with a prefix).
fn tensors(dir: &Path) -> HashMap<String, Tensor> {
    let cpu = candle_core::Device::Cpu;
    let mut out = candle_core::safetensors::load(dir.join("model.safetensors"), &cpu).unwrap();
    for file in ["vp_encoder.pt", "vp_adapters.pt"] {
        for (name, t) in candle_core::pickle::read_all(dir.join(file)).unwrap() {
            out.insert(format!("{file}:{name}"), t);
        }
    }
    out
}

fn changed(a: &Tensor, b: &Tensor) -> bool {
    let f32 = |t: &Tensor| t.to_dtype(candle_core::DType::F32).unwrap();
    crate::common::max_abs(&(f32(a) - f32(b)).unwrap()) > 0.0
}

fn log(path: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn vt_grpo_trains_the_gates_and_the_decoder_and_nothing_else() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    start(d);
    let done = grpo(
        d,
        &[
            "--model",
            "sft/final",
            "--out",
            "g",
            "--epochs",
            "2",
            "--eval",
            "tours.jsonl",
            "--eval-every",
            "1",
        ],
    )
    .ok();
    assert!(
        done.stderr().contains("held-out mean reward"),
        "{}",
        done.stderr()
    );
    let (before, after) = (tensors(&d.join("sft/final")), tensors(&d.join("g/current")));
    assert_eq!(before.len(), after.len());
    let mut moved = Vec::new();
    for (name, t) in &before {
        if changed(t, &after[name]) {
            moved.push(name.clone());
        }
    }
    let frozen = |n: &str| {
        n.starts_with("model.visual.")
            || n.starts_with("vp_encoder.pt:")
            || n.contains("vp_proj")
            || n.contains("norm_vp")
    };
    assert!(moved.iter().all(|n| !frozen(n)), "{moved:?}");
    assert!(moved.iter().any(|n| n.ends_with(".gate")), "{moved:?}");
    assert!(moved.iter().any(|n| n == "lm_head.weight"), "{moved:?}");
    assert!(
        moved
            .iter()
            .filter(|n| n.starts_with("model.language_model."))
            .count()
            > 10,
        "{moved:?}"
    );

    // Two epochs of one step (two prompts, batch 2); each line has the reward per metric.
    let lines = log(&d.join("g/log.jsonl"));
    assert_eq!(lines.len(), 2);
    for l in &lines {
        for m in ["bleu1", "bleu4", "meteor", "rouge_l", "cider"] {
            assert!(l["metrics"][m]["mean"].as_f64().unwrap() >= 0.0, "{l}");
        }
        assert!(
            l["metrics"]["meteor"]["mean"].as_f64().unwrap() > 0.0,
            "{l}"
        );
        assert!(
            l["gate_norm"].as_f64().unwrap() > 0.0 && l["tokens_per_s"].as_f64().unwrap() > 0.0
        );
        assert!(l["eval"]["reward"].as_f64().is_some(), "{l}");
    }
    // The first step starts from the reference itself: no KL yet but the rounding of the frozen
    // copy's kernels.
    assert!(
        lines[0]["kl"].as_f64().unwrap().abs() < 1e-6,
        "{}",
        lines[0]
    );
    assert!(
        lines[1]["kl"].as_f64().unwrap().abs() > 1e-5,
        "{}",
        lines[1]
    );
    let state: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(d.join("g/current/trainer_state.json")).unwrap(),
    )
    .unwrap();
    assert!(state["before"]["reward"].as_f64().is_some());
    assert_ne!(
        state["gate_norm_before"].as_f64().unwrap(),
        lines[1]["gate_norm"].as_f64().unwrap()
    );
    for f in [
        "reward.png",
        "trainer_state.json",
        "model.safetensors",
        "vp_adapters.pt",
    ] {
        assert!(
            d.join("g/best").join(f).is_file() && d.join("g/current").join(f).is_file(),
            "{f}"
        );
    }
    assert!(
        d.join("g/current/training_state/optimizer.safetensors")
            .is_file()
    );
    assert!(!d.join("g/best/training_state").exists());

    // The speaker reads the result.
    let out = vti(
        &[
            "--workdir",
            "w",
            "describe",
            "--speaker",
            "vlm",
            "--model",
            "g/best",
            "--prompt-file",
            "prompt.txt",
            "--max-new-tokens",
            "8",
            "tours.jsonl",
        ],
        b"",
        d,
    )
    .ok();
    assert_eq!(out.stdout().lines().count(), 2);
}

#[test]
fn a_grpo_run_resumed_ends_as_one_never_stopped_and_the_kl_stop_saves() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    start(d);
    grpo(
        d,
        &["--model", "sft/final", "--out", "whole", "--epochs", "3"],
    )
    .ok();
    grpo(
        d,
        &[
            "--model",
            "sft/final",
            "--out",
            "cut",
            "--epochs",
            "3",
            "--max-steps",
            "1",
        ],
    )
    .ok();
    let err = grpo(d, &["--resume", "cut/best", "--out", "cut"])
        .fails()
        .stderr();
    assert!(err.contains("resume from current"), "{err}");
    grpo(d, &["--resume", "cut/current", "--out", "cut"]).ok();
    let bytes = |dir: &str| -> Vec<Vec<u8>> {
        [
            "model.safetensors",
            "vp_adapters.pt",
            "training_state/optimizer.safetensors",
        ]
        .iter()
        .map(|f| std::fs::read(d.join(dir).join(f)).unwrap())
        .collect()
    };
    assert!(bytes("whole/current") == bytes("cut/current"));
    let steps: Vec<u64> = log(&d.join("cut/log.jsonl"))
        .iter()
        .map(|l| l["step"].as_u64().unwrap())
        .collect();
    assert_eq!(steps, [1, 2, 3]);

    // A KL measure beyond 1e-6 for one step stops the run at step 2 (step 1 starts at the
    // reference).
    let out = grpo(
        d,
        &[
            "--model",
            "sft/final",
            "--out",
            "kl",
            "--epochs",
            "3",
            "--kl-limit",
            "1e-6",
            "--kl-patience",
            "1",
        ],
    )
    .ok();
    assert!(
        out.stderr().contains("stopped early at step 2"),
        "{}",
        out.stderr()
    );
    let state: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(d.join("kl/current/trainer_state.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(state["step"], 2);
    assert!(state["stopped"].as_str().unwrap().contains("log-ratio"));
}

#[test]
fn vt_grpo_with_lora_trains_adapters_against_the_base_and_bad_input_is_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    start(d);
    // In bf16, as on a GPU: the adapters' f32 master copies make a resumed run end as one never
    // stopped only if they are saved and restored too.
    let lora = [
        "--model",
        "sft/final",
        "--lora-rank",
        "4",
        "--epochs",
        "2",
        "--dtype",
        "bf16",
    ];
    grpo(
        d,
        &[&lora[..], &["--out", "lora", "--max-steps", "1"]].concat(),
    )
    .ok();
    grpo(d, &["--resume", "lora/current", "--out", "lora"]).ok();
    assert!(
        d.join("lora/current/adapter/adapter_model.safetensors")
            .is_file()
    );
    // (That the reference is the base with the adapters off is tested in f32, in
    // vlm_speaker.rs: in bf16 the two passes round differently.)
    let steps: Vec<u64> = log(&d.join("lora/log.jsonl"))
        .iter()
        .map(|l| l["step"].as_u64().unwrap())
        .collect();
    assert_eq!(steps, [1, 2]);
    let (before, after) = (
        tensors(&d.join("sft/final")),
        tensors(&d.join("lora/current")),
    );
    assert!(
        after
            .iter()
            .any(|(n, t)| n.ends_with(".gate") && changed(t, &before[n]))
    );
    // The frozen tower is the start's, rounded to bf16.
    let qkv = "model.visual.blocks.0.attn.qkv.weight";
    let rounded = before[qkv].to_dtype(candle_core::DType::BF16).unwrap();
    assert!(!changed(&rounded, &after[qkv]));
    grpo(d, &[&lora[..], &["--out", "whole"]].concat()).ok();
    let adapters = |dir: &str| {
        std::fs::read(
            d.join(dir)
                .join("current/adapter/adapter_model.safetensors"),
        )
        .unwrap()
    };
    assert!(adapters("lora") == adapters("whole"));

    let records = std::fs::read_to_string(d.join("tours.jsonl")).unwrap();
    let mut bare: serde_json::Value =
        serde_json::from_str(records.lines().next().unwrap()).unwrap();
    bare.as_object_mut().unwrap().remove("instruction");
    bare.as_object_mut().unwrap().remove("references");
    std::fs::write(d.join("bare.jsonl"), format!("{bare}\n")).unwrap();
    let cases: [(&[&str], &str); 4] = [
        (
            &[
                "--model",
                "sft/final",
                "--out",
                "x",
                "--length-window",
                "40,25",
            ],
            "LO ≤ HI",
        ),
        (&["--model", "nowhere", "--out", "x"], "nowhere"),
        (
            &[
                "--resume",
                "lora/current",
                "--model",
                "sft/final",
                "--out",
                "x",
            ],
            "leave out --model",
        ),
        (
            &["--resume", "sft/final", "--out", "x"],
            "not a checkpoint of vti train grpo",
        ),
    ];
    for (args, says) in cases {
        let err = grpo(d, args).fails().stderr();
        assert!(err.contains(says), "{args:?}: {err}");
    }
    let plain = |data: &str, extra: &[&str]| {
        let mut args = vec![
            "--workdir",
            "w",
            "train",
            "grpo",
            data,
            "--model",
            "sft/final",
        ];
        args.extend_from_slice(&["--out", "x"]);
        args.extend_from_slice(extra);
        vti(&args, b"", d).fails().stderr()
    };
    let err = plain("tours.jsonl", &["--group", "1"]);
    assert!(err.contains("at least 2"), "{err}");
    let err = plain("bare.jsonl", &[]);
    assert!(err.contains("no references or instruction"), "{err}");
}

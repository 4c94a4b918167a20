//! LoRA on the text decoder: each targeted linear layer gets a trainable low-rank update
//! `W + (alpha/r)·B·A` while `W` stays frozen. A starts as PEFT starts it (uniform in
//! ±1/√in), B at zero, so training starts from the base model exactly. Checkpoints hold the
//! merged weights (what vti, transformers and the authors' scripts load) and the adapters under
//! the names PEFT writes (`adapter_model.safetensors`, `adapter_config.json`).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor, Var};

use super::TrainError;
use crate::rng::Rng;
use crate::vlm::model::Qwen3Vl;
use crate::vlm::nn::Lora;

/// The decoder's linear layers LoRA can target.
pub const TARGETS: [&str; 7] = [
    "q_proj",
    "k_proj",
    "v_proj",
    "o_proj",
    "gate_proj",
    "up_proj",
    "down_proj",
];

/// Which layers get which update.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LoraSpec {
    /// Rank.
    pub rank: usize,
    /// Scale numerator (the update is multiplied by alpha / rank).
    pub alpha: f64,
    /// Layer names (of [`TARGETS`]).
    pub targets: Vec<String>,
}

/// One attached adapter: the layer's checkpoint name (without `.weight`) and its A and B.
pub struct Adapter {
    /// `model.language_model.layers.0.self_attn.q_proj`, say.
    pub module: String,
    /// (rank, in).
    pub a: Var,
    /// (out, rank).
    pub b: Var,
}

impl LoraSpec {
    /// Checks the targets and the rank.
    pub fn validate(&self) -> Result<(), TrainError> {
        if self.rank == 0 {
            return Err(TrainError::Options(
                "the LoRA rank must be at least 1".into(),
            ));
        }
        if let Some(t) = self.targets.iter().find(|t| !TARGETS.contains(&t.as_str())) {
            return Err(TrainError::Options(format!(
                "LoRA target {t} is not one of {}",
                TARGETS.join(", ")
            )));
        }
        Ok(())
    }

    /// PEFT's `adapter_config.json` for these adapters on the model in `base`.
    pub fn peft_config(&self, base: &Path) -> serde_json::Value {
        serde_json::json!({
            "base_model_name_or_path": base,
            "peft_type": "LORA", "task_type": "CAUSAL_LM", "r": self.rank,
            "lora_alpha": self.alpha, "lora_dropout": 0.0, "bias": "none",
            "target_modules": self.targets, "fan_in_fan_out": false, "use_rslora": false,
            "init_lora_weights": true,
        })
    }
}

/// A LoRA checkpoint's adapters: their spec, the base model's folder, and the tensors under
/// PEFT's names, read from `dir/adapter`.
pub fn read(dir: &Path) -> Result<(LoraSpec, PathBuf, HashMap<String, Tensor>), TrainError> {
    let dir = dir.join("adapter");
    let path = dir.join("adapter_config.json");
    let bad = |message: String| TrainError::Io {
        path: path.clone(),
        message,
    };
    let text = std::fs::read_to_string(&path).map_err(|e| bad(e.to_string()))?;
    let c: serde_json::Value = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
    let spec = LoraSpec {
        rank: c["r"].as_u64().ok_or_else(|| bad("no rank r".into()))? as usize,
        alpha: c["lora_alpha"]
            .as_f64()
            .ok_or_else(|| bad("no lora_alpha".into()))?,
        targets: serde_json::from_value(c["target_modules"].clone())
            .map_err(|e| bad(format!("target_modules: {e}")))?,
    };
    let base = c["base_model_name_or_path"]
        .as_str()
        .ok_or_else(|| bad("no base_model_name_or_path".into()))?
        .into();
    let tensors_path = dir.join("adapter_model.safetensors");
    let tensors = candle_core::safetensors::load(&tensors_path, &Device::Cpu).map_err(|e| {
        TrainError::Io {
            path: tensors_path,
            message: crate::vlm::plain(&e),
        }
    })?;
    Ok((spec, base, tensors))
}

/// The checkpoint names of the weights `spec` adapts in a decoder of `layers` layers.
pub fn adapted_weights(spec: &LoraSpec, layers: usize) -> Vec<String> {
    let mut out = Vec::new();
    for i in 0..layers {
        for t in &spec.targets {
            let part = if ["gate_proj", "up_proj", "down_proj"].contains(&t.as_str()) {
                "mlp"
            } else {
                "self_attn"
            };
            out.push(format!("model.language_model.layers.{i}.{part}.{t}.weight"));
        }
    }
    out
}

/// Attaches adapters to `model`'s targeted decoder layers: drawn with `seed`, or taken from
/// `saved` (PEFT's names) when a run resumes.
pub fn attach(
    model: &mut Qwen3Vl,
    spec: &LoraSpec,
    seed: u64,
    saved: Option<&HashMap<String, Tensor>>,
    dtype: DType,
    device: &Device,
) -> Result<Vec<Adapter>, TrainError> {
    spec.validate()?;
    let mut rng = Rng::new(seed ^ 0x4C6F_5241);
    let scale = spec.alpha / spec.rank as f64;
    let mut out = Vec::new();
    for (module, layer) in model.text.linears_mut() {
        let kind = module.rsplit('.').next().unwrap_or_default();
        if !spec.targets.iter().any(|t| t == kind) {
            continue;
        }
        let (o, i) = layer.weight().dims2()?;
        // PEFT's kaiming_uniform with a = √5: uniform in ±1/√in.
        let bound = 1.0 / (i as f64).sqrt();
        let a: Vec<f32> = (0..spec.rank * i)
            .map(|_| rng.range(-bound, bound) as f32)
            .collect();
        let (a, b) = match saved {
            None => (
                Tensor::from_vec(a, (spec.rank, i), device)?,
                Tensor::zeros((o, spec.rank), dtype, device)?,
            ),
            Some(saved) => {
                let get = |which: &str, shape: (usize, usize)| {
                    let name = format!("base_model.model.{module}.{which}.weight");
                    match saved.get(&name) {
                        Some(t) if t.dims2()? == shape => Ok(t.to_device(device)?),
                        _ => Err(TrainError::Data(format!(
                            "the saved adapters have no {name} of shape {shape:?}"
                        ))),
                    }
                };
                (
                    get("lora_A", (spec.rank, i))?,
                    get("lora_B", (o, spec.rank))?,
                )
            }
        };
        let a = Var::from_tensor(&a.to_dtype(dtype)?)?;
        let b = Var::from_tensor(&b.to_dtype(dtype)?)?;
        layer.lora = Some(Lora {
            a: a.as_tensor().clone(),
            b: b.as_tensor().clone(),
            scale,
        });
        out.push(Adapter { module, a, b });
    }
    if out.is_empty() {
        return Err(TrainError::Options(
            "no decoder layer matches the LoRA targets".into(),
        ));
    }
    Ok(out)
}

/// The adapters under PEFT's names.
pub fn peft_tensors(adapters: &[Adapter]) -> Vec<(String, Tensor)> {
    adapters
        .iter()
        .flat_map(|a| {
            [
                (
                    format!("base_model.model.{}.lora_A.weight", a.module),
                    a.a.as_tensor().clone(),
                ),
                (
                    format!("base_model.model.{}.lora_B.weight", a.module),
                    a.b.as_tensor().clone(),
                ),
            ]
        })
        .collect()
}

/// `tensors` with every adapted layer's weight merged: W + scale·B·A, in W's dtype.
pub fn merged(
    tensors: Vec<(String, Tensor)>,
    adapters: &[Adapter],
    spec: &LoraSpec,
) -> Result<Vec<(String, Tensor)>, TrainError> {
    let scale = spec.alpha / spec.rank as f64;
    tensors
        .into_iter()
        .map(|(name, t)| {
            let Some(a) = adapters
                .iter()
                .find(|a| name == format!("{}.weight", a.module))
            else {
                return Ok((name, t));
            };
            let delta =
                a.b.as_tensor()
                    .to_dtype(DType::F32)?
                    .matmul(&a.a.as_tensor().to_dtype(DType::F32)?)?;
            let w = (t.to_dtype(DType::F32)? + (delta * scale)?)?.to_dtype(t.dtype())?;
            Ok((name, w))
        })
        .collect()
}

//! Checkpoints in the layout vti, transformers and the authors' scripts read: the weights as
//! (sharded) safetensors with their Hugging Face names, the configuration, tokenizer, processor
//! and chat-template files, and VTMod's `vp_encoder.pt` and `vp_adapters.pt` with the authors'
//! keys in the model's dtype. A checkpoint folder is written whole under a temporary name and
//! then renamed, so an interrupted save never leaves a half checkpoint.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use candle_core::Tensor;

use super::TrainError;
use super::pt::write_state_dict;
use crate::workdir::write_folder;

/// The files of a checkpoint folder that are not weights, copied from the folder trained from.
pub const COMPANION_FILES: [&str; 11] = [
    "config.json",
    "generation_config.json",
    "tokenizer.json",
    "tokenizer_config.json",
    "special_tokens_map.json",
    "chat_template.jinja",
    "chat_template.json",
    "preprocessor_config.json",
    "processor_config.json",
    "video_preprocessor_config.json",
    "vocab.json",
];

/// Shards of at most this many bytes, as `save_pretrained` writes by default.
pub const SHARD_BYTES: usize = 5_000_000_000;

/// Tensors by name.
pub type Named = Vec<(String, Tensor)>;

/// What goes into a checkpoint.
pub struct Contents<'a> {
    /// The model's tensors by their Hugging Face names.
    pub model: Named,
    /// VTMod's encoder (`features.*`) and modulators (`7.vp_proj.weight`, …), when in use.
    pub vtmod: Option<(Named, Named)>,
    /// The folder whose configuration and tokenizer files are copied.
    pub companions_from: &'a Path,
    /// Other tensors to keep (the optimiser's state), in `training_state/optimizer.safetensors`.
    pub state: Named,
    /// Other files to write (name, text), such as `trainer_state.json`.
    pub files: Vec<(String, String)>,
    /// LoRA adapters under PEFT's names and PEFT's `adapter_config.json`, written to `adapter/`
    /// (a folder of its own: transformers would take an `adapter_config.json` beside the
    /// merged weights for an adapter to load onto a base model).
    pub adapters: Option<(Named, serde_json::Value)>,
    /// The largest shard.
    pub shard_bytes: usize,
}

fn io(path: &Path, e: impl std::fmt::Display) -> TrainError {
    TrainError::Io {
        path: path.into(),
        message: e.to_string(),
    }
}

fn write_safetensors(path: &Path, tensors: &[(String, Tensor)]) -> Result<(), TrainError> {
    let tensors: Vec<(String, Tensor)> = tensors
        .iter()
        .map(|(n, t)| {
            Ok((
                n.clone(),
                t.to_device(&candle_core::Device::Cpu)?.contiguous()?,
            ))
        })
        .collect::<Result<_, candle_core::Error>>()?;
    let metadata = HashMap::from([("format".to_string(), "pt".to_string())]);
    safetensors::serialize_to_file(
        tensors.iter().map(|(n, t)| (n.as_str(), t)),
        Some(metadata),
        path,
    )
    .map_err(|e| io(path, e))
}

/// Splits `tensors` into shards of at most `limit` bytes (a tensor larger than that is a shard
/// of its own), in the given order.
fn shards(tensors: &[(String, Tensor)], limit: usize) -> Vec<Vec<(String, Tensor)>> {
    let mut out: Vec<Vec<(String, Tensor)>> = vec![Vec::new()];
    let mut size = 0;
    for (n, t) in tensors {
        let bytes = t.elem_count() * t.dtype().size_in_bytes();
        if size + bytes > limit && !out.last().is_some_and(Vec::is_empty) {
            out.push(Vec::new());
            size = 0;
        }
        size += bytes;
        out.last_mut()
            .expect("one shard at least")
            .push((n.clone(), t.clone()));
    }
    out
}

/// Writes the checkpoint `c` to the folder `dest`, replacing it whole.
pub fn save(dest: &Path, c: &Contents) -> Result<(), TrainError> {
    write_folder(
        dest,
        |tmp| {
            let parts = shards(&c.model, c.shard_bytes);
            if parts.len() == 1 {
                write_safetensors(&tmp.join("model.safetensors"), &parts[0])?;
            } else {
                let mut weight_map = BTreeMap::new();
                let total: usize = c
                    .model
                    .iter()
                    .map(|(_, t)| t.elem_count() * t.dtype().size_in_bytes())
                    .sum();
                for (i, part) in parts.iter().enumerate() {
                    let file = format!("model-{:05}-of-{:05}.safetensors", i + 1, parts.len());
                    write_safetensors(&tmp.join(&file), part)?;
                    for (n, _) in part {
                        weight_map.insert(n.clone(), file.clone());
                    }
                }
                let index = serde_json::json!({"metadata": {"total_size": total}, "weight_map": weight_map});
                let path = tmp.join("model.safetensors.index.json");
                std::fs::write(
                    &path,
                    serde_json::to_string_pretty(&index).expect("json") + "\n",
                )
                .map_err(|e| io(&path, e))?;
            }
            for name in COMPANION_FILES {
                let from = c.companions_from.join(name);
                if from.is_file() {
                    std::fs::copy(&from, tmp.join(name)).map_err(|e| io(&from, e))?;
                }
            }
            if let Some((encoder, adapters)) = &c.vtmod {
                for (name, tensors) in [("vp_encoder.pt", encoder), ("vp_adapters.pt", adapters)] {
                    let path = tmp.join(name);
                    write_state_dict(&path, tensors).map_err(|e| io(&path, e))?;
                }
            }
            if !c.state.is_empty() {
                let dir = tmp.join("training_state");
                std::fs::create_dir_all(&dir).map_err(|e| io(&dir, e))?;
                write_safetensors(&dir.join("optimizer.safetensors"), &c.state)?;
            }
            if let Some((tensors, config)) = &c.adapters {
                let dir = tmp.join("adapter");
                std::fs::create_dir_all(&dir).map_err(|e| io(&dir, e))?;
                write_safetensors(&dir.join("adapter_model.safetensors"), tensors)?;
                let path = dir.join("adapter_config.json");
                std::fs::write(
                    &path,
                    serde_json::to_string_pretty(config).expect("json") + "\n",
                )
                .map_err(|e| io(&path, e))?;
            }
            for (name, text) in &c.files {
                let path = tmp.join(name);
                std::fs::write(&path, text).map_err(|e| io(&path, e))?;
            }
            Ok(())
        },
        io,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_keep_the_order_and_the_limit() {
        let t = |n: usize| {
            Tensor::zeros(n, candle_core::DType::F32, &candle_core::Device::Cpu).unwrap()
        };
        let tensors: Vec<(String, Tensor)> = [10, 10, 30, 5, 5]
            .iter()
            .enumerate()
            .map(|(i, &n)| (format!("t{i}"), t(n)))
            .collect();
        let parts = shards(&tensors, 80);
        let names: Vec<Vec<&str>> = parts
            .iter()
            .map(|p| p.iter().map(|(n, _)| n.as_str()).collect())
            .collect();
        // t2 (120 bytes) is over the limit: a shard of its own.
        assert_eq!(names, [vec!["t0", "t1"], vec!["t2"], vec!["t3", "t4"]]);
        assert_eq!(shards(&tensors, 1).len(), 5);
    }
}

//! A new checkpoint with random weights: a Qwen3-VL `config.json`, weights drawn as Hugging
//! Face initialises them, and a tokenizer taken from another checkpoint or trained on a corpus
//! (a byte-level BPE with Qwen2's pre-tokenizer, then Qwen's special tokens). The folder has the
//! Hub's layout, so vti, transformers and the authors' scripts load it.

use std::path::Path;

use candle_core::{DType, Device};
use tokenizers::models::TrainerWrapper;
use tokenizers::models::bpe::{BPE, BpeTrainerBuilder};
use tokenizers::pre_tokenizers::byte_level::ByteLevel;
use tokenizers::pre_tokenizers::sequence::Sequence;
use tokenizers::pre_tokenizers::split::{Split, SplitPattern};
use tokenizers::{AddedToken, SplitDelimiterBehavior, Tokenizer};

use super::TrainError;
use super::weights::{Source, builder, qwen_draw};
use crate::vlm::Config;
use crate::vlm::model::Qwen3Vl;
use crate::workdir::write_folder;

/// Qwen's special tokens, in the order their ids follow the learned vocabulary.
pub const SPECIAL_TOKENS: [&str; 7] = [
    "<|endoftext|>",
    "<|im_start|>",
    "<|im_end|>",
    "<|vision_start|>",
    "<|vision_end|>",
    "<|image_pad|>",
    "<|video_pad|>",
];

/// Qwen2's pre-tokenizer pattern.
const SPLIT: &str = r"(?i:'s|'t|'re|'ve|'m|'ll|'d)|[^\r\n\p{L}\p{N}]?\p{L}+|\p{N}| ?[^\s\p{L}\p{N}]+[\r\n]*|\s*[\r\n]+|\s+(?!\S)|\s+";

/// The chat template written with a trained tokenizer: Qwen3-VL's layout for text and images.
pub const CHAT_TEMPLATE: &str = "{% for m in messages %}<|im_start|>{{ m['role'] }}\n\
{% if m['content'] is string %}{{ m['content'] }}{% else %}{% for c in m['content'] %}\
{% if c['type'] == 'image' %}<|vision_start|><|image_pad|><|vision_end|>\
{% elif c['type'] == 'text' %}{{ c['text'] }}{% endif %}{% endfor %}{% endif %}<|im_end|>\n\
{% endfor %}{% if add_generation_prompt %}<|im_start|>assistant\n{% endif %}";

/// Where the tokenizer comes from.
pub enum TokenizerFrom<'a> {
    /// Another checkpoint's files (`tokenizer.json`, its config, the chat template).
    Checkpoint(&'a Path),
    /// Trained on these texts, to this many learned tokens.
    Corpus {
        /// The texts.
        texts: &'a [String],
        /// Learned tokens (before the special ones).
        vocab: usize,
    },
}

fn io(path: &Path, e: impl std::fmt::Display) -> TrainError {
    TrainError::Io {
        path: path.into(),
        message: e.to_string(),
    }
}

/// A byte-level BPE trained on `texts`, with [`SPECIAL_TOKENS`] after its `vocab` tokens.
pub fn train_tokenizer(texts: &[String], vocab: usize) -> Result<Tokenizer, TrainError> {
    let tk = |e: Box<dyn std::error::Error + Send + Sync>| {
        TrainError::Data(format!("cannot train the tokenizer: {e}"))
    };
    let mut tokenizer = Tokenizer::new(BPE::default());
    let split = Split::new(
        SplitPattern::Regex(SPLIT.into()),
        SplitDelimiterBehavior::Isolated,
        false,
    )
    .map_err(tk)?;
    tokenizer.with_pre_tokenizer(Some(Sequence::new(vec![
        split.into(),
        ByteLevel::new(false, true, false).into(),
    ])));
    tokenizer.with_decoder(Some(ByteLevel::default()));
    let mut trainer: TrainerWrapper = BpeTrainerBuilder::new()
        .vocab_size(vocab)
        .initial_alphabet(ByteLevel::alphabet().into_iter().collect())
        .show_progress(false)
        .build()
        .into();
    tokenizer.train(&mut trainer, texts.iter()).map_err(tk)?;
    let specials: Vec<AddedToken> = SPECIAL_TOKENS
        .iter()
        .map(|t| AddedToken::from(*t, true))
        .collect();
    tokenizer.add_special_tokens(&specials);
    Ok(tokenizer)
}

/// Pixel limits of the image processor written with a new checkpoint: Qwen3-VL's, 256² to
/// 4096², unless a small experiment wants small frames.
pub const PIXELS: (usize, usize) = (65_536, 16_777_216);

/// Writes a checkpoint with random weights to `dest`: the model of `config` (its token ids and
/// vocabulary fitted to a trained tokenizer), its weights drawn with `seed`, frames resized to
/// `pixels` (fewest, most) unless the tokenizer's checkpoint has its own processor.
pub fn init(
    dest: &Path,
    config: &serde_json::Value,
    tokenizer: TokenizerFrom,
    seed: u64,
    pixels: (usize, usize),
) -> Result<(), TrainError> {
    if pixels.0 > pixels.1 || pixels.0 == 0 {
        return Err(TrainError::Options(format!(
            "the pixel limits {} to {} are inconsistent",
            pixels.0, pixels.1
        )));
    }
    // Parsed before anything is written into it: indexing a JSON value that is not an object
    // would panic.
    serde_json::from_value::<Config>(config.clone())
        .map_err(|e| TrainError::Options(format!("config.json: {e}")))?;
    let mut config = config.clone();
    let trained = match &tokenizer {
        TokenizerFrom::Corpus { texts, vocab } => Some(train_tokenizer(texts, *vocab)?),
        TokenizerFrom::Checkpoint(_) => None,
    };
    if let Some(t) = &trained {
        let id = |name: &str| t.token_to_id(name).expect("special tokens were added");
        config["image_token_id"] = id("<|image_pad|>").into();
        config["video_token_id"] = id("<|video_pad|>").into();
        config["vision_start_token_id"] = id("<|vision_start|>").into();
        config["vision_end_token_id"] = id("<|vision_end|>").into();
        let text = &mut config["text_config"];
        // Padded to a multiple of 64, as Qwen's vocabularies are.
        text["vocab_size"] = t
            .get_vocab_size(true)
            .div_ceil(64)
            .saturating_mul(64)
            .into();
        text["eos_token_id"] = id("<|im_end|>").into();
        text["bos_token_id"] = id("<|endoftext|>").into();
    }
    let parsed: Config = serde_json::from_value(config.clone())
        .map_err(|e| TrainError::Options(format!("config.json: {e}")))?;
    parsed
        .validate()
        .map_err(|e| TrainError::Options(format!("config.json: {e}")))?;
    let std = config["text_config"]["initializer_range"]
        .as_f64()
        .unwrap_or(0.02) as f32;
    let (vb, registry) = builder(
        Source::Random {
            draw: qwen_draw(std),
            seed,
        },
        |_| false,
        DType::F32,
        &Device::Cpu,
    );
    Qwen3Vl::from_var_builder(vb, parsed.clone())?;
    let tensors = registry.tensors();
    write_folder(
        dest,
        |tmp| {
            let path = tmp.join("model.safetensors");
            let metadata =
                std::collections::HashMap::from([("format".to_string(), "pt".to_string())]);
            safetensors::serialize_to_file(
                tensors.iter().map(|(n, t)| (n.as_str(), t)),
                Some(metadata),
                &path,
            )
            .map_err(|e| io(&path, e))?;
            let write = |name: &str, text: String| -> Result<(), TrainError> {
                std::fs::write(tmp.join(name), text).map_err(|e| io(&tmp.join(name), e))
            };
            write(
                "config.json",
                serde_json::to_string_pretty(&config).expect("json") + "\n",
            )?;
            let v = &parsed.vision_config;
            let processor = serde_json::json!({
                "image_processor_type": "Qwen2VLImageProcessor",
                "processor_class": "Qwen3VLProcessor",
                "patch_size": v.patch_size, "temporal_patch_size": v.temporal_patch_size,
                "merge_size": v.spatial_merge_size,
                "image_mean": [0.5, 0.5, 0.5], "image_std": [0.5, 0.5, 0.5],
                "size": {"shortest_edge": pixels.0, "longest_edge": pixels.1},
            });
            match &tokenizer {
                TokenizerFrom::Checkpoint(dir) => {
                    for name in super::save::COMPANION_FILES
                        .iter()
                        .filter(|n| **n != "config.json")
                    {
                        let from = dir.join(name);
                        if from.is_file() {
                            std::fs::copy(&from, tmp.join(name)).map_err(|e| io(&from, e))?;
                        }
                    }
                    if !dir.join("tokenizer.json").is_file() {
                        return Err(io(&dir.join("tokenizer.json"), "no tokenizer to take"));
                    }
                }
                TokenizerFrom::Corpus { .. } => {
                    let t = trained.as_ref().expect("trained above");
                    let path = tmp.join("tokenizer.json");
                    t.save(&path, false).map_err(|e| io(&path, e))?;
                    write("chat_template.jinja", CHAT_TEMPLATE.to_string())?;
                    let tc = serde_json::json!({
                        "tokenizer_class": "Qwen2TokenizerFast", "eos_token": "<|im_end|>",
                        "pad_token": "<|endoftext|>", "model_max_length": 262144,
                    });
                    write(
                        "tokenizer_config.json",
                        serde_json::to_string_pretty(&tc).expect("json") + "\n",
                    )?;
                }
            }
            if !tmp.join("preprocessor_config.json").is_file()
                && !tmp.join("processor_config.json").is_file()
            {
                write(
                    "preprocessor_config.json",
                    serde_json::to_string_pretty(&processor).expect("json") + "\n",
                )?;
            }
            Ok(())
        },
        io,
    )
}

//! `config.json` of a Qwen3-VL checkpoint, as the Hugging Face Hub lays it out.
//!
//! Two spellings of the rotary settings are read: the released checkpoints' `rope_scaling` with
//! `rope_theta` beside it, and the `rope_parameters` that newer `transformers` versions write.

use std::path::Path;

use serde::Deserialize;

use super::VlmError;

/// The whole model's configuration.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Config {
    /// The text decoder.
    pub text_config: TextConfig,
    /// The vision tower.
    pub vision_config: VisionConfig,
    /// `<|image_pad|>`.
    #[serde(default = "image_token")]
    pub image_token_id: u32,
    /// `<|video_pad|>`.
    #[serde(default = "video_token")]
    pub video_token_id: u32,
    /// `<|vision_start|>`.
    #[serde(default = "vision_start_token")]
    pub vision_start_token_id: u32,
    /// `<|vision_end|>`.
    #[serde(default = "vision_end_token")]
    pub vision_end_token_id: u32,
    /// Whether `lm_head` shares the token embedding (the 2B and 4B models); also read from
    /// `text_config`.
    #[serde(default)]
    pub tie_word_embeddings: Option<bool>,
}

fn image_token() -> u32 {
    151655
}
fn video_token() -> u32 {
    151656
}
fn vision_start_token() -> u32 {
    151652
}
fn vision_end_token() -> u32 {
    151653
}

/// Rotary settings, in either spelling.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct RopeSettings {
    /// Only `default` is known for the text decoder.
    #[serde(default)]
    pub rope_type: Option<String>,
    /// Frequencies given to the T, H and W position ids.
    #[serde(default)]
    pub mrope_section: Option<Vec<usize>>,
    /// Whether H and W frequencies are interleaved with T (Qwen3-VL) rather than in blocks.
    #[serde(default)]
    pub mrope_interleaved: Option<bool>,
    /// The base, when `rope_parameters` carries it.
    #[serde(default)]
    pub rope_theta: Option<f64>,
}

/// The Qwen3 text decoder.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct TextConfig {
    /// Tokens in the vocabulary.
    pub vocab_size: usize,
    /// Width of the residual stream.
    pub hidden_size: usize,
    /// Width of the SwiGLU MLP.
    pub intermediate_size: usize,
    /// Decoder layers.
    pub num_hidden_layers: usize,
    /// Query heads.
    pub num_attention_heads: usize,
    /// Key/value heads (grouped-query attention).
    #[serde(default)]
    pub num_key_value_heads: Option<usize>,
    /// Width of a head.
    #[serde(default)]
    pub head_dim: Option<usize>,
    /// RMSNorm epsilon.
    #[serde(default = "rms_eps")]
    pub rms_norm_eps: f64,
    /// Whether the attention projections have biases.
    #[serde(default)]
    pub attention_bias: bool,
    /// The MLP's activation (`silu`).
    #[serde(default = "silu")]
    pub hidden_act: String,
    /// The rotary base, in the released checkpoints' spelling.
    #[serde(default)]
    pub rope_theta: Option<f64>,
    /// Multimodal rotary settings, in the released checkpoints' spelling.
    #[serde(default)]
    pub rope_scaling: Option<RopeSettings>,
    /// Multimodal rotary settings, in newer `transformers`' spelling.
    #[serde(default)]
    pub rope_parameters: Option<RopeSettings>,
    /// See [`Config::tie_word_embeddings`].
    #[serde(default)]
    pub tie_word_embeddings: Option<bool>,
    /// The longest sequence of positions the model was made for.
    #[serde(default)]
    pub max_position_embeddings: Option<usize>,
}

fn rms_eps() -> f64 {
    1e-6
}
fn silu() -> String {
    "silu".into()
}

/// The vision tower.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct VisionConfig {
    /// Transformer blocks.
    pub depth: usize,
    /// Width of the residual stream.
    pub hidden_size: usize,
    /// The blocks' MLP activation (`gelu_pytorch_tanh`).
    #[serde(default = "gelu_tanh")]
    pub hidden_act: String,
    /// Width of the blocks' MLP.
    pub intermediate_size: usize,
    /// Attention heads.
    pub num_heads: usize,
    /// Image channels.
    #[serde(default = "three")]
    pub in_channels: usize,
    /// Patch side in pixels.
    pub patch_size: usize,
    /// Side of the window of patches merged into one LLM token.
    pub spatial_merge_size: usize,
    /// Frames per temporal patch (a still image is repeated to fill it).
    pub temporal_patch_size: usize,
    /// Width of the merged tokens (the text decoder's hidden size).
    pub out_hidden_size: usize,
    /// Rows of the learned position table (a square grid).
    pub num_position_embeddings: usize,
    /// Blocks (0-based) after which DeepStack features are taken.
    #[serde(default)]
    pub deepstack_visual_indexes: Vec<usize>,
    /// Rotary settings (base 10,000 when absent).
    #[serde(default)]
    pub rope_parameters: Option<RopeSettings>,
}

fn gelu_tanh() -> String {
    "gelu_pytorch_tanh".into()
}
fn three() -> usize {
    3
}

impl Config {
    /// Reads and checks `config.json`.
    pub fn from_file(path: &Path) -> Result<Config, VlmError> {
        let text = std::fs::read_to_string(path).map_err(|e| VlmError::Config {
            path: path.into(),
            message: e.to_string(),
        })?;
        let config: Config = serde_json::from_str(&text).map_err(|e| VlmError::Config {
            path: path.into(),
            message: e.to_string(),
        })?;
        config.validate().map_err(|message| VlmError::Config {
            path: path.into(),
            message,
        })?;
        Ok(config)
    }

    /// Image tokens one image of patch grid `grid` (frames, rows, columns) gives the text
    /// decoder.
    pub fn tokens_of(&self, grid: [usize; 3]) -> usize {
        let m = self.vision_config.spatial_merge_size;
        grid[0] * grid[1] * grid[2] / (m * m)
    }

    /// Whether `lm_head` is the token embedding.
    pub fn tied(&self) -> bool {
        self.tie_word_embeddings
            .or(self.text_config.tie_word_embeddings)
            .unwrap_or(false)
    }

    /// Checks the values the model relies on.
    pub fn validate(&self) -> Result<(), String> {
        let t = &self.text_config;
        let v = &self.vision_config;
        let positive = [
            ("text_config.vocab_size", t.vocab_size),
            ("text_config.hidden_size", t.hidden_size),
            ("text_config.num_attention_heads", t.num_attention_heads),
            ("text_config.num_hidden_layers", t.num_hidden_layers),
            ("vision_config.depth", v.depth),
            ("vision_config.num_heads", v.num_heads),
            ("vision_config.patch_size", v.patch_size),
            ("vision_config.spatial_merge_size", v.spatial_merge_size),
            ("vision_config.temporal_patch_size", v.temporal_patch_size),
        ];
        if let Some((name, _)) = positive.iter().find(|(_, n)| *n == 0) {
            return Err(format!("{name} must be positive"));
        }
        if t.num_attention_heads % t.num_kv_heads() != 0 {
            return Err(format!(
                "text_config.num_attention_heads ({}) is not a multiple of num_key_value_heads ({})",
                t.num_attention_heads,
                t.num_kv_heads()
            ));
        }
        if t.head_dim() % 2 != 0 {
            return Err(format!("text_config.head_dim {} is odd", t.head_dim()));
        }
        let section = t.mrope_section();
        if section.len() != 3 || section.iter().sum::<usize>() != t.head_dim() / 2 {
            return Err(format!(
                "text_config mrope_section {section:?} must have three parts adding up to head_dim / 2 = {}",
                t.head_dim() / 2
            ));
        }
        if t.hidden_act != "silu" {
            return Err(format!(
                "text_config.hidden_act {:?} is not supported (silu)",
                t.hidden_act
            ));
        }
        if v.hidden_size % v.num_heads != 0 || (v.hidden_size / v.num_heads) % 4 != 0 {
            return Err(format!(
                "vision_config.hidden_size {} must split into num_heads {} heads of a multiple of 4",
                v.hidden_size, v.num_heads
            ));
        }
        let side = (v.num_position_embeddings as f64).sqrt().round() as usize;
        if side * side != v.num_position_embeddings || side == 0 {
            return Err(format!(
                "vision_config.num_position_embeddings {} is not a square",
                v.num_position_embeddings
            ));
        }
        if let Some(&i) = v.deepstack_visual_indexes.iter().find(|&&i| i >= v.depth) {
            return Err(format!(
                "vision_config.deepstack_visual_indexes has block {i}, but depth is {}",
                v.depth
            ));
        }
        if !["gelu_pytorch_tanh", "gelu"].contains(&v.hidden_act.as_str()) {
            return Err(format!(
                "vision_config.hidden_act {:?} is not supported (gelu_pytorch_tanh, gelu)",
                v.hidden_act
            ));
        }
        if v.out_hidden_size != t.hidden_size {
            return Err(format!(
                "vision_config.out_hidden_size {} differs from text_config.hidden_size {}",
                v.out_hidden_size, t.hidden_size
            ));
        }
        Ok(())
    }
}

impl TextConfig {
    /// Key/value heads.
    pub fn num_kv_heads(&self) -> usize {
        self.num_key_value_heads
            .unwrap_or(self.num_attention_heads)
            .max(1)
    }

    /// Width of a head.
    pub fn head_dim(&self) -> usize {
        self.head_dim
            .unwrap_or(self.hidden_size / self.num_attention_heads.max(1))
    }

    fn rope(&self) -> Option<&RopeSettings> {
        self.rope_parameters.as_ref().or(self.rope_scaling.as_ref())
    }

    /// The rotary base.
    pub fn rope_theta(&self) -> f64 {
        self.rope()
            .and_then(|r| r.rope_theta)
            .or(self.rope_theta)
            .unwrap_or(5_000_000.0)
    }

    /// Frequencies for T, H and W.
    pub fn mrope_section(&self) -> Vec<usize> {
        self.rope()
            .and_then(|r| r.mrope_section.clone())
            .unwrap_or_else(|| vec![24, 20, 20])
    }
}

impl VisionConfig {
    /// Width of a head.
    pub fn head_dim(&self) -> usize {
        self.hidden_size / self.num_heads
    }

    /// The rotary base.
    pub fn rope_theta(&self) -> f64 {
        self.rope_parameters
            .as_ref()
            .and_then(|r| r.rope_theta)
            .unwrap_or(10_000.0)
    }

    /// Side of the learned position grid.
    pub fn position_grid_side(&self) -> usize {
        (self.num_position_embeddings as f64).sqrt().round() as usize
    }

    /// Values in one patch row of `pixel_values`.
    pub fn patch_values(&self) -> usize {
        self.in_channels * self.temporal_patch_size * self.patch_size * self.patch_size
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HUB_8B: &str = r#"{
      "architectures": ["Qwen3VLForConditionalGeneration"], "image_token_id": 151655,
      "model_type": "qwen3_vl",
      "text_config": {"attention_bias": false, "head_dim": 128, "hidden_act": "silu",
        "hidden_size": 4096, "intermediate_size": 12288, "num_attention_heads": 32,
        "num_hidden_layers": 36, "num_key_value_heads": 8, "rms_norm_eps": 1e-06,
        "rope_scaling": {"mrope_interleaved": true, "mrope_section": [24, 20, 20],
          "rope_type": "default"}, "rope_theta": 5000000, "vocab_size": 151936},
      "tie_word_embeddings": false, "video_token_id": 151656,
      "vision_config": {"deepstack_visual_indexes": [8, 16, 24], "depth": 27,
        "hidden_act": "gelu_pytorch_tanh", "hidden_size": 1152, "in_channels": 3,
        "intermediate_size": 4304, "model_type": "qwen3_vl", "num_heads": 16,
        "num_position_embeddings": 2304, "out_hidden_size": 4096, "patch_size": 16,
        "spatial_merge_size": 2, "temporal_patch_size": 2},
      "vision_end_token_id": 151653, "vision_start_token_id": 151652}"#;

    #[test]
    fn the_released_layout_and_the_newer_one_read_the_same() {
        let c: Config = serde_json::from_str(HUB_8B).unwrap();
        c.validate().unwrap();
        assert_eq!(c.text_config.rope_theta(), 5e6);
        assert_eq!(c.text_config.mrope_section(), [24, 20, 20]);
        assert_eq!(c.text_config.num_kv_heads(), 8);
        assert_eq!(c.vision_config.head_dim(), 72);
        assert_eq!(c.vision_config.position_grid_side(), 48);
        assert_eq!(c.vision_config.patch_values(), 1536);
        assert!(!c.tied());
        let newer = HUB_8B.replace(
            r#""rope_scaling": {"mrope_interleaved": true, "mrope_section": [24, 20, 20],
          "rope_type": "default"}, "rope_theta": 5000000,"#,
            r#""rope_parameters": {"mrope_interleaved": true, "mrope_section": [24, 20, 20],
          "rope_type": "default", "rope_theta": 5000000}, "tie_word_embeddings": true,"#,
        );
        assert_ne!(newer, HUB_8B);
        let n: Config = serde_json::from_str(&newer).unwrap();
        assert_eq!(n.text_config.rope_theta(), 5e6);
        assert_eq!(n.text_config.mrope_section(), [24, 20, 20]);
        assert!(!n.tied(), "the top level decides");
    }

    #[test]
    fn inconsistent_configs_name_the_field() {
        for (from, to, field) in [
            ("[24, 20, 20]", "[24, 20, 10]", "mrope_section"),
            (
                r#""num_key_value_heads": 8"#,
                r#""num_key_value_heads": 5"#,
                "num_key_value_heads",
            ),
            (
                r#""num_position_embeddings": 2304"#,
                r#""num_position_embeddings": 2300"#,
                "num_position_embeddings",
            ),
            ("[8, 16, 24]", "[8, 16, 27]", "deepstack_visual_indexes"),
            (
                r#""out_hidden_size": 4096"#,
                r#""out_hidden_size": 2048"#,
                "out_hidden_size",
            ),
            (
                r#""hidden_act": "silu""#,
                r#""hidden_act": "relu""#,
                "hidden_act",
            ),
        ] {
            let c: Config = serde_json::from_str(&HUB_8B.replace(from, to)).unwrap();
            let err = c.validate().unwrap_err();
            assert!(err.contains(field), "{field}: {err}");
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("config.json");
        std::fs::write(&path, HUB_8B.replace(r#""depth": 27,"#, "")).unwrap();
        let err = Config::from_file(&path).unwrap_err().to_string();
        assert!(
            err.contains("config.json") && err.contains("depth"),
            "{err}"
        );
    }
}

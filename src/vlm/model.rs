//! Qwen3-VL whole: the vision tower's tokens put in place of the image placeholders, the
//! multimodal position ids (`get_rope_index`), and the text decoder's logits.

use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Result as CResult, Tensor};
use candle_nn::VarBuilder;

use super::VlmError;
use super::chunked::Mode;
use super::config::Config;
use super::tensor_files::TensorFiles;
use super::text::{DeepStack, Position, TextModel};
use super::vision::{Grid, VisionModel, VisionOutput};

/// One image as the vision tower takes it.
#[derive(Debug, Clone)]
pub struct Image {
    /// (patches, channels·frames·patch²), in merge-window order.
    pub pixel_values: Tensor,
    /// Frames, rows and columns of patches.
    pub grid: Grid,
}

/// The tensors a checkpoint folder holds: every `*.safetensors` file in it.
pub fn safetensors_files(dir: &Path) -> Result<Vec<PathBuf>, VlmError> {
    let weights = |message: String| VlmError::Weights {
        dir: dir.into(),
        message,
    };
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| weights(e.to_string()))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "safetensors"))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(weights("no *.safetensors files".into()));
    }
    Ok(files)
}

/// One prompt being answered: its KV cache and where its positions go on.
#[derive(Debug, Default)]
pub struct Sequence {
    /// Its keys and values.
    pub cache: super::text::Cache,
    rope_delta: i64,
}

impl Sequence {
    /// A copy that goes on on its own (its KV cache copied).
    pub fn fork(&self) -> Result<Sequence, VlmError> {
        Ok(Sequence {
            cache: self.cache.fork()?,
            rope_delta: self.rope_delta,
        })
    }
}

/// Qwen3-VL for conditional generation.
pub struct Qwen3Vl {
    /// The vision tower.
    pub vision: VisionModel,
    /// The text decoder.
    pub text: TextModel,
    config: Config,
    /// How far the multimodal position ids run ahead of (or behind) the token count; decoding
    /// continues from there.
    rope_delta: i64,
    device: Device,
}

impl Qwen3Vl {
    /// Loads the checkpoint in `dir` (`config.json` and safetensors) in `dtype` on `device`.
    pub fn load(dir: &Path, dtype: DType, device: &Device) -> Result<Qwen3Vl, VlmError> {
        let config = Config::from_file(&dir.join("config.json"))?;
        let files = safetensors_files(dir)?;
        let tensors = TensorFiles::open(&files).map_err(|e| VlmError::Weights {
            dir: dir.into(),
            message: super::plain(&e),
        })?;
        let vb = VarBuilder::from_backend(Box::new(tensors), dtype, device.clone());
        Self::from_var_builder(vb, config).map_err(|e| VlmError::Weights {
            dir: dir.into(),
            message: super::plain(&e),
        })
    }

    /// Builds the model from tensors named as in the Hugging Face checkpoint.
    pub fn from_var_builder(vb: VarBuilder, config: Config) -> CResult<Qwen3Vl> {
        let vision = VisionModel::load(vb.pp("model.visual"), &config.vision_config)?;
        let head = (!config.tied()).then(|| vb.pp("lm_head"));
        let text = TextModel::load(vb.pp("model.language_model"), head, &config.text_config)?;
        Ok(Qwen3Vl {
            vision,
            text,
            config,
            rope_delta: 0,
            device: vb.device().clone(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The three position ids of every token of `ids`, and the delta at which decoding goes on:
    /// text advances all three axes together; each image's tokens take (t, row, column) of its
    /// merged grid offset by the running position, after which text resumes past the largest.
    pub fn positions(&self, ids: &[u32], grids: &[Grid]) -> Result<(Vec<Position>, i64), VlmError> {
        let m = self.config.vision_config.spatial_merge_size;
        let mut out = Vec::with_capacity(ids.len());
        let mut next: i64 = 0;
        let mut images = grids.iter();
        let mut i = 0;
        while i < ids.len() {
            if ids[i] != self.config.image_token_id {
                out.push([next; 3]);
                next += 1;
                i += 1;
                continue;
            }
            let &[t, h, w] = images.next().ok_or_else(|| {
                VlmError::Input("the prompt has more image placeholders than images".into())
            })?;
            let (h, w) = (h / m, w / m);
            let n = t * h * w;
            if ids[i..].len() < n
                || ids[i..i + n]
                    .iter()
                    .any(|&x| x != self.config.image_token_id)
            {
                return Err(VlmError::Input(format!(
                    "an image of {h}x{w} tokens needs {n} placeholders in a row at token {i}"
                )));
            }
            for ti in 0..t {
                for r in 0..h {
                    for c in 0..w {
                        out.push([next + ti as i64, next + r as i64, next + c as i64]);
                    }
                }
            }
            next += (t.max(h).max(w)) as i64;
            i += n;
        }
        if images.next().is_some() {
            return Err(VlmError::Input(
                "there are more images than image placeholders in the prompt".into(),
            ));
        }
        Ok((out, next - ids.len() as i64))
    }

    /// Runs the vision tower on `images`; `after_block` as in [`VisionModel::forward`].
    pub fn encode_images(
        &self,
        images: &[Image],
        after_block: &mut dyn FnMut(usize, Tensor) -> CResult<Tensor>,
    ) -> Result<Option<VisionOutput>, VlmError> {
        if images.is_empty() {
            return Ok(None);
        }
        let pixels: Vec<&Tensor> = images.iter().map(|i| &i.pixel_values).collect();
        let grids: Vec<Grid> = images.iter().map(|i| i.grid).collect();
        let expect = super::vision::patch_count(&grids);
        let pixels = Tensor::cat(&pixels, 0)?;
        let values = self.config.vision_config.patch_values();
        if pixels.dims2()? != (expect, values) {
            return Err(VlmError::Input(format!(
                "pixel values of shape {:?} do not fit the grids ({expect} patches of {values} values)",
                pixels.dims()
            )));
        }
        Ok(Some(self.vision.forward(&pixels, &grids, after_block)?))
    }

    /// Reads the prompt `ids` with its `images` from an empty cache and returns the logits of
    /// every token (tokens, vocab) when `all`, else of the last one (1, vocab).
    pub fn prefill(
        &mut self,
        ids: &[u32],
        images: &[Image],
        after_block: &mut dyn FnMut(usize, Tensor) -> CResult<Tensor>,
        all: bool,
    ) -> Result<Tensor, VlmError> {
        let hidden = self.hidden_states(ids, images, after_block)?;
        let hidden = if all {
            hidden
        } else {
            hidden.narrow(0, ids.len() - 1, 1)?
        };
        Ok(self.text.logits(&hidden)?)
    }

    /// The decoder's final hidden states (tokens, hidden) of `ids` with `images`, read from an
    /// empty cache (training takes the logits of the rows it needs from these).
    pub fn hidden_states(
        &mut self,
        ids: &[u32],
        images: &[Image],
        after_block: &mut dyn FnMut(usize, Tensor) -> CResult<Tensor>,
    ) -> Result<Tensor, VlmError> {
        self.check_ids(ids)?;
        let grids: Vec<Grid> = images.iter().map(|i| i.grid).collect();
        let vision = self.encode_images(images, after_block)?;
        let taps = vision.as_ref().map(|v| (&v.merged, v.deepstack.as_slice()));
        self.hidden_states_with(ids, &grids, taps)
    }

    /// [`Qwen3Vl::hidden_states`] with the vision tower's output for the images of `grids`
    /// given: the image tokens and the DeepStack taps. Sequences that show the same images (a
    /// group of completions of one prompt) share one pass of the tower.
    pub fn hidden_states_with(
        &mut self,
        ids: &[u32],
        grids: &[Grid],
        vision: Option<(&Tensor, &[Tensor])>,
    ) -> Result<Tensor, VlmError> {
        self.check_ids(ids)?;
        self.text.clear_cache();
        let (positions, delta) = self.positions(ids, grids)?;
        let (embeds, image_at) = self.embed(ids, vision.map(|v| v.0))?;
        let ds = vision.map(|v| DeepStack {
            positions: &image_at,
            features: v.1,
        });
        let hidden = self.text.forward(&embeds, &positions, ds.as_ref())?;
        self.rope_delta = delta;
        Ok(hidden)
    }

    /// Refuses an empty prompt or a token outside the vocabulary.
    fn check_ids(&self, ids: &[u32]) -> Result<(), VlmError> {
        if ids.is_empty() {
            return Err(VlmError::Input("the prompt is empty".into()));
        }
        let vocab = self.config.text_config.vocab_size;
        if let Some(bad) = ids.iter().find(|&&t| t as usize >= vocab) {
            return Err(VlmError::Input(format!(
                "token {bad} is outside the vocabulary of {vocab}"
            )));
        }
        Ok(())
    }

    /// The decoder's input for `ids`: their embeddings with the image tokens `merged` in place
    /// of the placeholders, and the placeholders' indexes (where DeepStack adds too).
    pub fn embed(
        &self,
        ids: &[u32],
        merged: Option<&Tensor>,
    ) -> Result<(Tensor, Tensor), VlmError> {
        let device = self.device();
        let embeds = self.text.embed(&Tensor::new(ids, &device)?)?;
        let image_at: Vec<u32> = (0..ids.len() as u32)
            .filter(|&i| ids[i as usize] == self.config.image_token_id)
            .collect();
        let image_at = Tensor::new(image_at.as_slice(), &device)?;
        let embeds = match merged {
            Some(m) => {
                let old = embeds.index_select(&image_at, 0)?;
                let new = m.to_dtype(embeds.dtype())?;
                embeds.index_add(&image_at, &(new - old)?, 0)?
            }
            None => embeds,
        };
        Ok((embeds, image_at))
    }

    /// Sets how the model runs: generation, or training (no KV cache, attention whose backward
    /// recomputes its scores).
    pub fn set_mode(&mut self, mode: Mode) {
        self.vision.set_mode(mode);
        self.text.set_mode(mode);
    }

    /// Feeds one more token after a prefill and returns its logits (1, vocab).
    pub fn step(&mut self, token: u32) -> Result<Tensor, VlmError> {
        let mut seq = self.take_sequence();
        let logits = self.step_rows(&[token], &mut [&mut seq]);
        self.put_sequence(seq);
        logits
    }

    /// The sequence a prefill left in the model, moved out so that another prompt can be read
    /// and both decoded together with [`Qwen3Vl::step_rows`].
    pub fn take_sequence(&mut self) -> Sequence {
        Sequence {
            cache: self.text.take_cache(),
            rope_delta: self.rope_delta,
        }
    }

    /// Makes `seq` the model's own again (what [`Qwen3Vl::step`] goes on from).
    pub fn put_sequence(&mut self, seq: Sequence) {
        self.text.put_cache(seq.cache);
        self.rope_delta = seq.rope_delta;
    }

    /// Feeds token `tokens[b]` to sequence `seqs[b]` for every `b` in one pass and returns their
    /// logits (rows, vocab); each row equals what the sequence alone would give.
    pub fn step_rows(
        &mut self,
        tokens: &[u32],
        seqs: &mut [&mut Sequence],
    ) -> Result<Tensor, VlmError> {
        let positions: Vec<Position> = seqs
            .iter()
            .map(|s| [s.cache.len() as i64 + s.rope_delta; 3])
            .collect();
        let embeds = self.text.embed(&Tensor::new(tokens, &self.device())?)?;
        let mut caches: Vec<&mut super::text::Cache> =
            seqs.iter_mut().map(|s| &mut s.cache).collect();
        let hidden = self.text.step_rows(&embeds, &positions, &mut caches)?;
        Ok(self.text.logits(&hidden)?)
    }

    /// Where the model's tensors are.
    pub fn device(&self) -> Device {
        self.device.clone()
    }
}

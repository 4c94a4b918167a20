//! Speed and memory of the instruction model: prefill and decode tokens per second and peak
//! resident memory, for a checkpoint folder or for Qwen3-VL-8B's shapes with random weights.
//!
//! cargo run --release --example bench_vlm -- CHECKPOINT_DIR|8b [--text-layers N] [--images N]
//!     [--dtype f32|bf16] [--device cpu|cuda] [--decode N]
//!
//! With `8b`, `--text-layers` keeps only that many decoder layers (the rest scale linearly), so
//! that the vision tower and the embeddings run at full size on a small machine.

use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use vti::vlm::{Config, Image, Qwen3Vl};

const QWEN3_VL_8B: &str = r#"{
  "image_token_id": 151655, "video_token_id": 151656, "vision_start_token_id": 151652,
  "vision_end_token_id": 151653, "tie_word_embeddings": false,
  "text_config": {"head_dim": 128, "hidden_size": 4096, "intermediate_size": 12288,
    "num_attention_heads": 32, "num_hidden_layers": 36, "num_key_value_heads": 8,
    "rms_norm_eps": 1e-6, "rope_theta": 5000000, "vocab_size": 151936,
    "max_position_embeddings": 262144,
    "rope_scaling": {"mrope_interleaved": true, "mrope_section": [24, 20, 20], "rope_type": "default"}},
  "vision_config": {"deepstack_visual_indexes": [8, 16, 24], "depth": 27, "hidden_size": 1152,
    "intermediate_size": 4304, "num_heads": 16, "num_position_embeddings": 2304,
    "out_hidden_size": 4096, "patch_size": 16, "spatial_merge_size": 2, "temporal_patch_size": 2}
}"#;

/// Small uniform random weights of whatever shape the model asks for. (Zeros would not do: the
/// allocator's untouched zero pages would make memory use and decoding look better than they are.)
struct Random;

impl candle_nn::var_builder::SimpleBackend for Random {
    fn get(
        &self,
        s: candle_core::Shape,
        _name: &str,
        _h: candle_nn::Init,
        dtype: DType,
        dev: &Device,
    ) -> candle_core::Result<Tensor> {
        Tensor::rand(-0.02f32, 0.02, s, dev)?.to_dtype(dtype)
    }
    fn get_unchecked(&self, name: &str, _: DType, _: &Device) -> candle_core::Result<Tensor> {
        candle_core::bail!("{name}: no shape given")
    }
    fn contains_tensor(&self, _: &str) -> bool {
        true
    }
}

fn peak_rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

fn arg<T: std::str::FromStr>(args: &[String], name: &str, default: T) -> T {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1)?.parse().ok())
        .unwrap_or(default)
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let which = args.first().cloned().unwrap_or_else(|| "8b".into());
    let dtype = match arg(&args, "--dtype", "f32".to_string()).as_str() {
        "bf16" => DType::BF16,
        _ => DType::F32,
    };
    let device = match arg(&args, "--device", "cpu".to_string()).as_str() {
        "cuda" => Device::new_cuda(0)?,
        _ => Device::Cpu,
    };
    let n_images: usize = arg(&args, "--images", 2);
    let decode: usize = arg(&args, "--decode", 16);
    let start = Instant::now();
    let (mut model, full_layers) = if which == "8b" {
        let mut config: Config = serde_json::from_str(QWEN3_VL_8B)?;
        let full = config.text_config.num_hidden_layers;
        config.text_config.num_hidden_layers = arg(&args, "--text-layers", full);
        let vb = VarBuilder::from_backend(Box::new(Random), dtype, device.clone());
        (Qwen3Vl::from_var_builder(vb, config)?, full)
    } else {
        let m = Qwen3Vl::load(std::path::Path::new(&which), dtype, &device)?;
        let layers = m.config().text_config.num_hidden_layers;
        (m, layers)
    };
    let load_s = start.elapsed().as_secs_f64();
    let c = model.config().clone();
    let v = &c.vision_config;
    // The authors' 768×384 panoramas: a grid of 24×48 patches of 16 pixels, scaled to the
    // model's patch size.
    let grid = [1, 384 / v.patch_size, 768 / v.patch_size];
    let patches = grid[1] * grid[2];
    let images: Vec<Image> = (0..n_images)
        .map(|_| {
            Ok(Image {
                pixel_values: Tensor::randn(0f32, 1.0, (patches, v.patch_values()), &device)?,
                grid,
            })
        })
        .collect::<candle_core::Result<_>>()?;
    let mut ids: Vec<u32> = (0..120).map(|i| (i * 7 % 1000) as u32).collect();
    for _ in 0..n_images {
        ids.push(c.vision_start_token_id);
        ids.extend(std::iter::repeat_n(
            c.image_token_id,
            model.config().tokens_of(grid),
        ));
        ids.push(c.vision_end_token_id);
        ids.extend((0..12).map(|i| (i * 13 % 1000) as u32));
    }
    let t = Instant::now();
    let vision = model.encode_images(&images, &mut |_, x| Ok(x))?;
    drop(vision);
    device.synchronize()?;
    let vision_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let logits = model.prefill(&ids, &images, &mut |_, x| Ok(x), false)?;
    logits.to_vec2::<f32>()?;
    let prefill_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let mut token = 0u32;
    for _ in 0..decode {
        let l = model.step(token)?;
        token = l.flatten_all()?.argmax(0)?.to_scalar::<u32>()?;
    }
    let decode_s = t.elapsed().as_secs_f64();
    let layers = c.text_config.num_hidden_layers;
    println!(
        "model {which} ({layers} of {full_layers} text layers, {:?}, {:?}): load {load_s:.1} s",
        dtype, device
    );
    println!(
        "vision: {n_images} images of {patches} patches in {vision_s:.2} s ({:.0} patches/s)",
        (n_images * patches) as f64 / vision_s
    );
    println!(
        "prefill: {} tokens in {prefill_s:.2} s ({:.1} tokens/s, vision included)",
        ids.len(),
        ids.len() as f64 / prefill_s
    );
    println!(
        "decode: {decode} tokens in {decode_s:.2} s ({:.2} tokens/s)",
        decode as f64 / decode_s
    );
    println!("peak resident memory: {:.0} MiB", peak_rss_mib());
    Ok(())
}

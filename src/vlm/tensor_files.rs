//! A checkpoint's safetensors files, read one tensor at a time.
//!
//! candle keeps its CPU tensors in buffers of its own, so a memory-mapped file is copied anyway;
//! and every page of the map that the copy touched counts as resident until the map goes, which
//! doubles the peak memory of loading. Reading each tensor with `pread` into its buffer keeps the
//! peak at the weights plus one tensor (the page cache is the kernel's, not the process's).

use std::collections::HashMap;
use std::fs::File;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Result, Shape, Tensor};
use candle_nn::Init;
use candle_nn::var_builder::SimpleBackend;

/// Where one tensor lies.
#[derive(Debug, Clone)]
struct Slot {
    file: usize,
    dtype: DType,
    shape: Vec<usize>,
    /// Byte range in its file.
    start: u64,
    end: u64,
}

/// The tensors of a set of safetensors files, by name.
#[derive(Debug)]
pub struct TensorFiles {
    files: Vec<(PathBuf, File)>,
    slots: HashMap<String, Slot>,
}

fn bad(path: &Path, message: impl std::fmt::Display) -> candle_core::Error {
    candle_core::Error::Msg(format!("{}: {message}", path.display()))
}

fn dtype_of(name: &str) -> Option<DType> {
    Some(match name {
        "F32" => DType::F32,
        "F16" => DType::F16,
        "BF16" => DType::BF16,
        "F64" => DType::F64,
        "U8" => DType::U8,
        "U32" => DType::U32,
        "I64" => DType::I64,
        _ => return None,
    })
}

impl TensorFiles {
    /// Reads the headers of `paths`; a tensor named in two files is an error.
    pub fn open(paths: &[PathBuf]) -> Result<TensorFiles> {
        let mut files = Vec::with_capacity(paths.len());
        let mut slots = HashMap::new();
        for (i, path) in paths.iter().enumerate() {
            let file = File::open(path).map_err(|e| bad(path, e))?;
            let size = file.metadata().map_err(|e| bad(path, e))?.len();
            let mut n = [0u8; 8];
            file.read_exact_at(&mut n, 0)
                .map_err(|_| bad(path, "too short for a safetensors header"))?;
            let n = u64::from_le_bytes(n);
            if n > size.saturating_sub(8) || n > 100 << 20 {
                return Err(bad(path, "not a safetensors file (bad header length)"));
            }
            let mut header = vec![0u8; n as usize];
            file.read_exact_at(&mut header, 8)
                .map_err(|e| bad(path, e))?;
            let header: serde_json::Map<String, serde_json::Value> =
                serde_json::from_slice(&header).map_err(|e| bad(path, format!("header: {e}")))?;
            let base = 8 + n;
            for (name, info) in header {
                if name == "__metadata__" {
                    continue;
                }
                let field = |k: &str| {
                    info.get(k)
                        .ok_or_else(|| bad(path, format!("{name}: no {k}")))
                };
                let dtype = field("dtype")?.as_str().and_then(dtype_of).ok_or_else(|| {
                    bad(path, format!("{name}: unsupported dtype {}", info["dtype"]))
                })?;
                let numbers = |v: &serde_json::Value| -> Option<Vec<u64>> {
                    v.as_array()?.iter().map(|x| x.as_u64()).collect()
                };
                let shape: Vec<usize> = numbers(field("shape")?)
                    .ok_or_else(|| bad(path, format!("{name}: bad shape")))?
                    .into_iter()
                    .map(|d| d as usize)
                    .collect();
                let offsets = numbers(field("data_offsets")?)
                    .filter(|o| o.len() == 2 && o[0] <= o[1])
                    .ok_or_else(|| bad(path, format!("{name}: bad data_offsets")))?;
                let (start, end) = (base + offsets[0], base + offsets[1]);
                let elements: usize = shape.iter().product();
                if end > size || (end - start) as usize != elements * dtype.size_in_bytes() {
                    return Err(bad(path, format!("{name}: its data does not fit the file")));
                }
                let slot = Slot {
                    file: i,
                    dtype,
                    shape,
                    start,
                    end,
                };
                if slots.insert(name.clone(), slot).is_some() {
                    return Err(bad(path, format!("{name} is also in another file")));
                }
            }
            files.push((path.clone(), file));
        }
        Ok(TensorFiles { files, slots })
    }

    /// Whether there is a tensor called `name`.
    pub fn contains(&self, name: &str) -> bool {
        self.slots.contains_key(name)
    }

    /// The tensor `name` as stored, on the CPU.
    pub fn load(&self, name: &str) -> Result<Tensor> {
        let slot = self
            .slots
            .get(name)
            .ok_or_else(|| candle_core::Error::CannotFindTensor { path: name.into() }.bt())?;
        let (path, file) = &self.files[slot.file];
        let read = |bytes: &mut [u8]| {
            huge_pages(bytes);
            file.read_exact_at(bytes, slot.start)
                .map_err(|e| bad(path, format!("{name}: {e}")))
        };
        let n = slot.shape.iter().product::<usize>();
        // The weights' own dtypes are read straight into the tensor's buffer (no second copy).
        match slot.dtype {
            DType::F32 => {
                let mut v = vec![0f32; n];
                read(as_bytes(&mut v))?;
                Tensor::from_vec(v, slot.shape.as_slice(), &Device::Cpu)
            }
            DType::BF16 => {
                let mut v = vec![half::bf16::ZERO; n];
                read(as_bytes(&mut v))?;
                Tensor::from_vec(v, slot.shape.as_slice(), &Device::Cpu)
            }
            _ => {
                let mut bytes = vec![0u8; (slot.end - slot.start) as usize];
                read(&mut bytes)?;
                Tensor::from_raw_buffer(&bytes, slot.dtype, &slot.shape, &Device::Cpu)
            }
        }
    }
}

/// The bytes of a buffer of f32 or bf16 values (stored little-endian, as safetensors are on
/// the machines candle runs on).
fn as_bytes<T: Copy>(v: &mut [T]) -> &mut [u8] {
    // SAFETY: f32 and bf16 have no padding and every bit pattern is a value of either.
    unsafe { std::slice::from_raw_parts_mut(v.as_mut_ptr().cast(), std::mem::size_of_val(v)) }
}

/// Asks for the buffer to be backed by 2 MiB pages: filling a weight matrix then takes one page
/// fault per 2 MiB instead of one per 4 KiB (half a million for 2 GB of weights, seconds of
/// kernel time). Only advice: where the kernel does not give them, nothing changes.
fn huge_pages(bytes: &mut [u8]) {
    const PAGE: usize = 4096;
    #[cfg(target_os = "linux")]
    if bytes.len() >= 4 << 20 {
        let start = (bytes.as_ptr() as usize).next_multiple_of(PAGE);
        let end = (bytes.as_ptr() as usize + bytes.len()) / PAGE * PAGE;
        // SAFETY: the range lies inside a buffer this function holds mutably; the advice does
        // not change its contents.
        unsafe { libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE) };
    }
}

impl SimpleBackend for TensorFiles {
    fn get(&self, s: Shape, name: &str, _: Init, dtype: DType, dev: &Device) -> Result<Tensor> {
        let t = self.get_unchecked(name, dtype, dev)?;
        if t.shape() != &s {
            return Err(candle_core::Error::UnexpectedShape {
                msg: format!("shape mismatch for {name}"),
                expected: s,
                got: t.shape().clone(),
            }
            .bt());
        }
        Ok(t)
    }

    fn get_unchecked(&self, name: &str, dtype: DType, dev: &Device) -> Result<Tensor> {
        self.load(name)?.to_dtype(dtype)?.to_device(dev)
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.contains(name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Tensors come back as candle's own safetensors writer stored them, across two files;
    /// a truncated file is an error, not a panic.
    #[test]
    fn reads_what_candle_wrote() {
        let dir = tempfile::tempdir().unwrap();
        let dev = Device::Cpu;
        let a = Tensor::arange(0f32, 12.0, &dev)
            .unwrap()
            .reshape((3, 4))
            .unwrap();
        let b = a.to_dtype(DType::BF16).unwrap().narrow(1, 1, 2).unwrap();
        let c = Tensor::new(&[7u32, 9], &dev).unwrap();
        let (p1, p2) = (
            dir.path().join("1.safetensors"),
            dir.path().join("2.safetensors"),
        );
        candle_core::safetensors::save(
            &HashMap::from([("a", a.clone()), ("b", b.contiguous().unwrap())]),
            &p1,
        )
        .unwrap();
        candle_core::safetensors::save(&HashMap::from([("c", c.clone())]), &p2).unwrap();
        let files = TensorFiles::open(&[p1.clone(), p2]).unwrap();
        let same = |x: &Tensor, y: &Tensor| {
            x.to_dtype(DType::F32)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
                == y.to_dtype(DType::F32)
                    .unwrap()
                    .flatten_all()
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap()
        };
        assert!(same(&files.load("a").unwrap(), &a));
        assert_eq!(files.load("b").unwrap().dtype(), DType::BF16);
        assert!(same(&files.load("b").unwrap(), &b));
        assert_eq!(
            files.load("c").unwrap().to_vec1::<u32>().unwrap(),
            vec![7, 9]
        );
        assert!(files.load("d").is_err());
        let wrong = files.get((4, 3).into(), "a", Init::Const(0.0), DType::F32, &dev);
        assert!(
            wrong
                .unwrap_err()
                .to_string()
                .contains("shape mismatch for a")
        );
        let bytes = std::fs::read(&p1).unwrap();
        std::fs::write(&p1, &bytes[..bytes.len() - 4]).unwrap();
        let err = TensorFiles::open(&[p1]).unwrap_err().to_string();
        assert!(err.contains("does not fit the file"), "{err}");
    }
}

//! PyTorch state-dict files (what `torch.save(model.state_dict(), path)` writes), so that the
//! parts VTInstructor keeps as `.pt` files (`vp_encoder.pt`, `vp_adapters.pt`) can be written
//! by vti and read back by PyTorch (`torch.load(path, weights_only=True)`) as well as by candle
//! (`candle_core::pickle`, `VarBuilder::from_pth`).
//!
//! The format is a zip archive (PyTorch ≥ 1.6) holding a pickle of the dictionary plus one raw
//! entry per tensor storage. The pickle is written by hand: a state dict needs only a dozen
//! opcodes, and everything in it is on the `weights_only` unpickler's allow-list (an
//! `OrderedDict`, `torch._utils._rebuild_tensor_v2`, the typed storage classes), so no Python
//! object beyond those can sneak in. Each tensor gets its own storage, copied to the CPU and made
//! contiguous, so a view never drags its base's bytes along and readers that only handle dense
//! row-major storages (candle) can read every tensor.

use std::io::{BufWriter, Write};
use std::path::Path;

use candle_core::{DType, Device, Tensor};
use zip::write::SimpleFileOptions;
use zip::{CompressionMethod, DateTime, ZipWriter};

/// The top folder of the archive's entries. PyTorch names it after the file; readers take
/// whatever the first entry's folder is, so a fixed name keeps the bytes independent of `path`.
const ARCHIVE: &str = "archive";

/// Writes `tensors` (name, tensor) as a PyTorch state dict (an OrderedDict) to `path`, in the
/// order given.
///
/// The file appears whole or not at all (it is written beside `path` and renamed into place),
/// and identical input gives identical bytes: entry timestamps are fixed and the archive's
/// serialization id is derived from the contents rather than drawn at random.
///
/// Supported dtypes are F32, BF16, F16, F64, I64 and U8; any other one, or a name given twice,
/// is an [`std::io::ErrorKind::InvalidInput`] error and nothing is written.
pub fn write_state_dict(path: &Path, tensors: &[(String, Tensor)]) -> std::io::Result<()> {
    let mut seen = std::collections::HashSet::new();
    let mut storage_classes = Vec::with_capacity(tensors.len());
    for (name, tensor) in tensors {
        if !seen.insert(name.as_str()) {
            return Err(invalid(format!(
                "tensor {name:?} is given twice; a state dict holds each name once"
            )));
        }
        let class = storage_class(tensor.dtype()).ok_or_else(|| {
            invalid(format!(
                "tensor {name:?} has dtype {:?}, which a PyTorch state dict file cannot hold here \
                 (supported: f32, bf16, f16, f64, i64, u8)",
                tensor.dtype()
            ))
        })?;
        storage_classes.push(class);
    }
    let pickle = state_dict_pickle(tensors, &storage_classes);
    crate::workdir::write_file(path, |tmp| write_archive(tmp, tensors, &pickle))
}

/// The torch storage class that holds elements of `dtype`, if it is one this writer supports.
fn storage_class(dtype: DType) -> Option<&'static str> {
    Some(match dtype {
        DType::F32 => "FloatStorage",
        DType::BF16 => "BFloat16Storage",
        DType::F16 => "HalfStorage",
        DType::F64 => "DoubleStorage",
        DType::I64 => "LongStorage",
        DType::U8 => "ByteStorage",
        _ => return None,
    })
}

fn invalid(message: String) -> std::io::Error {
    std::io::Error::new(std::io::ErrorKind::InvalidInput, message)
}

/// Writes the zip archive: the pickle, the byte order, the storages, the version and the id, in
/// the order PyTorch writes them. Entries are stored uncompressed with their data at 64-byte
/// boundaries, as PyTorch's own writer does, so that readers may map storages in place.
///
/// PyTorch's writer also adds `.format_version` and `.storage_alignment`; they are left out on
/// purpose. With `.format_version` present, `torch.load` may compute storage offsets itself,
/// assuming the exact layout its own zip writer (miniz) gives headers and data descriptors, which
/// this writer's does not match; without it, the loader reads each entry's own header, which works
/// for any valid archive.
fn write_archive(tmp: &Path, tensors: &[(String, Tensor)], pickle: &[u8]) -> std::io::Result<()> {
    let options = SimpleFileOptions::DEFAULT
        .compression_method(CompressionMethod::Stored)
        .last_modified_time(DateTime::DEFAULT)
        .unix_permissions(0o644)
        .with_alignment(64);
    let mut id = Fnv1a::new();
    let mut zip = ZipWriter::new(BufWriter::new(std::fs::File::create(tmp)?));
    let mut entry = |zip: &mut ZipWriter<_>, name: &str, bytes: &[u8]| -> std::io::Result<()> {
        // Entries of 4 GiB or more need the ZIP64 size fields; smaller ones are kept plain.
        let large = bytes.len() as u64 >= u64::from(u32::MAX);
        zip.start_file(format!("{ARCHIVE}/{name}"), options.large_file(large))?;
        zip.write_all(bytes)?;
        id.update(bytes);
        Ok(())
    };
    entry(&mut zip, "data.pkl", pickle)?;
    entry(&mut zip, "byteorder", b"little")?;
    for (key, (_, tensor)) in tensors.iter().enumerate() {
        let bytes = storage_bytes(tensor)?;
        entry(&mut zip, &format!("data/{key}"), &bytes)?;
    }
    entry(&mut zip, "version", b"3\n")?;
    // PyTorch draws this at random to tell saved files apart; a hash of the contents does that
    // too and keeps the bytes reproducible. It is 40 decimal digits, like PyTorch's.
    let serialization_id = format!("{:040}", id.finish());
    zip.start_file(format!("{ARCHIVE}/.data/serialization_id"), options)?;
    zip.write_all(serialization_id.as_bytes())?;
    let mut file = zip.finish()?;
    file.flush()?;
    Ok(())
}

/// A tensor's elements as little-endian bytes in row-major order, whatever its device and
/// layout.
fn storage_bytes(tensor: &Tensor) -> std::io::Result<Vec<u8>> {
    let cpu = tensor
        .to_device(&Device::Cpu)
        .and_then(|t| t.contiguous())
        .map_err(std::io::Error::other)?;
    let mut bytes = Vec::with_capacity(cpu.elem_count() * cpu.dtype().size_in_bytes());
    cpu.write_bytes(&mut bytes).map_err(std::io::Error::other)?;
    Ok(bytes)
}

/// The pickle (protocol 2) of the state dict. Storage `i` is the archive entry `data/i`.
///
/// Each value is `torch._utils._rebuild_tensor_v2(storage, 0, size, stride, False, OrderedDict())`,
/// the call PyTorch itself pickles for a tensor; the storage is a persistent id
/// `('storage', <storage class>, key, 'cpu', numel)` that the loader resolves to the entry. No
/// memo is used: every object is written out in full, which costs a few bytes per tensor and
/// keeps the writer free of bookkeeping.
fn state_dict_pickle(tensors: &[(String, Tensor)], storage_classes: &[&str]) -> Vec<u8> {
    let mut p = Pickler::default();
    p.op(op::PROTO);
    p.buf.push(2);
    p.empty_ordered_dict();
    if !tensors.is_empty() {
        p.op(op::MARK);
        for (key, ((name, tensor), class)) in tensors.iter().zip(storage_classes).enumerate() {
            p.unicode(name);
            p.global("torch._utils", "_rebuild_tensor_v2");
            p.op(op::MARK);
            {
                p.op(op::MARK);
                p.unicode("storage");
                p.global("torch", class);
                p.unicode(&key.to_string());
                p.unicode("cpu");
                p.int(tensor.elem_count() as u64);
                p.op(op::TUPLE);
                p.op(op::BINPERSID);
            }
            p.int(0);
            p.int_tuple(tensor.dims());
            p.int_tuple(&row_major_strides(tensor.dims()));
            p.op(op::NEWFALSE);
            p.empty_ordered_dict();
            p.op(op::TUPLE);
            p.op(op::REDUCE);
        }
        p.op(op::SETITEMS);
    }
    p.op(op::STOP);
    p.buf
}

/// The strides, in elements, of a dense row-major tensor of shape `dims`: what the storage written
/// for it holds, whatever the strides of the tensor given.
fn row_major_strides(dims: &[usize]) -> Vec<usize> {
    let mut strides = vec![1; dims.len()];
    for i in (0..dims.len().saturating_sub(1)).rev() {
        strides[i] = strides[i + 1] * dims[i + 1];
    }
    strides
}

/// The pickle opcodes a state dict needs (see Python's `pickletools` for their definitions).
mod op {
    pub const PROTO: u8 = 0x80;
    pub const GLOBAL: u8 = b'c';
    pub const MARK: u8 = b'(';
    pub const TUPLE: u8 = b't';
    pub const EMPTY_TUPLE: u8 = b')';
    pub const REDUCE: u8 = b'R';
    pub const BINUNICODE: u8 = b'X';
    pub const BININT1: u8 = b'K';
    pub const BININT2: u8 = b'M';
    pub const BININT: u8 = b'J';
    pub const LONG1: u8 = 0x8a;
    pub const NEWFALSE: u8 = 0x89;
    pub const BINPERSID: u8 = b'Q';
    pub const SETITEMS: u8 = b'u';
    pub const STOP: u8 = b'.';
}

#[derive(Default)]
struct Pickler {
    buf: Vec<u8>,
}

impl Pickler {
    fn op(&mut self, code: u8) {
        self.buf.push(code);
    }

    /// A reference to `module.name`, which the unpickler imports (or, with `weights_only`,
    /// checks against its allow-list).
    fn global(&mut self, module: &str, name: &str) {
        self.op(op::GLOBAL);
        for part in [module, name] {
            self.buf.extend_from_slice(part.as_bytes());
            self.buf.push(b'\n');
        }
    }

    fn unicode(&mut self, s: &str) {
        self.op(op::BINUNICODE);
        self.buf.extend_from_slice(&(s.len() as u32).to_le_bytes());
        self.buf.extend_from_slice(s.as_bytes());
    }

    /// A non-negative int in the shortest form Python's pickler would choose. BININT holds a
    /// signed 32-bit value, so anything from 2³¹ on (a storage of more elements, say) goes as
    /// LONG1: little-endian two's complement, with a zero byte added when the top bit is set.
    fn int(&mut self, v: u64) {
        if v < 1 << 8 {
            self.op(op::BININT1);
            self.buf.push(v as u8);
        } else if v < 1 << 16 {
            self.op(op::BININT2);
            self.buf.extend_from_slice(&(v as u16).to_le_bytes());
        } else if v < 1 << 31 {
            self.op(op::BININT);
            self.buf.extend_from_slice(&(v as u32).to_le_bytes());
        } else {
            let bytes = v.to_le_bytes();
            let mut n = bytes.len() - bytes.iter().rev().take_while(|&&b| b == 0).count();
            let mut long = bytes[..n].to_vec();
            if bytes[n - 1] & 0x80 != 0 {
                long.push(0);
                n += 1;
            }
            self.op(op::LONG1);
            self.buf.push(n as u8);
            self.buf.extend_from_slice(&long);
        }
    }

    fn int_tuple(&mut self, values: &[usize]) {
        if values.is_empty() {
            self.op(op::EMPTY_TUPLE);
            return;
        }
        self.op(op::MARK);
        for &v in values {
            self.int(v as u64);
        }
        self.op(op::TUPLE);
    }

    /// `collections.OrderedDict()`, the state dict itself and each tensor's (empty) backward
    /// hooks.
    fn empty_ordered_dict(&mut self) {
        self.global("collections", "OrderedDict");
        self.op(op::EMPTY_TUPLE);
        self.op(op::REDUCE);
    }
}

/// 64-bit FNV-1a, enough to give different contents different serialization ids.
struct Fnv1a(u64);

impl Fnv1a {
    fn new() -> Fnv1a {
        Fnv1a(0xcbf2_9ce4_8422_2325)
    }

    fn update(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
    }

    fn finish(&self) -> u64 {
        self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device, Tensor};
    use std::collections::HashMap;

    fn sample() -> Vec<(String, Tensor)> {
        let dev = Device::Cpu;
        let conv = Tensor::arange(0f32, 120., &dev)
            .unwrap()
            .affine(0.25, -3.0)
            .unwrap()
            .reshape((2, 3, 4, 5))
            .unwrap();
        let bias = Tensor::new(&[1.5f32, -2.0, 3.25], &dev)
            .unwrap()
            .to_dtype(DType::BF16)
            .unwrap();
        let gate = Tensor::new(0.375f32, &dev).unwrap();
        let gate_bf16 = Tensor::new(-1.25f32, &dev)
            .unwrap()
            .to_dtype(DType::BF16)
            .unwrap();
        // A transposed view: strides (1, 4) over a (4, 3) buffer.
        let proj = Tensor::arange(0f32, 12., &dev)
            .unwrap()
            .reshape((3, 4))
            .unwrap()
            .t()
            .unwrap();
        assert!(!proj.is_contiguous());
        let proj_bf16 = Tensor::arange(0f32, 6., &dev)
            .unwrap()
            .reshape((2, 3))
            .unwrap()
            .to_dtype(DType::BF16)
            .unwrap()
            .t()
            .unwrap();
        assert!(!proj_bf16.is_contiguous());
        vec![
            ("features.0.weight".to_string(), conv),
            ("features.0.bias".to_string(), bias),
            ("7.gate".to_string(), gate),
            ("8.gate".to_string(), gate_bf16),
            ("proj.weight".to_string(), proj),
            ("proj_bf16.weight".to_string(), proj_bf16),
        ]
    }

    fn values(t: &Tensor) -> Vec<f64> {
        t.to_dtype(DType::F64)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f64>()
            .unwrap()
    }

    fn assert_round_trip(tensors: &[(String, Tensor)], path: &Path) {
        let read: HashMap<String, Tensor> = candle_core::pickle::read_all(path)
            .unwrap()
            .into_iter()
            .collect();
        assert_eq!(read.len(), tensors.len());
        for (name, want) in tensors {
            let got = &read[name];
            assert_eq!(got.dims(), want.dims(), "{name}");
            assert_eq!(got.dtype(), want.dtype(), "{name}");
            assert_eq!(values(got), values(want), "{name}");
        }
    }

    #[test]
    fn candle_reads_back_names_shapes_dtypes_and_values() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("vp_encoder.pt");
        let tensors = sample();
        write_state_dict(&path, &tensors).unwrap();
        assert_round_trip(&tensors, &path);
        // Nothing is left beside the file.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn every_supported_dtype_round_trips() {
        let dev = Device::Cpu;
        let base = Tensor::new(&[[0f32, 1.0, 2.5], [7.0, 100.0, 255.0]], &dev).unwrap();
        let tensors: Vec<(String, Tensor)> = [
            DType::F32,
            DType::BF16,
            DType::F16,
            DType::F64,
            DType::I64,
            DType::U8,
        ]
        .into_iter()
        .map(|dt| (format!("{dt:?}"), base.to_dtype(dt).unwrap()))
        .collect();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("all.pt");
        write_state_dict(&path, &tensors).unwrap();
        assert_round_trip(&tensors, &path);
    }

    #[test]
    fn var_builder_reads_a_tensor_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("vp_adapters.pt");
        let tensors = sample();
        write_state_dict(&path, &tensors).unwrap();
        let vb = candle_nn::VarBuilder::from_pth(&path, DType::F32, &Device::Cpu).unwrap();
        let bias = vb.get(3, "features.0.bias").unwrap();
        assert_eq!(bias.dtype(), DType::F32);
        assert_eq!(bias.to_vec1::<f32>().unwrap(), vec![1.5, -2.0, 3.25]);
        let proj = vb.get((4, 3), "proj.weight").unwrap();
        assert_eq!(values(&proj), values(&tensors[4].1));
        let gate = vb.get((), "7.gate").unwrap();
        assert_eq!(gate.to_scalar::<f32>().unwrap(), 0.375);
    }

    fn entry(path: &Path, name: &str) -> Vec<u8> {
        let mut zip = zip::ZipArchive::new(std::fs::File::open(path).unwrap()).unwrap();
        let mut bytes = vec![];
        std::io::Read::read_to_end(&mut zip.by_name(name).unwrap(), &mut bytes).unwrap();
        bytes
    }

    #[test]
    fn identical_input_gives_identical_bytes() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a.pt"), dir.path().join("b.pt"));
        write_state_dict(&a, &sample()).unwrap();
        write_state_dict(&b, &sample()).unwrap();
        assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        // Other contents get another serialization id.
        let mut changed = sample();
        changed[2].1 = Tensor::new(0.5f32, &Device::Cpu).unwrap();
        let c = dir.path().join("c.pt");
        write_state_dict(&c, &changed).unwrap();
        let id = |p: &Path| entry(p, "archive/.data/serialization_id");
        assert_eq!(id(&a).len(), 40);
        assert!(id(&a).iter().all(u8::is_ascii_digit));
        assert_ne!(id(&a), id(&c));
    }

    #[test]
    fn entries_are_in_torch_order_stored_and_aligned() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.pt");
        write_state_dict(&path, &sample()).unwrap();
        let mut want = vec![
            "archive/data.pkl".to_string(),
            "archive/byteorder".to_string(),
        ];
        want.extend((0..6).map(|i| format!("archive/data/{i}")));
        want.push("archive/version".to_string());
        want.push("archive/.data/serialization_id".to_string());
        let mut zip = zip::ZipArchive::new(std::fs::File::open(&path).unwrap()).unwrap();
        let mut names = vec![];
        for i in 0..zip.len() {
            let e = zip.by_index(i).unwrap();
            assert_eq!(e.compression(), CompressionMethod::Stored, "{}", e.name());
            assert_eq!(e.data_start().unwrap() % 64, 0, "{}", e.name());
            names.push(e.name().to_string());
        }
        assert_eq!(names, want);
        assert_eq!(entry(&path, "archive/version"), b"3\n");
        assert_eq!(entry(&path, "archive/byteorder"), b"little");
        // The 4-D f32 storage is its 120 values, little-endian.
        let conv = entry(&path, "archive/data/0");
        assert_eq!(conv.len(), 120 * 4);
        assert_eq!(conv[4..8], (0.25f32 - 3.0).to_le_bytes());
    }

    #[test]
    fn unsupported_dtype_and_repeated_name_are_refused_without_a_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.pt");
        let u32s = Tensor::new(&[1u32, 2], &Device::Cpu).unwrap();
        let err = write_state_dict(&path, &[("ids".to_string(), u32s)]).unwrap_err();
        assert_eq!(err.kind(), std::io::ErrorKind::InvalidInput);
        assert!(err.to_string().contains("U32"), "{err}");
        let t = Tensor::new(1f32, &Device::Cpu).unwrap();
        let twice = [("a".to_string(), t.clone()), ("a".to_string(), t)];
        let err = write_state_dict(&path, &twice).unwrap_err();
        assert_eq!(err.kind(), std::io::ErrorKind::InvalidInput);
        assert!(!path.exists());
    }

    #[test]
    fn ints_take_the_shortest_pickle_form() {
        let encode = |v: u64| {
            let mut p = Pickler::default();
            p.int(v);
            p.buf
        };
        assert_eq!(encode(0), [op::BININT1, 0]);
        assert_eq!(encode(255), [op::BININT1, 255]);
        assert_eq!(encode(256), [op::BININT2, 0, 1]);
        assert_eq!(encode(65536), [op::BININT, 0, 0, 1, 0]);
        assert_eq!(encode((1 << 31) - 1), [op::BININT, 0xff, 0xff, 0xff, 0x7f]);
        assert_eq!(encode(1 << 31), [op::LONG1, 5, 0, 0, 0, 0x80, 0]);
        assert_eq!(encode(1 << 32), [op::LONG1, 5, 0, 0, 0, 0, 1]);
        assert_eq!(encode(0x7f_0000_0000), [op::LONG1, 5, 0, 0, 0, 0, 0x7f]);
    }

    #[test]
    fn strides_are_row_major() {
        assert_eq!(row_major_strides(&[]), Vec::<usize>::new());
        assert_eq!(row_major_strides(&[7]), [1]);
        assert_eq!(row_major_strides(&[2, 3, 4, 5]), [60, 20, 5, 1]);
        assert_eq!(row_major_strides(&[0, 3]), [3, 1]);
    }

    #[test]
    fn empty_state_dict_is_written() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("empty.pt");
        write_state_dict(&path, &[]).unwrap();
        assert!(candle_core::pickle::read_all(&path).unwrap().is_empty());
    }
}

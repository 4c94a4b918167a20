//! Whether vti's own CPU kernels run, or the plain candle ops that CUDA runs.

use candle_core::Device;

/// Whether vti's own CPU kernels (the vectorised GELU, SiLU and rotary embedding, and the
/// matrix-vector product of decoding) may run for tensors on `device`. On CUDA the plain candle
/// ops run instead; `VTI_PLAIN_OPS=1` (read once) makes the CPU run those too, so that the GPU's
/// code path is tested on machines without one.
pub fn own_kernels(device: &Device) -> bool {
    device.is_cpu() && !plain_ops()
}

/// Whether `VTI_PLAIN_OPS=1` asked for candle's plain ops on the CPU.
pub fn plain_ops() -> bool {
    static PLAIN: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *PLAIN.get_or_init(|| std::env::var_os("VTI_PLAIN_OPS").is_some_and(|v| v == "1"))
}

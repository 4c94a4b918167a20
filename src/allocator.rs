//! How the process's allocator treats the model's large buffers.

/// Keeps freed blocks of up to 256 MiB for reuse instead of handing them back to the kernel.
///
/// Every op of the model allocates its output: with glibc's defaults a buffer of more than a few
/// MiB is mapped fresh and unmapped when freed, so the next op's output pays a page fault per
/// 4 KiB (a quarter of a million in one prefill of a 400M model, a third of its CPU time in the
/// kernel). Reused blocks are already mapped. The peak memory is the same: the blocks kept are
/// ones the process already had.
pub fn keep_freed_blocks() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes the allocator's thresholds; called before other threads start.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 256 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 256 << 20);
    }
}

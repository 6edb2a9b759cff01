//! The allocator setting that the network's temporaries need on glibc.
//!
//! Every tensor op allocates its output; on 20k–23k-row tensors (5–6 MB) glibc's malloc hands
//! each one out by `mmap` and returns it by `munmap`, so every op pays for page faults on fresh
//! memory. Measured on the development machine (Flex backend, one op, median of 15): a
//! `[23040, 3] × [3, 64]` matmul 8.1 ms → 0.8 ms, a `[20480, 32]` elementwise chain 5× faster
//! once freed memory is kept for reuse. The binary calls [`keep_freed_memory`] first thing; a
//! program that embeds the model should do the same.

/// Keeps freed memory in the process for reuse: blocks up to 32 MiB (glibc's cap for this
/// setting) come from the heap instead of `mmap`, and the heap is not trimmed back below 1 GiB.
/// A no-op on targets other than Linux with glibc. Call it once, before any threads start.
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes malloc's tuning parameters; it is called before the
    // program's worker threads exist, as glibc asks.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30);
        libc::mallopt(libc::M_TOP_PAD, 64 << 20);
    }
}

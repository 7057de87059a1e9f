//! CPU floating-point settings for training and inference.
//!
//! Once a network's activations and gradients decay, many values become denormal (below
//! ~1.2e-38), and x86 CPUs compute on them up to a hundred times slower: an LSTM-CNN run on
//! the quick dataset slowed from 1.25 to 0.83 iterations/s by iteration 60, and to 0.33 later.
//! Flushing denormals to zero (SSE's FTZ and DAZ bits) keeps the speed; the values flushed
//! are far below anything the losses or the logits resolve.

/// Sets flush-to-zero and denormals-are-zero on the calling thread (x86-64; elsewhere
/// nothing).
pub fn flush_denormals() {
    #[cfg(target_arch = "x86_64")]
    #[allow(deprecated)]
    // SAFETY: `ldmxcsr` of the current MXCSR with the FTZ (bit 15) and DAZ (bit 6) bits set
    // changes only how this thread rounds denormal results and reads denormal inputs.
    unsafe {
        use std::arch::x86_64::{_mm_getcsr, _mm_setcsr};
        _mm_setcsr(_mm_getcsr() | 0x8040);
    }
}

/// [`flush_denormals`] on the calling thread and on every thread of rayon's global pool (the
/// pool burn's CPU backend and our kernels run on), which this builds; call it first thing in
/// `main`. Returns false when the global pool was already built (its threads then keep their
/// settings).
pub fn flush_denormals_everywhere() -> bool {
    flush_denormals();
    rayon::ThreadPoolBuilder::new()
        .start_handler(|_| flush_denormals())
        .build_global()
        .is_ok()
}

/// Keeps freed memory for reuse instead of handing it back to the kernel (glibc; elsewhere
/// nothing). Returns whether the allocator took the settings.
///
/// A train step allocates and frees hundreds of tensors of 1-16 MB. glibc serves blocks over
/// its (adaptive) mmap threshold with fresh `mmap`s and returns them with `munmap`, so every
/// step page-faults its working set back in and zeroes it: in a profile of the 17x17
/// convolution's forward and backward, page faults and the kernel's zeroing took over a
/// third of the time. With the threshold at glibc's maximum (32 MiB) and trimming off, the
/// same blocks are reused from the heap: the convolution took 50 instead of 135 ms, a CNN train
/// step ~10 % less. Only the process's peak memory stays reserved.
pub fn keep_freed_memory() -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: `mallopt` only changes glibc's allocation thresholds; called before the
    // allocations it concerns, it has no effect on memory already handed out.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20) == 1
            && libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX) == 1
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    false
}

/// A CPU (`flex`) tensor with a contiguous `f32` layout (a copy only when it is not one
/// already), and its shape; read it with [`f32_values`].
pub(crate) fn contiguous_f32(t: &burn_flex::FlexTensor) -> (burn_flex::FlexTensor, Vec<usize>) {
    let shape = t.layout().shape().to_vec();
    let t = t.to_contiguous();
    if t.as_slice::<f32>().is_some() {
        return (t, shape);
    }
    let v = t
        .into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap_or_default();
    (flex_tensor(v, shape.clone()), shape)
}

/// The values of a tensor from [`contiguous_f32`].
pub(crate) fn f32_values(t: &burn_flex::FlexTensor) -> &[f32] {
    t.as_slice::<f32>().unwrap_or(&[])
}

/// A CPU tensor of `shape` holding `v`.
pub(crate) fn flex_tensor(v: Vec<f32>, shape: Vec<usize>) -> burn_flex::FlexTensor {
    burn_flex::FlexTensor::from_data(burn::tensor::TensorData::new(v, shape))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn denormals_flush_to_zero_on_this_thread() {
        std::thread::spawn(|| {
            let tiny = std::hint::black_box(1e-38f32);
            assert!(tiny * 0.5 != 0.0 || !cfg!(target_arch = "x86_64"));
            flush_denormals();
            let half = std::hint::black_box(tiny) * std::hint::black_box(0.5f32);
            if cfg!(target_arch = "x86_64") {
                assert_eq!(half, 0.0);
            }
        })
        .join()
        .unwrap();
    }
}

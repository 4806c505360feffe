//! The host-only fast path (feature `host-simd`, which needs `std`): on an x86-64 CPU with
//! AVX2, detected at run time, the convolution micro-kernel runs compiled for AVX2 with 16
//! columns per tile instead of the portable build's SSE2 code with 8, and the padded copy in
//! front of each convolution (ELU, InstanceNorm++) with 8 lanes instead of 4. Same source,
//! same operations in the same order (multiplies and adds stay separate), so every output
//! is bit-identical to the portable path's; the tests compare the two.
//!
//! The firmware never enables this feature: its code is the portable path, unchanged.

use core::sync::atomic::{AtomicBool, Ordering};

static DISABLED: AtomicBool = AtomicBool::new(false);

/// Turns the fast path off (`false`) or back on (`true`, the default) for the whole process;
/// for comparisons and benchmarks.
pub fn set_enabled(enabled: bool) {
    DISABLED.store(!enabled, Ordering::Relaxed);
}

/// Whether the convolutions run the AVX2 code: enabled, and the CPU has AVX2.
pub fn avx2_enabled() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        !DISABLED.load(Ordering::Relaxed) && std::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The code path the convolutions take now: `"avx2"` or `"portable"`.
pub fn active() -> &'static str {
    if avx2_enabled() || cfg!(target_feature = "avx2") {
        "avx2"
    } else {
        "portable"
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::Ncsnv2;
    use crate::nn::kernels::tests::Lcg;
    use crate::nn::ncsnv2::tests::{net, random_weights};
    use crate::weights::{Shape, Tensor, TensorData};
    use std::collections::HashMap;
    use std::string::String;
    use std::vec::Vec;

    /// The forward pass with and without the fast path, f32 and f16 weights, at several
    /// noise levels: the outputs must be the same bits.
    #[test]
    fn fast_path_is_bit_identical_to_the_portable_path() {
        let (ngf, nodes) = (8usize, 64usize);
        let w32 = random_weights(ngf as u32, 0x5eed);
        let w16: HashMap<String, (Vec<u32>, Vec<half::f16>)> = w32
            .iter()
            .map(|(k, (d, v))| {
                (
                    k.clone(),
                    (d.clone(), v.iter().map(|&x| half::f16::from_f32(x)).collect()),
                )
            })
            .collect();
        let net32 = net(ngf, nodes, &w32);
        let net16 = Ncsnv2::from_tensors(ngf, nodes, |name| {
            let (d, v) = w16.get(name)?;
            Some(Tensor {
                shape: Shape::new(d)?,
                data: TensorData::F16(v),
            })
        })
        .expect("f16 network");
        let mut scratch = std::vec![0f32; Ncsnv2::scratch_len(ngf, nodes)];
        let mut rng = Lcg(7);
        let x: Vec<f32> = (0..6 * nodes).map(|_| 0.5 + 0.5 * rng.next()).collect();
        for net in [&net32, &net16] {
            for sigma in [10.0f32, 0.5, 0.01] {
                let mut fast = std::vec![0f32; 6 * nodes];
                let mut portable = fast.clone();
                set_enabled(true);
                net.forward(&x, sigma, &mut scratch, &mut fast).expect("fast forward");
                set_enabled(false);
                net.forward(&x, sigma, &mut scratch, &mut portable)
                    .expect("portable forward");
                set_enabled(true);
                assert!(fast.iter().any(|v| *v != 0.0));
                let same = fast.iter().zip(&portable).all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "sigma {sigma}: the fast path changed the output");
            }
        }
        std::eprintln!("host-simd fast path: {}", active());
    }
}

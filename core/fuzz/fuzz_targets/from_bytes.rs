//! Fuzzes `WeightsView::from_bytes` (and `from_prefix`) with arbitrary bytes, then every
//! accessor of an accepted view: none may panic, and an accepted view must be consistent.
#![no_main]

use libfuzzer_sys::fuzz_target;
use traj_core::weights::{LAYOUT, TENSOR_COUNT, TensorData, WeightsView, crc, layout};

fuzz_target!(|data: &[u8]| {
    // libFuzzer's buffer has no alignment promise, and a misaligned one would stop every
    // input at the first check: copy to the first 16-byte boundary of a slightly larger buffer.
    let mut buf = vec![0u8; data.len() + 15];
    let start = buf.as_ptr().align_offset(16).min(15);
    buf[start..start + data.len()].copy_from_slice(data);
    let bytes = &buf[start..start + data.len()];

    // The unaligned original too: must be rejected (or accepted if it happens to be aligned).
    let _ = WeightsView::from_bytes(data);
    let _ = WeightsView::from_prefix(bytes);
    exercise(bytes);

    // The CRC stops almost every mutation at check 11. Resealed, a mutated valid seed reaches
    // the finite-weight check and the accessors of an accepted view.
    if data.len() >= 4 {
        let n = data.len() - 4;
        let c = crc::crc32(&buf[start..start + n]);
        buf[start + n..start + data.len()].copy_from_slice(&c.to_le_bytes());
        exercise(&buf[start..start + data.len()]);
    }
});

/// Validates `bytes` and, if accepted, calls every accessor.
fn exercise(bytes: &[u8]) {
    if let Ok(view) = WeightsView::from_bytes(bytes) {
        assert_eq!(view.len(), bytes.len());
        assert_eq!(view.as_bytes().len(), bytes.len());
        let _ = view.header();
        let _ = (
            view.dtype(),
            view.version(),
            view.crc32(),
            view.is_empty(),
            view.tensor_count(),
        );
        for i in 0..TENSOR_COUNT {
            let t = view.tensor(i).expect("a validated view has every tensor");
            assert_eq!(Some(t.len() as u64), t.shape.numel());
            assert_eq!(view.get(LAYOUT[i].name()), Some(t));
            let mut out = vec![0f32; t.len()];
            t.widen_into(&mut out).expect("right length");
            assert!(out.iter().all(|v| v.is_finite()));
            let _ = t.get(t.len());
            match t.data {
                TensorData::F32(d) => assert_eq!(d.len(), t.len()),
                TensorData::F16(d) => assert_eq!(d.len(), t.len()),
            }
        }
        assert!(view.tensor(TENSOR_COUNT).is_none());
        assert_eq!(view.tensors().count(), TENSOR_COUNT);
        let _ = layout::index_of("not.a.tensor");
    }
}

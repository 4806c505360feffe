//! The `.npy` reader on arbitrary bytes: `npy::from_bytes` returns a typed error or an array
//! whose element count is the product of its shape; an accepted array converts to each of the
//! three element types or refuses with `WrongDtype`, and writing it and reading it back gives
//! the same array (the same bits, NaNs included).
#![no_main]

use libfuzzer_sys::fuzz_target;
use traj_host::npy::{self, NpyData};

fuzz_target!(|data: &[u8]| {
    let Ok(array) = npy::from_bytes(data) else { return };
    let (shape, len) = match &array {
        NpyData::F64(a) => (a.shape.clone(), a.len()),
        NpyData::F32(a) => (a.shape.clone(), a.len()),
        NpyData::I64(a) => (a.shape.clone(), a.len()),
    };
    assert_eq!(shape.iter().product::<usize>(), len, "shape {shape:?} but {len} elements");
    let bytes = match &array {
        NpyData::F64(a) => npy::to_bytes(&a.shape, &a.data),
        NpyData::F32(a) => npy::to_bytes(&a.shape, &a.data),
        NpyData::I64(a) => npy::to_bytes(&a.shape, &a.data),
    }
    .expect("an array that was read can be written");
    let again = npy::from_bytes(&bytes).expect("a written array reads back");
    let same = match (&array, &again) {
        (NpyData::F64(a), NpyData::F64(b)) => {
            a.shape == b.shape && a.data.iter().map(|v| v.to_bits()).eq(b.data.iter().map(|v| v.to_bits()))
        }
        (NpyData::F32(a), NpyData::F32(b)) => {
            a.shape == b.shape && a.data.iter().map(|v| v.to_bits()).eq(b.data.iter().map(|v| v.to_bits()))
        }
        (NpyData::I64(a), NpyData::I64(b)) => a == b,
        _ => false,
    };
    assert!(same, "the round trip changed the array");
    let dtype = array.dtype();
    let (f64_ok, f32_ok, i64_ok) =
        (array.clone().into_f64().is_ok(), array.clone().into_f32().is_ok(), array.into_i64().is_ok());
    assert_eq!(f64_ok, dtype != npy::Dtype::I64);
    assert_eq!(f32_ok, dtype == npy::Dtype::F32);
    assert_eq!(i64_ok, dtype == npy::Dtype::I64);
});

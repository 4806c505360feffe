//! The flat weight format writer (the format: `core/src/weights/FORMAT.md`; the reader:
//! `traj_core::weights::WeightsView`).
//!
//! [`write()`] checks that the tensors are exactly NCSNv2's for the header's `ngf` (any order),
//! rounds to f16 once (nearest, ties to even) when asked, and lays the file out canonically:
//! header, table, each payload at the next 16-byte boundary in layout order, CRC-32. [`verify`]
//! reloads the bytes through the `traj-core` reader and compares every value.

use std::fmt;

use half::f16;
use traj_core::weights::format::{self, CRC_LEN, ENTRY_LEN};
use traj_core::weights::{
    Family, FormatError, Header, LAYOUT, TENSOR_COUNT, TensorData, VERSION, Version, WeightsView, crc, layout,
};

pub use traj_core::weights::Dtype;

use crate::NamedTensor;

/// Why a flat file could not be written or did not verify.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum FlatError {
    /// The header would not pass the reader's checks (the field is named inside).
    Header(FormatError),
    /// A tensor name that NCSNv2 does not have.
    UnknownTensor {
        /// The name given.
        name: String,
    },
    /// The same name given twice.
    DuplicateTensor {
        /// The name given.
        name: String,
    },
    /// A variable of the layout that was not given.
    MissingTensor {
        /// The layout's name.
        name: &'static str,
    },
    /// A tensor whose shape is not the layout's for the header's `ngf`.
    ShapeMismatch {
        /// The variable.
        name: String,
        /// The layout's shape.
        expected: Vec<usize>,
        /// The shape given.
        found: Vec<usize>,
    },
    /// A tensor whose data length is not its shape's element count.
    DataLength {
        /// The variable.
        name: String,
        /// Elements the shape calls for.
        expected: usize,
        /// Elements given.
        found: usize,
    },
    /// A NaN or infinite weight (the reader rejects them), or one beyond the f16 range
    /// (|x| > 65504) when writing f16.
    NonFinite {
        /// The variable.
        name: String,
        /// The element (row-major).
        index: usize,
        /// The value given.
        value: f32,
    },
    /// The file would exceed the format's 4 GiB (u32 offsets).
    TooLarge {
        /// The size it would have, bytes.
        bytes: u64,
    },
    /// The `traj-core` reader rejected the bytes.
    Reload(FormatError),
    /// A value read back differs from the tensor (f32: bitwise; f16: from its rounding).
    ValueMismatch {
        /// The variable.
        name: String,
        /// The element (row-major).
        index: usize,
        /// The bits expected (f32 bits, or the f16 bits of the rounding).
        expected_bits: u32,
        /// The bits read.
        found_bits: u32,
    },
}

impl fmt::Display for FlatError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FlatError::Header(e) => write!(f, "flat: invalid header: {e}"),
            FlatError::UnknownTensor { name } => write!(f, "flat: NCSNv2 has no variable `{name}`"),
            FlatError::DuplicateTensor { name } => write!(f, "flat: variable `{name}` given twice"),
            FlatError::MissingTensor { name } => write!(f, "flat: variable `{name}` missing"),
            FlatError::ShapeMismatch { name, expected, found } => {
                write!(f, "flat: `{name}` has shape {found:?}, the layout says {expected:?}")
            }
            FlatError::DataLength { name, expected, found } => {
                write!(f, "flat: `{name}` has {found} values, its shape {expected}")
            }
            FlatError::NonFinite { name, index, value } => {
                write!(f, "flat: `{name}`[{index}] = {value} cannot be stored")
            }
            FlatError::TooLarge { bytes } => write!(f, "flat: file would be {bytes} bytes (> 4 GiB)"),
            FlatError::Reload(e) => write!(f, "flat: reader rejected the file: {e}"),
            FlatError::ValueMismatch {
                name,
                index,
                expected_bits,
                found_bits,
            } => write!(
                f,
                "flat: `{name}`[{index}] read back as bits {found_bits:#x}, expected {expected_bits:#x}"
            ),
        }
    }
}

impl std::error::Error for FlatError {}

/// The size of a canonical file of the `family` for `ngf` filters in `dtype`, bytes (header
/// with the family's row table, tensor table, payloads each padded to a 16-byte boundary,
/// CRC), or `None` when it does not fit the format.
pub fn file_len(family: Family, ngf: u32, dtype: Dtype) -> Option<u64> {
    file_len_as(VERSION, family, ngf, dtype)
}

/// [`file_len`] of a file of format `version` (1.0, 1.1 or 1.2; 1.1 and 1.2 have the same
/// length).
pub fn file_len_as(version: Version, family: Family, ngf: u32, dtype: Dtype) -> Option<u64> {
    let spans = spans(version, family, ngf, dtype)?;
    let end = spans.last().map_or(table_end(version, family), |s| s.1);
    end.checked_add(CRC_LEN as u64)
}

/// Where each payload goes: `(start, end)` byte offsets in layout order.
fn spans(version: Version, family: Family, ngf: u32, dtype: Dtype) -> Option<Vec<(u64, u64)>> {
    let mut end = table_end(version, family);
    LAYOUT
        .iter()
        .map(|e| {
            let n = e.shape(ngf)?.numel()?;
            let start = format::align_up(end)?;
            end = start.checked_add(n.checked_mul(dtype.size() as u64)?)?;
            Some((start, end))
        })
        .collect()
}

fn header_len(version: Version, family: Family) -> usize {
    format::header_len_as(version, family.rows().len() as u32)
}

fn table_end(version: Version, family: Family) -> u64 {
    (header_len(version, family) + TENSOR_COUNT * ENTRY_LEN) as u64
}

/// The tensors in layout order, after checking that they are exactly the layout's for `ngf`.
fn in_layout_order(tensors: &[NamedTensor], ngf: u32) -> Result<Vec<&NamedTensor>, FlatError> {
    let mut slots: Vec<Option<&NamedTensor>> = vec![None; TENSOR_COUNT];
    for t in tensors {
        let i = layout::index_of(&t.name).ok_or_else(|| FlatError::UnknownTensor { name: t.name.clone() })?;
        if slots[i].is_some() {
            return Err(FlatError::DuplicateTensor { name: t.name.clone() });
        }
        let expected: Vec<usize> = LAYOUT[i]
            .shape(ngf)
            .ok_or(FlatError::Header(FormatError::BadHeader { field: "ngf" }))?
            .dims()
            .iter()
            .map(|&d| d as usize)
            .collect();
        if t.shape != expected {
            return Err(FlatError::ShapeMismatch {
                name: t.name.clone(),
                expected,
                found: t.shape.clone(),
            });
        }
        if t.data.len() != t.numel() {
            return Err(FlatError::DataLength {
                name: t.name.clone(),
                expected: t.numel(),
                found: t.data.len(),
            });
        }
        slots[i] = Some(t);
    }
    slots
        .into_iter()
        .zip(LAYOUT.iter())
        .map(|(s, e)| s.ok_or(FlatError::MissingTensor { name: e.name() }))
        .collect()
}

/// Writes a flat weight file: `header` (validated as the reader would), the `tensors` (exactly
/// NCSNv2's variables for `header.ngf`, by PyTorch `state_dict` name, in any order) stored as
/// `dtype`. f16 values are rounded once from f32, to nearest with ties to even.
///
/// Returns the whole file; its length is [`file_len`]`(header.ngf, dtype)`.
pub fn write(header: &Header, tensors: &[NamedTensor], dtype: Dtype) -> Result<Vec<u8>, FlatError> {
    write_as(format::version_for(header), header, tensors, dtype)
}

/// [`write()`] in format `version`: 1.2 (which a header with a window needs), 1.1, or 1.0 for
/// a ballistic model (a file re-exported stays byte for byte what it was; the reader reads
/// all three).
pub fn write_as(
    version: Version,
    header: &Header,
    tensors: &[NamedTensor],
    dtype: Dtype,
) -> Result<Vec<u8>, FlatError> {
    header.validate().map_err(FlatError::Header)?;
    let ordered = in_layout_order(tensors, header.ngf)?;
    let too_large = |bytes| FlatError::TooLarge { bytes };
    let spans = spans(version, header.family, header.ngf, dtype).ok_or(too_large(u64::MAX))?;
    let len = file_len_as(version, header.family, header.ngf, dtype).ok_or(too_large(u64::MAX))?;
    let len32 = u32::try_from(len).map_err(|_| too_large(len))?;

    let mut out = vec![0u8; len as usize];
    let hl = header_len(version, header.family);
    format::encode_header_as(header, dtype, TENSOR_COUNT as u32, len32, version, &mut out[..hl])
        .map_err(FlatError::Header)?;
    for (i, ((t, e), &(start, end))) in ordered.iter().zip(LAYOUT.iter()).zip(&spans).enumerate() {
        let shape = e.shape(header.ngf).ok_or(too_large(len))?;
        let mut eb = [0u8; ENTRY_LEN];
        // Offsets fit u32: every span ends before `len`, which does.
        format::encode_entry(dtype, &shape, start as u32, (end - start) as u32, &mut eb);
        out[hl + i * ENTRY_LEN..][..ENTRY_LEN].copy_from_slice(&eb);
        let payload = &mut out[start as usize..end as usize];
        let non_finite = |index: usize, value: f32| FlatError::NonFinite {
            name: t.name.clone(),
            index,
            value,
        };
        match dtype {
            Dtype::F32 => {
                for (j, (chunk, &v)) in payload.chunks_exact_mut(4).zip(&t.data).enumerate() {
                    if !v.is_finite() {
                        return Err(non_finite(j, v));
                    }
                    chunk.copy_from_slice(&v.to_le_bytes());
                }
            }
            Dtype::F16 => {
                for (j, (chunk, &v)) in payload.chunks_exact_mut(2).zip(&t.data).enumerate() {
                    let h = f16::from_f32(v);
                    if !h.is_finite() {
                        return Err(non_finite(j, v));
                    }
                    chunk.copy_from_slice(&h.to_le_bytes());
                }
            }
        }
    }
    let body = out.len() - CRC_LEN;
    let c = crc::crc32(&out[..body]);
    out[body..].copy_from_slice(&c.to_le_bytes());
    Ok(out)
}

/// A copy of some bytes at a 16-byte aligned address, as [`WeightsView::from_bytes`] needs
/// (a `Vec<u8>` read from a file promises alignment 1).
#[derive(Clone, Debug)]
pub struct AlignedBytes {
    buf: Vec<u8>,
    start: usize,
    len: usize,
}

impl AlignedBytes {
    /// Copies `bytes` to an aligned address (over-allocates 15 bytes and starts at the first
    /// aligned one: no unsafe code).
    pub fn copy_from(bytes: &[u8]) -> Self {
        let mut buf = vec![0u8; bytes.len() + format::ALIGN - 1];
        let start = buf.as_ptr().align_offset(format::ALIGN).min(format::ALIGN - 1);
        buf[start..start + bytes.len()].copy_from_slice(bytes);
        AlignedBytes {
            buf,
            start,
            len: bytes.len(),
        }
    }

    /// The bytes (16-byte aligned).
    pub fn as_slice(&self) -> &[u8] {
        &self.buf[self.start..self.start + self.len]
    }
}

/// What [`verify`] found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlatReport {
    /// The stored dtype.
    pub dtype: Dtype,
    /// The file length, bytes.
    pub bytes: usize,
    /// The file's CRC-32.
    pub crc32: u32,
    /// Tensors compared (153).
    pub tensors: usize,
    /// Values compared.
    pub values: usize,
    /// Values that read back bit-identical to the f32 input (all of them for f32; for f16 those
    /// that f16 represents exactly).
    pub exact: usize,
    /// The largest |read - input| over all values (0 for f32).
    pub max_abs_error: f32,
    /// The largest |read - input| / |input| over inputs in f16's normal range
    /// (|x| >= 2^-14, where the bound is 2^-11; below it f16 has absolute steps of 2^-24).
    pub max_rel_error: f32,
}

/// Reloads `bytes` through the `traj-core` reader (copied to an aligned buffer if needed) and
/// checks every value against `tensors`: f32 files bitwise equal, f16 files equal to
/// `f16::from_f32` of each input. Also checks that the header's `ngf` layout and the tensors
/// agree (the same checks as [`write()`]).
pub fn verify(bytes: &[u8], tensors: &[NamedTensor]) -> Result<FlatReport, FlatError> {
    let aligned;
    let bytes = if (bytes.as_ptr() as usize).is_multiple_of(format::ALIGN) {
        bytes
    } else {
        aligned = AlignedBytes::copy_from(bytes);
        aligned.as_slice()
    };
    let view = WeightsView::from_bytes(bytes).map_err(FlatError::Reload)?;
    let ordered = in_layout_order(tensors, view.header().ngf)?;
    let mut report = FlatReport {
        dtype: view.dtype(),
        bytes: view.len(),
        crc32: view.crc32(),
        tensors: 0,
        values: 0,
        exact: 0,
        max_abs_error: 0.0,
        max_rel_error: 0.0,
    };
    for (i, t) in ordered.iter().enumerate() {
        let read = view.tensor(i).ok_or(FlatError::Reload(FormatError::TableOutOfBounds))?;
        let mismatch = |index: usize, expected_bits: u32, found_bits: u32| FlatError::ValueMismatch {
            name: t.name.clone(),
            index,
            expected_bits,
            found_bits,
        };
        if read.len() != t.data.len() {
            return Err(FlatError::DataLength {
                name: t.name.clone(),
                expected: t.data.len(),
                found: read.len(),
            });
        }
        for (j, &want) in t.data.iter().enumerate() {
            let got = match read.data {
                TensorData::F32(d) => {
                    if d[j].to_bits() != want.to_bits() {
                        return Err(mismatch(j, want.to_bits(), d[j].to_bits()));
                    }
                    d[j]
                }
                TensorData::F16(d) => {
                    let rounded = f16::from_f32(want);
                    if d[j].to_bits() != rounded.to_bits() {
                        return Err(mismatch(j, u32::from(rounded.to_bits()), u32::from(d[j].to_bits())));
                    }
                    d[j].to_f32()
                }
            };
            if got.to_bits() == want.to_bits() {
                report.exact += 1;
            }
            let err = (got - want).abs();
            report.max_abs_error = report.max_abs_error.max(err);
            if want.abs() >= f16::MIN_POSITIVE.to_f32() {
                report.max_rel_error = report.max_rel_error.max(err / want.abs());
            }
        }
        report.tensors += 1;
        report.values += t.data.len();
    }
    Ok(report)
}

/// One line of [`size_report`]: the size of a file for `ngf` in `dtype`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SizeLine {
    /// The filter count.
    pub ngf: u32,
    /// The stored dtype.
    pub dtype: Dtype,
    /// Network parameters (`1811 f^2 + 141 f + 1`).
    pub params: u64,
    /// Payload bytes (params x dtype size).
    pub payload: u64,
    /// Whole file, bytes (payload + header + 153 x 32 table + padding + 4 CRC).
    pub file: u64,
}

/// File sizes of the `family` for each `ngf` in both dtypes (f16 first), or `None` for an
/// `ngf` the format cannot hold.
pub fn size_report(family: Family, ngfs: &[u32]) -> Option<Vec<SizeLine>> {
    let mut lines = Vec::new();
    for &ngf in ngfs {
        for dtype in [Dtype::F16, Dtype::F32] {
            let params = layout::param_count(ngf)?;
            lines.push(SizeLine {
                ngf,
                dtype,
                params,
                payload: params * dtype.size() as u64,
                file: file_len(family, ngf, dtype)?,
            });
        }
    }
    Some(lines)
}

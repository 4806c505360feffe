//! [`WeightsView`]: a validated, zero-copy view of a weight file.

use super::crc::crc32;
use super::error::FormatError;
use super::format::{self, ALIGN, CRC_LEN, Version};
use super::layout::{self, LAYOUT, TENSOR_COUNT};
use super::{Dtype, Header, Tensor, TensorData};

/// Checks 1-6 of `FORMAT.md`: a little-endian host, the magic (so that a buffer that is no
/// weight file at all, the empty one included, says so first), the buffer's alignment, and the
/// fixed fields of the first 32 bytes.
fn preamble(bytes: &[u8]) -> Result<format::Preamble, FormatError> {
    if cfg!(target_endian = "big") {
        return Err(FormatError::BigEndianHost);
    }
    match format::bytes_at::<8>(bytes, format::field::MAGIC) {
        None => {
            return Err(FormatError::Truncated {
                needed: 8,
                actual: bytes.len() as u64,
            });
        }
        Some(m) if m != format::MAGIC => return Err(FormatError::BadMagic),
        Some(_) => {}
    }
    let offset = (bytes.as_ptr() as usize % ALIGN) as u8;
    if offset != 0 {
        return Err(FormatError::Misaligned { offset });
    }
    format::read_preamble(bytes)
}

/// A weight file checked once by [`WeightsView::from_bytes`]; every accessor afterwards reads
/// in place, allocates nothing and cannot panic.
#[derive(Clone, Copy, Debug)]
pub struct WeightsView<'a> {
    bytes: &'a [u8],
    header: Header,
    dtype: Dtype,
    version: Version,
    header_len: usize,
    entry_len: usize,
    crc: u32,
}

impl<'a> WeightsView<'a> {
    /// Validates `bytes` as a whole weight file (exactly its length) and returns a view of it.
    ///
    /// The checks, in order (`FORMAT.md`, "What a reader checks"): a little-endian host;
    /// magic; the buffer 16-byte aligned; major version; endianness marker; header and entry
    /// lengths; file length against the buffer; the header fields; the tensor count; the table
    /// inside the file; per entry dtype, shape (against [`LAYOUT`] for the header's `ngf`),
    /// reserved bytes, byte length, bounds, alignment and order; the CRC-32; finite weights.
    /// Costs one pass over the file for the CRC and one over the weights.
    pub fn from_bytes(bytes: &'a [u8]) -> Result<Self, FormatError> {
        let pre = preamble(bytes)?;
        let file_len = u64::from(pre.file_len);
        let actual = bytes.len() as u64;
        if actual < file_len {
            return Err(FormatError::Truncated {
                needed: file_len,
                actual,
            });
        }
        if actual > file_len {
            return Err(FormatError::LengthMismatch {
                header: file_len,
                actual,
            });
        }
        let header_len = pre.header_len as usize;
        let entry_len = pre.entry_len as usize;
        if actual < u64::from(pre.header_len) + CRC_LEN as u64 {
            return Err(FormatError::BadHeader { field: "file_len" });
        }
        let (header, dtype) = format::decode_header(bytes, pre.version, header_len)?;
        if pre.tensor_count as usize != TENSOR_COUNT {
            return Err(FormatError::TensorCount {
                expected: TENSOR_COUNT as u32,
                found: pre.tensor_count,
            });
        }
        // u64: header_len and entry_len are u32, so this cannot overflow.
        let table_end = pre.header_len as u64 + TENSOR_COUNT as u64 * pre.entry_len as u64;
        let payload_end = file_len - CRC_LEN as u64;
        if table_end > payload_end {
            return Err(FormatError::TableOutOfBounds);
        }
        let same_minor = pre.version.fully_known();

        let mut prev_end = table_end;
        for (i, layout_entry) in LAYOUT.iter().enumerate() {
            let index = i as u16;
            let raw = format::read_entry(bytes, header_len + i * entry_len).ok_or(FormatError::TableOutOfBounds)?;
            if Dtype::from_code(raw.dtype) != Some(dtype) {
                return Err(FormatError::BadDtype { index });
            }
            let mismatch = FormatError::ShapeMismatch {
                index,
                name: layout_entry.name(),
            };
            let expected = layout_entry.shape(header.ngf).ok_or(mismatch)?;
            let mut expected_dims = [0u32; layout::MAX_RANK];
            expected_dims[..expected.rank()].copy_from_slice(expected.dims());
            if usize::from(raw.rank) != expected.rank() || raw.dims != expected_dims {
                return Err(mismatch);
            }
            if same_minor && !raw.reserved_zero {
                return Err(FormatError::BadTableEntry { index });
            }
            let numel = expected.numel().ok_or(mismatch)?;
            if numel.checked_mul(dtype.size() as u64) != Some(u64::from(raw.len)) {
                return Err(FormatError::TensorLength { index });
            }
            let start = u64::from(raw.offset);
            let end = start + u64::from(raw.len);
            if start < table_end || end > payload_end {
                return Err(FormatError::TensorOutOfBounds { index });
            }
            if !start.is_multiple_of(ALIGN as u64) {
                return Err(FormatError::TensorMisaligned { index });
            }
            if start < prev_end {
                return Err(FormatError::TensorOverlap { index });
            }
            prev_end = end;
        }

        let payload_end = payload_end as usize;
        let stored = format::u32_at(bytes, payload_end).ok_or(FormatError::TableOutOfBounds)?;
        let computed = crc32(bytes.get(..payload_end).ok_or(FormatError::TableOutOfBounds)?);
        if stored != computed {
            return Err(FormatError::CrcMismatch { stored, computed });
        }

        let view = WeightsView {
            bytes,
            header,
            dtype,
            version: pre.version,
            header_len,
            entry_len,
            crc: stored,
        };
        for index in 0..TENSOR_COUNT {
            // Every entry was checked above, so `tensor` finds each one.
            let t = view.tensor(index).ok_or(FormatError::TableOutOfBounds)?;
            let bad = match t.data {
                TensorData::F32(d) => d.iter().position(|v| !v.is_finite()),
                TensorData::F16(d) => d.iter().position(|v| !v.is_finite()),
            };
            if let Some(element) = bad {
                return Err(FormatError::NonFinite {
                    index: index as u16,
                    element: element as u32,
                });
            }
        }
        Ok(view)
    }

    /// Like [`from_bytes`](Self::from_bytes) for a buffer that may continue past the file (a
    /// flash partition): takes the length from the header and validates that prefix.
    pub fn from_prefix(bytes: &'a [u8]) -> Result<Self, FormatError> {
        let pre = preamble(bytes)?;
        let file = bytes.get(..pre.file_len as usize).ok_or(FormatError::Truncated {
            needed: u64::from(pre.file_len),
            actual: bytes.len() as u64,
        })?;
        Self::from_bytes(file)
    }

    /// The validated header.
    pub fn header(&self) -> &Header {
        &self.header
    }

    /// How the weights are stored.
    pub fn dtype(&self) -> Dtype {
        self.dtype
    }

    /// The file's format version.
    pub fn version(&self) -> Version {
        self.version
    }

    /// The file length, bytes (including the CRC).
    pub fn len(&self) -> usize {
        self.bytes.len()
    }

    /// Always false: a valid file holds at least a header.
    pub fn is_empty(&self) -> bool {
        self.bytes.is_empty()
    }

    /// The number of tensors ([`TENSOR_COUNT`]).
    pub fn tensor_count(&self) -> usize {
        TENSOR_COUNT
    }

    /// The stored (and verified) CRC-32 of everything before it.
    pub fn crc32(&self) -> u32 {
        self.crc
    }

    /// The whole file.
    pub fn as_bytes(&self) -> &'a [u8] {
        self.bytes
    }

    /// Tensor `index` of the table (the variable [`LAYOUT`]`[index]`), or `None` past the end.
    pub fn tensor(&self, index: usize) -> Option<Tensor<'a>> {
        let entry = LAYOUT.get(index)?;
        let raw = format::read_entry(
            self.bytes,
            self.header_len.checked_add(index.checked_mul(self.entry_len)?)?,
        )?;
        let start = raw.offset as usize;
        let payload = self.bytes.get(start..start.checked_add(raw.len as usize)?)?;
        let data = match self.dtype {
            Dtype::F32 => TensorData::F32(bytemuck::try_cast_slice(payload).ok()?),
            Dtype::F16 => TensorData::F16(bytemuck::try_cast_slice(payload).ok()?),
        };
        Some(Tensor {
            shape: entry.shape(self.header.ngf)?,
            data,
        })
    }

    /// The variable called `name` (a PyTorch `state_dict` name such as
    /// `res1.0.conv1.weight`), or `None` when NCSNv2 has no such variable.
    pub fn get(&self, name: &str) -> Option<Tensor<'a>> {
        self.tensor(layout::index_of(name)?)
    }

    /// Every variable in file order, with its name.
    pub fn tensors(&self) -> impl Iterator<Item = (&'static str, Tensor<'a>)> + '_ {
        LAYOUT
            .iter()
            .enumerate()
            .filter_map(|(i, e)| Some((e.name(), self.tensor(i)?)))
    }
}

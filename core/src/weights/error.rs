//! Why a byte buffer is not a valid weight file.

/// Why [`WeightsView::from_bytes`](super::WeightsView::from_bytes) rejected a buffer. Each
/// check of `FORMAT.md` has its own variant; indices are positions in the tensor table (and in
/// [`LAYOUT`](super::LAYOUT)).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum FormatError {
    /// This build runs on a big-endian target; the format is little-endian and read in place.
    BigEndianHost,
    /// The buffer does not start on a 16-byte boundary (embed files with
    /// [`include_weights!`](crate::include_weights)).
    Misaligned {
        /// The buffer's address modulo 16.
        offset: u8,
    },
    /// The buffer ends before the data it must hold (bytes).
    Truncated {
        /// How many bytes were needed.
        needed: u64,
        /// How many the buffer has.
        actual: u64,
    },
    /// The first 8 bytes are not the format's magic.
    BadMagic,
    /// The major version is not one this reader knows.
    UnsupportedVersion {
        /// The file's major version.
        major: u16,
        /// The file's minor version.
        minor: u16,
    },
    /// The endianness marker is byte-swapped: the file was written big-endian.
    WrongEndianness,
    /// A header field is out of its documented range.
    BadHeader {
        /// The field, as named in `FORMAT.md` (`"sigma_min"`, `"nodes"`, ...).
        field: &'static str,
    },
    /// The buffer is longer than the file length the header states.
    LengthMismatch {
        /// The header's file length (bytes).
        header: u64,
        /// The buffer's length (bytes).
        actual: u64,
    },
    /// The tensor count is not the architecture's.
    TensorCount {
        /// The count the architecture has.
        expected: u32,
        /// The count the header states.
        found: u32,
    },
    /// The tensor table does not fit between the header and the CRC.
    TableOutOfBounds,
    /// A table entry's dtype is unknown or differs from the header's.
    BadDtype {
        /// The table entry.
        index: u16,
    },
    /// A table entry's rank or dimensions differ from the layout for the header's `ngf`.
    ShapeMismatch {
        /// The table entry.
        index: u16,
        /// The variable the layout puts there.
        name: &'static str,
    },
    /// A table entry's reserved bytes are not zero.
    BadTableEntry {
        /// The table entry.
        index: u16,
    },
    /// A table entry's byte length is not its element count times the dtype size.
    TensorLength {
        /// The table entry.
        index: u16,
    },
    /// A tensor's payload reaches into the header, the table or the CRC, or past the end.
    TensorOutOfBounds {
        /// The table entry.
        index: u16,
    },
    /// A tensor's payload offset is not a multiple of 16.
    TensorMisaligned {
        /// The table entry.
        index: u16,
    },
    /// A tensor's payload starts before the previous one ends (payloads are in table order).
    TensorOverlap {
        /// The table entry.
        index: u16,
    },
    /// The CRC-32 over header, table and payload differs from the stored one.
    CrcMismatch {
        /// The CRC in the file.
        stored: u32,
        /// The CRC of the bytes.
        computed: u32,
    },
    /// A weight is NaN or infinite.
    NonFinite {
        /// The table entry.
        index: u16,
        /// The element within the tensor (row-major).
        element: u32,
    },
}

impl core::fmt::Display for FormatError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        use FormatError::*;
        match *self {
            BigEndianHost => f.write_str("weights: big-endian targets cannot read the format in place"),
            Misaligned { offset } => {
                write!(f, "weights: buffer is not 16-byte aligned (address mod 16 = {offset})")
            }
            Truncated { needed, actual } => {
                write!(f, "weights: truncated: need {needed} bytes, have {actual}")
            }
            BadMagic => f.write_str("weights: not a weight file (bad magic)"),
            UnsupportedVersion { major, minor } => {
                write!(f, "weights: unsupported format version {major}.{minor}")
            }
            WrongEndianness => f.write_str("weights: file is big-endian"),
            BadHeader { field } => write!(f, "weights: header field `{field}` out of range"),
            LengthMismatch { header, actual } => {
                write!(f, "weights: header says {header} bytes, buffer has {actual}")
            }
            TensorCount { expected, found } => {
                write!(f, "weights: {found} tensors, the architecture has {expected}")
            }
            TableOutOfBounds => f.write_str("weights: tensor table out of bounds"),
            BadDtype { index } => write!(f, "weights: tensor {index}: bad dtype"),
            ShapeMismatch { index, name } => {
                write!(f, "weights: tensor {index} ({name}): shape differs from the layout")
            }
            BadTableEntry { index } => write!(f, "weights: tensor {index}: reserved bytes set"),
            TensorLength { index } => write!(f, "weights: tensor {index}: byte length mismatch"),
            TensorOutOfBounds { index } => write!(f, "weights: tensor {index}: out of bounds"),
            TensorMisaligned { index } => write!(f, "weights: tensor {index}: offset not 16-aligned"),
            TensorOverlap { index } => write!(f, "weights: tensor {index}: overlaps the previous"),
            CrcMismatch { stored, computed } => {
                write!(
                    f,
                    "weights: CRC mismatch (stored {stored:#010x}, computed {computed:#010x})"
                )
            }
            NonFinite { index, element } => {
                write!(f, "weights: tensor {index} element {element} is not finite")
            }
        }
    }
}

impl core::error::Error for FormatError {}

//! The byte layout of a weight file (`FORMAT.md`): constants, field offsets, and the
//! little-endian encoding of the header and the table entries, shared by the reader here and
//! the writer in `traj-export` so that the layout is written down in one place.
//!
//! Internal (hidden from the docs): the reader ([`super::WeightsView`]) and the writer are the
//! public ways in; these offsets are not a stable API.
//!
//! ```text
//! 0            header_len            header_len + count * entry_len        file_len - 4
//! | header      | table (count entries) | pad | payload 0 | pad | payload 1 | ... | CRC-32 |
//! ```

use super::error::FormatError;
use super::layout::{MAX_RANK, Shape};
use super::{Architecture, Dtype, Header, MAX_NGF, Range, Scaling, Schedule, Window};
use crate::family::{Family, ROW_NAME_LEN, ROW_UNIT_LEN, RowSpec};

/// A format version. Readers reject an unknown `major` and accept any `minor` (a higher minor
/// only adds fields in space that older readers skip: reserved bytes, a longer header, longer
/// table entries).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Version {
    /// Incompatible changes.
    pub major: u16,
    /// Compatible additions.
    pub minor: u16,
}

/// The newest version this crate writes (1.2: the training window); it reads 1.0 to 1.2, and
/// any later 1.x. A header without a window is written as 1.1 ([`version_for`]).
pub const VERSION: Version = Version { major: 1, minor: 2 };

/// The version 1.1 (the problem family and the row table).
pub const VERSION_1_1: Version = Version { major: 1, minor: 1 };

/// The oldest version that holds every field of `h`: 1.2 with a window, else 1.1.
pub const fn version_for(h: &Header) -> Version {
    if h.window.is_some() { VERSION } else { VERSION_1_1 }
}

impl Version {
    /// Whether this reader knows every field of a file of this version (same major, minor at
    /// most ours): then reserved bytes must be zero and the header and entry lengths exact.
    pub const fn fully_known(self) -> bool {
        self.major == VERSION.major && self.minor <= VERSION.minor
    }

    /// The version a writer of this crate uses to rewrite a file of this version: the same
    /// (1.0 stays 1.0), or [`VERSION`] for a later minor this writer does not know.
    pub const fn min_known(self) -> Version {
        if self.fully_known() { self } else { VERSION }
    }
}

/// The first 8 bytes: a non-ASCII byte (catches 7-bit transfers), `TRJW`, CR LF (catches
/// newline translation) and SUB (stops `type` on DOS), as PNG does.
pub const MAGIC: [u8; 8] = *b"\x89TRJW\r\n\x1a";

/// Written as a little-endian u32; a big-endian writer's file shows it byte-swapped.
pub const ENDIAN_MARKER: u32 = 0x0A0B_0C0D;

/// Bytes of the header's fixed part (all of a 1.0 header; in 1.1 the row table follows it).
pub const FIXED_HEADER_LEN: usize = 256;

/// Bytes per row of the row table (1.1): name, unit, scale code, range index, reserved.
pub const ROW_ENTRY_LEN: usize = 24;

/// The header length of a 1.1 file with `rows` image rows: the fixed part and the row table,
/// rounded up to 16 bytes.
pub const fn header_len(rows: u32) -> usize {
    let n = FIXED_HEADER_LEN + ROW_ENTRY_LEN * rows as usize;
    n.div_ceil(ALIGN) * ALIGN
}

/// Bytes per table entry in version 1.0 (readers accept more from a higher minor).
pub const ENTRY_LEN: usize = 32;

/// Alignment of the buffer and of every payload, bytes (enough for f32, f16 and 128-bit SIMD
/// loads).
pub const ALIGN: usize = 16;

/// The trailing CRC-32, bytes.
pub const CRC_LEN: usize = 4;

/// Byte offsets of the header fields (all little-endian).
pub mod field {
    /// `[u8; 8]` [`MAGIC`](super::MAGIC).
    pub const MAGIC: usize = 0;
    /// u16 major version.
    pub const MAJOR: usize = 8;
    /// u16 minor version.
    pub const MINOR: usize = 10;
    /// u32 [`ENDIAN_MARKER`](super::ENDIAN_MARKER).
    pub const ENDIAN: usize = 12;
    /// u32 header length, bytes (multiple of 16; 256 in 1.0, [`header_len`](super::header_len)
    /// in 1.1).
    pub const HEADER_LEN: usize = 16;
    /// u32 table entry length, bytes (multiple of 4, >= 32).
    pub const ENTRY_LEN: usize = 20;
    /// u32 number of tensors (153 for NCSNv2).
    pub const TENSOR_COUNT: usize = 24;
    /// u32 file length including the CRC, bytes.
    pub const FILE_LEN: usize = 28;
    /// u16 architecture code (1: NCSNv2).
    pub const ARCHITECTURE: usize = 32;
    /// u16 dtype code of every tensor (1: f32, 2: f16).
    pub const DTYPE: usize = 34;
    /// u32 filter count ngf.
    pub const NGF: usize = 36;
    /// u32 image channels (1).
    pub const CHANNELS: usize = 40;
    /// u32 image rows (the family's row count).
    pub const ROWS: usize = 44;
    /// u32 image columns, the nodes n.
    pub const NODES: usize = 48;
    /// u32 noise levels L.
    pub const LEVELS: usize = 52;
    /// f64 sigma_1 (scaled units).
    pub const SIGMA_MAX: usize = 56;
    /// f64 sigma_L (scaled units).
    pub const SIGMA_MIN: usize = 64;
    /// f64 Langevin step scale epsilon.
    pub const EPS: usize = 72;
    /// u32 Langevin steps per level T.
    pub const STEPS_PER_LEVEL: usize = 80;
    /// u8 denoising step (0 or 1), then 3 reserved bytes.
    pub const DENOISE: usize = 84;
    /// f64 t_max, seconds.
    pub const T_MAX_S: usize = 88;
    /// 5 x (f64 min, f64 max): the family's scaling ranges (ballistic: t (s), x (km), y (km),
    /// vx (km/s), vy (km/s)).
    pub const RANGES: usize = 96;
    /// u64 training steps.
    pub const TRAIN_STEPS: usize = 176;
    /// u16 problem family (1.1; zero in 1.0, whose files are all ballistic planar).
    pub const FAMILY: usize = 184;
    /// Reserved (zero) from here to [`WINDOW`] (in 1.1: to
    /// [`FIXED_HEADER_LEN`](super::FIXED_HEADER_LEN)).
    pub const RESERVED: usize = 186;
    /// 4 x f64 (1.2): the training window, first and last departure (MJD2000), shortest and
    /// longest time of flight (s); all zero when not recorded.
    pub const WINDOW: usize = 192;
    /// Reserved (zero) from here to [`FIXED_HEADER_LEN`](super::FIXED_HEADER_LEN) (1.2).
    pub const RESERVED_1_2: usize = 224;
    /// The row table (1.1), one [`ROW_ENTRY_LEN`](super::ROW_ENTRY_LEN)-byte entry per image
    /// row.
    pub const ROW_TABLE: usize = 256;
}

/// Byte offsets within a row-table entry.
pub mod row {
    /// `[u8; 12]` ASCII name, NUL-padded.
    pub const NAME: usize = 0;
    /// `[u8; 8]` ASCII unit, NUL-padded.
    pub const UNIT: usize = 12;
    /// u8 scale code (0 zero, 1 time, 2 min-max).
    pub const SCALE: usize = 20;
    /// u8 range index (min-max rows; 0 otherwise).
    pub const RANGE: usize = 21;
    /// Reserved (zero) from here to [`ROW_ENTRY_LEN`](super::ROW_ENTRY_LEN).
    pub const RESERVED: usize = 22;
}

/// Byte offsets within a table entry (all little-endian).
pub mod entry {
    /// u16 dtype code (equal to the header's).
    pub const DTYPE: usize = 0;
    /// u16 rank (1..=4).
    pub const RANK: usize = 2;
    /// 4 x u32 dimensions, outermost first; those past the rank are 0.
    pub const DIMS: usize = 4;
    /// u32 payload offset from the start of the file (multiple of 16).
    pub const OFFSET: usize = 20;
    /// u32 payload length, bytes (elements x dtype size).
    pub const LEN: usize = 24;
    /// Reserved (zero) from here to [`ENTRY_LEN`](super::ENTRY_LEN).
    pub const RESERVED: usize = 28;
}

/// `x` rounded up to a multiple of [`ALIGN`], or `None` on overflow.
pub const fn align_up(x: u64) -> Option<u64> {
    match x.checked_add(ALIGN as u64 - 1) {
        Some(v) => Some(v & !(ALIGN as u64 - 1)),
        None => None,
    }
}

// --- little-endian field access (bounds-checked: never panics) ---------------------------

pub(crate) fn bytes_at<const N: usize>(b: &[u8], off: usize) -> Option<[u8; N]> {
    b.get(off..off.checked_add(N)?)?.try_into().ok()
}
pub(crate) fn u16_at(b: &[u8], off: usize) -> Option<u16> {
    bytes_at(b, off).map(u16::from_le_bytes)
}
pub(crate) fn u32_at(b: &[u8], off: usize) -> Option<u32> {
    bytes_at(b, off).map(u32::from_le_bytes)
}
pub(crate) fn u64_at(b: &[u8], off: usize) -> Option<u64> {
    bytes_at(b, off).map(u64::from_le_bytes)
}
pub(crate) fn f64_at(b: &[u8], off: usize) -> Option<f64> {
    bytes_at(b, off).map(f64::from_le_bytes)
}

fn put(out: &mut [u8], off: usize, v: &[u8]) {
    if let Some(dst) = out.get_mut(off..off + v.len()) {
        dst.copy_from_slice(v);
    }
}

// --- header ----------------------------------------------------------------------------

impl Header {
    /// Checks every field against its documented range (what the reader checks), so a writer
    /// can refuse to write a header no reader would accept.
    pub fn validate(&self) -> Result<(), FormatError> {
        let bad = |field| Err(FormatError::BadHeader { field });
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if self.ngf == 0 || self.ngf > MAX_NGF {
            return bad("ngf");
        }
        if self.channels != 1 {
            return bad("channels");
        }
        if self.rows as usize != self.family.rows().len() {
            return bad("rows");
        }
        if self.nodes < 2 || !self.nodes.is_multiple_of(2) {
            return bad("nodes");
        }
        let s = &self.schedule;
        if !pos(s.sigma_max) {
            return bad("sigma_max");
        }
        if !pos(s.sigma_min) || s.sigma_min >= s.sigma_max {
            return bad("sigma_min");
        }
        if s.levels < 2 {
            return bad("levels");
        }
        if s.steps_per_level == 0 {
            return bad("steps_per_level");
        }
        if !pos(s.eps) {
            return bad("eps");
        }
        if !pos(self.scaling.t_max_s) {
            return bad("t_max_s");
        }
        for r in &self.scaling.ranges {
            if !(r.min.is_finite() && r.max.is_finite() && r.max > r.min) {
                return bad("ranges");
            }
        }
        if self.window.is_some_and(|w| !w.is_valid()) {
            return bad("window");
        }
        Ok(())
    }
}

/// The row-table entry of `spec`.
fn encode_row(spec: &RowSpec) -> [u8; ROW_ENTRY_LEN] {
    let mut e = [0u8; ROW_ENTRY_LEN];
    let name = spec.name.as_bytes();
    let unit = spec.unit.as_bytes();
    put(&mut e, row::NAME, &name[..name.len().min(ROW_NAME_LEN)]);
    put(&mut e, row::UNIT, &unit[..unit.len().min(ROW_UNIT_LEN)]);
    e[row::SCALE] = spec.scale.code();
    e[row::RANGE] = spec.scale.range();
    e
}

/// Encodes a header of [`version_for`]`(h)` (the fixed part, with the window in 1.2, and the
/// family's row table) into `out`, which must be [`header_len`]`(h.rows)` bytes (fields at
/// [`field`], reserved bytes zeroed).
/// `tensor_count` and `file_len` (bytes, including the CRC) are the writer's; the CRC is not
/// part of the header. Checks `h` first ([`Header::validate`]); a buffer of another length is
/// `BadHeader { field: "header_len" }`.
pub fn encode_header(
    h: &Header,
    dtype: Dtype,
    tensor_count: u32,
    file_len: u32,
    out: &mut [u8],
) -> Result<(), FormatError> {
    encode_header_as(h, dtype, tensor_count, file_len, version_for(h), out)
}

/// The header length of a file of `version` with `rows` image rows: 256 in 1.0, else
/// [`header_len`].
pub const fn header_len_as(version: Version, rows: u32) -> usize {
    if version.minor == 0 {
        FIXED_HEADER_LEN
    } else {
        header_len(rows)
    }
}

/// [`encode_header`] for `version`: 1.2, 1.1 (no window: `BadHeader { field: "window" }` for a
/// header with one), or 1.0 (the 256-byte fixed part alone, no family field, no row table;
/// ballistic planar models only, `BadHeader { field: "family" }` otherwise), so that a file
/// re-exported stays byte for byte what it was. Other versions are `UnsupportedVersion`.
pub fn encode_header_as(
    h: &Header,
    dtype: Dtype,
    tensor_count: u32,
    file_len: u32,
    version: Version,
    out: &mut [u8],
) -> Result<(), FormatError> {
    if version.major != VERSION.major || version.minor > VERSION.minor {
        return Err(FormatError::UnsupportedVersion {
            major: version.major,
            minor: version.minor,
        });
    }
    h.validate()?;
    if version.minor == 0 && h.family != Family::BallisticPlanar {
        return Err(FormatError::BadHeader { field: "family" });
    }
    if version.minor < 2 && h.window.is_some() {
        return Err(FormatError::BadHeader { field: "window" });
    }
    let len = header_len_as(version, h.rows);
    if out.len() != len {
        return Err(FormatError::BadHeader { field: "header_len" });
    }
    out.fill(0);
    put(out, field::MAGIC, &MAGIC);
    put(out, field::MAJOR, &version.major.to_le_bytes());
    put(out, field::MINOR, &version.minor.to_le_bytes());
    put(out, field::ENDIAN, &ENDIAN_MARKER.to_le_bytes());
    put(out, field::HEADER_LEN, &(len as u32).to_le_bytes());
    put(out, field::ENTRY_LEN, &(ENTRY_LEN as u32).to_le_bytes());
    put(out, field::TENSOR_COUNT, &tensor_count.to_le_bytes());
    put(out, field::FILE_LEN, &file_len.to_le_bytes());
    put(out, field::ARCHITECTURE, &h.architecture.code().to_le_bytes());
    put(out, field::DTYPE, &dtype.code().to_le_bytes());
    put(out, field::NGF, &h.ngf.to_le_bytes());
    put(out, field::CHANNELS, &h.channels.to_le_bytes());
    put(out, field::ROWS, &h.rows.to_le_bytes());
    put(out, field::NODES, &h.nodes.to_le_bytes());
    put(out, field::LEVELS, &h.schedule.levels.to_le_bytes());
    put(out, field::SIGMA_MAX, &h.schedule.sigma_max.to_le_bytes());
    put(out, field::SIGMA_MIN, &h.schedule.sigma_min.to_le_bytes());
    put(out, field::EPS, &h.schedule.eps.to_le_bytes());
    put(out, field::STEPS_PER_LEVEL, &h.schedule.steps_per_level.to_le_bytes());
    put(out, field::DENOISE, &[u8::from(h.schedule.denoise)]);
    put(out, field::T_MAX_S, &h.scaling.t_max_s.to_le_bytes());
    for (i, r) in h.scaling.ranges.iter().enumerate() {
        put(out, field::RANGES + 16 * i, &r.min.to_le_bytes());
        put(out, field::RANGES + 16 * i + 8, &r.max.to_le_bytes());
    }
    put(out, field::TRAIN_STEPS, &h.train_steps.to_le_bytes());
    if version.minor >= 1 {
        put(out, field::FAMILY, &h.family.code().to_le_bytes());
        for (i, spec) in h.family.rows().iter().enumerate() {
            put(out, field::ROW_TABLE + ROW_ENTRY_LEN * i, &encode_row(spec));
        }
    }
    if let Some(w) = h.window {
        let values = [w.depart_first_mjd2000, w.depart_last_mjd2000, w.tof_min_s, w.tof_max_s];
        for (i, v) in values.iter().enumerate() {
            put(out, field::WINDOW + 8 * i, &v.to_le_bytes());
        }
    }
    Ok(())
}

/// Encodes a table entry (the same in 1.0 and 1.1) into `out` (reserved bytes and unused dimensions zeroed).
pub fn encode_entry(dtype: Dtype, shape: &Shape, offset: u32, len: u32, out: &mut [u8; ENTRY_LEN]) {
    out.fill(0);
    put(out, entry::DTYPE, &dtype.code().to_le_bytes());
    put(out, entry::RANK, &(shape.rank() as u16).to_le_bytes());
    for (i, d) in shape.dims().iter().enumerate() {
        put(out, entry::DIMS + 4 * i, &d.to_le_bytes());
    }
    put(out, entry::OFFSET, &offset.to_le_bytes());
    put(out, entry::LEN, &len.to_le_bytes());
}

/// The fixed part of a header as read, before the checks that need the whole buffer.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Preamble {
    pub version: Version,
    pub header_len: u32,
    pub entry_len: u32,
    pub tensor_count: u32,
    pub file_len: u32,
}

/// Reads and checks the first 32 bytes: alignment aside, the checks a reader can make before
/// it knows the file length (`FORMAT.md`, reader checks 2-5).
pub(crate) fn read_preamble(b: &[u8]) -> Result<Preamble, FormatError> {
    let truncated = |needed: usize| FormatError::Truncated {
        needed: needed as u64,
        actual: b.len() as u64,
    };
    let magic: [u8; 8] = bytes_at(b, field::MAGIC).ok_or(truncated(8))?;
    if magic != MAGIC {
        return Err(FormatError::BadMagic);
    }
    let major = u16_at(b, field::MAJOR).ok_or(truncated(10))?;
    let minor = u16_at(b, field::MINOR).ok_or(truncated(12))?;
    if major != VERSION.major {
        return Err(FormatError::UnsupportedVersion { major, minor });
    }
    let marker = u32_at(b, field::ENDIAN).ok_or(truncated(16))?;
    if marker == ENDIAN_MARKER.swap_bytes() {
        return Err(FormatError::WrongEndianness);
    }
    if marker != ENDIAN_MARKER {
        return Err(FormatError::BadHeader { field: "endianness" });
    }
    let header_len = u32_at(b, field::HEADER_LEN).ok_or(truncated(20))?;
    let entry_len = u32_at(b, field::ENTRY_LEN).ok_or(truncated(24))?;
    let tensor_count = u32_at(b, field::TENSOR_COUNT).ok_or(truncated(28))?;
    let file_len = u32_at(b, field::FILE_LEN).ok_or(truncated(32))?;
    // A file of this reader's minor has exactly its sizes (a 1.1 header's length depends on
    // its rows and is checked with them); a higher minor may grow them.
    let same_minor = Version { major, minor }.fully_known();
    if (header_len as usize) < FIXED_HEADER_LEN
        || !(header_len as usize).is_multiple_of(ALIGN)
        || (minor == 0 && header_len as usize != FIXED_HEADER_LEN)
    {
        return Err(FormatError::BadHeader { field: "header_len" });
    }
    if (entry_len as usize) < ENTRY_LEN
        || !entry_len.is_multiple_of(4)
        || (same_minor && entry_len as usize != ENTRY_LEN)
    {
        return Err(FormatError::BadHeader { field: "entry_len" });
    }
    Ok(Preamble {
        version: Version { major, minor },
        header_len,
        entry_len,
        tensor_count,
        file_len,
    })
}

/// Decodes the model fields of a header of `header_len` bytes (the buffer holds at least that
/// many) and validates them ([`Header::validate`], the architecture, dtype and family codes,
/// the row table against the family's, reserved bytes).
pub(crate) fn decode_header(b: &[u8], version: Version, header_len: usize) -> Result<(Header, Dtype), FormatError> {
    let short = FormatError::Truncated {
        needed: header_len.max(FIXED_HEADER_LEN) as u64,
        actual: b.len() as u64,
    };
    let u16f = |o| u16_at(b, o).ok_or(short);
    let u32f = |o| u32_at(b, o).ok_or(short);
    let f64f = |o| f64_at(b, o).ok_or(short);
    let architecture =
        Architecture::from_code(u16f(field::ARCHITECTURE)?).ok_or(FormatError::BadHeader { field: "architecture" })?;
    let dtype = Dtype::from_code(u16f(field::DTYPE)?).ok_or(FormatError::BadHeader { field: "dtype" })?;
    let denoise = match b.get(field::DENOISE) {
        Some(0) => false,
        Some(1) => true,
        Some(_) => return Err(FormatError::BadHeader { field: "denoise" }),
        None => return Err(short),
    };
    let mut ranges = [Range { min: 0.0, max: 0.0 }; 5];
    for (i, r) in ranges.iter_mut().enumerate() {
        r.min = f64f(field::RANGES + 16 * i)?;
        r.max = f64f(field::RANGES + 16 * i + 8)?;
    }
    // 1.0 files have no family field (its bytes were reserved): they are all ballistic.
    let family = if version.minor == 0 {
        Family::BallisticPlanar
    } else {
        Family::from_code(u16f(field::FAMILY)?).ok_or(FormatError::BadHeader { field: "family" })?
    };
    let header = Header {
        architecture,
        family,
        ngf: u32f(field::NGF)?,
        channels: u32f(field::CHANNELS)?,
        rows: u32f(field::ROWS)?,
        nodes: u32f(field::NODES)?,
        schedule: Schedule {
            sigma_max: f64f(field::SIGMA_MAX)?,
            sigma_min: f64f(field::SIGMA_MIN)?,
            levels: u32f(field::LEVELS)?,
            steps_per_level: u32f(field::STEPS_PER_LEVEL)?,
            eps: f64f(field::EPS)?,
            denoise,
        },
        scaling: Scaling {
            t_max_s: f64f(field::T_MAX_S)?,
            ranges,
        },
        train_steps: u64_at(b, field::TRAIN_STEPS).ok_or(short)?,
        window: None,
    };
    // 1.2 (and later) files may record the window; all zero means none.
    let mut header = header;
    if version.minor >= 2 {
        let w = Window {
            depart_first_mjd2000: f64f(field::WINDOW)?,
            depart_last_mjd2000: f64f(field::WINDOW + 8)?,
            tof_min_s: f64f(field::WINDOW + 16)?,
            tof_max_s: f64f(field::WINDOW + 24)?,
        };
        let zero = b
            .get(field::WINDOW..field::RESERVED_1_2)
            .is_none_or(|s| s.iter().all(|&x| x == 0));
        if !zero {
            header.window = Some(w);
        }
    }
    header.validate()?;
    // Reserved bytes are zero in files of this reader's minor; a higher minor may use them.
    if version.fully_known() {
        let (tail, end) = match version.minor {
            0 => (field::FAMILY, FIXED_HEADER_LEN),
            1 => (field::RESERVED, FIXED_HEADER_LEN),
            _ => (field::RESERVED, field::WINDOW),
        };
        let after_window = if version.minor >= 2 {
            field::RESERVED_1_2..FIXED_HEADER_LEN
        } else {
            FIXED_HEADER_LEN..FIXED_HEADER_LEN
        };
        let reserved = [field::DENOISE + 1..field::T_MAX_S, tail..end, after_window];
        for r in reserved {
            if b.get(r).is_none_or(|s| s.iter().any(|&x| x != 0)) {
                return Err(FormatError::BadHeader { field: "reserved" });
            }
        }
    }
    if version.minor >= 1 {
        check_row_table(b, &header, version, header_len)?;
    }
    Ok((header, dtype))
}

/// The row table of a 1.1 (or later) header must be the family's, entry for entry; a 1.1
/// header ends right after it (rounded to 16 bytes), a later minor may grow its entries.
fn check_row_table(b: &[u8], header: &Header, version: Version, header_len: usize) -> Result<(), FormatError> {
    let bad = FormatError::BadHeader { field: "row table" };
    let rows = header.family.rows();
    if version.fully_known() && header_len != self::header_len(header.rows) {
        return Err(FormatError::BadHeader { field: "header_len" });
    }
    if header_len < self::header_len(header.rows) {
        return Err(FormatError::BadHeader { field: "header_len" });
    }
    for (i, spec) in rows.iter().enumerate() {
        let off = field::ROW_TABLE + ROW_ENTRY_LEN * i;
        let stored = b.get(off..off + ROW_ENTRY_LEN).ok_or(bad)?;
        let expected = encode_row(spec);
        let known = if version.fully_known() {
            ROW_ENTRY_LEN
        } else {
            row::RESERVED
        };
        if stored[..known] != expected[..known] {
            return Err(bad);
        }
    }
    let end = field::ROW_TABLE + ROW_ENTRY_LEN * rows.len();
    if version.fully_known() && b.get(end..header_len).is_none_or(|s| s.iter().any(|&x| x != 0)) {
        return Err(FormatError::BadHeader { field: "reserved" });
    }
    Ok(())
}

/// One table entry as read (no checks yet).
#[derive(Clone, Copy, Debug)]
pub(crate) struct RawEntry {
    pub dtype: u16,
    pub rank: u16,
    pub dims: [u32; MAX_RANK],
    pub offset: u32,
    pub len: u32,
    /// Whether the entry's reserved bytes (up to the 1.0 entry length) are all zero.
    pub reserved_zero: bool,
}

/// Reads the entry that starts at `off`, or `None` when it does not fit in `b`.
pub(crate) fn read_entry(b: &[u8], off: usize) -> Option<RawEntry> {
    let e = b.get(off..off.checked_add(ENTRY_LEN)?)?;
    let mut dims = [0u32; MAX_RANK];
    for (i, d) in dims.iter_mut().enumerate() {
        *d = u32_at(e, entry::DIMS + 4 * i)?;
    }
    Some(RawEntry {
        dtype: u16_at(e, entry::DTYPE)?,
        rank: u16_at(e, entry::RANK)?,
        dims,
        offset: u32_at(e, entry::OFFSET)?,
        len: u32_at(e, entry::LEN)?,
        reserved_zero: e.get(entry::RESERVED..ENTRY_LEN)?.iter().all(|&x| x == 0),
    })
}

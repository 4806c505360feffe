//! NumPy `.npy` files: little-endian, C order, dtypes `<f8`, `<f4` and `<i8`.
//!
//! Writes format 1.0 (2.0 only for a header too long for 1.0, as numpy does) byte for byte
//! as `numpy.save` 1.23+ does: the header dict
//! `{'descr': '<f8', 'fortran_order': False, 'shape': (26019, 5, 64), }`, the spaces numpy
//! reserves for growing the first axis, padding so the data start at a multiple of
//! 64 bytes, and a final `'\n'`. Writes are atomic ([`crate::atomic`]).
//!
//! Reads formats 1.0, 2.0 and 3.0. The header is checked against the file length before
//! anything is allocated for the data, so a corrupted shape cannot ask for terabytes, and
//! no input makes a reader panic: every fault is an [`NpyError`].
//!
//! Why not a crate: the well-kept `npyz` reads and writes the same files (each reads the
//! other's, with the data at the same offset), but it is slower in both directions on a
//! dataset-sized file, measured side by side in one run of
//! `cargo bench -p traj-host --bench parts -- npy` (the ratios are in `docs/benchmarks.md`).
//! Datasets and samples are the largest files the tool moves, so this module stays.
//!
//! ```no_run
//! # fn main() -> Result<(), traj_host::npy::NpyError> {
//! use std::path::Path;
//! use traj_host::npy;
//! // 2 trajectories x 5 rows x 3 nodes.
//! npy::write_f64(Path::new("x.npy"), &[2, 5, 3], &[0.0; 30])?;
//! let a = npy::read_f64(Path::new("x.npy"))?;
//! assert_eq!(a.shape, [2, 5, 3]);
//! # Ok(()) }
//! ```

use std::fmt;
use std::fs::File;
use std::io::{self, BufReader, Read, Write};
use std::path::Path;

use crate::atomic::write_atomic_with;

/// `\x93NUMPY`, the first six bytes of every `.npy` file.
pub const MAGIC: &[u8; 6] = b"\x93NUMPY";
/// Data start at a multiple of this many bytes (numpy's `ARRAY_ALIGN`).
const ALIGN: usize = 64;
/// Spaces numpy leaves for the first axis to grow to 21 digits (`GROWTH_AXIS_MAX_DIGITS`).
const GROWTH_DIGITS: usize = 21;
/// Longest header a reader accepts: 1 MiB (numpy's own default limit is 10,000 bytes).
const MAX_HEADER_BYTES: usize = 1 << 20;
/// Elements converted per chunk when encoding or decoding (1 MiB of `f64`): large enough
/// that buffered readers and writers pass chunks straight through.
const CHUNK_ELEMS: usize = 1 << 17;

/// Element types this module reads and writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dtype {
    /// `<f8`: IEEE 754 binary64, little-endian.
    F64,
    /// `<f4`: IEEE 754 binary32, little-endian.
    F32,
    /// `<i8`: two's-complement 64-bit integer, little-endian.
    I64,
}

impl Dtype {
    /// The numpy `descr` string, e.g. `"<f8"`.
    pub fn descr(self) -> &'static str {
        match self {
            Dtype::F64 => "<f8",
            Dtype::F32 => "<f4",
            Dtype::I64 => "<i8",
        }
    }

    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            Dtype::F64 | Dtype::I64 => 8,
            Dtype::F32 => 4,
        }
    }

    fn from_descr(descr: &str) -> Option<Self> {
        match descr {
            "<f8" => Some(Dtype::F64),
            "<f4" => Some(Dtype::F32),
            "<i8" => Some(Dtype::I64),
            _ => None,
        }
    }
}

impl fmt::Display for Dtype {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.descr())
    }
}

/// An n-dimensional array in C (row-major) order: `data.len()` is the product of `shape`
/// (1 for the 0-d shape `[]`).
#[derive(Debug, Clone, PartialEq)]
pub struct NpyArray<T> {
    /// Extent of each axis, outermost first.
    pub shape: Vec<usize>,
    /// Elements, last axis fastest.
    pub data: Vec<T>,
}

impl<T> NpyArray<T> {
    /// Number of elements.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// Whether the array has no elements (some axis is 0).
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
}

/// An array of whichever supported dtype the file held.
#[derive(Debug, Clone, PartialEq)]
pub enum NpyData {
    /// From a `<f8` file.
    F64(NpyArray<f64>),
    /// From a `<f4` file.
    F32(NpyArray<f32>),
    /// From a `<i8` file.
    I64(NpyArray<i64>),
}

impl NpyData {
    /// The stored dtype.
    pub fn dtype(&self) -> Dtype {
        match self {
            NpyData::F64(_) => Dtype::F64,
            NpyData::F32(_) => Dtype::F32,
            NpyData::I64(_) => Dtype::I64,
        }
    }

    /// As `f64`: `<f8` as is, `<f4` widened exactly. `<i8` is refused (it would round).
    pub fn into_f64(self) -> Result<NpyArray<f64>, NpyError> {
        match self {
            NpyData::F64(a) => Ok(a),
            NpyData::F32(a) => Ok(NpyArray {
                shape: a.shape,
                data: a.data.into_iter().map(f64::from).collect(),
            }),
            NpyData::I64(_) => Err(NpyError::WrongDtype {
                found: Dtype::I64,
                wanted: "<f8 or <f4",
            }),
        }
    }

    /// As `f32`: only `<f4` (narrowing `<f8` would lose precision silently).
    pub fn into_f32(self) -> Result<NpyArray<f32>, NpyError> {
        match self {
            NpyData::F32(a) => Ok(a),
            other => Err(NpyError::WrongDtype {
                found: other.dtype(),
                wanted: "<f4",
            }),
        }
    }

    /// As `i64`: only `<i8`.
    pub fn into_i64(self) -> Result<NpyArray<i64>, NpyError> {
        match self {
            NpyData::I64(a) => Ok(a),
            other => Err(NpyError::WrongDtype {
                found: other.dtype(),
                wanted: "<i8",
            }),
        }
    }
}

/// Why a `.npy` file could not be read or written.
#[derive(Debug)]
#[non_exhaustive]
pub enum NpyError {
    /// Opening, reading or writing the file failed.
    Io(io::Error),
    /// The file does not start with `\x93NUMPY`.
    BadMagic,
    /// A format version other than 1.0, 2.0 or 3.0.
    UnsupportedVersion {
        /// Major version byte.
        major: u8,
        /// Minor version byte.
        minor: u8,
    },
    /// A dtype this module does not handle, e.g. `>f8` or `|u1`; holds numpy's `descr`.
    UnsupportedDtype(String),
    /// A supported dtype, but not one the caller asked for (e.g. `read_f32` on `<f8`).
    WrongDtype {
        /// Dtype in the file.
        found: Dtype,
        /// What the caller accepts.
        wanted: &'static str,
    },
    /// `'fortran_order': True`: column-major data are not supported.
    FortranOrder,
    /// The header dict is not what numpy writes; says what was wrong.
    MalformedHeader(String),
    /// The file ends before the header does.
    TruncatedHeader,
    /// The data section is not `product(shape) * itemsize` bytes (a truncated file, most
    /// likely).
    DataLength {
        /// Bytes the shape and dtype call for.
        expected: u64,
        /// Bytes present after the header.
        found: u64,
    },
    /// Writing: `data.len()` is not the product of `shape`.
    ShapeMismatch {
        /// Shape asked for.
        shape: Vec<usize>,
        /// Elements given.
        len: usize,
    },
}

impl fmt::Display for NpyError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            NpyError::Io(e) => write!(f, "{e}"),
            NpyError::BadMagic => f.write_str("not a .npy file (no \\x93NUMPY magic)"),
            NpyError::UnsupportedVersion { major, minor } => {
                write!(f, "unsupported .npy format version {major}.{minor} (1.0, 2.0, 3.0 are)")
            }
            NpyError::UnsupportedDtype(d) => {
                write!(f, "unsupported npy dtype {d:?} (supported: '<f8', '<f4', '<i8')")
            }
            NpyError::WrongDtype { found, wanted } => {
                write!(f, "npy dtype is {found}, expected {wanted}")
            }
            NpyError::FortranOrder => f.write_str("npy array is in Fortran order (C order only)"),
            NpyError::MalformedHeader(why) => write!(f, "malformed npy header: {why}"),
            NpyError::TruncatedHeader => f.write_str("npy file ends inside its header"),
            NpyError::DataLength { expected, found } => write!(
                f,
                "npy data section is {found} bytes but the shape needs {expected} \
                 (truncated or corrupted file)"
            ),
            NpyError::ShapeMismatch { shape, len } => {
                write!(f, "shape {shape:?} does not hold {len} elements")
            }
        }
    }
}

impl std::error::Error for NpyError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            NpyError::Io(e) => Some(e),
            _ => None,
        }
    }
}

impl From<io::Error> for NpyError {
    fn from(e: io::Error) -> Self {
        NpyError::Io(e)
    }
}

/// A type stored as one of the supported dtypes. Sealed: implemented for `f64`, `f32`, `i64`.
pub trait Element: Copy + sealed::Sealed {
    /// Its dtype.
    const DTYPE: Dtype;
    /// Fills `out` (exactly `values.len() * size` bytes) with `values`, little-endian.
    #[doc(hidden)]
    fn encode_le(values: &[Self], out: &mut [u8]);
    /// Appends the elements whose little-endian bytes fill `bytes` to `out`.
    #[doc(hidden)]
    fn decode_le(bytes: &[u8], out: &mut Vec<Self>);
}

mod sealed {
    pub trait Sealed {}
    impl Sealed for f64 {}
    impl Sealed for f32 {}
    impl Sealed for i64 {}
}

macro_rules! element {
    ($t:ty, $d:expr, $n:literal) => {
        impl Element for $t {
            const DTYPE: Dtype = $d;
            fn encode_le(values: &[Self], out: &mut [u8]) {
                for (o, v) in out.as_chunks_mut::<$n>().0.iter_mut().zip(values) {
                    *o = v.to_le_bytes();
                }
            }
            fn decode_le(bytes: &[u8], out: &mut Vec<Self>) {
                let (whole, _) = bytes.as_chunks::<$n>();
                out.extend(whole.iter().map(|b| <$t>::from_le_bytes(*b)));
            }
        }
    };
}
element!(f64, Dtype::F64, 8);
element!(f32, Dtype::F32, 4);
element!(i64, Dtype::I64, 8);

// ---------------------------------------------------------------------------------------
// Writing
// ---------------------------------------------------------------------------------------

/// Writes `data` (C order, `product(shape)` values) as a `<f8` file, atomically.
pub fn write_f64(path: &Path, shape: &[usize], data: &[f64]) -> Result<(), NpyError> {
    write(path, shape, data)
}

/// Writes `data` (C order, `product(shape)` values) as a `<f4` file, atomically.
pub fn write_f32(path: &Path, shape: &[usize], data: &[f32]) -> Result<(), NpyError> {
    write(path, shape, data)
}

/// Writes `data` (C order, `product(shape)` values) as a `.npy` file of `T`'s dtype,
/// atomically.
pub fn write<T: Element>(path: &Path, shape: &[usize], data: &[T]) -> Result<(), NpyError> {
    let header = encode_header(T::DTYPE, shape, data.len())?;
    write_atomic_with(path, |w| {
        w.write_all(&header)?;
        write_body(w, data)
    })?;
    Ok(())
}

/// The whole file in memory, as [`write()`] would put it on disk.
pub fn to_bytes<T: Element>(shape: &[usize], data: &[T]) -> Result<Vec<u8>, NpyError> {
    let mut out = encode_header(T::DTYPE, shape, data.len())?;
    let start = out.len();
    out.resize(start + data.len() * T::DTYPE.size(), 0);
    T::encode_le(data, &mut out[start..]);
    Ok(out)
}

/// Converts in chunks so neither one syscall per value nor a second full-size copy.
fn write_body<T: Element, W: Write>(w: &mut W, data: &[T]) -> io::Result<()> {
    let size = T::DTYPE.size();
    let mut buf = vec![0u8; CHUNK_ELEMS.min(data.len()) * size];
    for chunk in data.chunks(CHUNK_ELEMS) {
        let bytes = &mut buf[..chunk.len() * size];
        T::encode_le(chunk, bytes);
        w.write_all(bytes)?;
    }
    Ok(())
}

/// Magic, version, header length and the padded header dict, exactly as numpy writes them.
fn encode_header(dtype: Dtype, shape: &[usize], len: usize) -> Result<Vec<u8>, NpyError> {
    if element_count(shape) != Some(len) {
        return Err(NpyError::ShapeMismatch {
            shape: shape.to_vec(),
            len,
        });
    }
    let mut dict = format!(
        "{{'descr': '{}', 'fortran_order': False, 'shape': {}, }}",
        dtype.descr(),
        shape_repr(shape)
    );
    if let Some(first) = shape.first() {
        let digits = first.to_string().len();
        dict.push_str(&" ".repeat(GROWTH_DIGITS.saturating_sub(digits)));
    }
    // Version 1.0 has a u16 header length; 2.0 a u32 (only for > 64 KiB headers).
    for (major, len_bytes) in [(1u8, 2usize), (2, 4)] {
        let unpadded = MAGIC.len() + 2 + len_bytes + dict.len() + 1; // + '\n'
        let pad = ALIGN - unpadded % ALIGN; // 1..=64, like numpy
        let header_len = dict.len() + pad + 1;
        let mut out = Vec::with_capacity(unpadded + pad);
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&[major, 0]);
        if major == 1 {
            match u16::try_from(header_len) {
                Ok(n) => out.extend_from_slice(&n.to_le_bytes()),
                Err(_) => continue,
            }
        } else {
            let n =
                u32::try_from(header_len).map_err(|_| NpyError::MalformedHeader("header longer than 4 GiB".into()))?;
            out.extend_from_slice(&n.to_le_bytes());
        }
        out.extend_from_slice(dict.as_bytes());
        out.resize(out.len() + pad, b' ');
        out.push(b'\n');
        return Ok(out);
    }
    Err(NpyError::MalformedHeader("header does not fit format 2.0".into()))
}

/// Python's `repr` of the shape tuple: `()`, `(5,)`, `(26019, 5, 64)`.
fn shape_repr(shape: &[usize]) -> String {
    match shape {
        [] => "()".to_owned(),
        [n] => format!("({n},)"),
        _ => {
            let dims: Vec<String> = shape.iter().map(usize::to_string).collect();
            format!("({})", dims.join(", "))
        }
    }
}

/// Product of the axes, `None` on overflow.
fn element_count(shape: &[usize]) -> Option<usize> {
    shape.iter().try_fold(1usize, |acc, &d| acc.checked_mul(d))
}

// ---------------------------------------------------------------------------------------
// Reading
// ---------------------------------------------------------------------------------------

/// What a `.npy` header says.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Header {
    /// Format version `(major, minor)`.
    pub version: (u8, u8),
    /// Element type.
    pub dtype: Dtype,
    /// Extent of each axis, outermost first.
    pub shape: Vec<usize>,
    /// Byte offset of the first element in the file.
    pub data_offset: usize,
}

impl Header {
    /// Bytes the data section must have, `None` if that overflows `u64`.
    pub fn data_bytes(&self) -> Option<u64> {
        let n = u64::try_from(element_count(&self.shape)?).ok()?;
        n.checked_mul(self.dtype.size() as u64)
    }
}

/// Reads a `<f8` or `<f4` file as `f64` (`<f4` widened exactly).
pub fn read_f64(path: &Path) -> Result<NpyArray<f64>, NpyError> {
    read(path)?.into_f64()
}

/// Reads a `<f4` file.
pub fn read_f32(path: &Path) -> Result<NpyArray<f32>, NpyError> {
    read(path)?.into_f32()
}

/// Reads a `<i8` file.
pub fn read_i64(path: &Path) -> Result<NpyArray<i64>, NpyError> {
    read(path)?.into_i64()
}

/// Reads a file of any supported dtype.
pub fn read(path: &Path) -> Result<NpyData, NpyError> {
    let open_err = |e: io::Error| NpyError::Io(io::Error::new(e.kind(), format!("{}: {e}", path.display())));
    let file = File::open(path).map_err(open_err)?;
    let file_len = file.metadata().map_err(open_err)?.len();
    read_from(BufReader::with_capacity(1 << 16, file), file_len)
}

/// Parses a whole file held in memory.
pub fn from_bytes(bytes: &[u8]) -> Result<NpyData, NpyError> {
    read_from(bytes, bytes.len() as u64)
}

/// Reads only the header of the file at `path`.
pub fn read_header(path: &Path) -> Result<Header, NpyError> {
    let file =
        File::open(path).map_err(|e| NpyError::Io(io::Error::new(e.kind(), format!("{}: {e}", path.display()))))?;
    parse_header(&mut BufReader::new(file))
}

/// `r` yields the whole file, `total_len` bytes long.
fn read_from<R: Read>(mut r: R, total_len: u64) -> Result<NpyData, NpyError> {
    let h = parse_header(&mut r)?;
    let expected = h
        .data_bytes()
        .ok_or_else(|| NpyError::MalformedHeader(format!("shape {:?} is too large", h.shape)))?;
    let found = total_len.saturating_sub(h.data_offset as u64);
    if expected != found {
        return Err(NpyError::DataLength { expected, found });
    }
    // `expected` fits the file, so this cannot overflow or over-allocate.
    let n = usize::try_from(expected / h.dtype.size() as u64)
        .map_err(|_| NpyError::MalformedHeader("array too large for this machine".into()))?;
    let shape = h.shape;
    Ok(match h.dtype {
        Dtype::F64 => NpyData::F64(NpyArray {
            shape,
            data: read_body(&mut r, n)?,
        }),
        Dtype::F32 => NpyData::F32(NpyArray {
            shape,
            data: read_body(&mut r, n)?,
        }),
        Dtype::I64 => NpyData::I64(NpyArray {
            shape,
            data: read_body(&mut r, n)?,
        }),
    })
}

/// Reads `n` elements, decoding a chunk at a time.
fn read_body<R: Read, T: Element>(r: &mut R, n: usize) -> Result<Vec<T>, NpyError> {
    let size = T::DTYPE.size();
    let mut out = Vec::with_capacity(n);
    let mut buf = vec![0u8; CHUNK_ELEMS.min(n) * size];
    let mut left = n;
    while left > 0 {
        let k = left.min(CHUNK_ELEMS);
        let bytes = &mut buf[..k * size];
        r.read_exact(bytes).map_err(|e| match e.kind() {
            // The length was checked, so this means the file shrank while being read.
            io::ErrorKind::UnexpectedEof => NpyError::DataLength {
                expected: (n * size) as u64,
                found: ((n - left) * size) as u64,
            },
            _ => NpyError::Io(e),
        })?;
        T::decode_le(bytes, &mut out);
        left -= k;
    }
    Ok(out)
}

/// Reads magic, version, header length and header dict; leaves `r` at the first element.
fn parse_header<R: Read>(r: &mut R) -> Result<Header, NpyError> {
    let mut pre = [0u8; 8];
    let got = read_up_to(r, &mut pre)?;
    let m = got.min(MAGIC.len());
    if pre[..m] != MAGIC[..m] || got == 0 {
        return Err(NpyError::BadMagic);
    }
    if got < pre.len() {
        return Err(NpyError::TruncatedHeader);
    }
    let version = (pre[6], pre[7]);
    let len_bytes = match version {
        (1, 0) => 2,
        (2, 0) | (3, 0) => 4,
        (major, minor) => return Err(NpyError::UnsupportedVersion { major, minor }),
    };
    let mut len_buf = [0u8; 4];
    if read_up_to(r, &mut len_buf[..len_bytes])? < len_bytes {
        return Err(NpyError::TruncatedHeader);
    }
    let header_len = u32::from_le_bytes(len_buf) as usize;
    if header_len > MAX_HEADER_BYTES {
        return Err(NpyError::MalformedHeader(format!(
            "header length {header_len} exceeds the {MAX_HEADER_BYTES}-byte limit"
        )));
    }
    let mut text = vec![0u8; header_len];
    if read_up_to(r, &mut text)? < header_len {
        return Err(NpyError::TruncatedHeader);
    }
    // 1.0 and 2.0 headers are latin-1 (in practice ASCII); 3.0 is UTF-8.
    let text =
        std::str::from_utf8(&text).map_err(|_| NpyError::MalformedHeader("header is not ASCII/UTF-8 text".into()))?;
    let (descr, fortran, shape) = parse_dict(text)?;
    let dtype = Dtype::from_descr(&descr).ok_or(NpyError::UnsupportedDtype(descr))?;
    if fortran {
        return Err(NpyError::FortranOrder);
    }
    Ok(Header {
        version,
        dtype,
        shape,
        data_offset: pre.len() + len_bytes + header_len,
    })
}

/// Fills as much of `buf` as the reader has; returns how many bytes that was.
fn read_up_to<R: Read>(r: &mut R, buf: &mut [u8]) -> Result<usize, NpyError> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(k) => got += k,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(NpyError::Io(e)),
        }
    }
    Ok(got)
}

/// A value in the header dict.
enum Value {
    Str(String),
    Bool(bool),
    Tuple(Vec<usize>),
    /// Anything else (e.g. a structured dtype's list), kept as source text.
    Other(String),
}

/// Parses `{'descr': ..., 'fortran_order': ..., 'shape': (...), }` followed by padding.
/// Keys may come in any order; each must appear exactly once and no other may.
fn parse_dict(text: &str) -> Result<(String, bool, Vec<usize>), NpyError> {
    let mut p = Parser {
        s: text.as_bytes(),
        i: 0,
    };
    let (mut descr, mut fortran, mut shape) = (None, None, None);
    p.expect(b'{')?;
    loop {
        p.skip_ws();
        if p.eat(b'}') {
            break;
        }
        let key = p.string()?;
        p.skip_ws();
        p.expect(b':')?;
        p.skip_ws();
        let value = p.value()?;
        let slot_taken = match (key.as_str(), value) {
            ("descr", Value::Str(s)) => descr.replace(s).is_some(),
            ("descr", Value::Other(s)) => return Err(NpyError::UnsupportedDtype(s)),
            ("fortran_order", Value::Bool(b)) => fortran.replace(b).is_some(),
            ("shape", Value::Tuple(t)) => shape.replace(t).is_some(),
            ("descr" | "fortran_order" | "shape", _) => {
                return Err(NpyError::MalformedHeader(format!("'{key}' has the wrong type")));
            }
            _ => return Err(NpyError::MalformedHeader(format!("unexpected key '{key}'"))),
        };
        if slot_taken {
            return Err(NpyError::MalformedHeader(format!("duplicate key '{key}'")));
        }
        p.skip_ws();
        if p.eat(b',') {
            continue;
        }
        p.skip_ws();
        p.expect(b'}')?;
        break;
    }
    p.skip_ws();
    if p.i != p.s.len() {
        return Err(NpyError::MalformedHeader("text after the header dict".into()));
    }
    let missing = |k: &str| NpyError::MalformedHeader(format!("missing key '{k}'"));
    Ok((
        descr.ok_or_else(|| missing("descr"))?,
        fortran.ok_or_else(|| missing("fortran_order"))?,
        shape.ok_or_else(|| missing("shape"))?,
    ))
}

/// A cursor over the header text; every method is bounds-checked.
struct Parser<'a> {
    s: &'a [u8],
    i: usize,
}

impl Parser<'_> {
    fn peek(&self) -> Option<u8> {
        self.s.get(self.i).copied()
    }

    fn skip_ws(&mut self) {
        while matches!(self.peek(), Some(b' ' | b'\t' | b'\n' | b'\r')) {
            self.i += 1;
        }
    }

    fn eat(&mut self, c: u8) -> bool {
        let hit = self.peek() == Some(c);
        if hit {
            self.i += 1;
        }
        hit
    }

    fn expect(&mut self, c: u8) -> Result<(), NpyError> {
        if self.eat(c) {
            Ok(())
        } else {
            Err(self.error(&format!("expected '{}'", c as char)))
        }
    }

    fn error(&self, what: &str) -> NpyError {
        NpyError::MalformedHeader(format!("{what} at byte {} of the header dict", self.i))
    }

    /// A quoted string without escapes: `'...'` or `"..."`.
    fn string(&mut self) -> Result<String, NpyError> {
        let q = match self.peek() {
            Some(q @ (b'\'' | b'"')) => q,
            _ => return Err(self.error("expected a quoted string")),
        };
        self.i += 1;
        let start = self.i;
        while let Some(c) = self.peek() {
            if c == q {
                let s = String::from_utf8_lossy(&self.s[start..self.i]).into_owned();
                self.i += 1;
                return Ok(s);
            }
            if c == b'\\' {
                return Err(self.error("escape sequence in string"));
            }
            self.i += 1;
        }
        Err(self.error("unterminated string"))
    }

    fn value(&mut self) -> Result<Value, NpyError> {
        match self.peek() {
            Some(b'\'' | b'"') => self.string().map(Value::Str),
            Some(b'(') => self.tuple().map(Value::Tuple),
            Some(b'[') => self.bracketed().map(Value::Other),
            Some(b'T' | b'F') => {
                let rest = &self.s[self.i..];
                if rest.starts_with(b"True") {
                    self.i += 4;
                    Ok(Value::Bool(true))
                } else if rest.starts_with(b"False") {
                    self.i += 5;
                    Ok(Value::Bool(false))
                } else {
                    Err(self.error("expected True or False"))
                }
            }
            _ => Err(self.error("expected a value")),
        }
    }

    /// `()`, `(5,)`, `(3, 4)` or `(3, 4,)`; Python 2's `3L` is accepted.
    fn tuple(&mut self) -> Result<Vec<usize>, NpyError> {
        self.expect(b'(')?;
        let mut dims = Vec::new();
        loop {
            self.skip_ws();
            if self.eat(b')') {
                break;
            }
            dims.push(self.uint()?);
            self.skip_ws();
            if self.eat(b',') {
                continue;
            }
            self.expect(b')')?;
            break;
        }
        Ok(dims)
    }

    fn uint(&mut self) -> Result<usize, NpyError> {
        let start = self.i;
        while matches!(self.peek(), Some(b'0'..=b'9')) {
            self.i += 1;
        }
        if start == self.i {
            return Err(self.error("expected a non-negative integer"));
        }
        let digits = std::str::from_utf8(&self.s[start..self.i]).unwrap_or("");
        let n = digits.parse().map_err(|_| self.error("axis length out of range"))?;
        self.eat(b'L');
        Ok(n)
    }

    /// A `[...]` value with nested brackets, returned as text.
    fn bracketed(&mut self) -> Result<String, NpyError> {
        let start = self.i;
        let mut depth = 0usize;
        while let Some(c) = self.peek() {
            self.i += 1;
            match c {
                b'[' => depth += 1,
                b']' => {
                    depth -= 1;
                    if depth == 0 {
                        return Ok(String::from_utf8_lossy(&self.s[start..self.i]).into_owned());
                    }
                }
                _ => {}
            }
        }
        Err(self.error("unterminated list"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::atomic::testutil::scratch_dir;
    use std::process::Command;

    fn ramp(n: usize) -> Vec<f64> {
        (0..n).map(|i| (i as f64) * 0.25 - 7.0 + (i as f64).sqrt()).collect()
    }

    #[test]
    fn header_matches_numpy_layout() {
        let b = to_bytes(&[26019, 5, 64], &vec![0.0f64; 26019 * 5 * 64]).unwrap();
        let h = parse_header(&mut &b[..]).unwrap();
        assert_eq!(h.data_offset % ALIGN, 0);
        assert_eq!(h.data_offset, 128);
        let text = std::str::from_utf8(&b[10..h.data_offset]).unwrap();
        assert!(
            text.starts_with("{'descr': '<f8', 'fortran_order': False, 'shape': (26019, 5, 64), }"),
            "{text}"
        );
        assert!(text.ends_with(" \n"));
        assert_eq!(&b[..8], b"\x93NUMPY\x01\x00");
        assert_eq!(u16::from_le_bytes([b[8], b[9]]) as usize, h.data_offset - 10);
    }

    #[test]
    fn shape_repr_is_pythons() {
        assert_eq!(shape_repr(&[]), "()");
        assert_eq!(shape_repr(&[5]), "(5,)");
        assert_eq!(shape_repr(&[2, 3]), "(2, 3)");
    }

    #[test]
    fn round_trips_f64_f32_i64_and_odd_shapes() {
        let d = scratch_dir("npy-rt");
        for shape in [vec![], vec![0], vec![7], vec![3, 5, 4], vec![2, 0, 3]] {
            let n: usize = shape.iter().product();
            let x = ramp(n);
            let p = d.join("a.npy");
            write_f64(&p, &shape, &x).unwrap();
            let a = read_f64(&p).unwrap();
            assert_eq!((a.shape.as_slice(), &a.data), (shape.as_slice(), &x));

            let x32: Vec<f32> = x.iter().map(|&v| v as f32).collect();
            write_f32(&p, &shape, &x32).unwrap();
            assert_eq!(read_f32(&p).unwrap().data, x32);
            // read_f64 widens <f4 exactly.
            let wide = read_f64(&p).unwrap();
            assert_eq!(wide.data, x32.iter().map(|&v| f64::from(v)).collect::<Vec<_>>());

            let xi: Vec<i64> = (0..n as i64).map(|i| i * 1_000_000_007 - 5).collect();
            write(&p, &shape, &xi).unwrap();
            assert_eq!(read_i64(&p).unwrap().data, xi);
        }
        std::fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn special_values_survive() {
        let x = [
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            -0.0,
            f64::MIN_POSITIVE / 4.0,
        ];
        let a = from_bytes(&to_bytes(&[5], &x).unwrap()).unwrap().into_f64().unwrap();
        let bits = |v: &[f64]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a.data), bits(&x));
    }

    #[test]
    fn wrong_dtype_is_refused_by_name() {
        let b = to_bytes(&[2], &[1.0f64, 2.0]).unwrap();
        let e = from_bytes(&b).unwrap().into_f32().unwrap_err();
        assert!(matches!(e, NpyError::WrongDtype { found: Dtype::F64, .. }), "{e}");
        let b = to_bytes(&[2], &[1i64, 2]).unwrap();
        assert!(from_bytes(&b).unwrap().into_f64().is_err());
    }

    #[test]
    fn shape_mismatch_on_write() {
        let d = scratch_dir("npy-sm");
        let e = write_f64(&d.join("a.npy"), &[2, 3], &[0.0; 5]).unwrap_err();
        assert!(matches!(e, NpyError::ShapeMismatch { len: 5, .. }), "{e}");
        assert!(!d.join("a.npy").exists());
        let e = to_bytes(&[usize::MAX, 3], &[0.0f64; 0]).unwrap_err();
        assert!(matches!(e, NpyError::ShapeMismatch { .. }));
        std::fs::remove_dir_all(d).unwrap();
    }

    /// A header with `dict` in place of numpy's, version 1.0, padded to 64.
    fn with_dict(dict: &str, data: &[u8]) -> Vec<u8> {
        let mut b = MAGIC.to_vec();
        b.extend_from_slice(&[1, 0]);
        let mut text = dict.as_bytes().to_vec();
        while !(10 + text.len() + 1).is_multiple_of(64) {
            text.push(b' ');
        }
        text.push(b'\n');
        b.extend_from_slice(&(text.len() as u16).to_le_bytes());
        b.extend_from_slice(&text);
        b.extend_from_slice(data);
        b
    }

    #[test]
    fn each_fault_has_its_error() {
        let ok = to_bytes(&[3], &[1.0f64, 2.0, 3.0]).unwrap();
        let err = |b: &[u8]| from_bytes(b).unwrap_err();

        assert!(matches!(err(b""), NpyError::BadMagic));
        assert!(matches!(err(b"PK\x03\x04 zip, not npy"), NpyError::BadMagic));
        assert!(matches!(err(&ok[..4]), NpyError::TruncatedHeader));
        assert!(matches!(err(&ok[..9]), NpyError::TruncatedHeader));
        assert!(matches!(err(&ok[..40]), NpyError::TruncatedHeader));
        assert!(matches!(
            err(&ok[..ok.len() - 1]),
            NpyError::DataLength {
                expected: 24,
                found: 23
            }
        ));
        let mut long = ok.clone();
        long.push(0);
        assert!(matches!(
            err(&long),
            NpyError::DataLength {
                expected: 24,
                found: 25
            }
        ));

        let mut v = ok.clone();
        v[6] = 4;
        assert!(matches!(err(&v), NpyError::UnsupportedVersion { major: 4, minor: 0 }));

        let e = err(&with_dict(
            "{'descr': '>f8', 'fortran_order': False, 'shape': (1,), }",
            &[0; 8],
        ));
        assert!(matches!(&e, NpyError::UnsupportedDtype(d) if d == ">f8"), "{e}");
        assert!(e.to_string().contains(">f8"));
        let e = err(&with_dict(
            "{'descr': [('a', '<f8')], 'fortran_order': False, 'shape': (1,), }",
            &[0; 8],
        ));
        assert!(matches!(e, NpyError::UnsupportedDtype(_)), "{e}");
        let e = err(&with_dict(
            "{'descr': '<f8', 'fortran_order': True, 'shape': (2, 2), }",
            &[0; 32],
        ));
        assert!(matches!(e, NpyError::FortranOrder), "{e}");

        for bad in [
            "",
            "{",
            "{'descr': '<f8', 'fortran_order': False}",
            "{'descr': '<f8', 'fortran_order': False, 'shape': (1,), 'x': 1}",
            "{'descr': '<f8', 'descr': '<f8', 'fortran_order': False, 'shape': (1,)}",
            "{'descr': '<f8', 'fortran_order': Maybe, 'shape': (1,)}",
            "{'descr': '<f8', 'fortran_order': False, 'shape': (-1,)}",
            "{'descr': '<f8', 'fortran_order': False, 'shape': (1,) junk",
            "{'descr': '<f8', 'fortran_order': False, 'shape': (1,)} junk",
            "{'descr': '<f8', 'fortran_order': False, 'shape': (99999999999999999999999,)}",
            "{'descr': '<f8', 'fortran_order': 'no', 'shape': (1,)}",
            "{'descr: '<f8'}",
        ] {
            let e = err(&with_dict(bad, &[0; 8]));
            assert!(matches!(e, NpyError::MalformedHeader(_)), "{bad:?} gave {e}");
        }
        // A huge shape is caught by the length check, before any allocation.
        let e = err(&with_dict(
            "{'descr': '<f8', 'fortran_order': False, 'shape': (1000000000000,)}",
            &[0; 8],
        ));
        assert!(matches!(e, NpyError::DataLength { .. }), "{e}");
        let e = err(&with_dict(
            "{'descr': '<f8', 'fortran_order': False, 'shape': (4294967296, 4294967296, 4294967296)}",
            &[0; 8],
        ));
        assert!(matches!(e, NpyError::MalformedHeader(_)), "{e}");
    }

    #[test]
    fn accepts_variants_numpy_could_write() {
        // Other key order, double quotes, Python 2 longs, no trailing comma, 2.0 and 3.0.
        let b = with_dict(
            r#"{"shape": (2L, 1), "fortran_order": False, "descr": "<f4"}"#,
            &[0, 0, 128, 63, 0, 0, 0, 64],
        );
        let a = from_bytes(&b).unwrap().into_f64().unwrap();
        assert_eq!((a.shape, a.data), (vec![2, 1], vec![1.0, 2.0]));

        let v1 = to_bytes(&[2], &[1.5f64, -2.5]).unwrap();
        for major in [2u8, 3] {
            let mut v = MAGIC.to_vec();
            v.extend_from_slice(&[major, 0]);
            v.extend_from_slice(&(u32::from(u16::from_le_bytes([v1[8], v1[9]]))).to_le_bytes());
            v.extend_from_slice(&v1[10..]);
            let a = from_bytes(&v).unwrap().into_f64().unwrap();
            assert_eq!(a.data, [1.5, -2.5]);
        }
    }

    #[test]
    fn never_panics_on_corrupted_or_truncated_input() {
        let good = to_bytes(&[4, 3], &ramp(12)).unwrap();
        // Every truncation.
        for n in 0..good.len() {
            assert!(from_bytes(&good[..n]).is_err(), "prefix {n} accepted");
        }
        // Every single-byte corruption with a few values, plus a cheap xorshift fuzz.
        for i in 0..good.len() {
            for v in [0u8, b' ', b'(', b'\'', b',', b'}', 0xff, b'9'] {
                let mut b = good.clone();
                b[i] = v;
                let _ = from_bytes(&b);
            }
        }
        let mut s = 0x9e37_79b9_7f4a_7c15u64;
        for _ in 0..20_000 {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            let mut b = good.clone();
            for k in 0..(s % 4 + 1) {
                let i = ((s >> (8 * k)) as usize) % b.len();
                b[i] = (s >> (8 * k + 3)) as u8;
            }
            b.truncate(b.len() - (s >> 40) as usize % 8);
            let _ = from_bytes(&b);
        }
    }

    #[test]
    fn file_errors_name_the_path() {
        let e = read_f64(Path::new("/nonexistent/dir/x.npy")).unwrap_err();
        assert!(matches!(e, NpyError::Io(_)));
        assert!(e.to_string().contains("/nonexistent/dir/x.npy"), "{e}");
    }

    #[test]
    fn header_can_be_read_alone() {
        let d = scratch_dir("npy-hdr");
        let p = d.join("a.npy");
        write_f32(&p, &[2, 3], &[0.0; 6]).unwrap();
        let h = read_header(&p).unwrap();
        assert_eq!(
            (h.version, h.dtype, h.shape, h.data_offset),
            ((1, 0), Dtype::F32, vec![2, 3], 128)
        );
        std::fs::remove_dir_all(d).unwrap();
    }

    /// A Python with numpy: `$TRAJ_NUMPY_PYTHON`, the workspace `.venv`, or `python3`.
    fn numpy_python() -> Option<String> {
        let venv = concat!(env!("CARGO_MANIFEST_DIR"), "/../.venv/bin/python");
        let candidates = std::env::var("TRAJ_NUMPY_PYTHON")
            .into_iter()
            .chain([venv.into(), "python3".into()]);
        candidates.into_iter().find(|py| {
            Command::new(py)
                .args(["-c", "import numpy"])
                .output()
                .is_ok_and(|o| o.status.success())
        })
    }

    /// Files written here load in numpy with the same values, numpy writes the same bytes,
    /// and numpy's own files (1.0, 2.0, <f4, <i8, Fortran, big-endian) read as they should.
    #[test]
    fn agrees_with_real_numpy() {
        let Some(py) = numpy_python() else {
            println!("skipped: numpy not available (set TRAJ_NUMPY_PYTHON to a python with numpy)");
            return;
        };
        let d = scratch_dir("npy-numpy");
        let shape = [7, 5, 3];
        write_f64(&d.join("rust_f8.npy"), &shape, &ramp(105)).unwrap();
        let r32: Vec<f32> = ramp(105).iter().map(|&v| v as f32).collect();
        write_f32(&d.join("rust_f4.npy"), &shape, &r32).unwrap();
        write_f64(&d.join("rust_1d.npy"), &[4], &ramp(4)).unwrap();
        write_f64(&d.join("rust_0d.npy"), &[], &ramp(1)).unwrap();
        let script = r#"
import sys, numpy as np
from numpy.lib import format as fmt
d = sys.argv[1]
def ramp(n):
    i = np.arange(n, dtype=np.float64)
    return i * 0.25 - 7.0 + np.sqrt(i)
for name, want in [("rust_f8", ramp(105).reshape(7, 5, 3)),
                   ("rust_f4", ramp(105).astype(np.float32).reshape(7, 5, 3)),
                   ("rust_1d", ramp(4)), ("rust_0d", ramp(1).reshape(()))]:
    a = np.load(f"{d}/{name}.npy")
    assert a.dtype == want.dtype and a.shape == want.shape, (name, a.dtype, a.shape)
    assert np.array_equal(a, want), name
    np.save(f"{d}/np_{name}.npy", want)
np.save(f"{d}/np_i8.npy", np.arange(-6, 6, dtype=np.int64).reshape(3, 4) * 123456789012)
with open(f"{d}/np_v2.npy", "wb") as f:
    fmt.write_array(f, ramp(6).reshape(2, 3), version=(2, 0))
np.save(f"{d}/np_fortran.npy", np.asfortranarray(ramp(6).reshape(2, 3)))
np.save(f"{d}/np_big.npy", ramp(3).astype(">f8"))
np.save(f"{d}/np_u1.npy", np.zeros(3, dtype=np.uint8))
print("numpy", np.__version__, "ok")
"#;
        let out = Command::new(&py)
            .args(["-c", script, d.to_str().unwrap()])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "numpy side failed:\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        println!("{}", String::from_utf8_lossy(&out.stdout).trim());

        for name in ["rust_f8", "rust_f4", "rust_1d", "rust_0d"] {
            let ours = std::fs::read(d.join(format!("{name}.npy"))).unwrap();
            let theirs = std::fs::read(d.join(format!("np_{name}.npy"))).unwrap();
            assert!(ours == theirs, "{name}: bytes differ from numpy.save");
        }
        let a = read_f64(&d.join("np_rust_f8.npy")).unwrap();
        assert_eq!((a.shape.as_slice(), a.data), (&shape[..], ramp(105)));
        let a = read_i64(&d.join("np_i8.npy")).unwrap();
        assert_eq!(a.shape, [3, 4]);
        assert_eq!(a.data, (-6..6).map(|i| i * 123_456_789_012).collect::<Vec<i64>>());
        let a = read_f64(&d.join("np_v2.npy")).unwrap();
        assert_eq!((a.shape, a.data), (vec![2, 3], ramp(6)));
        assert_eq!(read_header(&d.join("np_v2.npy")).unwrap().version, (2, 0));
        assert!(matches!(
            read_f64(&d.join("np_fortran.npy")),
            Err(NpyError::FortranOrder)
        ));
        assert!(matches!(read_f64(&d.join("np_big.npy")), Err(NpyError::UnsupportedDtype(s)) if s == ">f8"));
        assert!(matches!(read_f64(&d.join("np_u1.npy")), Err(NpyError::UnsupportedDtype(s)) if s == "|u1"));
        std::fs::remove_dir_all(d).unwrap();
    }
}

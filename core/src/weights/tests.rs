//! Reader tests on files built here with the shared encoders (the writer proper lives in
//! `traj-export`; `export/tests/flat.rs` checks that it produces the committed test file).

use super::format::{self, ALIGN, CRC_LEN, ENTRY_LEN, FIXED_HEADER_LEN, entry, field};
use super::*;
use proptest::prelude::*;

/// A header that passes every check (ngf 1, 4 nodes: a 9 KiB file in f16).
fn header(ngf: u32, nodes: u32) -> Header {
    Header {
        architecture: Architecture::Ncsnv2,
        family: Family::BallisticPlanar,
        ngf,
        channels: 1,
        rows: 6,
        nodes,
        schedule: Schedule {
            sigma_max: 10.0,
            sigma_min: 0.01,
            levels: 232,
            steps_per_level: 5,
            eps: 6.2e-6,
            denoise: true,
        },
        scaling: Scaling {
            t_max_s: 4.0e7,
            ranges: [
                Range { min: 0.0, max: 4.0e7 },
                Range {
                    min: -2.5e8,
                    max: 2.5e8,
                },
                Range {
                    min: -2.4e8,
                    max: 2.6e8,
                },
                Range { min: -35.0, max: 35.0 },
                Range { min: -34.0, max: 36.0 },
            ],
        },
        train_steps: 20_000,
        window: None,
    }
}

/// A deterministic value in [-1, 1) for element `j` of tensor `i`, exact in f16 half the time.
fn value(i: usize, j: usize) -> f32 {
    let mut z = (i as u64) << 32 | j as u64;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 40) as f32 / (1u64 << 23) as f32 - 1.0
}

/// Header bytes of the test files: a 1.1 ballistic header (fixed part and six-row table).
fn hl() -> usize {
    format::header_len(6)
}

/// Builds a canonical file: header, table, payloads packed at the next 16-byte boundary, CRC.
fn build(h: &Header, dtype: Dtype) -> Vec<u8> {
    build_as(h, dtype, format::version_for(h))
}

/// [`build`] for version 1.0 (no family field, no row table: a 256-byte header) or 1.1.
fn build_as(h: &Header, dtype: Dtype, version: Version) -> Vec<u8> {
    let mut hb = vec![0u8; format::header_len_as(version, h.rows)];
    format::encode_header_as(h, dtype, TENSOR_COUNT as u32, 0, version, &mut hb).unwrap();
    let header_len = hb.len();
    let table_end = (header_len + TENSOR_COUNT * ENTRY_LEN) as u64;
    let mut spans = Vec::new();
    let mut end = table_end;
    for e in LAYOUT.iter() {
        let n = e.shape(h.ngf).unwrap().numel().unwrap();
        let start = format::align_up(end).unwrap();
        end = start + n * dtype.size() as u64;
        spans.push((start, end));
    }
    let file_len = end as usize + CRC_LEN;
    let mut out = vec![0u8; file_len];
    hb[field::FILE_LEN..][..4].copy_from_slice(&(file_len as u32).to_le_bytes());
    out[..header_len].copy_from_slice(&hb);
    for (i, (e, &(start, end))) in LAYOUT.iter().zip(&spans).enumerate() {
        let shape = e.shape(h.ngf).unwrap();
        let mut eb = [0u8; ENTRY_LEN];
        format::encode_entry(dtype, &shape, start as u32, (end - start) as u32, &mut eb);
        out[header_len + i * ENTRY_LEN..][..ENTRY_LEN].copy_from_slice(&eb);
        let payload = &mut out[start as usize..end as usize];
        for (j, chunk) in payload.chunks_exact_mut(dtype.size()).enumerate() {
            match dtype {
                Dtype::F32 => chunk.copy_from_slice(&value(i, j).to_le_bytes()),
                Dtype::F16 => chunk.copy_from_slice(&half::f16::from_f32(value(i, j)).to_le_bytes()),
            }
        }
    }
    reseal(&mut out);
    out
}

/// Rewrites the trailing CRC after an edit, so that a test reaches the check it targets.
fn reseal(file: &mut [u8]) {
    let n = file.len() - CRC_LEN;
    let c = crc::crc32(&file[..n]);
    file[n..].copy_from_slice(&c.to_le_bytes());
}

/// A 16-byte aligned copy of `bytes` (`u128` has alignment 16 on the test hosts).
struct Aligned {
    words: Vec<u128>,
    len: usize,
}

impl Aligned {
    fn new(bytes: &[u8]) -> Self {
        let mut words = vec![0u128; bytes.len().div_ceil(16) + 1];
        bytemuck::cast_slice_mut::<u128, u8>(&mut words)[..bytes.len()].copy_from_slice(bytes);
        Aligned {
            words,
            len: bytes.len(),
        }
    }
    fn bytes(&self) -> &[u8] {
        &bytemuck::cast_slice::<u128, u8>(&self.words)[..self.len]
    }
    fn bytes_mut(&mut self) -> &mut [u8] {
        &mut bytemuck::cast_slice_mut::<u128, u8>(&mut self.words)[..self.len]
    }
}

fn check(bytes: &[u8]) -> Result<WeightsView<'_>, FormatError> {
    WeightsView::from_bytes(bytes)
}

/// Applies `edit`, reseals the CRC and returns the reader's verdict.
fn edited(edit: impl FnOnce(&mut [u8])) -> Result<(), FormatError> {
    let mut buf = Aligned::new(&build(&header(1, 4), Dtype::F16));
    edit(buf.bytes_mut());
    reseal(buf.bytes_mut());
    check(buf.bytes()).map(|_| ())
}

fn entry_at(i: usize, off: usize) -> usize {
    hl() + i * ENTRY_LEN + off
}

#[test]
fn round_trip_f32_is_bitwise_and_f16_is_the_rounding() {
    for (ngf, nodes) in [(1, 2), (2, 8)] {
        let h = header(ngf, nodes);
        for dtype in [Dtype::F32, Dtype::F16] {
            let buf = Aligned::new(&build(&h, dtype));
            let v = check(buf.bytes()).unwrap();
            assert_eq!(*v.header(), h);
            assert_eq!(v.dtype(), dtype);
            assert_eq!(v.version(), format::VERSION_1_1);
            assert_eq!(v.len(), buf.bytes().len());
            assert_eq!(v.as_bytes().as_ptr(), buf.bytes().as_ptr(), "zero copy");
            assert_eq!(
                v.crc32(),
                u32::from_le_bytes(buf.bytes()[v.len() - 4..].try_into().unwrap())
            );
            let mut count = 0;
            for (i, (name, t)) in v.tensors().enumerate() {
                assert_eq!(v.get(name), Some(t));
                assert_eq!(t.shape, LAYOUT[i].shape(ngf).unwrap());
                assert_eq!(t.len() as u64, t.shape.numel().unwrap());
                assert_eq!(t.dtype(), dtype);
                let mut wide = vec![0f32; t.len()];
                t.widen_into(&mut wide).unwrap();
                for (j, &w) in wide.iter().enumerate() {
                    let want = match dtype {
                        Dtype::F32 => value(i, j),
                        Dtype::F16 => half::f16::from_f32(value(i, j)).to_f32(),
                    };
                    assert_eq!(w.to_bits(), want.to_bits(), "{name}[{j}]");
                    assert_eq!(t.get(j), Some(w));
                }
                assert_eq!(t.get(t.len()), None);
                assert!(t.widen_into(&mut vec![0f32; t.len() + 1]).is_err());
                count += 1;
            }
            assert_eq!(count, TENSOR_COUNT);
            assert_eq!(v.tensor(TENSOR_COUNT), None);
            assert_eq!(v.get("res1.0.conv3.weight"), None);
            let w = v.get("refine2.adapt_convs.1.2_1_conv.weight").unwrap();
            assert_eq!(w.shape.dims(), &[2 * ngf, 2 * ngf, 3, 3]);
        }
    }
}

#[test]
fn sizes_are_header_table_padded_payload_and_crc() {
    let f16 = build(&header(8, 64), Dtype::F16);
    let f32 = build(&header(8, 64), Dtype::F32);
    let table = hl() + TENSOR_COUNT * ENTRY_LEN + CRC_LEN;
    assert!(f16.len() >= 117_033 * 2 + table && f16.len() < 117_033 * 2 + table + TENSOR_COUNT * ALIGN);
    assert!(f16.len() <= 240_000, "ngf 8 f16 is {} bytes", f16.len());
    assert!(f32.len() >= 117_033 * 4 + table && f32.len() < 117_033 * 4 + table + TENSOR_COUNT * ALIGN);
}

#[test]
fn schedule_sigmas_are_geometric() {
    let s = header(1, 4).schedule;
    assert!((s.sigma(0).unwrap() - 10.0).abs() < 1e-12);
    assert!((s.sigma(231).unwrap() - 0.01).abs() < 1e-15);
    let r = s.sigma(1).unwrap() / s.sigma(0).unwrap();
    assert!((s.sigma(101).unwrap() / s.sigma(100).unwrap() - r).abs() < 1e-12);
    assert_eq!(s.sigma(232), None);
}

#[test]
fn misaligned_buffer() {
    let file = build(&header(1, 4), Dtype::F16);
    let mut words = vec![0u128; file.len() / 16 + 2];
    let raw = bytemuck::cast_slice_mut::<u128, u8>(&mut words);
    raw[1..1 + file.len()].copy_from_slice(&file);
    assert_eq!(
        check(&raw[1..1 + file.len()]).unwrap_err(),
        FormatError::Misaligned { offset: 1 }
    );
    assert_eq!(
        WeightsView::from_prefix(&raw[1..]).unwrap_err(),
        FormatError::Misaligned { offset: 1 }
    );
    // No weight file at all says so first, whatever its address.
    assert_eq!(check(&[]).unwrap_err(), FormatError::Truncated { needed: 8, actual: 0 });
    assert_eq!(check(&raw[2..40]).unwrap_err(), FormatError::BadMagic);
}

#[test]
fn truncated_at_every_length() {
    let file = build(&header(1, 4), Dtype::F16);
    let buf = Aligned::new(&file);
    for n in 0..file.len() {
        let err = check(&buf.bytes()[..n]).unwrap_err();
        assert!(
            matches!(err, FormatError::Truncated { needed, actual } if actual == n as u64 && needed > actual),
            "{n}: {err:?}"
        );
        assert!(matches!(
            WeightsView::from_prefix(&buf.bytes()[..n]),
            Err(FormatError::Truncated { .. })
        ));
    }
}

#[test]
fn longer_buffer_is_a_length_mismatch_but_a_valid_prefix() {
    let mut file = build(&header(1, 4), Dtype::F32);
    let n = file.len();
    file.extend_from_slice(&[0xFF; 20]);
    let buf = Aligned::new(&file);
    assert_eq!(
        check(buf.bytes()).unwrap_err(),
        FormatError::LengthMismatch {
            header: n as u64,
            actual: n as u64 + 20
        }
    );
    assert_eq!(WeightsView::from_prefix(buf.bytes()).unwrap().len(), n);
}

#[test]
fn every_byte_flip_is_detected() {
    let file = build(&header(1, 4), Dtype::F16);
    let mut buf = Aligned::new(&file);
    assert!(check(buf.bytes()).is_ok());
    for i in 0..file.len() {
        buf.bytes_mut()[i] ^= 0xFF;
        assert!(check(buf.bytes()).is_err(), "flip of byte {i} accepted");
        buf.bytes_mut()[i] ^= 0xFF;
    }
    assert!(check(buf.bytes()).is_ok());
}

#[test]
fn every_bit_flip_is_detected() {
    for dtype in [Dtype::F16, Dtype::F32] {
        let file = build(&header(1, 2), dtype);
        let mut buf = Aligned::new(&file);
        for i in 0..file.len() * 8 {
            buf.bytes_mut()[i / 8] ^= 1 << (i % 8);
            assert!(check(buf.bytes()).is_err(), "flip of bit {i} accepted");
            buf.bytes_mut()[i / 8] ^= 1 << (i % 8);
        }
    }
}

#[test]
fn payload_flip_is_a_crc_mismatch() {
    let mut buf = Aligned::new(&build(&header(1, 4), Dtype::F32));
    let n = buf.bytes().len();
    buf.bytes_mut()[n - 100] ^= 0x01;
    assert!(
        matches!(check(buf.bytes()).unwrap_err(), FormatError::CrcMismatch { stored, computed } if stored != computed)
    );
    buf.bytes_mut()[n - 100] ^= 0x01;
    buf.bytes_mut()[n - 1] ^= 0x80; // the CRC itself
    assert!(matches!(
        check(buf.bytes()).unwrap_err(),
        FormatError::CrcMismatch { .. }
    ));
}

#[test]
fn magic_version_endianness() {
    assert_eq!(edited(|b| b[0] = b'P'), Err(FormatError::BadMagic));
    assert_eq!(edited(|b| b[7] ^= 0x20), Err(FormatError::BadMagic));
    assert_eq!(
        edited(|b| b[field::MAJOR..][..2].copy_from_slice(&2u16.to_le_bytes())),
        Err(FormatError::UnsupportedVersion { major: 2, minor: 1 })
    );
    assert_eq!(
        edited(|b| b[field::MAJOR..][..2].copy_from_slice(&0u16.to_le_bytes())),
        Err(FormatError::UnsupportedVersion { major: 0, minor: 1 })
    );
    assert_eq!(
        edited(|b| b[field::ENDIAN..][..4].reverse()),
        Err(FormatError::WrongEndianness)
    );
    assert_eq!(
        edited(|b| b[field::ENDIAN] = 0),
        Err(FormatError::BadHeader { field: "endianness" })
    );
}

#[test]
fn a_higher_minor_is_accepted_and_may_use_reserved_bytes() {
    let r = edited(|b| {
        b[field::MINOR..][..2].copy_from_slice(&7u16.to_le_bytes());
        b[field::RESERVED] = 0xAB;
        b[entry_at(3, entry::RESERVED)] = 0xCD;
    });
    assert_eq!(r, Ok(()));
    // The same bytes in a 1.0 file are an error.
    assert_eq!(
        edited(|b| b[field::RESERVED + 5] = 1),
        Err(FormatError::BadHeader { field: "reserved" })
    );
    assert_eq!(
        edited(|b| b[field::DENOISE + 1] = 1),
        Err(FormatError::BadHeader { field: "reserved" })
    );
    assert_eq!(
        edited(|b| b[entry_at(3, entry::RESERVED)] = 1),
        Err(FormatError::BadTableEntry { index: 3 })
    );
}

fn set_u32(b: &mut [u8], off: usize, v: u32) {
    b[off..off + 4].copy_from_slice(&v.to_le_bytes());
}
fn set_f64(b: &mut [u8], off: usize, v: f64) {
    b[off..off + 8].copy_from_slice(&v.to_le_bytes());
}

#[test]
fn header_fields_out_of_range() {
    let bad = |field| Err(FormatError::BadHeader { field });
    assert_eq!(edited(|b| set_u32(b, field::HEADER_LEN, 416)), bad("header_len"));
    assert_eq!(edited(|b| set_u32(b, field::HEADER_LEN, 272)), bad("header_len"));
    assert_eq!(edited(|b| set_u32(b, field::HEADER_LEN, 8)), bad("header_len"));
    assert_eq!(edited(|b| set_u32(b, field::ENTRY_LEN, 36)), bad("entry_len"));
    assert_eq!(edited(|b| b[field::ARCHITECTURE] = 2), bad("architecture"));
    assert_eq!(edited(|b| b[field::DTYPE] = 3), bad("dtype"));
    assert_eq!(edited(|b| set_u32(b, field::NGF, 0)), bad("ngf"));
    assert_eq!(edited(|b| set_u32(b, field::NGF, MAX_NGF + 1)), bad("ngf"));
    assert_eq!(edited(|b| set_u32(b, field::CHANNELS, 3)), bad("channels"));
    assert_eq!(edited(|b| set_u32(b, field::ROWS, 5)), bad("rows"));
    assert_eq!(edited(|b| set_u32(b, field::NODES, 5)), bad("nodes"));
    assert_eq!(edited(|b| set_u32(b, field::NODES, 0)), bad("nodes"));
    assert_eq!(edited(|b| set_u32(b, field::LEVELS, 1)), bad("levels"));
    assert_eq!(
        edited(|b| set_u32(b, field::STEPS_PER_LEVEL, 0)),
        bad("steps_per_level")
    );
    assert_eq!(edited(|b| set_f64(b, field::SIGMA_MAX, f64::NAN)), bad("sigma_max"));
    assert_eq!(
        edited(|b| set_f64(b, field::SIGMA_MAX, f64::INFINITY)),
        bad("sigma_max")
    );
    assert_eq!(edited(|b| set_f64(b, field::SIGMA_MIN, 0.0)), bad("sigma_min"));
    assert_eq!(edited(|b| set_f64(b, field::SIGMA_MIN, 10.0)), bad("sigma_min"));
    assert_eq!(edited(|b| set_f64(b, field::EPS, -1.0)), bad("eps"));
    assert_eq!(edited(|b| b[field::DENOISE] = 2), bad("denoise"));
    assert_eq!(edited(|b| set_f64(b, field::T_MAX_S, 0.0)), bad("t_max_s"));
    assert_eq!(edited(|b| set_f64(b, field::RANGES + 16 * 3 + 8, -35.0)), bad("ranges"));
    assert_eq!(
        edited(|b| set_f64(b, field::RANGES + 16 * 4, f64::NEG_INFINITY)),
        bad("ranges")
    );
    // train_steps is informational: any value is accepted.
    assert_eq!(edited(|b| b[field::TRAIN_STEPS..][..8].fill(0xFF)), Ok(()));
}

#[test]
fn file_length_field() {
    // Smaller than the real file: the buffer is longer than the file it claims to be.
    let r = edited(|b| set_u32(b, field::FILE_LEN, 300));
    assert!(
        matches!(r, Err(FormatError::LengthMismatch { header: 300, .. })),
        "{r:?}"
    );
    let r = edited(|b| set_u32(b, field::FILE_LEN, u32::MAX));
    assert!(
        matches!(r, Err(FormatError::Truncated { needed, .. }) if needed == u64::from(u32::MAX)),
        "{r:?}"
    );
    // A file that claims to be shorter than its own header.
    let mut b = build(&header(1, 4), Dtype::F16);
    b.truncate(100);
    set_u32(&mut b, field::FILE_LEN, 100);
    let buf = Aligned::new(&b);
    assert_eq!(
        check(buf.bytes()).unwrap_err(),
        FormatError::BadHeader { field: "file_len" }
    );
}

#[test]
fn tensor_count_and_table_bounds() {
    assert_eq!(
        edited(|b| set_u32(b, field::TENSOR_COUNT, 152)),
        Err(FormatError::TensorCount {
            expected: 153,
            found: 152
        })
    );
    // A higher minor with entries so long that the table leaves the file.
    let r = edited(|b| {
        b[field::MINOR] = 3;
        set_u32(b, field::ENTRY_LEN, 4096);
    });
    assert_eq!(r, Err(FormatError::TableOutOfBounds));
}

#[test]
fn shape_dtype_and_length_of_entries() {
    let idx = layout::index_of("res2.0.conv2.conv.weight").unwrap();
    let name = LAYOUT[idx].name();
    // The header says ngf 2, the table has ngf 1 shapes: entry 0 (begin_conv.bias [1]) is the
    // first to disagree.
    assert_eq!(
        edited(|b| set_u32(b, field::NGF, 2)),
        Err(FormatError::ShapeMismatch {
            index: 0,
            name: "begin_conv.bias"
        })
    );
    assert_eq!(
        edited(|b| set_u32(b, entry_at(idx, entry::DIMS + 4), 3)),
        Err(FormatError::ShapeMismatch {
            index: idx as u16,
            name
        })
    );
    assert_eq!(
        edited(|b| b[entry_at(idx, entry::RANK)] = 3),
        Err(FormatError::ShapeMismatch {
            index: idx as u16,
            name
        })
    );
    let bias = layout::index_of("res2.0.conv2.conv.bias").unwrap();
    assert_eq!(
        edited(|b| set_u32(b, entry_at(bias, entry::DIMS + 4), 1)),
        Err(FormatError::ShapeMismatch {
            index: bias as u16,
            name: "res2.0.conv2.conv.bias"
        }),
        "dimensions past the rank must be 0"
    );
    assert_eq!(
        edited(|b| b[entry_at(5, entry::DTYPE)] = 1),
        Err(FormatError::BadDtype { index: 5 })
    );
    assert_eq!(
        edited(|b| b[entry_at(5, entry::DTYPE)] = 9),
        Err(FormatError::BadDtype { index: 5 })
    );
    assert_eq!(
        edited(|b| b[entry_at(7, entry::LEN)] ^= 2),
        Err(FormatError::TensorLength { index: 7 })
    );
}

fn offset_of(b: &[u8], i: usize) -> u32 {
    u32::from_le_bytes(b[entry_at(i, entry::OFFSET)..][..4].try_into().unwrap())
}

#[test]
fn payload_placement() {
    assert_eq!(
        edited(|b| set_u32(b, entry_at(0, entry::OFFSET), 0)),
        Err(FormatError::TensorOutOfBounds { index: 0 })
    );
    assert_eq!(
        edited(|b| set_u32(
            b,
            entry_at(152, entry::OFFSET),
            format::align_up((b.len() - CRC_LEN) as u64).unwrap() as u32
        )),
        Err(FormatError::TensorOutOfBounds { index: 152 })
    );
    assert_eq!(
        edited(|b| set_u32(b, entry_at(152, entry::OFFSET), u32::MAX - 15)),
        Err(FormatError::TensorOutOfBounds { index: 152 })
    );
    assert_eq!(
        edited(|b| {
            let o = offset_of(b, 10);
            set_u32(b, entry_at(10, entry::OFFSET), o + 2);
        }),
        Err(FormatError::TensorMisaligned { index: 10 })
    );
    assert_eq!(
        edited(|b| {
            let o = offset_of(b, 10);
            set_u32(b, entry_at(11, entry::OFFSET), o);
        }),
        Err(FormatError::TensorOverlap { index: 11 })
    );
    // A gap between payloads is allowed (a later minor may align to more than 16 bytes):
    // insert 16 bytes before the last payload.
    let mut file = build(&header(1, 4), Dtype::F16);
    let last = TENSOR_COUNT - 1;
    let o = offset_of(&file, last);
    file.splice(o as usize..o as usize, [0u8; 16]);
    set_u32(&mut file, entry_at(last, entry::OFFSET), o + 16);
    let n = file.len() as u32;
    set_u32(&mut file, field::FILE_LEN, n);
    reseal(&mut file);
    let buf = Aligned::new(&file);
    let v = check(buf.bytes()).unwrap();
    assert_eq!(
        v.tensor(last).unwrap().get(0),
        Some(half::f16::from_f32(value(last, 0)).to_f32())
    );
}

#[test]
fn non_finite_weights() {
    let first = |b: &[u8]| offset_of(b, 3) as usize;
    assert_eq!(
        edited(|b| {
            let o = first(b) + 2 * 2;
            b[o..o + 2].copy_from_slice(&half::f16::NAN.to_le_bytes());
        }),
        Err(FormatError::NonFinite { index: 3, element: 2 })
    );
    let mut buf = Aligned::new(&build(&header(1, 4), Dtype::F32));
    let o = offset_of(buf.bytes(), 4) as usize;
    buf.bytes_mut()[o..o + 4].copy_from_slice(&f32::INFINITY.to_le_bytes());
    reseal(buf.bytes_mut());
    assert_eq!(
        check(buf.bytes()).unwrap_err(),
        FormatError::NonFinite { index: 4, element: 0 }
    );
}

#[test]
fn include_weights_aligns_a_committed_file() {
    static FILE: &[u8] = crate::include_weights!("testdata/ngf1-n4-f16.trajw");
    assert_eq!(FILE.as_ptr() as usize % ALIGN, 0);
    let v = check(FILE).unwrap();
    assert_eq!(v.header().ngf, 1);
    assert_eq!(v.header().nodes, 4);
    assert_eq!(v.dtype(), Dtype::F16);
    // The committed file is what `build` makes: same header, same values, same bytes.
    assert_eq!(FILE, &build(v.header(), Dtype::F16)[..]);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 4096, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..2048)) {
        let buf = Aligned::new(&bytes);
        prop_assert!(check(buf.bytes()).is_err());
        let _ = WeightsView::from_prefix(buf.bytes());
    }

    #[test]
    fn random_edits_of_a_valid_file_never_panic_and_are_caught(
        edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
        reseal_crc in any::<bool>(),
    ) {
        let file = build(&header(1, 2), Dtype::F16);
        let mut buf = Aligned::new(&file);
        for (at, v) in &edits {
            let i = at.index(file.len());
            buf.bytes_mut()[i] = *v;
        }
        if reseal_crc {
            reseal(buf.bytes_mut());
        }
        let changed = buf.bytes() != &file[..];
        match check(buf.bytes()) {
            Ok(v) => {
                // Only a resealed edit of something the checks allow (a weight, train_steps,
                // a gap) can pass; then every accessor still works.
                prop_assert!(reseal_crc || !changed);
                for i in 0..TENSOR_COUNT {
                    let t = v.tensor(i).unwrap();
                    let mut w = vec![0f32; t.len()];
                    t.widen_into(&mut w).unwrap();
                }
            }
            Err(_) => prop_assert!(changed),
        }
    }
}

/// The committed test file and the fuzz seed corpus are what `build` makes (run with
/// `TRAJ_REGEN_TESTDATA=1` to rewrite them after a format change; `export/tests/flat.rs`
/// checks that the writer makes the same test file).
#[test]
fn committed_test_files_are_current() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let small = build(&header(1, 2), Dtype::F16);
    let mut minor = small.clone();
    minor[field::MINOR] = 3;
    minor[field::RESERVED] = 0x5A;
    reseal(&mut minor);
    let mut major = small.clone();
    major[field::MAJOR] = 2;
    let mut swapped = small.clone();
    swapped[field::ENDIAN..][..4].reverse();
    let v10 = Version { major: 1, minor: 0 };
    let mut files: Vec<(std::path::PathBuf, Vec<u8>)> = vec![
        (
            root.join("src/weights/testdata/ngf1-n4-f16.trajw"),
            build(&header(1, 4), Dtype::F16),
        ),
        (
            root.join("src/weights/testdata/ngf1-n4-f16-v1.0.trajw"),
            build_as(&header(1, 4), Dtype::F16, v10),
        ),
    ];
    let corpus = root.join("fuzz/corpus/from_bytes");
    let mut seed = |name: &str, bytes: Vec<u8>| files.push((corpus.join(name), bytes));
    seed("ngf1-n2-f16", small.clone());
    seed("ngf1-n2-f32", build(&header(1, 2), Dtype::F32));
    seed("ngf1-n2-f16-minor3", minor);
    seed("ngf1-n2-f16-major2", major);
    seed("ngf1-n2-f16-bigendian", swapped);
    seed("ngf1-n2-f16-v1.0", build_as(&header(1, 2), Dtype::F16, v10));
    seed("ngf1-n2-f16-low-thrust", build(&low_thrust_header(1, 2), Dtype::F16));
    let table_end = hl() + TENSOR_COUNT * ENTRY_LEN;
    for n in [
        16,
        32,
        FIXED_HEADER_LEN,
        hl(),
        table_end,
        small.len() - 4,
        small.len() - 1,
    ] {
        seed(&format!("ngf1-n2-f16-truncated-{n}"), small[..n].to_vec());
    }
    let regen = std::env::var_os("TRAJ_REGEN_TESTDATA").is_some();
    for (path, bytes) in &files {
        if regen {
            std::fs::create_dir_all(path.parent().unwrap()).unwrap();
            std::fs::write(path, bytes).unwrap();
        } else {
            let on_disk = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert!(
                on_disk == *bytes,
                "{} is stale: rerun with TRAJ_REGEN_TESTDATA=1",
                path.display()
            );
        }
    }
}

/// A low-thrust header (16 rows) that passes every check.
fn low_thrust_header(ngf: u32, nodes: u32) -> Header {
    let mut h = header(ngf, nodes);
    h.family = Family::LowThrust;
    h.rows = 16;
    h
}

#[test]
fn version_1_0_files_load_as_ballistic_and_keep_their_header() {
    let h = header(1, 4);
    let v10 = Version { major: 1, minor: 0 };
    let buf = Aligned::new(&build_as(&h, Dtype::F16, v10));
    let v = check(buf.bytes()).unwrap();
    assert_eq!(v.version(), v10);
    assert_eq!(*v.header(), h);
    assert_eq!(v.header().family, Family::BallisticPlanar);
    // Same tensors as the 1.1 file of the same header.
    let new = Aligned::new(&build(&h, Dtype::F16));
    let w = check(new.bytes()).unwrap();
    assert_eq!(w.version(), format::VERSION_1_1);
    for i in 0..TENSOR_COUNT {
        assert_eq!(v.tensor(i), w.tensor(i));
    }
    // In 1.0 the family bytes were reserved: they must be zero, and the header exactly 256.
    let mut b = build_as(&h, Dtype::F16, v10);
    b[field::FAMILY] = 2;
    reseal(&mut b);
    let buf = Aligned::new(&b);
    assert_eq!(
        check(buf.bytes()).unwrap_err(),
        FormatError::BadHeader { field: "reserved" }
    );
    let mut b = build_as(&h, Dtype::F16, v10);
    set_u32(&mut b, field::HEADER_LEN, hl() as u32);
    reseal(&mut b);
    let buf = Aligned::new(&b);
    assert_eq!(
        check(buf.bytes()).unwrap_err(),
        FormatError::BadHeader { field: "header_len" }
    );
    // The committed 1.0 file still loads.
    static OLD: &[u8] = crate::include_weights!("testdata/ngf1-n4-f16-v1.0.trajw");
    let v = check(OLD).unwrap();
    assert_eq!((v.version(), v.header().family), (v10, Family::BallisticPlanar));
}

#[test]
fn the_family_and_its_row_table_are_checked() {
    let bad = |field| Err(FormatError::BadHeader { field });
    assert_eq!(edited(|b| b[field::FAMILY] = 0), bad("family"));
    assert_eq!(edited(|b| b[field::FAMILY] = 3), bad("family"));
    // A low-thrust family code on a six-row image.
    assert_eq!(edited(|b| b[field::FAMILY] = 2), bad("rows"));
    // Any byte of the row table: a name, a unit, a scale code, a range index, reserved.
    let row = |i: usize, off: usize| field::ROW_TABLE + format::ROW_ENTRY_LEN * i + off;
    assert_eq!(edited(|b| b[row(1, format::row::NAME)] = b'q'), bad("row table"));
    assert_eq!(edited(|b| b[row(3, format::row::UNIT + 3)] = b'x'), bad("row table"));
    assert_eq!(edited(|b| b[row(5, format::row::SCALE)] = 2), bad("row table"));
    assert_eq!(edited(|b| b[row(2, format::row::RANGE)] = 1), bad("row table"));
    assert_eq!(edited(|b| b[row(0, format::row::RESERVED)] = 1), bad("row table"));
    // The last byte of the table (the header ends there: 24 bytes times an even row count
    // is a multiple of 16, so there is no padding).
    assert_eq!(hl(), field::ROW_TABLE + format::ROW_ENTRY_LEN * 6);
    assert_eq!(edited(|b| b[hl() - 1] = 1), bad("row table"));
    // A later minor may use the reserved bytes of a row entry.
    assert_eq!(
        edited(|b| {
            b[field::MINOR] = 3;
            b[row(0, format::row::RESERVED)] = 1;
        }),
        Ok(())
    );
}

#[test]
fn a_low_thrust_file_round_trips() {
    let h = low_thrust_header(1, 4);
    let bytes = build(&h, Dtype::F32);
    let buf = Aligned::new(&bytes);
    let v = check(buf.bytes()).unwrap();
    assert_eq!(*v.header(), h);
    assert_eq!(v.header().family.rows().len(), 16);
    assert_eq!(
        format::u32_at(&bytes, field::HEADER_LEN),
        Some(format::header_len(16) as u32)
    );
    // The row table names every row.
    let name = |i: usize| {
        let o = field::ROW_TABLE + format::ROW_ENTRY_LEN * i;
        let raw = &bytes[o..o + crate::family::ROW_NAME_LEN];
        std::str::from_utf8(raw).unwrap().trim_end_matches('\0').to_string()
    };
    assert_eq!(name(0), "t");
    assert_eq!(name(8), "lambda_rx");
    assert_eq!(name(15), "lambda0");
}

#[test]
fn version_1_0_is_written_for_ballistic_models_only() {
    let v10 = Version { major: 1, minor: 0 };
    let mut out = vec![0u8; FIXED_HEADER_LEN];
    let h = low_thrust_header(1, 4);
    assert_eq!(
        format::encode_header_as(&h, Dtype::F16, TENSOR_COUNT as u32, 0, v10, &mut out),
        Err(FormatError::BadHeader { field: "family" })
    );
    let later = Version { major: 1, minor: 3 };
    assert!(matches!(
        format::encode_header_as(&header(1, 4), Dtype::F16, TENSOR_COUNT as u32, 0, later, &mut out),
        Err(FormatError::UnsupportedVersion { major: 1, minor: 3 })
    ));
    assert_eq!(v10.min_known(), v10);
    assert_eq!(later.min_known(), VERSION);
}

#[test]
fn version_1_2_records_the_training_window() {
    let window = super::Window {
        depart_first_mjd2000: 1827.0,
        depart_last_mjd2000: 2556.0,
        tof_min_s: 250.0 * 86_400.0,
        tof_max_s: 500.0 * 86_400.0,
    };
    let mut h = low_thrust_header(1, 4);
    h.window = Some(window);
    assert_eq!(format::version_for(&h), VERSION);
    let buf = Aligned::new(&build(&h, Dtype::F16));
    let v = check(buf.bytes()).unwrap();
    assert_eq!(v.version(), Version { major: 1, minor: 2 });
    assert_eq!(v.header().window, Some(window));
    assert!(window.contains(2000.5, 400.0 * 86_400.0) && !window.contains(2600.0, 400.0 * 86_400.0));
    assert!(!window.contains(2000.5, 200.0 * 86_400.0));
    // Without a window the writer keeps 1.1, and a 1.1 file cannot carry one.
    let plain = low_thrust_header(1, 4);
    assert_eq!(format::version_for(&plain), format::VERSION_1_1);
    let mut out = vec![0u8; format::header_len(16)];
    assert_eq!(
        format::encode_header_as(&h, Dtype::F16, TENSOR_COUNT as u32, 0, format::VERSION_1_1, &mut out),
        Err(FormatError::BadHeader { field: "window" })
    );
    // A window that is not one is refused on both sides; bytes set in a 1.1 file's reserved
    // window field are refused by the reader.
    let mut bad = h;
    bad.window = Some(super::Window {
        tof_min_s: -1.0,
        ..window
    });
    assert_eq!(bad.validate(), Err(FormatError::BadHeader { field: "window" }));
    let mut v11 = build(&plain, Dtype::F16);
    v11[field::WINDOW] = 1;
    reseal(&mut v11);
    assert_eq!(
        check(Aligned::new(&v11).bytes()).unwrap_err(),
        FormatError::BadHeader { field: "reserved" }
    );
    let mut v12 = build(&h, Dtype::F16);
    v12[field::WINDOW..field::WINDOW + 8].copy_from_slice(&f64::NAN.to_le_bytes());
    reseal(&mut v12);
    assert_eq!(
        check(Aligned::new(&v12).bytes()).unwrap_err(),
        FormatError::BadHeader { field: "window" }
    );
}

#[test]
fn the_writer_refuses_a_header_no_reader_accepts() {
    let mut h = header(1, 4);
    h.rows = 16;
    let mut out = vec![0u8; format::header_len(16)];
    assert_eq!(
        format::encode_header(&h, Dtype::F16, TENSOR_COUNT as u32, 0, &mut out),
        Err(FormatError::BadHeader { field: "rows" })
    );
    let h = header(1, 4);
    let mut short = vec![0u8; FIXED_HEADER_LEN];
    assert_eq!(
        format::encode_header(&h, Dtype::F16, TENSOR_COUNT as u32, 0, &mut short),
        Err(FormatError::BadHeader { field: "header_len" })
    );
}

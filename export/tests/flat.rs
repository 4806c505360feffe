//! The flat writer: round trips through the `traj-core` reader for ngf 1, 8 and 16 in f32 and
//! f16, file sizes, and the writer's refusals.

use traj_core::weights::{Architecture, Family, Header, LAYOUT, Range, Scaling, Schedule, WeightsView, layout};
use traj_export::NamedTensor;
use traj_export::flat::{self, AlignedBytes, Dtype, FlatError};

/// SplitMix64: seeded pseudo-random numbers without a dependency.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Roughly what trained weights look like: mostly small, some near 1, a few tiny
    /// (f16 subnormals) and exact ties between f16 neighbours.
    fn weight(&mut self) -> f32 {
        let u = (self.next() >> 40) as f32 / (1u64 << 24) as f32; // [0, 1)
        match self.next() % 16 {
            0 => (u - 0.5) * 1e-6,                                             // f16 subnormal range
            1 => 1.0 + (2 * (self.next() % 1024) + 1) as f32 * 2f32.powi(-11), // ties at 2^-11
            2 => 0.0,
            _ => (u - 0.5) * 0.4,
        }
    }
}

fn header(ngf: u32, nodes: u32) -> Header {
    Header {
        family: Family::BallisticPlanar,
        architecture: Architecture::Ncsnv2,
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
        train_steps: 12_345,
        window: None,
    }
}

/// NCSNv2's variables for `ngf` with seeded values, in reverse layout order (the writer must
/// not depend on the order it is given).
fn tensors(ngf: u32, seed: u64) -> Vec<NamedTensor> {
    let mut rng = SplitMix(seed);
    let mut out: Vec<NamedTensor> = LAYOUT
        .iter()
        .map(|e| {
            let shape: Vec<usize> = e.shape(ngf).unwrap().dims().iter().map(|&d| d as usize).collect();
            let n = shape.iter().product();
            NamedTensor {
                name: e.name().to_string(),
                shape,
                data: (0..n).map(|_| rng.weight()).collect(),
            }
        })
        .collect();
    out.reverse();
    out
}

#[test]
fn round_trips_for_ngf_1_8_16() {
    for ngf in [1u32, 8, 16] {
        let ts = tensors(ngf, 0xC0FFEE + u64::from(ngf));
        let h = header(ngf, 64);
        for dtype in [Dtype::F32, Dtype::F16] {
            let bytes = flat::write(&h, &ts, dtype).unwrap();
            assert_eq!(
                bytes.len() as u64,
                flat::file_len(Family::BallisticPlanar, ngf, dtype).unwrap()
            );
            let report = flat::verify(&bytes, &ts).unwrap();
            let params = layout::param_count(ngf).unwrap() as usize;
            assert_eq!(report.values, params);
            assert_eq!(report.tensors, 153);
            assert_eq!(report.dtype, dtype);
            match dtype {
                Dtype::F32 => {
                    assert_eq!(report.exact, params);
                    assert_eq!(report.max_abs_error, 0.0);
                }
                Dtype::F16 => {
                    // Zeros are exact, most others not; rounding is at most half an ulp:
                    // 2^-11 relative in the normal range, so 2^-11 absolute below 2.
                    assert!(report.exact > 0 && report.exact < params, "{report:?}");
                    assert!(report.max_abs_error <= 2f32.powi(-11), "{report:?}");
                    assert!(report.max_rel_error <= 2f32.powi(-11), "{report:?}");
                }
            }
            // The reader sees the header and the values directly.
            let aligned = AlignedBytes::copy_from(&bytes);
            let view = WeightsView::from_bytes(aligned.as_slice()).unwrap();
            assert_eq!(*view.header(), h);
            for t in &ts {
                let read = view.get(&t.name).unwrap();
                for (j, &v) in t.data.iter().enumerate() {
                    let want = match dtype {
                        Dtype::F32 => v,
                        Dtype::F16 => half::f16::from_f32(v).to_f32(),
                    };
                    assert_eq!(read.get(j).unwrap().to_bits(), want.to_bits());
                }
            }
            println!("ngf {ngf:2} {dtype:?}: {} bytes, {report:?}", bytes.len());
        }
    }
}

#[test]
fn f16_rounds_to_nearest_even_once() {
    let mut ts = tensors(1, 7);
    let k = ts.iter().position(|t| t.name == "begin_conv.weight").unwrap();
    ts.swap(0, k);
    // 1 + 2^-11 is halfway between f16 1.0 and 1 + 2^-10: ties go to even (1.0);
    // 1 + 3 * 2^-11 is halfway between 1 + 2^-10 and 1 + 2^-9: goes to 1 + 2^-9.
    ts[0].data[0] = 1.0 + 2f32.powi(-11);
    ts[0].data[1] = 1.0 + 3.0 * 2f32.powi(-11);
    ts[0].data[2] = 65504.0; // f16::MAX
    let bytes = flat::write(&header(1, 4), &ts, Dtype::F16).unwrap();
    let aligned = AlignedBytes::copy_from(&bytes);
    let view = WeightsView::from_bytes(aligned.as_slice()).unwrap();
    let t = view.get(&ts[0].name).unwrap();
    assert_eq!(t.get(0), Some(1.0));
    assert_eq!(t.get(1), Some(1.0 + 2f32.powi(-9)));
    assert_eq!(t.get(2), Some(65504.0));
}

#[test]
fn sizes_for_ngf_8_and_16() {
    let lines = flat::size_report(Family::BallisticPlanar, &[8, 16]).unwrap();
    for l in &lines {
        println!(
            "ngf {:2} {:?}: {:7} params, payload {:7} B, file {:7} B (overhead {} B)",
            l.ngf,
            l.dtype,
            l.params,
            l.payload,
            l.file,
            l.file - l.payload
        );
        let bytes = flat::write(&header(l.ngf, 64), &tensors(l.ngf, 1), l.dtype).unwrap();
        assert_eq!(bytes.len() as u64, l.file);
        // Header, table and CRC, plus less than 16 bytes of padding per tensor.
        assert!(l.file >= l.payload + 256 + 153 * 32 + 4 && l.file < l.payload + 256 + 153 * 48 + 4);
    }
    let ngf8_f16 = lines.iter().find(|l| l.ngf == 8 && l.dtype == Dtype::F16).unwrap();
    assert_eq!(ngf8_f16.params, 117_033);
    assert!(ngf8_f16.file <= 240_000, "ngf 8 f16 is {} bytes", ngf8_f16.file);
}

#[test]
fn writer_refuses_anything_but_the_layout() {
    let h = header(1, 4);
    let good = tensors(1, 3);
    assert!(flat::write(&h, &good, Dtype::F16).is_ok());

    let mut ts = good.clone();
    ts.pop();
    let missing = LAYOUT
        .iter()
        .find(|e| !ts.iter().any(|t| t.name == e.name()))
        .unwrap()
        .name();
    assert_eq!(
        flat::write(&h, &ts, Dtype::F16),
        Err(FlatError::MissingTensor { name: missing })
    );

    let mut ts = good.clone();
    ts.push(good[5].clone());
    assert_eq!(
        flat::write(&h, &ts, Dtype::F16),
        Err(FlatError::DuplicateTensor {
            name: good[5].name.clone()
        })
    );

    let mut ts = good.clone();
    ts[0].name = "res1.0.conv9.weight".into();
    assert!(matches!(
        flat::write(&h, &ts, Dtype::F32),
        Err(FlatError::UnknownTensor { .. })
    ));

    let mut ts = good.clone();
    let conv = ts.iter_mut().find(|t| t.name == "res2.0.conv1.weight").unwrap();
    conv.shape = vec![1, 1, 9, 1];
    assert_eq!(
        flat::write(&h, &ts, Dtype::F32),
        Err(FlatError::ShapeMismatch {
            name: "res2.0.conv1.weight".into(),
            expected: vec![1, 1, 3, 3],
            found: vec![1, 1, 9, 1]
        })
    );
    // Tensors for ngf 1 under a header that says ngf 2.
    assert!(matches!(
        flat::write(&header(2, 4), &good, Dtype::F32),
        Err(FlatError::ShapeMismatch { .. })
    ));

    let mut ts = good.clone();
    ts[3].data.pop();
    assert!(matches!(
        flat::write(&h, &ts, Dtype::F32),
        Err(FlatError::DataLength { .. })
    ));

    let mut ts = good.clone();
    ts[4].data[0] = f32::NAN;
    assert!(matches!(
        flat::write(&h, &ts, Dtype::F32),
        Err(FlatError::NonFinite { index: 0, .. })
    ));
    let mut ts = good.clone();
    ts[4].data[1] = 70_000.0; // finite in f32, infinite in f16
    assert!(flat::write(&h, &ts, Dtype::F32).is_ok());
    assert!(matches!(
        flat::write(&h, &ts, Dtype::F16),
        Err(FlatError::NonFinite { index: 1, .. })
    ));

    let mut bad = h;
    bad.schedule.sigma_min = 20.0;
    assert_eq!(
        flat::write(&bad, &good, Dtype::F16),
        Err(FlatError::Header(traj_core::weights::FormatError::BadHeader {
            field: "sigma_min"
        }))
    );
    let mut bad = h;
    bad.nodes = 7;
    assert!(matches!(
        flat::write(&bad, &good, Dtype::F16),
        Err(FlatError::Header(_))
    ));
}

#[test]
fn verify_catches_other_weights_and_corruption() {
    let h = header(1, 4);
    let ts = tensors(1, 11);
    let ts = {
        let mut ts = ts;
        let k = ts.iter().position(|t| t.name == "res1.0.conv1.weight").unwrap();
        ts.swap(9, k);
        ts
    };
    for dtype in [Dtype::F32, Dtype::F16] {
        let bytes = flat::write(&h, &ts, dtype).unwrap();
        let mut other = ts.clone();
        // A change below f16 resolution is caught in f32 only; a large one in both.
        other[9].data[2] = f32::from_bits(other[9].data[2].to_bits() ^ 1);
        let r = flat::verify(&bytes, &other);
        match dtype {
            Dtype::F32 => assert!(matches!(r, Err(FlatError::ValueMismatch { index: 2, .. })), "{r:?}"),
            Dtype::F16 => assert!(r.is_ok() || matches!(r, Err(FlatError::ValueMismatch { .. }))),
        }
        other[9].data[2] += 0.5;
        assert!(matches!(
            flat::verify(&bytes, &other),
            Err(FlatError::ValueMismatch { index: 2, .. })
        ));

        let mut corrupt = bytes.clone();
        corrupt[1000] ^= 0x10;
        assert!(matches!(flat::verify(&corrupt, &ts), Err(FlatError::Reload(_))));
    }
}

#[test]
fn crc_matches_python_zlib() {
    let bytes = flat::write(&header(1, 4), &tensors(1, 5), Dtype::F16).unwrap();
    let dir = std::env::temp_dir().join(format!("traj-flat-crc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("w.trajw");
    std::fs::write(&path, &bytes).unwrap();
    let out = std::process::Command::new("python3")
        .arg("-c")
        .arg("import sys, zlib; d = open(sys.argv[1], 'rb').read(); print(zlib.crc32(d[:-4]), int.from_bytes(d[-4:], 'little'))")
        .arg(&path)
        .output();
    std::fs::remove_dir_all(&dir).ok();
    let Some(out) = out.ok().filter(|o| o.status.success()) else {
        traj_test_support::missing_tool(
            "crc_matches_python_zlib",
            "python3 is not on PATH (for the zlib cross-check)",
        );
        return;
    };
    let text = String::from_utf8(out.stdout).unwrap();
    let nums: Vec<u32> = text.split_whitespace().map(|s| s.parse().unwrap()).collect();
    let ours = traj_core::weights::crc::crc32(&bytes[..bytes.len() - 4]);
    assert_eq!(nums, vec![ours, ours], "zlib.crc32 of the body, and the stored CRC");
}

/// The writer makes exactly `core/src/weights/testdata/ngf1-n4-f16.trajw`, the file the
/// reader's tests embed with `include_weights!` (made there by the tests' own encoder from the
/// same header and values): a change to either side of the format shows up here.
#[test]
fn writer_output_equals_the_committed_test_file() {
    fn value(i: usize, j: usize) -> f32 {
        let mut z = (i as u64) << 32 | j as u64;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 40) as f32 / (1u64 << 23) as f32 - 1.0
    }
    let ts: Vec<NamedTensor> = LAYOUT
        .iter()
        .enumerate()
        .map(|(i, e)| {
            let shape: Vec<usize> = e.shape(1).unwrap().dims().iter().map(|&d| d as usize).collect();
            let n = shape.iter().product();
            NamedTensor {
                name: e.name().to_string(),
                shape,
                data: (0..n).map(|j| value(i, j)).collect(),
            }
        })
        .collect();
    let h = Header {
        nodes: 4,
        train_steps: 20_000,
        ..header(1, 4)
    };
    let bytes = flat::write(&h, &ts, Dtype::F16).unwrap();
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../core/src/weights/testdata/ngf1-n4-f16.trajw"
    );
    let committed = std::fs::read(path).unwrap();
    assert_eq!(bytes.len(), committed.len());
    assert!(bytes == committed, "writer output differs from {path}");
    assert_eq!(flat::verify(&committed, &ts).unwrap().values, 1953);
    // In format 1.0 (the shipped models' version) it makes the committed 1.0 file.
    let v10 = traj_core::weights::Version { major: 1, minor: 0 };
    let old = flat::write_as(v10, &h, &ts, Dtype::F16).unwrap();
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../core/src/weights/testdata/ngf1-n4-f16-v1.0.trajw"
    );
    assert!(old == std::fs::read(path).unwrap(), "writer output differs from {path}");
}

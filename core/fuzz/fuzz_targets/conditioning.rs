//! The conditioning inputs: an arbitrary departure (MJD2000), time of flight, ends and image
//! width through `known_entries` and `polar_guess`, and an arbitrary date string through
//! `CalendarDate::parse`. Each returns a typed error or fills its buffers with finite values,
//! never panics.
#![no_main]

use libfuzzer_sys::fuzz_target;
use traj_core::conditioning::{self, Condition, Ends};
use traj_core::time::CalendarDate;
use traj_core::weights::{Range, Scaling};

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = core::str::from_utf8(data) {
        if let Ok(date) = CalendarDate::parse(text) {
            assert!(date.to_mjd2000().is_finite());
        }
    }
    let Some((&shape, rest)) = data.split_first() else { return };
    let mut f = rest.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap()));
    let ends = match shape % 3 {
        0 => Ends::Neither,
        1 => Ends::Departure,
        _ => Ends::Both,
    };
    let condition = Condition { depart_mjd2000: f.next().unwrap_or(2053.0), tof_s: f.next().unwrap_or(1.7e7), ends };
    let scaling = Scaling {
        t_max_s: 4.0e7,
        ranges: [
            Range { min: 0.0, max: 4.0e7 },
            Range { min: -2.5e8, max: 2.5e8 },
            Range { min: -2.4e8, max: 2.6e8 },
            Range { min: -35.0, max: 35.0 },
            Range { min: -34.0, max: 36.0 },
        ],
    };
    // Widths of 0 to 31 values: most are not 6 n, which must be refused, not sliced.
    let len = usize::from(shape >> 3);
    let (mut values, mut known, mut image) = (vec![0.0f32; len], vec![false; len], vec![0.0f32; len]);
    if conditioning::known_entries(&scaling, &condition, &mut values, &mut known).is_ok() {
        assert!(values.iter().all(|v| v.is_finite()));
    }
    if conditioning::polar_guess(&scaling, &condition, &mut image).is_ok() {
        assert!(image.iter().all(|v| v.is_finite()));
    }
});

//! Problem families: what a model's image holds, row by row.
//!
//! A score network sees a `[rows, nodes]` image of a trajectory sampled at `nodes` times. The
//! family says what each row is (its name and unit), how the row is scaled into the image, and
//! which of the file's scaling ranges it uses. A weight file names its family and stores this
//! row table ([`crate::weights`], `FORMAT.md`), and the reader checks the table against the
//! family's, so a model is never sampled under the wrong meaning of its rows. Code that
//! belongs to one family (the ballistic corrector and metrics, the low-thrust solver) asks the
//! model for its family first and refuses another with [`WrongFamily`].
//!
//! | family | code | rows | ranges (index: quantity, unit) |
//! | --- | ---: | --- | --- |
//! | ballistic planar Earth->Mars | 1 | t, x, y, vx, vy, a zero row | 0: t s, 1: x km, 2: y km, 3: vx km/s, 4: vy km/s |
//! | low-thrust 3-D Earth->Mars, minimum fuel | 2 | t, x, y, z, vx, vy, vz, m, the seven costates, lambda0 | 0: t s, 1: position km, 2: velocity km/s, 3: mass kg, 4: costates (non-dimensional) |
//!
//! The low-thrust rows share one range per quantity (x, y and z use the position range), so
//! the scaling keeps directions: a rotation of a transfer scales to a rotation of its image.

/// How a row's values map to the image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum RowScale {
    /// Always zero (padding to an even row count for the network's downsampling).
    Zero,
    /// Time since departure over the file's `t_max_s`.
    Time,
    /// `(v - min) / (max - min)` with the file's scaling range `range`.
    MinMax {
        /// Index of the range in the file's scaling ranges.
        range: u8,
    },
}

impl RowScale {
    /// The code stored in a weight file's row table (0 zero, 1 time, 2 min-max).
    pub const fn code(self) -> u8 {
        match self {
            RowScale::Zero => 0,
            RowScale::Time => 1,
            RowScale::MinMax { .. } => 2,
        }
    }

    /// The range index stored beside the code (0 for rows without a range).
    pub const fn range(self) -> u8 {
        match self {
            RowScale::MinMax { range } => range,
            _ => 0,
        }
    }
}

/// One row of a family's image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct RowSpec {
    /// Short ASCII name (at most [`ROW_NAME_LEN`] bytes), as stored in the file.
    pub name: &'static str,
    /// Unit of the unscaled values (at most [`ROW_UNIT_LEN`] ASCII bytes; `"1"` for
    /// non-dimensional, `""` for the zero row).
    pub unit: &'static str,
    /// How the row is scaled.
    pub scale: RowScale,
}

/// Longest row name a weight file stores, bytes.
pub const ROW_NAME_LEN: usize = 12;

/// Longest row unit a weight file stores, bytes.
pub const ROW_UNIT_LEN: usize = 8;

/// Scaling ranges every family stores (`[min, max]` each).
pub const RANGES: usize = 5;

const fn minmax(name: &'static str, unit: &'static str, range: u8) -> RowSpec {
    RowSpec {
        name,
        unit,
        scale: RowScale::MinMax { range },
    }
}

const TIME: RowSpec = RowSpec {
    name: "t",
    unit: "s",
    scale: RowScale::Time,
};

/// The ballistic family's rows.
pub const BALLISTIC_PLANAR_ROWS: [RowSpec; 6] = [
    TIME,
    minmax("x", "km", 1),
    minmax("y", "km", 2),
    minmax("vx", "km/s", 3),
    minmax("vy", "km/s", 4),
    RowSpec {
        name: "zero",
        unit: "",
        scale: RowScale::Zero,
    },
];

/// The low-thrust family's rows: the state `(r, v, m)` in the ecliptic J2000 frame and the
/// costates in the solver's non-dimensional units (`traj_core::lowthrust`), with `lambda0`
/// constant along the transfer.
pub const LOW_THRUST_ROWS: [RowSpec; 16] = [
    TIME,
    minmax("x", "km", 1),
    minmax("y", "km", 1),
    minmax("z", "km", 1),
    minmax("vx", "km/s", 2),
    minmax("vy", "km/s", 2),
    minmax("vz", "km/s", 2),
    minmax("m", "kg", 3),
    minmax("lambda_rx", "1", 4),
    minmax("lambda_ry", "1", 4),
    minmax("lambda_rz", "1", 4),
    minmax("lambda_vx", "1", 4),
    minmax("lambda_vy", "1", 4),
    minmax("lambda_vz", "1", 4),
    minmax("lambda_m", "1", 4),
    minmax("lambda0", "1", 4),
];

/// A problem family: what a model generates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum Family {
    /// Ballistic Earth->Mars transfers in the ecliptic plane (the paper's problem): the image
    /// is the path and velocity of a two-body arc.
    BallisticPlanar,
    /// Minimum-fuel low-thrust Earth->Mars rendezvous in 3-D: the image is the state and the
    /// costates along an optimal transfer, whose first column starts the indirect solver.
    LowThrust,
}

impl Family {
    /// Every family, in code order.
    pub const ALL: [Family; 2] = [Family::BallisticPlanar, Family::LowThrust];

    /// The code stored in a weight file's header.
    pub const fn code(self) -> u16 {
        match self {
            Family::BallisticPlanar => 1,
            Family::LowThrust => 2,
        }
    }

    /// The family of a header code, or `None` for an unknown one.
    pub const fn from_code(code: u16) -> Option<Family> {
        match code {
            1 => Some(Family::BallisticPlanar),
            2 => Some(Family::LowThrust),
            _ => None,
        }
    }

    /// The family named `name` ([`Family::name`]), or `None`.
    pub fn from_name(name: &str) -> Option<Family> {
        Family::ALL.into_iter().find(|f| f.name() == name)
    }

    /// The name users read (`"ballistic planar"`, `"low-thrust"`).
    pub const fn name(self) -> &'static str {
        match self {
            Family::BallisticPlanar => "ballistic planar",
            Family::LowThrust => "low-thrust",
        }
    }

    /// The image's rows, top to bottom.
    pub const fn rows(self) -> &'static [RowSpec] {
        match self {
            Family::BallisticPlanar => &BALLISTIC_PLANAR_ROWS,
            Family::LowThrust => &LOW_THRUST_ROWS,
        }
    }

    /// The quantity and unit of each of the [`RANGES`] scaling ranges.
    pub const fn ranges(self) -> [(&'static str, &'static str); RANGES] {
        match self {
            Family::BallisticPlanar => [("t", "s"), ("x", "km"), ("y", "km"), ("vx", "km/s"), ("vy", "km/s")],
            Family::LowThrust => [
                ("t", "s"),
                ("position", "km"),
                ("velocity", "km/s"),
                ("mass", "kg"),
                ("costates", "1"),
            ],
        }
    }

    /// The key of each scaling range in a dataset's `meta.json`: the quantity and its unit.
    pub const fn range_keys(self) -> [&'static str; RANGES] {
        match self {
            Family::BallisticPlanar => ["t_s", "x_km", "y_km", "vx_km_s", "vy_km_s"],
            Family::LowThrust => ["t_s", "position_km", "velocity_km_s", "mass_kg", "costates"],
        }
    }

    /// `Ok` when `self` is `expected`, else the [`WrongFamily`] that names both.
    pub const fn expect(self, expected: Family) -> Result<(), WrongFamily> {
        if self.code() == expected.code() {
            Ok(())
        } else {
            Err(WrongFamily { expected, found: self })
        }
    }
}

impl core::fmt::Display for Family {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

/// A model of one family was given where another is needed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct WrongFamily {
    /// The family the caller needs.
    pub expected: Family,
    /// The model's family.
    pub found: Family,
}

impl core::fmt::Display for WrongFamily {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "the model is of the {} family; this needs a {} model",
            self.found, self.expected
        )
    }
}

impl core::error::Error for WrongFamily {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_round_trip_and_tables_fit_the_file() {
        for f in Family::ALL {
            assert_eq!(Family::from_code(f.code()), Some(f));
            assert!(f.rows().len() % 2 == 0, "{f}: the network halves the rows once");
            for r in f.rows() {
                assert!(
                    r.name.is_ascii() && !r.name.is_empty() && r.name.len() <= ROW_NAME_LEN,
                    "{}",
                    r.name
                );
                assert!(r.unit.is_ascii() && r.unit.len() <= ROW_UNIT_LEN, "{}", r.unit);
                assert!(usize::from(r.scale.range()) < RANGES);
            }
        }
        assert_eq!(Family::from_code(0), None);
        assert_eq!(Family::from_code(3), None);
    }

    #[test]
    fn wrong_family_names_both() {
        let e = Family::LowThrust.expect(Family::BallisticPlanar).unwrap_err();
        assert_eq!(
            e.to_string(),
            "the model is of the low-thrust family; this needs a ballistic planar model"
        );
        assert_eq!(Family::LowThrust.expect(Family::LowThrust), Ok(()));
    }
}

//! `traj porkchop`: departure C3 and arrival v-infinity of the direct Lambert arc from Earth
//! to Mars over a grid of departure dates and times of flight (planar ephemeris, the
//! dataset's problem), as a CSV and two maps.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde_json::json;
use traj_core::constants::{DAY_S, MU_SUN_M3_S2};
use traj_core::ephemeris::{self, Body};
use traj_core::lambert::{self, Direction};
use traj_core::time::CalendarDate;

use super::{CliError, Report};
use crate::atomic;

/// Arguments of `traj porkchop`.
#[derive(clap::Args, Debug)]
#[command(after_help = "\
For each departure date and time of flight of the grid: Earth's planar state at departure and
Mars's at arrival (JPL low-precision ephemeris, ecliptic plane), the zero-revolution prograde
Lambert arc between them, and from it the departure C3 = |v1 - v_earth|^2 (km^2/s^2) and the
departure and arrival v-infinity (km/s). Cells where the Lambert solver fails are empty.

Files in --out: porkchop.csv (depart, depart_mjd2000, tof_days, c3_km2_s2, v_inf_depart_km_s,
v_inf_arrive_km_s), porkchop-c3.png and porkchop-v-inf-arrive.png (the maps, departure on
the x axis, time of flight on the y axis), summary.json (the printed JSON).")]
pub struct Args {
    /// First departure (YYYY-MM-DD).
    #[arg(long, default_value = "2005-01-01")]
    pub first_depart: String,
    /// Last departure (YYYY-MM-DD).
    #[arg(long, default_value = "2005-12-31")]
    pub last_depart: String,
    /// Departure step, days (> 0).
    #[arg(long, default_value_t = 2.0)]
    pub depart_step_days: f64,
    /// Shortest time of flight, days (> 0).
    #[arg(long, default_value_t = 100.0)]
    pub tof_min_days: f64,
    /// Longest time of flight, days (>= the shortest).
    #[arg(long, default_value_t = 400.0)]
    pub tof_max_days: f64,
    /// Time-of-flight step, days (> 0).
    #[arg(long, default_value_t = 2.0)]
    pub tof_step_days: f64,
    /// Output folder.
    #[arg(long, default_value = "runs/porkchop")]
    pub out: PathBuf,
}

/// One cell of the grid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cell {
    /// Departure, MJD2000 days.
    pub depart_mjd2000: f64,
    /// Time of flight, days.
    pub tof_days: f64,
    /// `(C3 km^2/s^2, v_inf at departure km/s, v_inf at arrival km/s)`, `None` where the
    /// Lambert solver fails.
    pub excess: Option<(f64, f64, f64)>,
}

/// The C3 and v-infinity of the direct prograde Lambert arc from Earth at `depart_mjd2000`
/// (days) to Mars `tof_days` later, in the ecliptic plane; `None` where it has no solution.
pub fn lambert_excess(depart_mjd2000: f64, tof_days: f64) -> Option<(f64, f64, f64)> {
    let earth = ephemeris::state(Body::Earth, depart_mjd2000).ok()?.planar_m();
    let mars = ephemeris::state(Body::Mars, depart_mjd2000 + tof_days).ok()?.planar_m();
    let sol = lambert::solve(earth.r, mars.r, tof_days * DAY_S, MU_SUN_M3_S2, Direction::Prograde).ok()?;
    let v_dep = (sol.v1 - earth.v).norm() / 1e3;
    let v_arr = (sol.v2 - mars.v).norm() / 1e3;
    Some((v_dep * v_dep, v_dep, v_arr))
}

fn date(key: &str, text: &str) -> Result<f64, CliError> {
    let d = CalendarDate::parse(text).map_err(|e| CliError::Usage(format!("--{key}: {e}")))?;
    let mjd = d.to_mjd2000();
    if !(ephemeris::FIRST_MJD2000..=ephemeris::LAST_MJD2000).contains(&mjd) {
        return Err(CliError::Usage(format!(
            "--{key} {text}: outside the ephemeris' 1800-2050"
        )));
    }
    Ok(mjd)
}

/// Runs `traj porkchop`.
pub fn run(a: &Args) -> Result<Report, CliError> {
    let first = date("first-depart", &a.first_depart)?;
    let last = date("last-depart", &a.last_depart)?;
    if last < first {
        return Err(CliError::Usage("--last-depart: before --first-depart".into()));
    }
    for (key, v) in [
        ("depart-step-days", a.depart_step_days),
        ("tof-min-days", a.tof_min_days),
        ("tof-max-days", a.tof_max_days),
        ("tof-step-days", a.tof_step_days),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(CliError::Usage(format!("--{key}: must be a positive number, not {v}")));
        }
    }
    if a.tof_max_days < a.tof_min_days {
        return Err(CliError::Usage("--tof-max-days: below --tof-min-days".into()));
    }
    if last + a.tof_max_days > ephemeris::LAST_MJD2000 {
        return Err(CliError::Usage(
            "--last-depart plus --tof-max-days: arrivals past the ephemeris' 2050".into(),
        ));
    }
    let departures = ((last - first) / a.depart_step_days).floor() as usize + 1;
    let tofs = ((a.tof_max_days - a.tof_min_days) / a.tof_step_days).floor() as usize + 1;
    if departures.saturating_mul(tofs) > 4_000_000 {
        return Err(CliError::Usage(format!(
            "{departures} x {tofs} cells: at most 4,000,000; take larger steps"
        )));
    }
    let mut cells = Vec::with_capacity(departures * tofs);
    for i in 0..departures {
        let d = first + i as f64 * a.depart_step_days;
        for j in 0..tofs {
            let t = a.tof_min_days + j as f64 * a.tof_step_days;
            cells.push(Cell {
                depart_mjd2000: d,
                tof_days: t,
                excess: lambert_excess(d, t),
            });
        }
        crate::interrupt::check()?;
    }
    let best = cells
        .iter()
        .filter_map(|c| c.excess.map(|e| (c, e)))
        .min_by(|a, b| a.1.0.total_cmp(&b.1.0));
    write(&a.out, a, &cells)?;
    let to_date = |mjd: f64| {
        CalendarDate::from_mjd2000(mjd).map_or(format!("MJD2000 {mjd}"), |d| {
            format!("{:04}-{:02}-{:02}", d.year, d.month, d.day)
        })
    };
    let best_json = best.map(|(c, e)| {
        json!({"depart": to_date(c.depart_mjd2000), "depart_mjd2000": c.depart_mjd2000, "tof_days": c.tof_days,
               "c3_km2_s2": e.0, "v_inf_depart_km_s": e.1, "v_inf_arrive_km_s": e.2})
    });
    let solved = cells.iter().filter(|c| c.excess.is_some()).count();
    let json = json!({
        "first_depart": a.first_depart, "last_depart": a.last_depart, "depart_step_days": a.depart_step_days,
        "tof_min_days": a.tof_min_days, "tof_max_days": a.tof_max_days, "tof_step_days": a.tof_step_days,
        "cells": cells.len(), "solved": solved, "lowest_c3": best_json,
        "files": {"csv": a.out.join("porkchop.csv"), "c3_png": a.out.join("porkchop-c3.png"),
                  "v_inf_arrive_png": a.out.join("porkchop-v-inf-arrive.png"), "summary_json": a.out.join("summary.json")},
    });
    super::low_thrust::write_json(&a.out.join("summary.json"), &json)?;
    let text = match best {
        Some((c, e)) => format!(
            "{} cells ({departures} departures x {tofs} times of flight), {solved} solved; lowest C3 {:.3} km^2/s^2 departing {} with {} d of flight (v-infinity {:.3} / {:.3} km/s)\nwrote {}",
            cells.len(),
            e.0,
            to_date(c.depart_mjd2000),
            c.tof_days,
            e.1,
            e.2,
            a.out.display()
        ),
        None => format!("{} cells, none solved; wrote {}", cells.len(), a.out.display()),
    };
    Ok(Report { json, text })
}

/// The CSV and the two maps, written together.
fn write(out: &Path, a: &Args, cells: &[Cell]) -> Result<(), CliError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| CliError::Io { path, source }
    };
    let group = atomic::Group::begin();
    std::fs::create_dir_all(out).map_err(io(out))?;
    let mut csv = String::from("depart,depart_mjd2000,tof_days,c3_km2_s2,v_inf_depart_km_s,v_inf_arrive_km_s\n");
    for c in cells {
        let d = CalendarDate::from_mjd2000(c.depart_mjd2000)
            .map_or(String::new(), |d| format!("{:04}-{:02}-{:02}", d.year, d.month, d.day));
        let _ = write!(csv, "{d},{},{},", c.depart_mjd2000, c.tof_days);
        match c.excess {
            Some((c3, vd, va)) => {
                let _ = writeln!(csv, "{c3},{vd},{va}");
            }
            None => csv.push_str(",,\n"),
        }
    }
    let csv_path = out.join("porkchop.csv");
    atomic::write_atomic(&csv_path, csv.as_bytes()).map_err(io(&csv_path))?;
    let first = cells.first().map_or(0.0, |c| c.depart_mjd2000);
    for (file, label, pick) in [
        ("porkchop-c3.png", "departure C3 (km^2/s^2)", 0usize),
        ("porkchop-v-inf-arrive.png", "arrival v-infinity (km/s)", 2),
    ] {
        let map: Vec<(f64, f64, Option<f64>)> = cells
            .iter()
            .map(|c| {
                (
                    c.depart_mjd2000 - first,
                    c.tof_days,
                    c.excess.map(|e| [e.0, e.1, e.2][pick]),
                )
            })
            .collect();
        crate::figures::porkchop::map(
            &out.join(file),
            label,
            &a.first_depart,
            &map,
            (a.depart_step_days, a.tof_step_days),
        )?;
    }
    group.commit().map_err(io(out))?;
    Ok(())
}

//! `traj porkchop` against pykep: the departure C3 and the v-infinity of the direct
//! Earth->Mars Lambert arc at cells of the grid equal pykep 3's (`tests/data/pykep_porkchop.csv`,
//! computed by `tests/data/make_porkchop.py`), and bad grids are refused with one line.

use std::path::PathBuf;
use std::process::Command;

fn traj(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_traj")).args(args).output().unwrap()
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("traj-porkchop-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn the_porkchop_grid_matches_pykep() {
    let out = scratch("grid");
    let o = traj(&[
        "--json",
        "porkchop",
        "--first-depart",
        "2005-01-01",
        "--last-depart",
        "2005-12-31",
        "--depart-step-days",
        "1",
        "--tof-min-days",
        "100",
        "--tof-max-days",
        "400",
        "--tof-step-days",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["cells"], 365 * 151);
    for f in [
        "porkchop.csv",
        "porkchop-c3.png",
        "porkchop-v-inf-arrive.png",
        "summary.json",
    ] {
        assert!(out.join(f).metadata().is_ok_and(|m| m.len() > 0), "{f}");
    }
    let csv = std::fs::read_to_string(out.join("porkchop.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv.lines().skip(1).map(|l| l.split(',').collect()).collect();
    let oracle =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/data/pykep_porkchop.csv")).unwrap();
    let mut checked = 0;
    for line in oracle.lines().skip(1) {
        let p: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
        let row = rows
            .iter()
            .find(|r| r[1].parse::<f64>().unwrap() == p[0] && r[2].parse::<f64>().unwrap() == p[1])
            .unwrap_or_else(|| panic!("no cell {} + {} d", p[0], p[1]));
        for (k, want) in [(3, p[2]), (4, p[3]), (5, p[4])] {
            let got: f64 = row[k].parse().unwrap();
            // The ephemerides agree to millimetres and the Lambert solvers to about 1e-9.
            assert!(
                ((got - want) / want).abs() < 1e-6,
                "{} + {} d, column {k}: {got} against pykep's {want}",
                p[0],
                p[1]
            );
        }
        checked += 1;
    }
    assert_eq!(checked, 8);
    // The lowest C3 of 2005 lies in the Mars window of late 2005.
    let best = &v["lowest_c3"];
    assert!(best["c3_km2_s2"].as_f64().unwrap() < 20.0, "{best}");
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn bad_grids_are_refused_with_one_line() {
    let out = scratch("bad");
    for (args, needle) in [
        (vec!["--first-depart", "2005-02-30"], "--first-depart"),
        (vec!["--first-depart", "1700-01-01"], "outside the ephemeris"),
        (vec!["--last-depart", "2004-01-01"], "before --first-depart"),
        (vec!["--tof-step-days", "0"], "--tof-step-days"),
        (vec!["--depart-step-days", "nan"], "--depart-step-days"),
        (
            vec!["--tof-min-days", "300", "--tof-max-days", "200"],
            "below --tof-min-days",
        ),
        (vec!["--last-depart", "2049-12-01"], "past the ephemeris"),
    ] {
        let mut a = vec!["porkchop", "--out", out.to_str().unwrap()];
        a.extend(args.iter().copied());
        let o = traj(&a);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains(needle) && err.trim().lines().count() == 1,
            "{args:?}: {err}"
        );
        assert!(!out.exists(), "{args:?} wrote nothing");
    }
}

//! `traj ephem`: the JPL approximate ephemeris at one epoch.

use clap::ValueEnum;
use serde_json::json;
use traj_core::ephemeris::{self, Body};
use traj_core::time::CalendarDate;

use super::{CliError, Report};

/// A body of the ephemeris.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum BodyArg {
    /// The Earth-Moon barycentre.
    Earth,
    /// Mars.
    Mars,
}

/// Arguments of `traj ephem`.
#[derive(clap::Args, Debug)]
#[command(group = clap::ArgGroup::new("epoch").required(true).args(["date", "mjd2000"]))]
pub struct Args {
    /// Which body.
    #[arg(long, value_enum)]
    pub body: BodyArg,
    /// Epoch as YYYY-MM-DD or YYYY-MM-DDTHH:MM:SS (no leap seconds).
    #[arg(long)]
    pub date: Option<String>,
    /// Epoch in days since 2000-01-01 00:00.
    #[arg(long, allow_negative_numbers = true, value_parser = super::parse_finite)]
    pub mjd2000: Option<f64>,
}

pub fn run(args: &Args) -> Result<Report, CliError> {
    let mjd2000 = match (&args.date, args.mjd2000) {
        (Some(d), _) => CalendarDate::parse(d)
            .map_err(|e| CliError::Usage(format!("--date {d:?}: {e}")))?
            .to_mjd2000(),
        (None, Some(m)) => m,
        (None, None) => return Err(CliError::Usage("give --date or --mjd2000".into())),
    };
    let body = match args.body {
        BodyArg::Earth => Body::Earth,
        BodyArg::Mars => Body::Mars,
    };
    let s = ephemeris::state(body, mjd2000).map_err(|e| CliError::Usage(e.to_string()))?;
    let r = [s.r_m.x, s.r_m.y, s.r_m.z];
    let v = [s.v_m_s.x, s.v_m_s.y, s.v_m_s.z];
    let date = CalendarDate::from_mjd2000(mjd2000)
        .map(|d| d.to_string())
        .unwrap_or_default();
    Ok(Report {
        json: json!({ "body": body.name(), "mjd2000": mjd2000, "r_m": r, "v_m_s": v }),
        text: format!(
            "{} at MJD2000 {mjd2000} ({date})\n  r = [{:.3}, {:.3}, {:.3}] m\n  v = [{:.6}, {:.6}, {:.6}] m/s",
            body.name(),
            r[0],
            r[1],
            r[2],
            v[0],
            v[1],
            v[2]
        ),
    })
}

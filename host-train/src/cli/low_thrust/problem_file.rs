//! The problem file of `traj low-thrust solve`: one JSON object in SI units, heliocentric
//! ecliptic J2000, read into a checked [`Problem`]. Every key is checked before any work and
//! the first wrong one is named; a key the file format does not know is an error, so that a
//! typo is not ignored.

use std::fmt;

use serde_json::{Map, Value};
use traj_core::constants::DAY_S;
use traj_core::ephemeris::{self, Body};
use traj_core::lowthrust::problem::{G0_M_S2, MU_SUN_PYKEP_M3_S2};
use traj_core::lowthrust::{Arrival, Objective, Problem, ProblemError, Spacecraft};
use traj_core::time::CalendarDate;

/// The keys of the four boundary states.
pub const STATE_KEYS: [&str; 4] = ["r0_m", "v0_m_s", "rf_m", "vf_m_s"];
/// The keys that name the bodies and the departure instead of the states.
pub const BODY_KEYS: [&str; 3] = ["depart", "from", "to"];
/// Every key a problem file may hold.
pub const KEYS: [&str; 15] = [
    "mu_m3_s2",
    "g0_m_s2",
    "m0_kg",
    "thrust_n",
    "isp_s",
    "tof_days",
    "objective",
    "r0_m",
    "v0_m_s",
    "rf_m",
    "vf_m_s",
    "depart",
    "from",
    "to",
    "description",
];

/// Where the boundary states of a problem file came from.
#[derive(Clone, Debug, PartialEq)]
pub enum Source {
    /// Given as `r0_m`, `v0_m_s`, `rf_m`, `vf_m_s`.
    States,
    /// From the ephemeris: leave `from` on `depart`, meet `to` `tof_days` later.
    Bodies {
        /// The departure body.
        from: Body,
        /// The arrival body.
        to: Body,
        /// The departure date as written in the file.
        depart: String,
        /// The departure epoch, days since 2000-01-01 00:00.
        depart_mjd2000: f64,
    },
}

/// A problem file, read and checked.
#[derive(Clone, Debug, PartialEq)]
pub struct ProblemFile {
    /// The request, validated.
    pub problem: Problem,
    /// The time of flight as given, days.
    pub tof_days: f64,
    /// Where the states came from.
    pub source: Source,
    /// Whether `mu_m3_s2` was missing and [`MU_SUN_PYKEP_M3_S2`] used.
    pub mu_default: bool,
    /// Whether `g0_m_s2` was missing and [`G0_M_S2`] used.
    pub g0_default: bool,
    /// The optional free-text `description`.
    pub description: Option<String>,
}

/// What is wrong with a problem file.
#[derive(Debug)]
pub enum ProblemFileError {
    /// The text is not JSON.
    Json(serde_json::Error),
    /// The JSON is not one object.
    NotAnObject,
    /// A key the format does not know.
    UnknownKey(String),
    /// A required key is absent; the text says what it belongs to.
    Missing {
        /// The key.
        key: &'static str,
        /// Why it is needed.
        hint: &'static str,
    },
    /// Both the states and the bodies are given.
    Both,
    /// A key's value is wrong.
    Value {
        /// The key, with an index for a vector's component (`r0_m[1]`).
        key: String,
        /// What is wrong.
        what: String,
    },
    /// The solver's own check refused the request (its message names the key).
    Problem(ProblemError),
}

impl fmt::Display for ProblemFileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ProblemFileError::Json(e) => write!(f, "not valid JSON: {e}"),
            ProblemFileError::NotAnObject => {
                write!(
                    f,
                    "the file must hold one JSON object (its keys: traj low-thrust solve --help)"
                )
            }
            ProblemFileError::UnknownKey(k) => write!(f, "unknown key {k:?} (the keys are {})", KEYS.join(", ")),
            ProblemFileError::Missing { key, hint } => write!(f, "key {key:?} is missing{hint}"),
            ProblemFileError::Both => write!(
                f,
                "keys \"r0_m\" and \"depart\": give the four states (r0_m, v0_m_s, rf_m, vf_m_s) or depart, from and to, not both"
            ),
            ProblemFileError::Value { key, what } => write!(f, "key {key:?}: {what}"),
            ProblemFileError::Problem(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for ProblemFileError {}

/// A short description of a JSON value for an error message.
fn describe(v: &Value) -> String {
    match v {
        Value::Null => "null".into(),
        Value::Bool(b) => b.to_string(),
        Value::Number(n) => n.to_string(),
        Value::String(s) if s.chars().count() <= 40 => format!("the string {s:?}"),
        Value::String(_) => "a string".into(),
        Value::Array(a) => format!("an array of {}", a.len()),
        Value::Object(_) => "an object".into(),
    }
}

fn wrong(key: impl Into<String>, what: impl Into<String>) -> ProblemFileError {
    ProblemFileError::Value {
        key: key.into(),
        what: what.into(),
    }
}

/// A finite JSON number (JSON holds no NaN or infinity: strings, nulls and numbers too large
/// for a float are refused).
fn finite(key: &str, v: &Value) -> Result<f64, ProblemFileError> {
    match v.as_f64() {
        Some(x) if v.is_number() && x.is_finite() => Ok(x),
        _ => Err(wrong(key, format!("must be a finite number, got {}", describe(v)))),
    }
}

/// A positive finite number.
fn positive(key: &str, v: &Value) -> Result<f64, ProblemFileError> {
    let x = finite(key, v)?;
    if x > 0.0 {
        Ok(x)
    } else {
        Err(wrong(key, format!("must be positive, got {}", describe(v))))
    }
}

/// Three finite numbers.
fn vector(key: &str, v: &Value) -> Result<[f64; 3], ProblemFileError> {
    let Some(items) = v.as_array() else {
        return Err(wrong(
            key,
            format!("must be an array of 3 numbers, got {}", describe(v)),
        ));
    };
    if items.len() != 3 {
        return Err(wrong(
            key,
            format!("must hold 3 numbers (x, y, z), got {}", items.len()),
        ));
    }
    let mut out = [0.0; 3];
    for (i, (o, item)) in out.iter_mut().zip(items).enumerate() {
        *o = finite(&format!("{key}[{i}]"), item)?;
    }
    Ok(out)
}

/// A string value.
fn string<'a>(key: &str, v: &'a Value, expected: &str) -> Result<&'a str, ProblemFileError> {
    v.as_str()
        .ok_or_else(|| wrong(key, format!("must be {expected}, got {}", describe(v))))
}

fn body(key: &str, v: &Value) -> Result<Body, ProblemFileError> {
    match string(key, v, "\"earth\" or \"mars\"")? {
        "earth" => Ok(Body::Earth),
        "mars" => Ok(Body::Mars),
        other => Err(wrong(
            key,
            format!("unknown body {other:?} (the bodies are \"earth\" and \"mars\")"),
        )),
    }
}

/// The ephemeris' span as dates, for messages.
fn span() -> String {
    let date = |m: f64| CalendarDate::from_mjd2000(m).map(|d| d.to_string()).unwrap_or_default();
    format!("{}..{}", date(ephemeris::FIRST_MJD2000), date(ephemeris::LAST_MJD2000))
}

impl ProblemFile {
    /// Reads and checks the text of a problem file.
    pub fn parse(text: &str) -> Result<ProblemFile, ProblemFileError> {
        let value: Value = serde_json::from_str(text).map_err(ProblemFileError::Json)?;
        let Value::Object(map) = value else {
            return Err(ProblemFileError::NotAnObject);
        };
        if let Some(k) = map.keys().find(|k| !KEYS.contains(&k.as_str())) {
            return Err(ProblemFileError::UnknownKey(k.clone()));
        }
        Self::from_map(&map)
    }

    fn from_map(map: &Map<String, Value>) -> Result<ProblemFile, ProblemFileError> {
        let required =
            |key: &'static str, hint: &'static str| map.get(key).ok_or(ProblemFileError::Missing { key, hint });
        let mu = map.get("mu_m3_s2").map(|v| positive("mu_m3_s2", v)).transpose()?;
        let g0 = map.get("g0_m_s2").map(|v| positive("g0_m_s2", v)).transpose()?;
        let craft = Spacecraft {
            m0_kg: positive("m0_kg", required("m0_kg", "")?)?,
            thrust_n: positive("thrust_n", required("thrust_n", "")?)?,
            isp_s: positive("isp_s", required("isp_s", "")?)?,
        };
        let tof_days = positive("tof_days", required("tof_days", "")?)?;
        let tof_s = tof_days * DAY_S;
        if !tof_s.is_finite() {
            return Err(wrong("tof_days", format!("{tof_days} days is too long")));
        }
        let objective_value = required("objective", " (\"fuel\", \"energy\" or \"time\")")?;
        let objective_name = string("objective", objective_value, "\"fuel\", \"energy\" or \"time\"")?;
        let objective = Objective::parse(objective_name).ok_or_else(|| {
            wrong(
                "objective",
                format!("unknown objective {objective_name:?} (the objectives are \"fuel\", \"energy\" and \"time\")"),
            )
        })?;
        let has_states = STATE_KEYS.iter().any(|k| map.contains_key(*k));
        let has_bodies = BODY_KEYS.iter().any(|k| map.contains_key(*k));
        let (mut problem, source) = match (has_states, has_bodies) {
            (true, true) => return Err(ProblemFileError::Both),
            (false, true) => {
                let hint = " (with depart, from and to)";
                let depart = string("depart", required("depart", hint)?, "a date \"YYYY-MM-DD\"")?;
                let from = body("from", required("from", hint)?)?;
                let to = body("to", required("to", hint)?)?;
                let depart_mjd2000 = CalendarDate::parse(depart)
                    .map_err(|e| wrong("depart", format!("{depart:?}: {e}")))?
                    .to_mjd2000();
                if !(ephemeris::FIRST_MJD2000..=ephemeris::LAST_MJD2000).contains(&depart_mjd2000) {
                    return Err(wrong(
                        "depart",
                        format!("{depart} lies outside the ephemeris ({})", span()),
                    ));
                }
                if depart_mjd2000 + tof_days > ephemeris::LAST_MJD2000 {
                    return Err(wrong(
                        "tof_days",
                        format!(
                            "the arrival, {depart} + {tof_days} days, lies outside the ephemeris ({})",
                            span()
                        ),
                    ));
                }
                let problem = Problem::between_bodies(from, to, depart_mjd2000, tof_s, craft, objective)
                    .map_err(ProblemFileError::Problem)?;
                let source = Source::Bodies {
                    from,
                    to,
                    depart: depart.to_string(),
                    depart_mjd2000,
                };
                (problem, source)
            }
            _ => {
                let hint = " (give r0_m, v0_m_s, rf_m and vf_m_s, or depart, from and to)";
                let [r0_m, v0_m_s, rf_m, vf_m_s] = STATE_KEYS.map(|k| required(k, hint).and_then(|v| vector(k, v)));
                let (r0_m, v0_m_s, rf_m, vf_m_s) = (r0_m?, v0_m_s?, rf_m?, vf_m_s?);
                for (key, r) in [("r0_m", r0_m), ("rf_m", rf_m)] {
                    if r.iter().all(|&x| x == 0.0) {
                        return Err(wrong(key, "must not be zero (the Sun's centre)"));
                    }
                }
                let problem = Problem {
                    mu_m3_s2: MU_SUN_PYKEP_M3_S2,
                    g0_m_s2: G0_M_S2,
                    craft,
                    tof_s,
                    objective,
                    r0_m,
                    v0_m_s,
                    rf_m,
                    vf_m_s,
                    arrival: Arrival::Fixed,
                };
                (problem, Source::States)
            }
        };
        problem.mu_m3_s2 = mu.unwrap_or(MU_SUN_PYKEP_M3_S2);
        problem.g0_m_s2 = g0.unwrap_or(G0_M_S2);
        problem.validate().map_err(ProblemFileError::Problem)?;
        let description = map
            .get("description")
            .map(|v| string("description", v, "a string").map(str::to_string))
            .transpose()?;
        Ok(ProblemFile {
            problem,
            tof_days,
            source,
            mu_default: mu.is_none(),
            g0_default: g0.is_none(),
            description,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CASE_A: &str = r#"{"m0_kg": 1500, "thrust_n": 0.6, "isp_s": 3000, "tof_days": 250, "objective": "fuel",
        "r0_m": [34110913367.783306, -139910016918.87585, -14037825669.025244],
        "v0_m_s": [29090.9902134693, 10000.390168313803, 1003.3858682643288],
        "rf_m": [-159018773159.22266, -18832495968.945133, 15781467087.350443],
        "vf_m_s": [2781.182556622003, -28898.40730995848, -483.4533989771214]}"#;

    fn with(key: &str, value: Value) -> String {
        let mut v: Value = serde_json::from_str(CASE_A).unwrap();
        v[key] = value;
        v.to_string()
    }

    fn without(key: &str) -> String {
        let mut v: Value = serde_json::from_str(CASE_A).unwrap();
        v.as_object_mut().unwrap().remove(key);
        v.to_string()
    }

    fn error(text: &str) -> String {
        ProblemFile::parse(text).unwrap_err().to_string()
    }

    #[test]
    fn case_a_reads_with_the_defaults() {
        let f = ProblemFile::parse(CASE_A).unwrap();
        assert!(f.mu_default && f.g0_default);
        assert_eq!(f.problem.mu_m3_s2, MU_SUN_PYKEP_M3_S2);
        assert_eq!(f.problem.tof_s, 250.0 * DAY_S);
        assert_eq!(f.problem.objective, Objective::Fuel);
        assert_eq!(f.source, Source::States);
        let f = ProblemFile::parse(&with("mu_m3_s2", serde_json::json!(1.3e20))).unwrap();
        assert!(!f.mu_default && f.g0_default);
        assert_eq!(f.problem.mu_m3_s2, 1.3e20);
    }

    #[test]
    fn bodies_give_the_ephemeris_states() {
        let text = r#"{"m0_kg": 1500, "thrust_n": 0.6, "isp_s": 3000, "tof_days": 400, "objective": "fuel",
            "depart": "2005-06-21", "from": "earth", "to": "mars"}"#;
        let f = ProblemFile::parse(text).unwrap();
        let Source::Bodies {
            from,
            to,
            depart_mjd2000,
            ..
        } = f.source
        else {
            panic!("{:?}", f.source)
        };
        assert_eq!((from, to), (Body::Earth, Body::Mars));
        assert_eq!(
            f.problem.arrival,
            Arrival::Body {
                body: Body::Mars,
                depart_mjd2000
            }
        );
        let mars = ephemeris::state(Body::Mars, depart_mjd2000 + 400.0).unwrap();
        assert_eq!(f.problem.rf_m, <[f64; 3]>::from(mars.r_m));
    }

    #[test]
    fn each_wrong_key_is_named() {
        use serde_json::json;
        let cases = [
            (without("thrust_n"), "key \"thrust_n\" is missing"),
            (without("rf_m"), "key \"rf_m\" is missing"),
            (with("thrust_n", json!(-0.6)), "key \"thrust_n\": must be positive"),
            (with("m0_kg", json!(0)), "key \"m0_kg\": must be positive"),
            (
                with("isp_s", json!("3000")),
                "key \"isp_s\": must be a finite number, got the string \"3000\"",
            ),
            (
                with("tof_days", Value::Null),
                "key \"tof_days\": must be a finite number, got null",
            ),
            (
                with("r0_m", json!([1.0, "NaN", 2.0])),
                "key \"r0_m[1]\": must be a finite number, got the string \"NaN\"",
            ),
            (with("v0_m_s", json!([1.0, 2.0])), "key \"v0_m_s\": must hold 3 numbers"),
            (with("rf_m", json!([0, 0, 0])), "key \"rf_m\": must not be zero"),
            (
                with("objective", json!("mass")),
                "key \"objective\": unknown objective \"mass\"",
            ),
            (with("thrust", json!(0.6)), "unknown key \"thrust\""),
            (with("depart", json!("2005-06-21")), "not both"),
            ("[1, 2]".into(), "one JSON object"),
            ("{\"m0_kg\": 15".into(), "not valid JSON"),
            ("{\"m0_kg\": 1e400}".into(), "key \"m0_kg\": must be a finite number"),
        ];
        for (text, needle) in cases {
            let e = error(&text);
            assert!(e.contains(needle), "{needle:?} not in {e:?}");
        }
    }

    #[test]
    fn bodies_and_dates_are_checked() {
        let base = r#"{"m0_kg": 1500, "thrust_n": 0.6, "isp_s": 3000, "tof_days": 400, "objective": "fuel""#;
        let file = |rest: &str| format!("{base}, {rest}}}");
        let cases = [
            (
                file(r#""depart": "2005-06-21", "from": "earth", "to": "venus""#),
                "key \"to\": unknown body \"venus\"",
            ),
            (
                file(r#""depart": "2100-01-01", "from": "earth", "to": "mars""#),
                "key \"depart\": 2100-01-01 lies outside",
            ),
            (
                file(r#""depart": "2049-12-01", "from": "earth", "to": "mars""#),
                "key \"tof_days\": the arrival",
            ),
            (
                file(r#""depart": "2005-02-30", "from": "earth", "to": "mars""#),
                "key \"depart\": \"2005-02-30\"",
            ),
            (
                file(r#""depart": "2005-06-21", "from": "earth""#),
                "key \"to\" is missing",
            ),
        ];
        for (text, needle) in cases {
            let e = error(&text);
            assert!(e.contains(needle), "{needle:?} not in {e:?}");
        }
    }
}

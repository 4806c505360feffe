//! Per-trajectory metrics, shared by `traj drn` and `traj evaluate`: DRN, EDRN, Lambert
//! dv, endpoint misses, time of flight, the scaled defect per segment and how those defects
//! add up along the arc ([`SegmentDefects`]).
//!
//! Each metric is computed on its own, so a trajectory whose Lambert problem has no
//! solution still gets its DRN; failures are kept as messages, never fatal. Trajectories
//! are evaluated on all cores, results in input order.

use serde_json::{Value, json};
use traj_core::constants::DAY_S;
use traj_core::metrics::{self, EndpointMiss, LambertComparison, MetricError, Propagator, TrajectoryView};

/// The summarised per-trajectory numbers, in report order (the fields of `traj drn`).
pub const FIELDS: [&str; 8] = [
    "drn",
    "edrn",
    "dv1_m_s",
    "dv2_m_s",
    "dv1_scaled",
    "dv2_scaled",
    "earth_miss_km",
    "mars_miss_km",
];

/// What to compute besides the paper's metrics.
#[derive(Clone, Copy, Debug)]
pub struct MetricOptions {
    /// Propagator of the DRN's half segments.
    pub propagator: Propagator,
    /// Departure search window for the Earth miss, MJD2000 days.
    pub window_mjd2000: (f64, f64),
    /// Also the scaled defect norm of every segment.
    pub defects: bool,
}

/// The metrics of one trajectory; each is a value or why it could not be computed.
#[derive(Clone, Debug, PartialEq)]
pub struct TrajectoryMetrics {
    /// Dynamics residual norm.
    pub drn: Result<f64, MetricError>,
    /// The DRN of the 16 condensed nodes.
    pub edrn: Result<f64, MetricError>,
    /// Velocity differences to the Lambert arc of the same endpoints.
    pub lambert: Result<LambertComparison, MetricError>,
    /// Distances of the endpoints to Earth and Mars, and the inferred departure.
    pub endpoints: Result<EndpointMiss, MetricError>,
    /// Last time minus first time, days (when the time row is finite).
    pub tof_days: Option<f64>,
    /// The scaled defect of every segment and their coherence, when asked for.
    pub defects: Option<Result<SegmentDefects, MetricError>>,
}

impl TrajectoryMetrics {
    /// The value of one of [`FIELDS`], if it was computed.
    pub fn field(&self, name: &str) -> Option<f64> {
        let lam = self.lambert.as_ref().ok();
        let ends = self.endpoints.as_ref().ok();
        match name {
            "drn" => self.drn.as_ref().ok().copied(),
            "edrn" => self.edrn.as_ref().ok().copied(),
            "dv1_m_s" => lam.map(|l| l.dv1_m_s),
            "dv2_m_s" => lam.map(|l| l.dv2_m_s),
            "dv1_scaled" => lam.map(|l| l.dv1_scaled),
            "dv2_scaled" => lam.map(|l| l.dv2_scaled),
            "earth_miss_km" => ends.map(|e| e.earth_miss_km),
            "mars_miss_km" => ends.map(|e| e.mars_miss_km),
            "departure_mjd2000" => ends.map(|e| e.departure_mjd2000),
            "tof_days" => self.tof_days,
            _ => None,
        }
    }

    /// The first failure in the order DRN, EDRN, Lambert, endpoints, defects.
    pub fn first_error(&self) -> Option<(&'static str, MetricError)> {
        self.errors().into_iter().next()
    }

    /// Every failure: (metric, why).
    pub fn errors(&self) -> Vec<(&'static str, MetricError)> {
        let mut e = Vec::new();
        if let Err(m) = self.drn {
            e.push(("drn", m));
        }
        if let Err(m) = self.edrn {
            e.push(("edrn", m));
        }
        if let Err(m) = &self.lambert {
            e.push(("lambert", *m));
        }
        if let Err(m) = &self.endpoints {
            e.push(("endpoints", *m));
        }
        if let Some(Err(m)) = &self.defects {
            e.push(("defects", *m));
        }
        e
    }

    /// The object `traj drn` prints per trajectory: every metric, or `{"error": ...}` with
    /// the first failure.
    pub fn drn_json(&self) -> Value {
        if let Some((_, e)) = self.first_error() {
            return json!({ "error": e.to_string() });
        }
        let f = |name| self.field(name);
        json!({
            "drn": f("drn"), "edrn": f("edrn"),
            "dv1_m_s": f("dv1_m_s"), "dv2_m_s": f("dv2_m_s"),
            "dv1_scaled": f("dv1_scaled"), "dv2_scaled": f("dv2_scaled"),
            "departure_mjd2000": f("departure_mjd2000"),
            "earth_miss_km": f("earth_miss_km"), "mars_miss_km": f("mars_miss_km"),
        })
    }

    /// The per-sample object of `traj evaluate`: `index`, every metric that was computed,
    /// `tof_days`, and `errors` (metric -> message) when any failed. No defects (they are
    /// summarised per segment instead).
    pub fn sample_json(&self, index: usize) -> Value {
        let mut m = serde_json::Map::new();
        m.insert("index".into(), json!(index));
        for name in FIELDS.iter().chain(&["departure_mjd2000", "tof_days"]) {
            if let Some(v) = self.field(name) {
                m.insert((*name).into(), json!(v));
            }
        }
        let errors = self.errors();
        if !errors.is_empty() {
            let e: serde_json::Map<String, Value> = errors
                .into_iter()
                .map(|(k, v)| (k.to_string(), json!(v.to_string())))
                .collect();
            m.insert("errors".into(), Value::Object(e));
        }
        Value::Object(m)
    }
}

/// A trajectory's scaled segment defects `d_k = [dx/AU, dy/AU, dvx/(30 km/s), dvy/(30 km/s)]`
/// (the DRN's midpoint defects, dimensionless) and how they add up along the arc.
#[derive(Clone, Debug, PartialEq)]
pub struct SegmentDefects {
    /// `|d_k|` for each of the `n - 1` segments.
    pub norms: Vec<f64>,
    /// The coherence of the defects (dimensionless; `None` when every defect is 0):
    ///
    /// ```text
    ///   c = |sum_k L_k d_k| / sqrt(sum_k |d_k|^2)
    /// ```
    ///
    /// `L_k` turns the position and the velocity part of `d_k` into the radial /
    /// along-track frame of segment k's first node, so that a defect that keeps its
    /// direction relative to the orbit counts as alike all along the arc. `c` is about 1
    /// when the defects are independent (they add up like a random walk, to `sqrt(n - 1)`
    /// times one of them), `sqrt(n - 1)` when they are all alike, and below 1 when
    /// neighbours cancel (independent errors on the nodes, which leave the arc between the
    /// ends as it was). It tells why a small DRN can come with a large Lambert dv.
    pub coherence: Option<f64>,
}

impl SegmentDefects {
    /// The defects of every segment of `view` under `propagator`.
    pub fn of(view: &TrajectoryView<'_>, propagator: &Propagator) -> Result<SegmentDefects, MetricError> {
        let mut norms = Vec::with_capacity(view.len() - 1);
        let mut local_sum = [0.0f64; 4];
        let mut squares = 0.0;
        metrics::segment_defects(view, propagator, |k, d| {
            let r = view.node(k).state.r;
            let r_km = r.norm();
            // Radial unit vector (cos, sin); along-track is (-sin, cos) for prograde motion.
            let (cos, sin) = if r_km > 0.0 {
                (r.x / r_km, r.y / r_km)
            } else {
                (1.0, 0.0)
            };
            let local = [
                d[0] * cos + d[1] * sin,
                -d[0] * sin + d[1] * cos,
                d[2] * cos + d[3] * sin,
                -d[2] * sin + d[3] * cos,
            ];
            for (sum, l) in local_sum.iter_mut().zip(local) {
                *sum += l;
            }
            let square = d.iter().map(|c| c * c).sum::<f64>();
            squares += square;
            norms.push(square.sqrt());
        })?;
        let sum_norm = local_sum.iter().map(|c| c * c).sum::<f64>().sqrt();
        let coherence = (squares > 0.0).then(|| sum_norm / squares.sqrt());
        Ok(SegmentDefects { norms, coherence })
    }
}

/// The metrics of one trajectory, `rows` = `[5, n]` values (t s, x y km, vx vy km/s).
pub fn trajectory_metrics(rows: &[f64], n: usize, opts: &MetricOptions) -> TrajectoryMetrics {
    let tof_days = (rows.len() == 5 * n && n >= 1)
        .then(|| (rows[n - 1] - rows[0]) / DAY_S)
        .filter(|t| t.is_finite());
    let view = match TrajectoryView::new(rows, n) {
        Ok(v) => v,
        Err(e) => {
            return TrajectoryMetrics {
                drn: Err(e),
                edrn: Err(e),
                lambert: Err(e),
                endpoints: Err(e),
                tof_days,
                defects: opts.defects.then_some(Err(e)),
            };
        }
    };
    TrajectoryMetrics {
        drn: metrics::drn(&view, &opts.propagator),
        edrn: metrics::edrn(&view, &opts.propagator),
        lambert: metrics::lambert_comparison(&view),
        endpoints: metrics::endpoint_miss(&view, opts.window_mjd2000),
        tof_days,
        defects: opts.defects.then(|| SegmentDefects::of(&view, &opts.propagator)),
    }
}

/// The metrics of every trajectory in `data` = `[count, 5, n]`, on all cores, in order.
pub fn all_metrics(data: &[f64], n: usize, opts: &MetricOptions) -> Vec<TrajectoryMetrics> {
    let per = 5 * n;
    if per == 0 {
        return Vec::new();
    }
    let count = data.len() / per;
    let threads = std::thread::available_parallelism()
        .map_or(1, |t| t.get())
        .clamp(1, count.max(1));
    let chunk = count.div_ceil(threads).max(1);
    std::thread::scope(|scope| {
        let workers: Vec<_> = data[..count * per]
            .chunks(chunk * per)
            .map(|part| {
                scope.spawn(move || {
                    part.chunks_exact(per)
                        .map(|rows| trajectory_metrics(rows, n, opts))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        workers
            .into_iter()
            .flat_map(|w| w.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
            .collect()
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use traj_core::constants::MU_SUN_KM3_S2;
    use traj_core::kepler;
    use traj_core::state::PlanarState;

    /// An exact Earth->Mars transfer of the dataset's grid, `[5, n]`.
    fn exact(n: usize) -> Vec<f64> {
        let (dep, tof) = (1827.0, 200.0);
        let e = traj_core::ephemeris::position_planar_km(traj_core::ephemeris::Body::Earth, dep).unwrap();
        let m = traj_core::ephemeris::position_planar_km(traj_core::ephemeris::Body::Mars, dep + tof).unwrap();
        let sol = traj_core::lambert::solve(
            e,
            m,
            tof * DAY_S,
            MU_SUN_KM3_S2,
            traj_core::lambert::Direction::Prograde,
        )
        .unwrap();
        let s0 = PlanarState { r: e, v: sol.v1 };
        let mut rows = vec![0.0; 5 * n];
        kepler::sample_arc(&s0, tof * DAY_S, MU_SUN_KM3_S2, &mut rows).unwrap();
        rows
    }

    fn opts() -> MetricOptions {
        MetricOptions {
            propagator: Propagator::Kepler,
            window_mjd2000: metrics::DATASET_DEPARTURE_WINDOW_MJD2000,
            defects: true,
        }
    }

    #[test]
    fn exact_transfer_scores_zero_and_keeps_order() {
        let n = 16;
        let one = exact(n);
        let mut data = one.clone();
        data.extend(vec![f64::NAN; 5 * n]);
        data.extend(&one);
        let all = all_metrics(&data, n, &opts());
        assert_eq!(all.len(), 3);
        let m = &all[0];
        assert!(m.drn.as_ref().unwrap() < &1e-13);
        assert!(m.field("dv1_m_s").unwrap() < 1e-6 && m.field("earth_miss_km").unwrap() < 1e-3);
        assert!((m.field("departure_mjd2000").unwrap() - 1827.0).abs() < 1e-6);
        assert!((m.tof_days.unwrap() - 200.0).abs() < 1e-9);
        let d = m.defects.as_ref().unwrap().as_ref().unwrap();
        assert_eq!(d.norms.len(), n - 1);
        assert!(d.norms.iter().all(|x| *x < 1e-13));
        // The NaN trajectory fails everything, with a message, and does not disturb order.
        assert_eq!(all[1].errors().len(), 5);
        assert!(all[1].drn_json()["error"].as_str().unwrap().contains("not finite"));
        assert!(all[1].sample_json(1)["errors"]["lambert"].is_string());
        assert_eq!(all[2], all[0]);
    }

    #[test]
    fn a_failing_metric_leaves_the_others() {
        let n = 16;
        let mut rows = exact(n);
        // The last node at the first node's position: no Lambert arc (zero chord), but the
        // DRN is still computed.
        rows[n + n - 1] = rows[n];
        rows[2 * n + n - 1] = rows[2 * n];
        let m = trajectory_metrics(&rows, n, &opts());
        assert!(m.drn.is_ok() && m.endpoints.is_ok());
        let j = m.sample_json(7);
        assert_eq!(j["index"], 7);
        assert!(j["drn"].is_number());
        if m.lambert.is_err() {
            assert!(j["errors"]["lambert"].is_string());
            assert!(j.get("dv1_m_s").is_none());
        }
    }

    /// The mean coherence of `trials` copies of the 64-node exact arc, each disturbed by
    /// `disturb(rows, trial)`.
    fn mean_coherence(trials: u64, disturb: impl Fn(&mut [f64], u64)) -> f64 {
        let n = 64;
        let mut sum = 0.0;
        for trial in 0..trials {
            let mut rows = exact(n);
            disturb(&mut rows, trial);
            let view = TrajectoryView::new(&rows, n).unwrap();
            sum += SegmentDefects::of(&view, &Propagator::Kepler)
                .unwrap()
                .coherence
                .unwrap();
        }
        sum / trials as f64
    }

    #[test]
    fn coherence_tells_alike_independent_and_cancelling_defects_apart() {
        let n = 64;
        let alike_bound = ((n - 1) as f64).sqrt();
        // All alike: the time row stretched by 1e-4, so every segment is too long by the
        // same fraction and its defect points the same way in the orbit's frame.
        let alike = mean_coherence(1, |rows, _| {
            let t0 = rows[0];
            for t in &mut rows[..n] {
                *t = t0 + (*t - t0) * (1.0 + 1e-4);
            }
        });
        assert!(alike > 0.9 * alike_bound && alike <= alike_bound + 1e-9, "{alike}");
        // Independent: every node after the first carries its own velocity kick, on an arc
        // re-propagated from kicked node to kicked node, so segment k's defect is kick k.
        let independent = mean_coherence(200, |rows, trial| {
            let mut noise = traj_core::rng::NoiseStream::new(11, trial);
            let dt = rows[1] - rows[0];
            let mut s = PlanarState::new(rows[n], rows[2 * n], rows[3 * n], rows[4 * n]);
            for k in 1..n {
                s = kepler::propagate(&s, dt, MU_SUN_KM3_S2).unwrap();
                let (a, b) = noise.gaussian_pair();
                s.v.x += 1e-4 * f64::from(a);
                s.v.y += 1e-4 * f64::from(b);
                rows[n + k] = s.r.x;
                rows[2 * n + k] = s.r.y;
                rows[3 * n + k] = s.v.x;
                rows[4 * n + k] = s.v.y;
            }
        });
        assert!((0.7..1.3).contains(&independent), "{independent}");
        // Cancelling: independent errors on the node positions, so neighbouring defects
        // share each error with opposite signs and the sum telescopes.
        let cancelling = mean_coherence(200, |rows, trial| {
            let mut noise = traj_core::rng::NoiseStream::new(12, trial);
            for k in 0..n {
                let (a, b) = noise.gaussian_pair();
                rows[n + k] += 100.0 * f64::from(a);
                rows[2 * n + k] += 100.0 * f64::from(b);
            }
        });
        assert!(cancelling < 0.5, "{cancelling}");
    }
}

//! Tests of [`super`].

use super::*;
use crate::kepler;
use crate::state::PlanarState;
use proptest::prelude::*;

const MU: f64 = 1.0;

fn rel(a: Vec2, b: Vec2) -> f64 {
    (a - b).norm() / b.norm()
}

/// Propagates (r1, v1) for `tof` and returns the relative misses of r2 and v2.
///
/// `kepler::propagate` first. Arcs that pass very close to the focus (near-collision
/// hyperbolas at short tof, and transfers within a hair of 360 degrees in their direction
/// of travel, whose angular momentum is ~ sin(theta/2)) make it fail to converge or lose
/// accuracy; then the collision-regular [`levi_civita_propagate`] must land instead.
fn misses(r1: Vec2, r2: Vec2, tof: f64, mu: f64, sol: &LambertSolution) -> (f64, f64) {
    let start = PlanarState { r: r1, v: sol.v1 };
    let miss = |end: PlanarState| (rel(end.r, r2), rel(end.v, sol.v2));
    match kepler::propagate(&start, tof, mu).map(miss) {
        Ok((dr, dv)) if dr <= 1e-7 && dv <= 1e-7 => (dr, dv),
        _ => miss(levi_civita_propagate(start, tof, mu)),
    }
}

/// Complex product and conjugate on (re, im) pairs.
fn cmul(a: Vec2, b: Vec2) -> Vec2 {
    Vec2::new(a.x * b.x - a.y * b.y, a.x * b.y + a.y * b.x)
}
fn conj(a: Vec2) -> Vec2 {
    Vec2::new(a.x, -a.y)
}

/// `z - sin z` (or `sinh z - z` when `hyp`) without cancellation for small `z`.
fn z_minus_sin(z: f64, hyp: bool) -> f64 {
    if z.abs() > 0.5 {
        return if hyp { z.sinh() - z } else { z - z.sin() };
    }
    let (mut term, mut sum, z2) = (z * z * z / 6.0, 0.0, z * z);
    let sign = if hyp { 1.0 } else { -1.0 };
    for k in 0..12 {
        sum += term;
        term *= sign * z2 / ((2 * k + 4) as f64 * (2 * k + 5) as f64);
    }
    sum
}

/// Test-only two-body propagation by the Levi-Civita regularisation (independent of
/// `kepler`): with `x = u^2` (complex), `dt = |x| ds` and energy `eps`, the motion is the
/// oscillator `u'' = (eps/2) u`, solved in closed form, and `t(s)` is in closed form too,
/// inverted by bracketed Newton. Collisions are regular points, so
/// near-rectilinear arcs through the focus keep their accuracy.
fn levi_civita_propagate(s0: PlanarState, dt: f64, mu: f64) -> PlanarState {
    let r0 = s0.r.norm();
    let eps = 0.5 * s0.v.norm_squared() - mu / r0;
    // A complex square root of x0, without cancellation on either side of the y axis.
    let u0 = if s0.r.x >= 0.0 {
        let ux = (0.5 * (r0 + s0.r.x)).sqrt();
        Vec2::new(ux, 0.5 * s0.r.y / ux)
    } else {
        let uy = (0.5 * (r0 - s0.r.x)).sqrt();
        Vec2::new(0.5 * s0.r.y / uy, uy)
    };
    let du0 = cmul(s0.v, conj(u0)) * 0.5;
    let hyp = eps > 0.0;
    let w = (0.5 * eps.abs()).sqrt();
    // u(s) = u0 C(s) + du0 S(s); C = cos ws or cosh ws, S = sin(ws)/w or sinh(ws)/w.
    let cs = |s: f64| -> (f64, f64, f64) {
        if w == 0.0 {
            return (1.0, s, 0.0);
        }
        let z = w * s;
        if hyp {
            (z.cosh(), z.sinh() / w, w * w)
        } else {
            (z.cos(), z.sin() / w, -w * w)
        }
    };
    let (a2, b2, ab) = (u0.norm_squared(), du0.norm_squared(), u0.dot(&du0));
    let u_at = |s: f64| {
        let (c, sv, k) = cs(s);
        (u0 * c + du0 * sv, u0 * (k * sv) + du0 * c)
    };
    // t(s) two ways, whichever rounds less: (a) |u0|^2 I_cc + |du0|^2 I_ss + 2 u0.du0 I_cs
    // with the integrals of C^2, S^2, C S (cancels when u passes near 0); (b) from
    // d(u.u')/ds = eps |u|^2 + mu/2: t = (u.u' - u0.du0 - mu s / 2) / eps (bad as eps -> 0).
    let t_of = |s: f64| -> f64 {
        let (_, sv, _) = cs(s);
        let z2 = 2.0 * w * s;
        // I_ss = (2ws - sin 2ws) / (4 w^3) (elliptic) or (sinh 2ws - 2ws) / (4 w^3).
        let i_ss = if w == 0.0 {
            s * s * s / 3.0
        } else {
            z_minus_sin(z2, hyp) / (4.0 * w * w * w)
        };
        let i_cc = if hyp { s + w * w * i_ss } else { s - w * w * i_ss };
        let i_cs = 0.5 * sv * sv;
        let (p, q, r) = (a2 * i_cc, b2 * i_ss, 2.0 * ab * i_cs);
        let err_a = p.abs() + q.abs() + r.abs();
        let (u, du) = u_at(s);
        let (m, n, o) = (u.dot(&du), ab, 0.5 * mu * s);
        let err_b = (m.abs() + n.abs() + o) / eps.abs();
        if err_a <= err_b { p + q + r } else { (m - n - o) / eps }
    };
    let (mut lo, mut hi) = (0.0, dt / r0);
    while t_of(hi) < dt {
        lo = hi;
        hi *= 2.0;
    }
    let mut s = 0.5 * (lo + hi);
    for _ in 0..300 {
        let f = t_of(s) - dt;
        if f > 0.0 {
            hi = s
        } else {
            lo = s
        }
        let mut next = s - f / u_at(s).0.norm_squared();
        if !(next > lo && next < hi) {
            next = 0.5 * (lo + hi);
        }
        if next == s || hi - lo <= 2.0 * f64::EPSILON * hi {
            break;
        }
        s = next;
    }
    let (u, du) = u_at(s);
    let r = cmul(u, u);
    let v = cmul(du, Vec2::new(u.x, u.y)) * (2.0 / u.norm_squared());
    PlanarState { r, v }
}

fn izzo(r1: Vec2, r2: Vec2, tof: f64, mu: f64, direction: Direction) -> (Vec2, Vec2) {
    // lambert_izzo takes the plane from r1 x r2 and the way explicitly.
    let cross = r1.x * r2.y - r1.y * r2.x;
    let short = (cross > 0.0) == (direction == Direction::Prograde);
    let input = lambert_izzo::LambertInput {
        r1: [r1.x, r1.y, 0.0],
        r2: [r2.x, r2.y, 0.0],
        tof,
        mu,
        way: if short {
            lambert_izzo::TransferWay::Short
        } else {
            lambert_izzo::TransferWay::Long
        },
        revolutions: lambert_izzo::RevolutionBudget::SingleOnly,
    };
    let sol = lambert_izzo::lambert(&input).unwrap().single;
    (Vec2::new(sol.v1[0], sol.v1[1]), Vec2::new(sol.v2[0], sol.v2[1]))
}

fn polar(radius: f64, angle: f64) -> Vec2 {
    Vec2::new(radius * angle.cos(), radius * angle.sin())
}

#[test]
fn solves_across_fifty_decades_of_time_of_flight() {
    // Non-dimensional T from about 1e-50 (x ~ 1e50, hyperbolic) to 1e15 (x -> -1).
    for angle in [0.0, 1.0, PI, 4.0, TAU - 1e-9] {
        for direction in [Direction::Prograde, Direction::Retrograde] {
            for k in -50..=15 {
                let tof = 10f64.powi(k);
                let sol = solve(Vec2::new(1.0, 0.0), polar(1.5, angle), tof, MU, direction);
                assert!(sol.is_ok(), "angle {angle} tof 1e{k}: {sol:?}");
            }
        }
    }
}

#[test]
fn vallado_example_7_5() {
    // Vallado, Fundamentals of Astrodynamics and Applications (4th ed.), Example 7-5.
    let mu = 398_600.441_8;
    let r1 = Vec2::new(15_945.34, 0.0);
    let r2 = Vec2::new(12_214.838_99, 10_249.467_31);
    let sol = solve(r1, r2, 76.0 * 60.0, mu, Direction::Prograde).unwrap();
    assert!(rel(sol.v1, Vec2::new(2.058_913, 2.915_965)) < 1e-6, "{sol:?}");
    assert!(rel(sol.v2, Vec2::new(-3.451_565, 0.910_315)) < 1e-6, "{sol:?}");
}

#[test]
fn curtis_example_5_2_in_its_own_plane() {
    // Curtis, Orbital Mechanics for Engineering Students, Example 5.2 (3-D, prograde):
    // solved in the plane of r1 and r2 and rotated back.
    type V3 = nalgebra::Vector3<f64>;
    let mu = 398_600.0;
    let (r1, r2) = (V3::new(5000.0, 10_000.0, 2100.0), V3::new(-14_600.0, 2500.0, 7000.0));
    let e1 = r1.normalize();
    let n = r1.cross(&r2).normalize();
    let e2 = n.cross(&e1);
    let to_plane = |v: V3| Vec2::new(v.dot(&e1), v.dot(&e2));
    let back = |v: Vec2| e1 * v.x + e2 * v.y;
    let sol = solve(to_plane(r1), to_plane(r2), 3600.0, mu, Direction::Prograde).unwrap();
    let (v1, v2) = (back(sol.v1), back(sol.v2));
    let expect_v1 = V3::new(-5.9925, 1.9254, 3.2456);
    let expect_v2 = V3::new(-3.3125, -4.1966, -0.38529);
    assert!((v1 - expect_v1).norm() < 1e-4 * expect_v1.norm(), "{v1:?}");
    assert!((v2 - expect_v2).norm() < 1e-4 * expect_v2.norm(), "{v2:?}");
}

#[test]
fn recovers_propagated_orbits() {
    // (state, tof, direction): prograde and retrograde ellipses on both sides of 180
    // degrees, a hyperbola, and a near-parabola.
    let cases = [
        (PlanarState::new(1.0, 0.0, 0.1, 1.1), 2.0, Direction::Prograde),
        (PlanarState::new(1.0, 0.0, 0.1, 1.1), 6.0, Direction::Prograde),
        (PlanarState::new(1.2, 0.3, -0.1, -0.9), 1.5, Direction::Retrograde),
        (PlanarState::new(1.2, 0.3, -0.1, -0.9), 5.0, Direction::Retrograde),
        (PlanarState::new(0.8, -0.5, 1.3, 1.0), 3.0, Direction::Prograde),
        (
            PlanarState::new(1.0, 0.0, 0.0, 2.0_f64.sqrt() * (1.0 - 1e-9)),
            2.0,
            Direction::Prograde,
        ),
    ];
    for (start, tof, direction) in cases {
        let end = kepler::propagate(&start, tof, MU).unwrap();
        let sol = solve(start.r, end.r, tof, MU, direction).unwrap();
        assert!(rel(sol.v1, start.v) < 1e-12, "{start:?} {tof}: {sol:?}");
        assert!(rel(sol.v2, end.v) < 1e-12, "{start:?} {tof}: {sol:?}");
        assert!((1..=4).contains(&sol.iterations), "{sol:?}");
    }
}

#[test]
fn levi_civita_helper_agrees_with_kepler() {
    for (st, dt) in [
        (PlanarState::new(1.0, 0.2, 0.1, 1.1), 7.0),
        (PlanarState::new(-0.5, 1.2, -0.9, -0.3), 3.0),
        (PlanarState::new(0.8, -0.5, 1.3, 1.0), 3.0),
        (PlanarState::new(0.0, -2.0, 1.0, 0.0), 0.01),
        (PlanarState::new(-1.0, 0.0, 0.0, 2.0_f64.sqrt()), 5.0),
    ] {
        let a = kepler::propagate(&st, dt, MU).unwrap();
        let b = levi_civita_propagate(st, dt, MU);
        assert!(rel(b.r, a.r) < 1e-12 && rel(b.v, a.v) < 1e-12, "{st:?}: {a:?} {b:?}");
    }
}

#[test]
fn hyperbola_grazing_the_focus() {
    // A 233-degree prograde transfer in 1.9e-3 time units: a hyperbola (e = 2.2) that
    // swings 1.1e-5 from the focus. kepler::propagate does not converge across that
    // periapsis (reported); lambert_izzo and the Levi-Civita propagator confirm the arc.
    let (r1, r2) = (polar(0.3, 0.0), polar(0.3, 4.073_463_322_374_113));
    let tof = 10f64.powf(-2.730_077_722_070_901);
    let sol = solve(r1, r2, tof, MU, Direction::Prograde).unwrap();
    let (v1, v2) = izzo(r1, r2, tof, MU, Direction::Prograde);
    assert!(rel(sol.v1, v1) < 1e-12 && rel(sol.v2, v2) < 1e-12, "{sol:?}");
    let end = levi_civita_propagate(PlanarState { r: r1, v: sol.v1 }, tof, MU);
    assert!(rel(end.r, r2) < 1e-10 && rel(end.v, sol.v2) < 1e-10, "{end:?}");
}

#[test]
fn former_property_test_failures_land() {
    // Cases the property test once shrank to (each failed in kepler::propagate, not here):
    // an exact-180-degree near-collision hyperbola, an exact-360-degree (rectilinear,
    // through-the-focus) arc and a 1e-8 rad retrograde-sense near-collision hyperbola.
    for (rad1, rad2, theta, log_tof, direction) in [
        (
            3.698_876_184_262_340_8,
            0.3,
            PI,
            -2.856_924_445_449_384_7,
            Direction::Prograde,
        ),
        (
            1.208_074_050_130_075_5,
            0.3,
            TAU,
            -1.856_219_591_679_070_2,
            Direction::Prograde,
        ),
        (
            1.000_006_514_031_660_5,
            1.645_784_398_611_621_6,
            1.364_548_368_943_789e-8,
            -2.128_343_174_838_101,
            Direction::Retrograde,
        ),
    ] {
        let (r1, r2) = (polar(rad1, 0.0), polar(rad2, theta));
        let tof = 10f64.powf(log_tof);
        let sol = solve(r1, r2, tof, MU, direction).unwrap();
        let (dr, dv) = misses(r1, r2, tof, MU, &sol);
        assert!(dr <= 1e-6 && dv <= 1e-6, "{dr:e} {dv:e} {sol:?}");
    }
}

#[test]
fn half_circle_is_regular() {
    // Exactly 180 degrees: lambda = 0, no plane ambiguity because the normal is fixed.
    let (r1, r2) = (Vec2::new(1.0, 0.0), Vec2::new(-1.0, 0.0));
    let pro = solve(r1, r2, PI, MU, Direction::Prograde).unwrap();
    assert!((pro.v1 - Vec2::new(0.0, 1.0)).norm() < 1e-14, "{pro:?}");
    assert!((pro.v2 - Vec2::new(0.0, -1.0)).norm() < 1e-14, "{pro:?}");
    let retro = solve(r1, r2, PI, MU, Direction::Retrograde).unwrap();
    assert!((retro.v1 - Vec2::new(0.0, -1.0)).norm() < 1e-14, "{retro:?}");
    assert!((retro.v2 - Vec2::new(0.0, 1.0)).norm() < 1e-14, "{retro:?}");
    // A hair either side of 180 degrees gives a hair-different arc.
    for eps in [1e-12, -1e-12, 1e-8, -1e-8] {
        let r2 = polar(1.0, PI + eps);
        let sol = solve(r1, r2, PI, MU, Direction::Prograde).unwrap();
        assert!((sol.v1 - pro.v1).norm() < 10.0 * eps.abs() + 1e-14, "{eps}: {sol:?}");
    }
}

#[test]
fn radial_transfer() {
    // Zero transfer angle, r1 != r2: a rectilinear arc, velocity along the radius.
    let (r1, r2) = (Vec2::new(0.0, 1.0), Vec2::new(0.0, 2.0));
    for tof in [0.3, 1.0, 3.0] {
        for direction in [Direction::Prograde, Direction::Retrograde] {
            let sol = solve(r1, r2, tof, MU, direction).unwrap();
            assert_eq!(sol.v1.x, 0.0);
            assert_eq!(sol.v2.x, 0.0);
            let (dr, dv) = misses(r1, r2, tof, MU, &sol);
            assert!(dr < 1e-9 && dv < 1e-9, "{tof}: {dr:e} {dv:e} {sol:?}");
        }
    }
}

#[test]
fn bad_input_is_an_error() {
    let (r1, r2) = (Vec2::new(1.0, 0.0), Vec2::new(0.0, 1.5));
    let p = Direction::Prograde;
    let nan = f64::NAN;
    let inf = f64::INFINITY;
    for (a, b) in [
        (Vec2::new(nan, 0.0), r2),
        (r1, Vec2::new(0.0, inf)),
        (Vec2::new(-inf, 1.0), r2),
    ] {
        assert_eq!(solve(a, b, 1.0, MU, p), Err(LambertError::NonFinite));
    }
    assert_eq!(solve(r1, r2, nan, MU, p), Err(LambertError::NonFinite));
    assert_eq!(solve(r1, r2, inf, MU, p), Err(LambertError::NonFinite));
    assert_eq!(solve(r1, r2, 1.0, nan, p), Err(LambertError::NonFinite));
    assert_eq!(solve(r1, r2, 1.0, inf, p), Err(LambertError::NonFinite));
    assert_eq!(solve(r1, r2, 1.0, 0.0, p), Err(LambertError::NonPositiveMu));
    assert_eq!(solve(r1, r2, 1.0, -1.0, p), Err(LambertError::NonPositiveMu));
    assert_eq!(solve(r1, r2, 0.0, MU, p), Err(LambertError::NonPositiveTimeOfFlight));
    assert_eq!(solve(r1, r2, -1.0, MU, p), Err(LambertError::NonPositiveTimeOfFlight));
    assert_eq!(solve(Vec2::zeros(), r2, 1.0, MU, p), Err(LambertError::ZeroRadius));
    assert_eq!(solve(r1, Vec2::zeros(), 1.0, MU, p), Err(LambertError::ZeroRadius));
    assert_eq!(solve(r1, r1, 1.0, MU, p), Err(LambertError::DegenerateGeometry));
    assert_eq!(
        solve(r2, r2, 1.0, MU, Direction::Retrograde),
        Err(LambertError::DegenerateGeometry)
    );
    // Overflowing magnitudes are reported, not turned into NaN velocities.
    let huge = Vec2::new(1e200, 0.0);
    assert_eq!(solve(huge, r2, 1.0, MU, p), Err(LambertError::NonFinite));
    assert_eq!(
        solve_multi_rev(r1, r1, 1.0, MU, p, 1, Branch::Left),
        Err(LambertError::DegenerateGeometry)
    );
    assert_eq!(
        solve_multi_rev(r1, r2, -1.0, MU, p, 2, Branch::Right),
        Err(LambertError::NonPositiveTimeOfFlight)
    );
    for e in [
        LambertError::NoSolution,
        LambertError::NoConvergence,
        LambertError::ZeroRadius,
    ] {
        assert!(format!("{e}").starts_with("lambert: "));
    }
}

#[test]
fn extreme_but_finite_inputs_never_panic() {
    let values = [1e-300, 1e-12, 1e-3, 0.7, 1.0, 3.0, 1e6, 1e150, 1e300];
    let points = [
        Vec2::new(1.0, 0.0),
        Vec2::new(-1.0, 1e-300),
        Vec2::new(1.0, 1e-17),
        Vec2::new(0.0, -2.0),
    ];
    for &a in &points {
        for &b in &points {
            for &scale in &values {
                for &tof in &values {
                    for &mu in &values {
                        for direction in [Direction::Prograde, Direction::Retrograde] {
                            if let Ok(sol) = solve(a * scale, b, tof, mu, direction) {
                                assert!(sol.v1.x.is_finite() && sol.v2.y.is_finite());
                            }
                            for n in 1..3 {
                                let _ = solve_multi_rev(a * scale, b, tof, mu, direction, n, Branch::Left);
                            }
                        }
                    }
                }
            }
        }
    }
}

#[test]
fn transfer_angles() {
    let d = |r2: Vec2, direction| transfer_angle_rad(Vec2::new(2.0, 0.0), r2, direction);
    let close = |a: f64, b: f64| (a - b).abs() < 1e-15;
    assert!(close(d(Vec2::new(0.0, 1.0), Direction::Prograde), PI / 2.0));
    assert!(close(d(Vec2::new(0.0, 1.0), Direction::Retrograde), 1.5 * PI));
    assert!(close(d(Vec2::new(0.0, -1.0), Direction::Prograde), 1.5 * PI));
    assert!(close(d(Vec2::new(-1.0, 0.0), Direction::Prograde), PI));
    assert!(close(d(Vec2::new(-1.0, 0.0), Direction::Retrograde), PI));
    assert_eq!(d(Vec2::new(3.0, 0.0), Direction::Prograde), 0.0);
    assert_eq!(d(Vec2::new(3.0, 0.0), Direction::Retrograde), 0.0);
    assert!(d(Vec2::new(3.0, -0.0), Direction::Prograde).is_sign_positive());
    // Angles that would round to 2 pi stay below it.
    let a = d(Vec2::new(1.0, -1e-300), Direction::Prograde);
    assert_eq!(a, TAU.next_down());
    let b = d(Vec2::new(1.0, 1e-300), Direction::Retrograde);
    assert_eq!(b, TAU.next_down());
    assert!(d(Vec2::new(f64::NAN, 0.0), Direction::Prograde).is_nan());
}

#[test]
fn multi_rev_circle() {
    // Circle of radius 1: a quarter turn plus N full turns takes (2N + 1/2) pi.
    let (r1, r2) = (Vec2::new(1.0, 0.0), Vec2::new(0.0, 1.0));
    for n in 1..4u32 {
        let tof = (2.0 * n as f64 + 0.5) * PI;
        let left = solve_multi_rev(r1, r2, tof, MU, Direction::Prograde, n, Branch::Left).unwrap();
        let right = solve_multi_rev(r1, r2, tof, MU, Direction::Prograde, n, Branch::Right).unwrap();
        let circular = Vec2::new(0.0, 1.0);
        assert!(
            rel(left.v1, circular) < 1e-9 || rel(right.v1, circular) < 1e-9,
            "{left:?} {right:?}"
        );
        assert!(rel(left.v1, right.v1) > 1e-3, "the branches differ");
        for sol in [left, right] {
            let (dr, dv) = misses(r1, r2, tof, MU, &sol);
            assert!(dr < 1e-9 && dv < 1e-9, "{n}: {dr:e} {dv:e} {sol:?}");
        }
        // Zero revolutions through the same call.
        let zero = solve_multi_rev(r1, r2, tof, MU, Direction::Prograde, 0, Branch::Right).unwrap();
        assert_eq!(zero, solve(r1, r2, tof, MU, Direction::Prograde).unwrap());
        // Too short for N revolutions: below N pi in units of sqrt(s^3 / (2 mu)).
        let s = 0.5 * (2.0 + 2.0_f64.sqrt());
        let short = 0.99 * n as f64 * PI * (s * s * s / (2.0 * MU)).sqrt();
        assert_eq!(
            solve_multi_rev(r1, r2, short, MU, Direction::Prograde, n, Branch::Left),
            Err(LambertError::NoSolution)
        );
    }
}

#[test]
fn multi_rev_minimum_time_of_flight() {
    // Between N pi and T(x = 0) the Halley search for T_min decides; compare it with a
    // brute-force scan of T(x) and check both sides of the minimum.
    for (r2, n, direction) in [
        (polar(1.5, 1.0), 1u32, Direction::Prograde),
        (polar(0.7, 4.0), 2, Direction::Prograde),
        (polar(2.0, 2.5), 1, Direction::Retrograde),
        (polar(1.2, PI), 3, Direction::Prograde),
    ] {
        let r1 = Vec2::new(1.0, 0.0);
        let g = Geometry::new(r1, r2, 1.0, MU, direction).unwrap();
        let scale = 1.0 / g.t; // tof per unit of non-dimensional T
        let t_min = (1..20_000)
            .map(|i| g.tof(-1.0 + i as f64 * 1e-4, n).t)
            .fold(f64::INFINITY, f64::min);
        assert!(t_min < g.t00() + n as f64 * PI && t_min > n as f64 * PI);
        for branch in [Branch::Left, Branch::Right] {
            let below = solve_multi_rev(r1, r2, t_min * (1.0 - 1e-6) * scale, MU, direction, n, branch);
            assert_eq!(below, Err(LambertError::NoSolution), "{n} {branch:?}");
            let tof = t_min * (1.0 + 1e-3) * scale;
            let sol = solve_multi_rev(r1, r2, tof, MU, direction, n, branch).unwrap();
            let (dr, dv) = misses(r1, r2, tof, MU, &sol);
            assert!(dr < 1e-9 && dv < 1e-9, "{n} {branch:?}: {dr:e} {dv:e}");
        }
    }
}

#[test]
fn multi_rev_recovers_propagated_orbit() {
    let start = PlanarState::new(1.0, 0.0, 0.2, 1.05);
    let period = {
        let a = 1.0 / (2.0 / start.r.norm() - start.v.norm_squared() / MU);
        TAU * (a * a * a / MU).sqrt()
    };
    for (n, frac) in [(1u32, 0.3), (2, 0.7), (3, 0.55)] {
        let tof = (n as f64 + frac) * period;
        let end = kepler::propagate(&start, tof, MU).unwrap();
        let hit = [Branch::Left, Branch::Right]
            .into_iter()
            .map(|b| solve_multi_rev(start.r, end.r, tof, MU, Direction::Prograde, n, b).unwrap())
            .filter(|s| rel(s.v1, start.v) < 1e-10 && rel(s.v2, end.v) < 1e-10)
            .count();
        assert_eq!(hit, 1, "{n} revolutions: exactly one branch is the propagated orbit");
    }
}

#[test]
fn iteration_counts_over_random_problems() {
    // Deterministic LCG sweep: radii 0.3..5, any angle, tof log-uniform 1e-2..1e3, both
    // directions. Prints the histogram; asserts a small cap and a low mean.
    let mut state = 0x2545_F491_4F6C_DD1D_u64;
    let mut next = || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut histogram = [0u32; 16];
    let total = 50_000;
    for i in 0..total {
        let r1 = polar(0.3 + 4.7 * next(), TAU * next());
        let r2 = polar(0.3 + 4.7 * next(), TAU * next());
        let tof = 10f64.powf(-2.0 + 5.0 * next());
        let direction = if i % 2 == 0 {
            Direction::Prograde
        } else {
            Direction::Retrograde
        };
        let sol = solve(r1, r2, tof, MU, direction).unwrap();
        histogram[sol.iterations.min(15) as usize] += 1;
    }
    let mean = histogram
        .iter()
        .enumerate()
        .map(|(k, &n)| k as f64 * n as f64)
        .sum::<f64>()
        / total as f64;
    println!("iterations histogram {histogram:?}, mean {mean:.2}");
    assert!(mean < 3.0, "{histogram:?}");
    assert!(histogram[8..].iter().all(|&n| n == 0), "{histogram:?}");
}

/// Transfer angles: anywhere, or within 1e-6 deg of 180, 0 or 360 degrees.
fn transfer_angle() -> impl Strategy<Value = f64> {
    let tiny = 1e-6 * crate::constants::RAD_PER_DEG;
    prop_oneof![
        4 => 0.0..TAU,
        1 => (-tiny..tiny).prop_map(|d| PI + d),
        1 => 0.0..tiny,
        1 => (0.0..tiny).prop_map(|d| TAU - d),
        1 => Just(PI),
    ]
}

fn direction() -> impl Strategy<Value = Direction> {
    prop_oneof![Just(Direction::Prograde), Just(Direction::Retrograde)]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn solution_lands_on_r2(
        rad1 in 0.3..5.0f64, rad2 in 0.3..5.0f64, a1 in 0.0..TAU, theta in transfer_angle(),
        log_tof in -3.0..3.0f64, direction in direction(),
    ) {
        let (r1, r2) = (polar(rad1, a1), polar(rad2, a1 + theta));
        let tof = 10f64.powf(log_tof);
        let sol = match solve(r1, r2, tof, MU, direction) {
            Err(LambertError::DegenerateGeometry) if r1 == r2 => return Ok(()),
            other => other.unwrap(),
        };
        let (dr, dv) = misses(r1, r2, tof, MU, &sol);
        prop_assert!(dr <= 1e-6, "r2 miss {:e}: {:?}", dr, sol);
        prop_assert!(dv <= 1e-6, "v2 miss {:e}: {:?}", dv, sol);
    }

    #[test]
    fn agrees_with_lambert_izzo(
        rad1 in 0.3..5.0f64, rad2 in 0.3..5.0f64, a1 in 0.0..TAU, theta in 1e-3..(TAU - 1e-3),
        log_tof in -3.0..3.0f64, direction in direction(),
    ) {
        // lambert_izzo refuses (near-)collinear geometry; stay 1e-3 rad from it.
        prop_assume!((theta - PI).abs() > 1e-3);
        let (r1, r2) = (polar(rad1, a1), polar(rad2, a1 + theta));
        let tof = 10f64.powf(log_tof);
        let ours = solve(r1, r2, tof, MU, direction).unwrap();
        let (v1, v2) = izzo(r1, r2, tof, MU, direction);
        prop_assert!(rel(ours.v1, v1) < 1e-9, "{:?} vs {:?}", ours.v1, v1);
        prop_assert!(rel(ours.v2, v2) < 1e-9, "{:?} vs {:?}", ours.v2, v2);
    }

    #[test]
    fn retrograde_is_the_mirror_of_prograde(
        rad1 in 0.3..5.0f64, rad2 in 0.3..5.0f64, a1 in 0.0..TAU, theta in transfer_angle(),
        log_tof in -2.0..2.0f64,
    ) {
        let mirror = |v: Vec2| Vec2::new(v.x, -v.y);
        let (r1, r2) = (polar(rad1, a1), polar(rad2, a1 + theta));
        prop_assume!(r1 != r2);
        let tof = 10f64.powf(log_tof);
        let retro = solve(r1, r2, tof, MU, Direction::Retrograde).unwrap();
        let pro = solve(mirror(r1), mirror(r2), tof, MU, Direction::Prograde).unwrap();
        prop_assert!(rel(retro.v1, mirror(pro.v1)) < 1e-13);
        prop_assert!(rel(retro.v2, mirror(pro.v2)) < 1e-13);
        let a = transfer_angle_rad(r1, r2, Direction::Retrograde);
        let b = transfer_angle_rad(mirror(r1), mirror(r2), Direction::Prograde);
        prop_assert!((0.0..TAU).contains(&a));
        prop_assert!((a - b).abs() < 1e-12 || (a - b).abs() > TAU - 1e-12);
    }

    #[test]
    fn multi_rev_lands_on_r2(
        rad1 in 0.3..5.0f64, rad2 in 0.3..5.0f64, a1 in 0.0..TAU, theta in transfer_angle(),
        n in 1u32..4, margin in 0.0..2.0f64, left in any::<bool>(), direction in direction(),
    ) {
        let (r1, r2) = (polar(rad1, a1), polar(rad2, a1 + theta));
        prop_assume!(r1 != r2);
        // Above T(x = 0) = T00 + N pi an N-revolution arc always exists.
        let c = (r2 - r1).norm();
        let s = 0.5 * (rad1 + rad2 + c);
        let lambda = {
            let l = (1.0 - c / s).max(0.0).sqrt();
            if transfer_angle_rad(r1, r2, direction) > PI { -l } else { l }
        };
        let t0 = lambda.acos() + lambda * (1.0 - lambda * lambda).max(0.0).sqrt() + n as f64 * PI;
        let tof = t0 * (1.0 + margin) / (2.0 * MU / (s * s * s)).sqrt();
        let branch = if left { Branch::Left } else { Branch::Right };
        let sol = solve_multi_rev(r1, r2, tof, MU, direction, n, branch).unwrap();
        let (dr, dv) = misses(r1, r2, tof, MU, &sol);
        prop_assert!(dr <= 1e-6, "r2 miss {:e}: {:?}", dr, sol);
        prop_assert!(dv <= 1e-6, "v2 miss {:e}: {:?}", dv, sol);
        // Below N pi (non-dimensional) there is none.
        let short = 0.999 * n as f64 * PI / (2.0 * MU / (s * s * s)).sqrt();
        prop_assert_eq!(solve_multi_rev(r1, r2, short, MU, direction, n, branch), Err(LambertError::NoSolution));
    }
}

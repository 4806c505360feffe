//! Distribution distances between pooled samples.

/// The 1-D Wasserstein-1 (earth mover's) distance between the empirical distributions of
/// `a` and `b`, each value weighted equally within its set (the sets may differ in size):
///
/// ```text
///   W1 = integral over x of | F_a(x) - F_b(x) | dx
/// ```
///
/// with `F` the empirical CDFs; in the units of the values. Non-finite values are left
/// out; `None` when either set has no finite value. The CDF differences are formed in exact
/// integer arithmetic, so equal sets give exactly 0 and a set against a shifted copy of
/// itself gives the shift to rounding.
pub fn wasserstein1(a: &[f64], b: &[f64]) -> Option<f64> {
    let sorted = |v: &[f64]| {
        let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
        s.sort_unstable_by(f64::total_cmp);
        s
    };
    let (a, b) = (sorted(a), sorted(b));
    if a.is_empty() || b.is_empty() {
        return None;
    }
    let (na, nb) = (a.len() as u128, b.len() as u128);
    let denom = (na * nb) as f64;
    let (mut i, mut j) = (0usize, 0usize);
    let mut prev = a[0].min(b[0]);
    let mut sum = 0.0;
    while i < a.len() || j < b.len() {
        let x = match (a.get(i), b.get(j)) {
            (Some(&p), Some(&q)) => p.min(q),
            (Some(&p), None) => p,
            (None, Some(&q)) => q,
            (None, None) => unreachable!(),
        };
        // On [prev, x) the CDFs are i / na and j / nb.
        let diff = (i as u128 * nb).abs_diff(j as u128 * na);
        if diff != 0 {
            sum += diff as f64 / denom * (x - prev);
        }
        while a.get(i) == Some(&x) {
            i += 1;
        }
        while b.get(j) == Some(&x) {
            j += 1;
        }
        prev = x;
    }
    Some(sum)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * b.abs().max(1.0)
    }

    #[test]
    fn hand_computed_values() {
        // One point against two: half the mass moves 1, half moves 3.
        assert_eq!(wasserstein1(&[0.0], &[1.0, 3.0]), Some(2.0));
        // {0, 2} against {1}: each half moves 1.
        assert_eq!(wasserstein1(&[0.0, 2.0], &[1.0]), Some(1.0));
        // {0, 1, 2} against {0, 2}: |1/3 - 1/2| on [0, 1) and |2/3 - 1/2| on [1, 2).
        assert!(close(
            wasserstein1(&[0.0, 1.0, 2.0], &[0.0, 2.0]).unwrap(),
            1.0 / 3.0,
            1e-15
        ));
        // Duplicated values do not change an empirical distribution.
        assert_eq!(wasserstein1(&[0.0, 1.0], &[1.0, 0.0, 0.0, 1.0]), Some(0.0));
        // Order does not matter; the distance is symmetric.
        let (p, q) = ([3.0, -1.0, 4.0, 1.5], [2.0, 7.0, -3.0]);
        assert_eq!(wasserstein1(&p, &q), wasserstein1(&q, &p));
        // {-1, 1.5, 3, 4} vs {-3, 2, 7}, by hand: the CDFs differ by 1/3 on [-3, -1),
        // 1/12 on [-1, 1.5), 1/6 on [1.5, 2), 1/6 on [2, 3), 1/12 on [3, 4), 1/3 on [4, 7).
        let by_hand = 2.0 / 3.0 + 2.5 / 12.0 + 0.5 / 6.0 + 1.0 / 6.0 + 1.0 / 12.0 + 3.0 / 3.0;
        assert!(close(wasserstein1(&p, &q).unwrap(), by_hand, 1e-15));
    }

    #[test]
    fn shifted_copies_are_the_shift_apart() {
        // Closed form: W1(P, P shifted by c) = |c| for any P.
        let p: Vec<f64> = (0..5000)
            .map(|i| ((i as f64) * 0.618_034).fract().powi(3) * 4.0e8 - 2.0e8)
            .collect();
        for c in [1.0, -2.5e6, 3.3e7] {
            let q: Vec<f64> = p.iter().map(|x| x + c).collect();
            let w = wasserstein1(&p, &q).unwrap();
            assert!(close(w, c.abs(), 1e-9), "shift {c}: {w}");
        }
        // Two uniform grids on [0, 1] and [0.5, 1.5]: 0.5.
        let u: Vec<f64> = (0..1000).map(|i| i as f64 / 999.0).collect();
        let v: Vec<f64> = u.iter().map(|x| x + 0.5).collect();
        assert!(close(wasserstein1(&u, &v).unwrap(), 0.5, 1e-12));
    }

    #[test]
    fn uniform_against_a_point_mass() {
        // U[0, 1] against the point 0: E|U| = 1/2 (the grid approximates it to 1/(2n)).
        let u: Vec<f64> = (0..=10_000).map(|i| i as f64 / 10_000.0).collect();
        assert!(close(wasserstein1(&u, &[0.0]).unwrap(), 0.5, 1e-12));
        // Against its median: E|U - 1/2| = 1/4.
        assert!(close(wasserstein1(&u, &[0.5]).unwrap(), 0.25, 1e-4));
    }

    #[test]
    fn non_finite_values_are_left_out() {
        assert_eq!(wasserstein1(&[0.0, f64::NAN], &[1.0, f64::INFINITY]), Some(1.0));
        assert_eq!(wasserstein1(&[f64::NAN], &[1.0]), None);
        assert_eq!(wasserstein1(&[], &[1.0]), None);
        assert_eq!(wasserstein1(&[2.0], &[2.0]), Some(0.0));
    }
}

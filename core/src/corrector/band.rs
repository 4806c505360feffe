//! A banded linear system `A x = b` solved in caller-supplied storage: Gaussian elimination
//! with partial (row) pivoting, the right-hand side carried along, so no pivot indices are
//! stored.
//!
//! `A` is `N x N` with at most `kl` non-zeros below and `ku` above the diagonal. Row `i` is
//! stored as the window of columns `i - kl ..= i + kl + ku` (width [`band_width`]): the `kl`
//! extra columns on the right hold the fill that row interchanges create in `U`. Entry
//! `(i, j)` lives at `data[i * W + (j + kl - i)]`; columns outside the window are zero.
//! Storage is `N W` values, linear in `N`.
//!
//! Internal to the crate: [`super::refine`] is the public way in.

/// Values per stored row for lower bandwidth `kl` and upper `ku`: `2 kl + ku + 1`.
pub const fn band_width(kl: usize, ku: usize) -> usize {
    2 * kl + ku + 1
}

/// Why a banded solve failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum BandError {
    /// The storage or the right-hand side has the wrong length.
    Length,
    /// No usable pivot in this column (the matrix is singular to working precision).
    Singular {
        /// Column of the elimination step (0-based).
        column: usize,
    },
}

/// A mutable view of a banded `N x N` matrix in row-window storage (module docs).
pub struct BandMatrix<'a> {
    data: &'a mut [f64],
    n: usize,
    kl: usize,
    ku: usize,
}

impl<'a> BandMatrix<'a> {
    /// Zeroes `data` (at least `n * band_width(kl, ku)` values) and views it as an `n x n`
    /// band matrix.
    pub fn zeroed(data: &'a mut [f64], n: usize, kl: usize, ku: usize) -> Result<Self, BandError> {
        let len = n.checked_mul(band_width(kl, ku)).ok_or(BandError::Length)?;
        let data = data.get_mut(..len).ok_or(BandError::Length)?;
        data.fill(0.0);
        Ok(BandMatrix { data, n, kl, ku })
    }

    fn index(&self, i: usize, j: usize) -> Option<usize> {
        let w = band_width(self.kl, self.ku);
        let k = (j + self.kl)
            .checked_sub(i)
            .filter(|&k| k < w && i < self.n && j < self.n)?;
        Some(i * w + k)
    }

    /// Entry `(i, j)`, zero outside the stored window.
    pub fn get(&self, i: usize, j: usize) -> f64 {
        self.index(i, j).map_or(0.0, |k| self.data[k])
    }

    /// Sets entry `(i, j)` of the original matrix. Entries outside the band (`j < i - kl` or
    /// `j > i + ku`) are refused with [`BandError::Length`]: the solver would not see them.
    pub fn set(&mut self, i: usize, j: usize, v: f64) -> Result<(), BandError> {
        if j + self.kl < i || j > i + self.ku {
            return Err(BandError::Length);
        }
        let k = self.index(i, j).ok_or(BandError::Length)?;
        self.data[k] = v;
        Ok(())
    }

    /// Solves `A x = b` in place (`b` becomes `x`), destroying `A`. A pivot whose magnitude
    /// is at most `1e-14` times the largest entry of `A` counts as zero.
    pub fn solve(self, b: &mut [f64]) -> Result<(), BandError> {
        let (n, kl, ku) = (self.n, self.kl, self.ku);
        if b.len() != n {
            return Err(BandError::Length);
        }
        let scale = self.data.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let tiny = 1e-14 * scale;
        let last = |i: usize| (i + kl + ku).min(n - 1);
        for k in 0..n {
            // Pivot: the largest magnitude in column k among rows k ..= k + kl.
            let rows = k..=(k + kl).min(n - 1);
            let (p, pivot) =
                rows.map(|i| (i, self.get(i, k))).fold(
                    (k, 0.0f64),
                    |best, (i, v)| {
                        if v.abs() > best.1.abs() { (i, v) } else { best }
                    },
                );
            // Also catches NaN.
            if pivot.abs().partial_cmp(&tiny) != Some(core::cmp::Ordering::Greater) {
                return Err(BandError::Singular { column: k });
            }
            if p != k {
                for j in k..=last(k) {
                    let (a, c) = (self.index(k, j), self.index(p, j));
                    if let (Some(a), Some(c)) = (a, c) {
                        self.data.swap(a, c);
                    }
                }
                b.swap(k, p);
            }
            for i in k + 1..=(k + kl).min(n - 1) {
                let l = self.get(i, k) / pivot;
                if l == 0.0 {
                    continue;
                }
                for j in k + 1..=last(k) {
                    let akj = self.get(k, j);
                    if akj != 0.0
                        && let Some(idx) = self.index(i, j)
                    {
                        self.data[idx] -= l * akj;
                    }
                }
                b[i] -= l * b[k];
            }
        }
        for i in (0..n).rev() {
            let mut s = b[i];
            for (j, bj) in b.iter().enumerate().take(last(i) + 1).skip(i + 1) {
                s -= self.get(i, j) * bj;
            }
            b[i] = s / self.get(i, i);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::vec;
    use std::vec::Vec;

    /// Dense Gaussian elimination with partial pivoting, the reference.
    fn dense_solve(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Option<Vec<f64>> {
        let n = b.len();
        for k in 0..n {
            let p = (k..n).max_by(|&x, &y| a[x][k].abs().total_cmp(&a[y][k].abs()))?;
            if a[p][k] == 0.0 {
                return None;
            }
            a.swap(k, p);
            b.swap(k, p);
            for i in k + 1..n {
                let l = a[i][k] / a[k][k];
                let pivot_row = a[k].clone();
                for (aij, akj) in a[i].iter_mut().zip(&pivot_row).skip(k) {
                    *aij -= l * akj;
                }
                b[i] -= l * b[k];
            }
        }
        for i in (0..n).rev() {
            let s: f64 = (i + 1..n).map(|j| a[i][j] * b[j]).sum();
            b[i] = (b[i] - s) / a[i][i];
        }
        Some(b)
    }

    #[test]
    fn a_hand_solved_tridiagonal_system() {
        // [2 1 0; 1 2 1; 0 1 2] x = [3 4 3] has x = [1 1 1].
        let mut storage = vec![0.0; 3 * band_width(1, 1)];
        let mut m = BandMatrix::zeroed(&mut storage, 3, 1, 1).unwrap();
        for i in 0..3 {
            m.set(i, i, 2.0).unwrap();
            if i + 1 < 3 {
                m.set(i, i + 1, 1.0).unwrap();
                m.set(i + 1, i, 1.0).unwrap();
            }
        }
        assert_eq!(m.set(0, 2, 1.0), Err(BandError::Length));
        let mut b = [3.0, 4.0, 3.0];
        m.solve(&mut b).unwrap();
        for v in b {
            assert!((v - 1.0).abs() < 1e-15);
        }
    }

    #[test]
    fn pivoting_handles_a_zero_diagonal_and_singular_matrices_are_errors() {
        // [0 1; 1 0] x = [2 3]: needs a row swap.
        let mut storage = vec![0.0; 2 * band_width(1, 1)];
        let mut m = BandMatrix::zeroed(&mut storage, 2, 1, 1).unwrap();
        m.set(0, 1, 1.0).unwrap();
        m.set(1, 0, 1.0).unwrap();
        let mut b = [2.0, 3.0];
        m.solve(&mut b).unwrap();
        assert_eq!(b, [3.0, 2.0]);
        let mut m = BandMatrix::zeroed(&mut storage, 2, 1, 1).unwrap();
        m.set(0, 0, 1.0).unwrap();
        m.set(0, 1, 2.0).unwrap();
        m.set(1, 0, 2.0).unwrap();
        m.set(1, 1, 4.0).unwrap();
        assert_eq!(m.solve(&mut [1.0, 1.0]), Err(BandError::Singular { column: 1 }));
        assert!(BandMatrix::zeroed(&mut storage[..3], 2, 1, 1).is_err());
        let m = BandMatrix::zeroed(&mut storage, 2, 1, 1).unwrap();
        assert_eq!(m.solve(&mut [1.0]), Err(BandError::Length));
    }

    proptest! {
        /// Random band matrices (kl, ku up to 5, diagonal not dominant, so pivoting happens)
        /// agree with dense elimination.
        #[test]
        fn agrees_with_dense_elimination(
            n in 1usize..40,
            kl in 0usize..6,
            ku in 0usize..6,
            seed in any::<u64>(),
        ) {
            let mut s = seed | 1;
            let mut next = || super::super::tests::xorshift_pm1(&mut s);
            let mut dense = vec![vec![0.0; n]; n];
            let mut storage = vec![0.0; n * band_width(kl, ku)];
            let mut m = BandMatrix::zeroed(&mut storage, n, kl, ku).unwrap();
            for (i, row) in dense.iter_mut().enumerate() {
                for (j, v) in row.iter_mut().enumerate() {
                    if j + kl >= i && j <= i + ku {
                        *v = next();
                        m.set(i, j, *v).unwrap();
                    }
                }
            }
            let b: Vec<f64> = (0..n).map(|_| next()).collect();
            let want = dense_solve(dense.clone(), b.clone());
            let mut got = b.clone();
            match (m.solve(&mut got), want) {
                (Ok(()), Some(want)) => {
                    // Compare residuals rather than solutions (random matrices can be
                    // ill-conditioned): |A x - b| small relative to |A| |x|.
                    let norm_x = got.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1.0);
                    for (i, row) in dense.iter().enumerate() {
                        let r: f64 = row.iter().zip(&got).map(|(a, x)| a * x).sum::<f64>() - b[i];
                        prop_assert!(r.abs() <= 1e-9 * norm_x * n as f64, "row {} residual {}", i, r);
                    }
                    let norm_w = want.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1.0);
                    if norm_w < 1e6 {
                        for (g, w) in got.iter().zip(&want) {
                            prop_assert!((g - w).abs() <= 1e-6 * norm_w, "{} vs {}", g, w);
                        }
                    }
                }
                (Err(BandError::Singular { .. }), _) => {}
                (Ok(()), None) => prop_assert!(false, "dense elimination found it singular"),
                (Err(e), _) => prop_assert!(false, "{:?}", e),
            }
        }
    }
}

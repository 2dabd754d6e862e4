//! Small dense linear algebra on row-major slices, in place and without allocation: the inner loop
//! of every solver (normal equations, Cholesky, covariance).
//!
//! Each function takes the dimension `n` at run time; the common small sizes dispatch to copies
//! the compiler specialises for a constant `n` (unrolled, without bounds checks), from one body.

/// Calls `$f::<N>` for the sizes worth specialising, `$f::<0>` (run-time `n`) otherwise.
macro_rules! specialise {
    ($n:expr, $f:ident($($arg:expr),*)) => {
        match $n {
            3 => $f::<3>($($arg),*),
            4 => $f::<4>($($arg),*),
            5 => $f::<5>($($arg),*),
            6 => $f::<6>($($arg),*),
            // A Kalman filter's 5-DOF error state under constant velocity (position, velocity,
            // 2 tangent coordinates).
            8 => $f::<8>($($arg),*),
            // Full state (position, axis, strength, background), and two magnets of 5 DOF.
            9 => $f::<9>($($arg),*),
            10 => $f::<10>($($arg),*),
            _ => $f::<0>($($arg),*),
        }
    };
}

/// The dimension: the constant `N` when specialised, else the run-time `n`.
#[inline(always)]
pub const fn dim<const N: usize>(n: usize) -> usize {
    if N > 0 {
        N
    } else {
        n
    }
}

/// A = J^T J and g = J^T r for a row-major `m x n` Jacobian.
#[inline]
pub fn normal_equations(jac: &[f64], r: &[f64], n: usize, a: &mut [f64], g: &mut [f64]) {
    if n > WIDE {
        return normal_equations_wide(jac, r, n, a, g);
    }
    specialise!(n, normal_equations_n(jac, r, n, a, g))
}

/// Above this many columns the normal equations take four rows at a time.
const WIDE: usize = 16;

/// [`normal_equations`] for wide problems (a calibration's hundreds of parameters): four rows at
/// a time, so that each entry of A is loaded and stored once for four products (A no longer
/// fits in the first cache level), and a column that is zero in all four is passed over (block-
/// structured problems, each row depending on a few of the parameters).
fn normal_equations_wide(jac: &[f64], r: &[f64], n: usize, a: &mut [f64], g: &mut [f64]) {
    let (a, g) = (&mut a[..n * n], &mut g[..n]);
    a.fill(0.0);
    g.fill(0.0);
    let quads = r.len() / 4;
    for q in 0..quads {
        let rows = &jac[4 * q * n..4 * (q + 1) * n];
        let (j0, rest) = rows.split_at(n);
        let (j1, rest) = rest.split_at(n);
        let (j2, j3) = rest.split_at(n);
        let [r0, r1, r2, r3] = [r[4 * q], r[4 * q + 1], r[4 * q + 2], r[4 * q + 3]];
        for i in 0..n {
            let (x0, x1, x2, x3) = (j0[i], j1[i], j2[i], j3[i]);
            if x0 == 0.0 && x1 == 0.0 && x2 == 0.0 && x3 == 0.0 {
                continue;
            }
            g[i] += x0 * r0 + x1 * r1 + x2 * r2 + x3 * r3;
            let row = &mut a[i * n + i..(i + 1) * n];
            for (((aik, &y0), (&y1, &y2)), &y3) in row
                .iter_mut()
                .zip(&j0[i..])
                .zip(j1[i..].iter().zip(&j2[i..]))
                .zip(&j3[i..])
            {
                *aik += x0 * y0 + x1 * y1 + x2 * y2 + x3 * y3;
            }
        }
    }
    add_rows(&jac[4 * quads * n..], &r[4 * quads..], n, a, g);
    mirror_upper(a, n);
}

#[inline(always)]
fn normal_equations_n<const N: usize>(
    jac: &[f64],
    r: &[f64],
    n: usize,
    a: &mut [f64],
    g: &mut [f64],
) {
    let n = dim::<N>(n);
    let (a, g) = (&mut a[..n * n], &mut g[..n]);
    a.fill(0.0);
    g[..n].fill(0.0);
    add_rows(jac, r, n, a, g);
    mirror_upper(a, n);
}

/// Adds each row's products to the upper triangle of A and to g, one row at a time.
#[inline(always)]
fn add_rows(jac: &[f64], r: &[f64], n: usize, a: &mut [f64], g: &mut [f64]) {
    for (row, &ri) in jac.chunks_exact(n).zip(r) {
        for i in 0..n {
            let ji = row[i];
            g[i] += ji * ri;
            for k in i..n {
                a[i * n + k] += ji * row[k];
            }
        }
    }
}

/// Copies A's upper triangle into its lower one.
#[inline(always)]
fn mirror_upper(a: &mut [f64], n: usize) {
    for i in 0..n {
        for k in 0..i {
            a[i * n + k] = a[k * n + i];
        }
    }
}

/// Cholesky factorisation A = L L^T in place: the strict lower triangle holds L, the diagonal
/// holds 1 / L_ii (so solves multiply instead of divide). Returns false when A is not numerically
/// positive definite.
#[inline]
pub fn cholesky_in_place(a: &mut [f64], n: usize) -> bool {
    specialise!(n, cholesky_in_place_n(a, n))
}

#[inline(always)]
fn cholesky_in_place_n<const N: usize>(a: &mut [f64], n: usize) -> bool {
    let n = dim::<N>(n);
    let a = &mut a[..n * n];
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        // NaN and infinity fail with the non-positive.
        if !(d.is_finite() && d > 0.0) {
            return false;
        }
        let recip = 1.0 / d.sqrt();
        a[j * n + j] = recip;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s * recip;
        }
    }
    true
}

/// Solves L L^T x = b in place (b becomes x) with the factor from [`cholesky_in_place`].
#[inline]
pub fn cholesky_solve(l: &[f64], n: usize, b: &mut [f64]) {
    specialise!(n, cholesky_solve_n(l, n, b))
}

#[inline(always)]
fn cholesky_solve_n<const N: usize>(l: &[f64], n: usize, b: &mut [f64]) {
    let n = dim::<N>(n);
    let (l, b) = (&l[..n * n], &mut b[..n]);
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i * n + k] * b[k];
        }
        b[i] = s * l[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= l[k * n + i] * b[k];
        }
        b[i] = s * l[i * n + i];
    }
}

/// Inverse of A = L L^T from its Cholesky factor, into `inverse` (n x n, row-major):
/// A^-1 = L^-T L^-1, with L^-1 by forward substitution.
#[inline]
pub fn cholesky_inverse(l: &[f64], n: usize, inverse: &mut [f64]) {
    specialise!(n, cholesky_inverse_n(l, n, inverse))
}

#[inline(always)]
fn cholesky_inverse_n<const N: usize>(l: &[f64], n: usize, inverse: &mut [f64]) {
    let n = dim::<N>(n);
    let (l, inverse) = (&l[..n * n], &mut inverse[..n * n]);
    // L^-1 into the lower triangle of `inverse`.
    for i in 0..n {
        let recip = l[i * n + i];
        inverse[i * n + i] = recip;
        for j in 0..i {
            let mut s = 0.0;
            for k in j..i {
                s -= l[i * n + k] * inverse[k * n + j];
            }
            inverse[i * n + j] = s * recip;
        }
    }
    // (L^-T L^-1)_ij = sum_k>=max(i,j) Linv_ki Linv_kj; fill the upper triangle, then mirror.
    for i in 0..n {
        for j in i..n {
            let mut s = 0.0;
            for k in j..n {
                s += inverse[k * n + i] * inverse[k * n + j];
            }
            inverse[i * n + j] = s;
        }
    }
    for i in 0..n {
        for j in 0..i {
            inverse[i * n + j] = inverse[j * n + i];
        }
    }
}

/// Solves A x = b for a symmetric positive definite A (row-major n x n), b becoming x; `scratch`
/// (n x n) is overwritten. Returns false when A is not numerically positive definite. 3 x 3
/// systems, the 3-DOF tracking step, take a closed form: Sylvester's test for definiteness and
/// the adjugate, one division instead of Cholesky's chain of roots and divisions.
#[inline]
pub fn spd_solve(a: &[f64], n: usize, scratch: &mut [f64], b: &mut [f64]) -> bool {
    if n == 3 {
        let Some((adj, det)) = spd_adjugate_3(a) else {
            return false;
        };
        let inv_det = 1.0 / det;
        let x = [
            (adj[0] * b[0] + adj[1] * b[1] + adj[2] * b[2]) * inv_det,
            (adj[1] * b[0] + adj[3] * b[1] + adj[4] * b[2]) * inv_det,
            (adj[2] * b[0] + adj[4] * b[1] + adj[5] * b[2]) * inv_det,
        ];
        b[..3].copy_from_slice(&x);
        return true;
    }
    scratch[..n * n].copy_from_slice(&a[..n * n]);
    if !cholesky_in_place(scratch, n) {
        return false;
    }
    cholesky_solve(scratch, n, b);
    true
}

/// Inverse of a symmetric positive definite A into `inverse`; false when A is not positive
/// definite. Same closed form as [`spd_solve`] for 3 x 3, Cholesky otherwise.
#[inline]
pub fn spd_inverse(a: &[f64], n: usize, scratch: &mut [f64], inverse: &mut [f64]) -> bool {
    if n == 3 {
        let Some((adj, det)) = spd_adjugate_3(a) else {
            return false;
        };
        let inv_det = 1.0 / det;
        let [a00, a01, a02, a11, a12, a22] = adj.map(|v| v * inv_det);
        inverse[..9].copy_from_slice(&[a00, a01, a02, a01, a11, a12, a02, a12, a22]);
        return true;
    }
    scratch[..n * n].copy_from_slice(&a[..n * n]);
    if !cholesky_in_place(scratch, n) {
        return false;
    }
    cholesky_inverse(scratch, n, inverse);
    true
}

/// Upper triangle (00, 01, 02, 11, 12, 22) of the adjugate of a symmetric 3 x 3 matrix and its
/// determinant, when the matrix is positive definite with a margin for rounding (every leading
/// minor positive, relative to the scale of the entries).
#[inline(always)]
fn spd_adjugate_3(a: &[f64]) -> Option<([f64; 6], f64)> {
    let (m00, m01, m02, m11, m12, m22) = (a[0], a[1], a[2], a[4], a[5], a[8]);
    let c00 = m11 * m22 - m12 * m12;
    let c01 = m02 * m12 - m01 * m22;
    let c02 = m01 * m12 - m02 * m11;
    let det = m00 * c00 + m01 * c01 + m02 * c02;
    let minor2 = m00 * m11 - m01 * m01;
    // A determinant below this is rounding noise for entries of this size (cond ~ 1e13).
    let scale = m00 * m11 * m22;
    let definite =
        m00 > 0.0 && minor2 > 1e-13 * m00 * m11 && det > 1e-13 * scale && det.is_finite();
    if !definite {
        return None;
    }
    let c11 = m00 * m22 - m02 * m02;
    let c12 = m01 * m02 - m00 * m12;
    Some(([c00, c01, c02, c11, c12, minor2], det))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_and_inverts_a_known_system() {
        // A = [[4, 2, 0.4], [2, 5, 1], [0.4, 1, 3]]
        let a = [4.0, 2.0, 0.4, 2.0, 5.0, 1.0, 0.4, 1.0, 3.0];
        let mut l = a;
        assert!(cholesky_in_place(&mut l, 3));
        let mut x = [1.0, 2.0, 3.0];
        cholesky_solve(&l, 3, &mut x);
        for i in 0..3 {
            let ax: f64 = (0..3).map(|k| a[i * 3 + k] * x[k]).sum();
            assert!((ax - [1.0, 2.0, 3.0][i]).abs() < 1e-12);
        }
        let mut inv = [0.0; 9];
        cholesky_inverse(&l, 3, &mut inv);
        for i in 0..3 {
            for j in 0..3 {
                let p: f64 = (0..3).map(|k| a[i * 3 + k] * inv[k * 3 + j]).sum();
                assert!((p - if i == j { 1.0 } else { 0.0 }).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn closed_form_3x3_agrees_with_cholesky() {
        let a = [4.0, 2.0, 0.4, 2.0, 5.0, 1.0, 0.4, 1.0, 3.0];
        let mut scratch = [0.0; 9];
        let mut x = [1.0, 2.0, 3.0];
        assert!(spd_solve(&a, 3, &mut scratch, &mut x));
        let mut l = a;
        assert!(cholesky_in_place(&mut l, 3));
        let mut y = [1.0, 2.0, 3.0];
        cholesky_solve(&l, 3, &mut y);
        for i in 0..3 {
            assert!((x[i] - y[i]).abs() < 1e-14);
        }
        let (mut inv, mut inv_chol) = ([0.0; 9], [0.0; 9]);
        assert!(spd_inverse(&a, 3, &mut scratch, &mut inv));
        cholesky_inverse(&l, 3, &mut inv_chol);
        for i in 0..9 {
            assert!((inv[i] - inv_chol[i]).abs() < 1e-14);
        }
        // Indefinite and singular matrices are refused.
        let indefinite = [1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        assert!(!spd_solve(&indefinite, 3, &mut scratch, &mut x));
        let singular = [1.0, 1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        assert!(!spd_inverse(&singular, 3, &mut scratch, &mut inv));
    }

    #[test]
    fn general_size_solve_and_inverse() {
        // A 4 x 4 SPD matrix through the Cholesky path.
        let a = [
            5.0, 1.0, 0.5, 0.2, 1.0, 4.0, 0.3, 0.1, 0.5, 0.3, 3.0, 0.4, 0.2, 0.1, 0.4, 2.0,
        ];
        let mut scratch = [0.0; 16];
        let mut inv = [0.0; 16];
        assert!(spd_inverse(&a, 4, &mut scratch, &mut inv));
        for i in 0..4 {
            for j in 0..4 {
                let p: f64 = (0..4).map(|k| a[i * 4 + k] * inv[k * 4 + j]).sum();
                assert!((p - if i == j { 1.0 } else { 0.0 }).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn refuses_an_indefinite_matrix() {
        let mut a = [1.0, 2.0, 2.0, 1.0];
        assert!(!cholesky_in_place(&mut a, 2));
        let mut nan = [f64::NAN, 0.0, 0.0, 1.0];
        assert!(!cholesky_in_place(&mut nan, 2));
    }

    #[test]
    fn normal_equations_match_a_direct_product() {
        let jac = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]; // 3 x 2
        let r = [1.0, -1.0, 2.0];
        let mut a = [0.0; 4];
        let mut g = [0.0; 2];
        normal_equations(&jac, &r, 2, &mut a, &mut g);
        assert_eq!(a, [35.0, 44.0, 44.0, 56.0]);
        assert_eq!(g, [8.0, 10.0]);
    }

    /// The wide path (four rows at a time, zero columns passed over) against the direct sums,
    /// for a row count that leaves a remainder and a Jacobian with zero blocks.
    #[test]
    fn wide_normal_equations_match_the_direct_sums() {
        let (m, n) = (23, 40);
        let jac: Vec<f64> = (0..m * n)
            .map(|e| {
                let (i, k) = (e / n, e % n);
                // Each row sees the first four columns and a block of eight of its own.
                if k < 4 || (k - 4) / 8 == i % 4 {
                    ((e * 7919) % 101) as f64 / 50.0 - 1.0
                } else {
                    0.0
                }
            })
            .collect();
        let r: Vec<f64> = (0..m).map(|i| (i as f64 * 0.37).sin()).collect();
        let (mut a, mut g) = (vec![0.0; n * n], vec![0.0; n]);
        normal_equations(&jac, &r, n, &mut a, &mut g);
        for i in 0..n {
            let gi: f64 = (0..m).map(|row| jac[row * n + i] * r[row]).sum();
            assert!((g[i] - gi).abs() <= 1e-12, "g[{i}]");
            for k in 0..n {
                let aik: f64 = (0..m).map(|row| jac[row * n + i] * jac[row * n + k]).sum();
                assert!((a[i * n + k] - aik).abs() <= 1e-12, "a[{i}, {k}]");
            }
        }
    }
}

//! Numerical-Jacobian checks shared by the tests of residuals, camera models and propagators.
//!
//! Every analytic Jacobian in the crate is checked against central differences with
//! [`assert_jacobian`]. Jacobians with respect to manifold states are checked by handing the
//! helper a function of the *tangent perturbation* δ that already performs the retraction and
//! the local-coordinates map, e.g. for a right-perturbed pose `T` and a residual `r`:
//!
//! ```text
//! f(δ) = r(T · Exp(δ))            (vector-valued residual, Jacobian w.r.t. δ at δ = 0)
//! f(δ) = Log(g(T)⁻¹ · g(T·Exp(δ)))   (manifold-valued output, same convention on both sides)
//! ```
//!
//! and differentiating at δ = 0 ([`assert_tangent_jacobian`] is that shorthand).
//!
//! Entry comparison is absolute-or-relative: an entry passes when
//! `|analytic − numeric| ≤ tol · max(1, |numeric|)`; NaN never passes.

use core::ops::Range;

use nalgebra::{DMatrix, DVector};

/// A named sub-block of a Jacobian (e.g. "d residual / d rotation").
#[derive(Clone, Debug)]
pub struct JacobianBlock<'a> {
    pub name: &'a str,
    pub rows: Range<usize>,
    pub cols: Range<usize>,
}

impl<'a> JacobianBlock<'a> {
    pub fn new(name: &'a str, rows: Range<usize>, cols: Range<usize>) -> Self {
        Self { name, rows, cols }
    }
}

/// Central differences `(f(x + h e_j) − f(x − h e_j)) / (2h)`, column by column.
///
/// The divisor is the step actually representable in floating point, `(x_j+h) − (x_j−h)`,
/// so large `|x_j|` does not bias the quotient.
pub fn numerical_jacobian(
    f: impl Fn(&DVector<f64>) -> DVector<f64>,
    x: &DVector<f64>,
    h: f64,
) -> DMatrix<f64> {
    assert!(
        h > 0.0 && h.is_finite(),
        "numerical_jacobian: step h = {h} must be positive"
    );
    let m = f(x).len();
    let mut jac = DMatrix::zeros(m, x.len());
    let mut xp = x.clone();
    for j in 0..x.len() {
        let xj = x[j];
        xp[j] = xj + h;
        let fp = f(&xp);
        xp[j] = xj - h;
        let fm = f(&xp);
        xp[j] = xj;
        assert!(
            fp.len() == m && fm.len() == m,
            "numerical_jacobian: f changed output length ({m} at x, {} / {} at column {j})",
            fp.len(),
            fm.len()
        );
        let step = (xj + h) - (xj - h);
        jac.column_mut(j).copy_from(&((fp - fm) / step));
    }
    jac
}

/// Worst entry of one block, scored as `|a − n| / max(1, |n|)`.
#[derive(Clone, Copy, Debug)]
struct Worst {
    score: f64,
    row: usize,
    col: usize,
    analytic: f64,
    numeric: f64,
}

fn worst_in_block(analytic: &DMatrix<f64>, numeric: &DMatrix<f64>, b: &JacobianBlock) -> Worst {
    let mut worst: Option<Worst> = None;
    for r in b.rows.clone() {
        for c in b.cols.clone() {
            let (a, n) = (analytic[(r, c)], numeric[(r, c)]);
            let score = (a - n).abs() / n.abs().max(1.0);
            // NaN compares false everywhere; score it as the worst possible entry.
            let score = if score.is_nan() { f64::INFINITY } else { score };
            if worst.is_none_or(|w| score > w.score) {
                worst = Some(Worst {
                    score,
                    row: r,
                    col: c,
                    analytic: a,
                    numeric: n,
                });
            }
        }
    }
    worst.unwrap_or(Worst {
        score: 0.0,
        row: b.rows.start,
        col: b.cols.start,
        analytic: 0.0,
        numeric: 0.0,
    })
}

fn check_shapes(
    label: &str,
    analytic: &DMatrix<f64>,
    numeric: &DMatrix<f64>,
    blocks: &[JacobianBlock],
) {
    assert!(
        analytic.shape() == numeric.shape(),
        "{label}: analytic Jacobian is {:?} but f: R^{} -> R^{} gives {:?}",
        analytic.shape(),
        numeric.ncols(),
        numeric.nrows(),
        numeric.shape()
    );
    for b in blocks {
        assert!(
            b.rows.end <= numeric.nrows() && b.cols.end <= numeric.ncols(),
            "{label}: block `{}` (rows {:?}, cols {:?}) exceeds the {:?} Jacobian",
            b.name,
            b.rows,
            b.cols,
            numeric.shape()
        );
    }
}

fn whole(m: &DMatrix<f64>) -> [JacobianBlock<'static>; 1] {
    [JacobianBlock::new("full", 0..m.nrows(), 0..m.ncols())]
}

/// Largest `|a − n| / max(1, |n|)` over `blocks` (or the whole matrix if `blocks` is empty).
/// Non-panicking companion of [`assert_jacobian`], for measuring error budgets.
pub fn jacobian_error(
    f: impl Fn(&DVector<f64>) -> DVector<f64>,
    x: &DVector<f64>,
    analytic: &DMatrix<f64>,
    blocks: &[JacobianBlock],
    h: f64,
) -> f64 {
    let numeric = numerical_jacobian(f, x, h);
    check_shapes("jacobian_error", analytic, &numeric, blocks);
    let all = whole(&numeric);
    let blocks = if blocks.is_empty() { &all[..] } else { blocks };
    blocks
        .iter()
        .map(|b| worst_in_block(analytic, &numeric, b).score)
        .fold(0.0, f64::max)
}

/// Central differences of `f` at `x` (step `h` per coordinate), compared block by block
/// against `analytic`. An empty `blocks` slice checks the whole matrix as block "full".
///
/// # Panics
/// If any block has an entry with `|a − n| > tol · max(1, |n|)`. The message names `label`,
/// every failing block, its worst entry (global row, col), the analytic and numeric values,
/// and the tolerance. Also panics on shape mismatches or out-of-range blocks.
#[track_caller]
pub fn assert_jacobian(
    label: &str,
    f: impl Fn(&DVector<f64>) -> DVector<f64>,
    x: &DVector<f64>,
    analytic: &DMatrix<f64>,
    blocks: &[JacobianBlock],
    h: f64,
    tol: f64,
) {
    let numeric = numerical_jacobian(f, x, h);
    check_shapes(label, analytic, &numeric, blocks);
    let all = whole(&numeric);
    let blocks = if blocks.is_empty() { &all[..] } else { blocks };
    let failures: Vec<String> = blocks
        .iter()
        .filter_map(|b| {
            let w = worst_in_block(analytic, &numeric, b);
            (w.score > tol).then(|| {
                format!(
                    "block `{}` (rows {:?}, cols {:?}): worst entry (row {}, col {}) \
                     analytic = {:+.9e}, numeric = {:+.9e}, |diff| = {:.3e} > \
                     tol * max(1, |numeric|) = {:.3e}",
                    b.name,
                    b.rows,
                    b.cols,
                    w.row,
                    w.col,
                    w.analytic,
                    w.numeric,
                    (w.analytic - w.numeric).abs(),
                    tol * w.numeric.abs().max(1.0)
                )
            })
        })
        .collect();
    if !failures.is_empty() {
        panic!(
            "assert_jacobian `{label}` failed (tol = {tol:e}, h = {h:e}):\n  {}\nanalytic = {analytic:.6e}numeric = {numeric:.6e}",
            failures.join("\n  ")
        );
    }
}

/// [`assert_jacobian`] at δ = 0 of a `dim`-dimensional tangent perturbation; `f` performs
/// the retraction / local-coordinates itself (see the module docs).
#[track_caller]
pub fn assert_tangent_jacobian(
    label: &str,
    f: impl Fn(&DVector<f64>) -> DVector<f64>,
    dim: usize,
    analytic: &DMatrix<f64>,
    blocks: &[JacobianBlock],
    h: f64,
    tol: f64,
) {
    assert_jacobian(label, f, &DVector::zeros(dim), analytic, blocks, h, tol);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_for_quadratics() {
        // Central differences are exact (up to rounding) on quadratics.
        let f = |x: &DVector<f64>| DVector::from_vec(vec![x[0] * x[1], x[0] * x[0] - 3.0 * x[1]]);
        let x = DVector::from_vec(vec![2.0, -1.0]);
        let j = DMatrix::from_row_slice(2, 2, &[-1.0, 2.0, 4.0, -3.0]);
        assert!(jacobian_error(f, &x, &j, &[], 1e-3) < 1e-12);
        assert_jacobian("quadratic", f, &x, &j, &[], 1e-3, 1e-10);
    }

    #[test]
    #[should_panic(expected = "analytic Jacobian is (2, 2)")]
    fn shape_mismatch_is_reported() {
        let f = |x: &DVector<f64>| x.clone();
        let x = DVector::zeros(3);
        assert_jacobian("shape", f, &x, &DMatrix::zeros(2, 2), &[], 1e-6, 1e-6);
    }

    #[test]
    #[should_panic(expected = "worst entry (row 0, col 0)")]
    fn nan_fails() {
        let f = |x: &DVector<f64>| x.clone();
        let x = DVector::zeros(1);
        assert_jacobian(
            "nan",
            f,
            &x,
            &DMatrix::from_element(1, 1, f64::NAN),
            &[],
            1e-6,
            1.0,
        );
    }
}

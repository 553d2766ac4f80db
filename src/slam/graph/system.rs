//! The damped normal equations `(H + λI) δ = −g` with the landmarks eliminated.
//!
//! Landmarks that no factor shares with another landmark have a block-diagonal `H_ll` (3×3
//! blocks), so the reduced camera system `S = H_cc − H_cl H_ll⁻¹ H_lc`,
//! `S δ_c = −g_c + H_cl H_ll⁻¹ g_l` is formed block by block, factored by faer's dense LLᵀ
//! up to [`DENSE_MAX_DIM`] scalars (a VIO window of 25 keyframes is ~400) and by its sparse
//! LLᵀ (upper triangle) above, and the landmarks are back-substituted,
//! `δ_l = H_ll⁻¹ (−g_l − H_lc δ_c)`. Damping is gtsam's default `λ I` on every variable
//! (`diagonalDamping = false`), added before the elimination, so the step equals gtsam's full
//! damped solve up to rounding.

use std::collections::{BTreeMap, HashMap};

use faer::Side;
use faer::linalg::solvers::SolveCore;
use faer::sparse::{SparseColMat, Triplet};
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

use super::values::{RawKey, Values, VarKind};
use super::{GraphError, Linearized};

/// The landmarks that a factor (given by its keys) shares with another landmark: their
/// information is not block-diagonal, so they cannot be eliminated 3×3 block by block.
pub(crate) fn shared_landmarks<'a>(
    factor_keys: impl IntoIterator<Item = &'a [RawKey]>,
) -> std::collections::HashSet<RawKey> {
    let mut shared = std::collections::HashSet::new();
    for keys in factor_keys {
        let landmarks = || keys.iter().copied().filter(|k| k.kind == VarKind::Landmark);
        if landmarks().nth(1).is_some() {
            shared.extend(landmarks());
        }
    }
    shared
}

/// Where each variable lives in the solve.
#[derive(Clone, Copy, Debug)]
enum Slot {
    /// Reduced-system variable: index and scalar offset.
    Reduced { var: usize, offset: usize },
    /// Eliminated landmark index.
    Eliminated(usize),
}

/// Variable ordering: every key of `values`, landmarks eliminated where possible.
pub(crate) struct Ordering {
    slots: HashMap<RawKey, Slot>,
    reduced: Vec<(RawKey, usize)>,
    eliminated: Vec<RawKey>,
    n_reduced: usize,
}

impl Ordering {
    pub fn new(values: &Values, lins: &[Linearized], schur: bool) -> Self {
        let shared = shared_landmarks(lins.iter().map(|l| l.keys.as_slice()));
        let (eliminated, reduced): (Vec<RawKey>, Vec<RawKey>) = values
            .keys()
            .partition(|k| schur && k.kind == VarKind::Landmark && !shared.contains(k));
        Self::split(&reduced, &eliminated)
    }

    /// `reduced` in this order, then `eliminated` (landmarks that no factor shares with
    /// another landmark: the caller's guarantee).
    pub fn split(reduced: &[RawKey], eliminated: &[RawKey]) -> Self {
        let mut slots = HashMap::new();
        let mut red = Vec::new();
        let mut n = 0;
        for &k in reduced {
            slots.insert(
                k,
                Slot::Reduced {
                    var: red.len(),
                    offset: n,
                },
            );
            red.push((k, n));
            n += k.kind.dim();
        }
        for (l, &k) in eliminated.iter().enumerate() {
            slots.insert(k, Slot::Eliminated(l));
        }
        Self {
            slots,
            reduced: red,
            eliminated: eliminated.to_vec(),
            n_reduced: n,
        }
    }

    pub fn n_eliminated(&self) -> usize {
        self.eliminated.len()
    }
    pub fn n_reduced(&self) -> usize {
        self.n_reduced
    }
}

/// Reduced systems up to this many scalars are assembled and factored dense (faer's blocked
/// LLᵀ): the VIO's window (25 keyframes × 15 plus a few) is a few hundred, where a dense solve
/// beats building, ordering and factoring a sparse matrix whose Schur complement is nearly
/// full anyway. Larger systems use faer's sparse LLᵀ. Same equations either way (the choice
/// only changes the rounding).
const DENSE_MAX_DIM: usize = 2000;

/// The largest variable dimension (pose, bias).
const MAX_DIM: usize = 6;

/// One `H_cl` block (reduced variable × landmark), its `dim` rows used.
#[derive(Clone, Copy)]
struct Link {
    var: usize,
    offset: usize,
    dim: usize,
    w: nalgebra::SMatrix<f64, MAX_DIM, 3>,
}

/// The reduced-variable blocks of `H`.
enum Reduced {
    /// The upper triangle of the whole `n × n` matrix.
    Dense(faer::Mat<f64>),
    /// Blocks `(var_i, var_j)` with `i ≤ j`.
    Blocks(BTreeMap<(usize, usize), DMatrix<f64>>),
}

/// One landmark's `Y_a` stacked by rows, one array per column, and the runs of its links that
/// sit next to each other in the reduced system (a track seen by consecutive keyframes is one
/// run): the Schur update `S_ab −= Y_a W_bᵀ` (a ≤ b) of a column of `S` is then one long
/// three-term update per run instead of one per link, which vectorises.
#[derive(Default)]
struct StackedY {
    cols: [Vec<f64>; 3],
    /// Per link, its first row in `cols`.
    row: Vec<usize>,
    /// Runs of links `first..=last` with consecutive offsets.
    runs: Vec<(usize, usize)>,
}

impl StackedY {
    fn subtract_upper(
        &mut self,
        links: &[Link],
        y: &[nalgebra::SMatrix<f64, MAX_DIM, 3>],
        s: &mut faer::Mat<f64>,
    ) {
        for c in &mut self.cols {
            c.clear();
        }
        self.row.clear();
        self.runs.clear();
        for (a, (k, ya)) in links.iter().zip(y).enumerate() {
            self.row.push(self.cols[0].len());
            for (j, col) in self.cols.iter_mut().enumerate() {
                col.extend((0..k.dim).map(|r| ya[(r, j)]));
            }
            match self.runs.last_mut() {
                Some((_, last)) if links[*last].offset + links[*last].dim == k.offset => *last = a,
                _ => self.runs.push((a, a)),
            }
        }
        let [y0, y1, y2] = &self.cols;
        for (b, kb) in links.iter().enumerate() {
            for c in 0..kb.dim {
                let w = [kb.w[(c, 0)], kb.w[(c, 1)], kb.w[(c, 2)]];
                let col = s.col_as_slice_mut(kb.offset + c);
                for &(first, last) in &self.runs {
                    if first > b {
                        break;
                    }
                    let last = last.min(b);
                    let (r0, r1) = (self.row[first], self.row[last] + links[last].dim);
                    let dst = &mut col[links[first].offset..][..r1 - r0];
                    let (a0, a1, a2) = (&y0[r0..r1], &y1[r0..r1], &y2[r0..r1]);
                    for (i, d) in dst.iter_mut().enumerate() {
                        *d -= a0[i] * w[0] + a1[i] * w[1] + a2[i] * w[2];
                    }
                }
            }
        }
    }
}

/// The damped reduced matrix, its right-hand side and the damped landmark blocks' inverses.
type ReducedSystem = (Reduced, DVector<f64>, Vec<Matrix3<f64>>);

/// Undamped `H` and `g` in the ordering's block structure.
pub(crate) struct Assembly {
    hcc: Reduced,
    gc: DVector<f64>,
    hll: Vec<Matrix3<f64>>,
    gl: Vec<Vector3<f64>>,
    /// Per eliminated landmark, its `H_cl` blocks sorted by reduced variable.
    hcl: Vec<Vec<Link>>,
}

/// A solved step: reduced part and eliminated landmarks.
pub(crate) struct Step {
    pub dc: Vec<f64>,
    pub dl: Vec<Vector3<f64>>,
}

/// `Σ a_k b_k`, summed in order (the assembly's sums do not depend on how a library groups
/// them).
#[inline(always)]
fn dot_in_order(a: &[f64], b: &[f64]) -> f64 {
    let mut v = 0.0;
    for (x, y) in a.iter().zip(b) {
        v += x * y;
    }
    v
}

/// Calls `f(i, j, (aᵀ b)_ij)` for `a` (m × p) and `b` (m × q), both column-major, every
/// entry summed over the rows in order.
#[inline(always)]
fn for_each_at_b(a: &DMatrix<f64>, b: &DMatrix<f64>, mut f: impl FnMut(usize, usize, f64)) {
    let m = a.nrows();
    let (sa, sb) = (a.as_slice(), b.as_slice());
    for (j, cb) in sb.chunks_exact(m).enumerate() {
        for (i, ca) in sa.chunks_exact(m).enumerate() {
            f(i, j, dot_in_order(ca, cb));
        }
    }
}

/// Calls `f(r, c, H_rc)` over the `(i, j)` block of the factor's `H = AᵀA`: from its Gram
/// matrix when it has one (`cols`: the blocks' first columns), else from the blocks.
#[inline(always)]
fn for_each_h(
    lin: &Linearized,
    cols: &[usize],
    i: usize,
    j: usize,
    mut f: impl FnMut(usize, usize, f64),
) {
    match &lin.gram {
        Some(g) => {
            for c in 0..lin.blocks[j].ncols() {
                for r in 0..lin.blocks[i].ncols() {
                    f(r, c, g[(cols[i] + r, cols[j] + c)]);
                }
            }
        }
        None => for_each_at_b(&lin.blocks[i], &lin.blocks[j], f),
    }
}

/// `out += aᵀ r` for `a` (m × p) and `r` (m).
#[inline(always)]
fn add_at_r(a: &DMatrix<f64>, r: &DVector<f64>, out: &mut [f64]) {
    let m = a.nrows();
    for (o, ca) in out.iter_mut().zip(a.as_slice().chunks_exact(m)) {
        *o += dot_in_order(ca, r.as_slice());
    }
}

impl Assembly {
    pub fn new(ord: &Ordering, lins: &[Linearized]) -> Result<Self, GraphError> {
        Self::with_dense_limit(ord, lins, DENSE_MAX_DIM)
    }

    /// [`Assembly::new`] with another dense/sparse switch (tests run both paths on one graph).
    pub fn with_dense_limit(
        ord: &Ordering,
        lins: &[Linearized],
        dense_max_dim: usize,
    ) -> Result<Self, GraphError> {
        let ne = ord.eliminated.len();
        let n = ord.n_reduced;
        let mut a = Assembly {
            hcc: if n <= dense_max_dim {
                Reduced::Dense(faer::Mat::zeros(n, n))
            } else {
                Reduced::Blocks(BTreeMap::new())
            },
            gc: DVector::zeros(n),
            hll: vec![Matrix3::zeros(); ne],
            gl: vec![Vector3::zeros(); ne],
            hcl: vec![Vec::new(); ne],
        };
        for lin in lins {
            let slots: Vec<Slot> = lin
                .keys
                .iter()
                .map(|k| ord.slots.get(k).copied().ok_or(GraphError::UnknownKey(*k)))
                .collect::<Result<_, _>>()?;
            let cols: Vec<usize> = match &lin.gram {
                Some(_) => lin
                    .blocks
                    .iter()
                    .scan(0, |c, b| {
                        let at = *c;
                        *c += b.ncols();
                        Some(at)
                    })
                    .collect(),
                None => Vec::new(),
            };
            for (i, bi) in lin.blocks.iter().enumerate() {
                if bi.nrows() == 0 {
                    continue;
                }
                match slots[i] {
                    Slot::Reduced { offset, .. } => add_at_r(
                        bi,
                        &lin.r,
                        &mut a.gc.as_mut_slice()[offset..offset + bi.ncols()],
                    ),
                    Slot::Eliminated(l) => add_at_r(bi, &lin.r, a.gl[l].as_mut_slice()),
                }
                for (j, bj) in lin.blocks.iter().enumerate() {
                    match (slots[i], slots[j]) {
                        (
                            Slot::Reduced {
                                var: vi,
                                offset: oi,
                            },
                            Slot::Reduced {
                                var: vj,
                                offset: oj,
                            },
                        ) if vi <= vj => match &mut a.hcc {
                            Reduced::Dense(h) => {
                                for_each_h(lin, &cols, i, j, |r, c, v| h[(oi + r, oj + c)] += v)
                            }
                            Reduced::Blocks(b) => {
                                let blk = b
                                    .entry((vi, vj))
                                    .or_insert_with(|| DMatrix::zeros(bi.ncols(), bj.ncols()));
                                for_each_h(lin, &cols, i, j, |r, c, v| blk[(r, c)] += v);
                            }
                        },
                        (Slot::Reduced { var, offset }, Slot::Eliminated(l)) => {
                            let links = &mut a.hcl[l];
                            let at = match links.binary_search_by_key(&var, |k| k.var) {
                                Ok(at) => at,
                                Err(at) => {
                                    if bi.ncols() > MAX_DIM {
                                        return Err(GraphError::DimensionMismatch(format!(
                                            "a {}-dimensional variable beside a landmark",
                                            bi.ncols()
                                        )));
                                    }
                                    links.insert(
                                        at,
                                        Link {
                                            var,
                                            offset,
                                            dim: bi.ncols(),
                                            w: nalgebra::SMatrix::zeros(),
                                        },
                                    );
                                    at
                                }
                            };
                            let w = &mut links[at].w;
                            for_each_h(lin, &cols, i, j, |r, c, v| w[(r, c)] += v);
                        }
                        // Only the same landmark can meet itself (Ordering guarantees it).
                        (Slot::Eliminated(l), Slot::Eliminated(m)) if l == m => {
                            let h = &mut a.hll[l];
                            for_each_h(lin, &cols, i, j, |r, c, v| h[(r, c)] += v);
                        }
                        _ => {}
                    }
                }
            }
        }
        Ok(a)
    }

    /// The damped reduced system: `S` (upper triangle), `−g_c + H_cl V⁻¹ g_l` and the damped
    /// landmark blocks' inverses `V⁻¹`; `Err(SingularSystem)` if a landmark block is not
    /// positive definite.
    fn reduce(&self, ord: &Ordering, lambda: f64) -> Result<ReducedSystem, GraphError> {
        let n = ord.n_reduced;
        let mut rhs = -&self.gc;
        let mut vinv = Vec::with_capacity(self.hll.len());
        let mut s = match &self.hcc {
            Reduced::Dense(h) => {
                // faer's `Clone` copies entry by entry; the upper triangle is all LLᵀ reads.
                let mut s = faer::Mat::<f64>::zeros(n, n);
                for j in 0..n {
                    s.col_as_slice_mut(j)[..=j].copy_from_slice(&h.col_as_slice(j)[..=j]);
                }
                for i in 0..n {
                    s[(i, i)] += lambda;
                }
                Reduced::Dense(s)
            }
            Reduced::Blocks(b) => {
                let mut s = b.clone();
                for (var, (key, _)) in ord.reduced.iter().enumerate() {
                    let d = key.kind.dim();
                    let blk = s.entry((var, var)).or_insert_with(|| DMatrix::zeros(d, d));
                    for i in 0..d {
                        blk[(i, i)] += lambda;
                    }
                }
                Reduced::Blocks(s)
            }
        };
        let mut y: Vec<nalgebra::SMatrix<f64, MAX_DIM, 3>> = Vec::new();
        let mut stacked = StackedY::default();
        for (l, h) in self.hll.iter().enumerate() {
            let v = h + Matrix3::identity() * lambda;
            let inv = v.cholesky().map(|c| c.inverse()).ok_or_else(|| {
                GraphError::SingularSystem(format!("landmark block {}", ord.eliminated[l]))
            })?;
            let links = &self.hcl[l];
            // Y_a = W_a V⁻¹ (d_a × 3), so that S_ab −= Y_a W_bᵀ and rhs_a += Y_a g_l.
            y.clear();
            y.extend(links.iter().map(|k| k.w * inv));
            for (ka, ya) in links.iter().zip(&y) {
                let yg = ya * self.gl[l];
                for r in 0..ka.dim {
                    rhs[ka.offset + r] += yg[r];
                }
            }
            // `links` is sorted by reduced index, so a ≤ b below.
            match &mut s {
                Reduced::Dense(m) => stacked.subtract_upper(links, &y, m),
                Reduced::Blocks(m) => {
                    for (a, ka) in links.iter().enumerate() {
                        for kb in &links[a..] {
                            // Rows and columns past the variables' dimensions are zero.
                            let blk = y[a] * kb.w.transpose();
                            let e = m
                                .entry((ka.var, kb.var))
                                .or_insert_with(|| DMatrix::zeros(ka.dim, kb.dim));
                            for c in 0..kb.dim {
                                for r in 0..ka.dim {
                                    e[(r, c)] -= blk[(r, c)];
                                }
                            }
                        }
                    }
                }
            }
            vinv.push(inv);
        }
        Ok((s, rhs, vinv))
    }

    /// `H` and `g` of `lins` with the ordering's eliminated landmarks marginalised out
    /// (`λ = 0`): the information and information vector of the reduced variables, dense and
    /// symmetric, in the ordering's order.
    pub fn marginal(
        ord: &Ordering,
        lins: &[Linearized],
    ) -> Result<(DMatrix<f64>, DVector<f64>), GraphError> {
        let n = ord.n_reduced;
        let (s, rhs, _) = Self::with_dense_limit(ord, lins, usize::MAX)?.reduce(ord, 0.0)?;
        let Reduced::Dense(m) = &s else {
            unreachable!("assembled dense at any size")
        };
        let h = DMatrix::from_fn(n, n, |i, j| m[(i.min(j), i.max(j))]);
        Ok((h, -rhs))
    }

    /// Solves `(H + λI) δ = −g`; `Err(SingularSystem)` if a landmark block or the reduced
    /// system is not positive definite.
    pub fn solve(&self, ord: &Ordering, lambda: f64) -> Result<Step, GraphError> {
        let n = ord.n_reduced;
        let (s, rhs, vinv) = self.reduce(ord, lambda)?;
        let dc = if n == 0 {
            Vec::new()
        } else {
            let mut x = faer::Mat::<f64>::from_fn(n, 1, |i, _| rhs[i]);
            match &s {
                Reduced::Dense(m) => {
                    let llt = m.llt(Side::Upper).map_err(|e| {
                        GraphError::SingularSystem(format!("reduced system: {e:?}"))
                    })?;
                    llt.solve_in_place_with_conj(faer::Conj::No, x.as_mut());
                }
                Reduced::Blocks(blocks) => {
                    let mut trip = Vec::new();
                    for (&(vi, vj), blk) in blocks {
                        let (oi, oj) = (ord.reduced[vi].1, ord.reduced[vj].1);
                        for c in 0..blk.ncols() {
                            for r in 0..blk.nrows() {
                                if vi != vj || r <= c {
                                    trip.push(Triplet::new(oi + r, oj + c, blk[(r, c)]));
                                }
                            }
                        }
                    }
                    let mat = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &trip)
                        .map_err(|e| {
                            GraphError::SingularSystem(format!("sparse assembly: {e:?}"))
                        })?;
                    let llt = mat.sp_cholesky(Side::Upper).map_err(|e| {
                        GraphError::SingularSystem(format!("reduced system: {e:?}"))
                    })?;
                    llt.solve_in_place_with_conj(faer::Conj::No, x.as_mut());
                }
            }
            let dc: Vec<f64> = (0..n).map(|i| x[(i, 0)]).collect();
            if dc.iter().any(|v| !v.is_finite()) {
                return Err(GraphError::SingularSystem("non-finite step".into()));
            }
            dc
        };
        let mut dl = Vec::with_capacity(self.hll.len());
        for (l, inv) in vinv.iter().enumerate() {
            let mut b = -self.gl[l];
            for k in &self.hcl[l] {
                for c in 0..3 {
                    for r in 0..k.dim {
                        b[c] -= k.w[(r, c)] * dc[k.offset + r];
                    }
                }
            }
            dl.push(inv * b);
        }
        Ok(Step { dc, dl })
    }
}

impl Step {
    /// The step for one key.
    pub fn delta<'a>(&'a self, ord: &Ordering, key: RawKey) -> Option<&'a [f64]> {
        match ord.slots.get(&key)? {
            Slot::Reduced { offset, .. } => Some(&self.dc[*offset..*offset + key.kind.dim()]),
            Slot::Eliminated(l) => Some(self.dl[*l].as_slice()),
        }
    }

    /// `values ⊕ δ` for every key.
    pub fn retract(&self, ord: &Ordering, values: &Values) -> Result<Values, GraphError> {
        let mut out = values.clone();
        for (k, v) in values.iter() {
            let d = self.delta(ord, *k).ok_or(GraphError::UnknownKey(*k))?;
            out.set(*k, v.retract(d));
        }
        Ok(out)
    }

    /// gtsam's `linear.deltaError`: `(½Σ‖r‖², ½Σ‖Aδ + r‖²)` over the undamped linearisation.
    pub fn linear_errors(&self, ord: &Ordering, lins: &[Linearized]) -> (f64, f64) {
        let (mut old, mut new) = (0.0, 0.0);
        for l in lins {
            let mut e = l.r.clone();
            for (k, b) in l.keys.iter().zip(&l.blocks) {
                if let Some(d) = self.delta(ord, *k) {
                    e += b * DVector::from_column_slice(d);
                }
            }
            old += 0.5 * l.r.norm_squared();
            new += 0.5 * e.norm_squared();
        }
        (old, new)
    }
}

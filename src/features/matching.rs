//! Descriptor matching: brute-force Hamming with Lowe's ratio test and cross-check, and a
//! grid-accelerated matcher for tracking against a map (each query looks only at the train
//! features within a radius of its predicted position).
//!
//! Brute force follows `cv::BFMatcher(NORM_HAMMING)`: for each query, the train descriptor at the
//! smallest Hamming distance, ties to the lowest train index; with cross-check, kept only if that
//! train descriptor's own best query is this query (OpenCV's `crossCheck = true`). The ratio test
//! is the one Kimera's loop closer applies to `knnMatch(k = 2)`: keep the best when
//! `d₁ < ratio · d₂` (SPECS §6: ratio 0.9). `tests/matching_opencv.rs` checks both against OpenCV
//! 4.6 and finds the same matches on every case (bit-exact distances, same indices).
//!
//! The grid matcher is exact, not approximate: it returns what brute force returns when the train
//! set is cut to the features within `radius` of each prediction (a property test checks it).

use super::{Descriptor, FeatureError};

/// One correspondence between a query and a train descriptor.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Match {
    /// Index into the query descriptors.
    pub query: usize,
    /// Index into the train descriptors.
    pub train: usize,
    /// Hamming distance (bits).
    pub distance: u32,
}

/// The matcher's filters. All off by default, which is plain nearest-neighbour matching.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MatchParams {
    /// Lowe's ratio: keep the best match only if `best < ratio · second best` (SPECS §6: 0.9 in
    /// Kimera's loop closer). `None` disables the test. A query with a single candidate passes.
    pub ratio: Option<f32>,
    /// Keep a match only if the query is also the train descriptor's best match.
    pub cross_check: bool,
    /// Largest accepted Hamming distance (bits); `None` accepts any.
    pub max_distance: Option<u32>,
}

impl MatchParams {
    fn validate(&self) -> Result<(), FeatureError> {
        if let Some(r) = self.ratio
            && !(r > 0.0 && r <= 1.0)
        {
            return Err(FeatureError::InvalidParams {
                field: "ratio",
                reason: format!("must lie in (0, 1], got {r}"),
            });
        }
        Ok(())
    }
}

/// The best and second-best candidates seen so far for one descriptor.
#[derive(Clone, Copy, Debug)]
struct Best2 {
    index: usize,
    distance: u32,
    second: u32,
}

impl Best2 {
    const NONE: Best2 = Best2 {
        index: usize::MAX,
        distance: u32::MAX,
        second: u32::MAX,
    };

    /// Offers candidate `index` at `distance`; candidates must come in ascending index order so
    /// that ties go to the lowest index, as in OpenCV.
    fn offer(&mut self, index: usize, distance: u32) {
        if distance < self.distance {
            self.second = self.distance;
            self.distance = distance;
            self.index = index;
        } else if distance < self.second {
            self.second = distance;
        }
    }

    fn found(&self) -> bool {
        self.index != usize::MAX
    }

    fn passes(&self, params: &MatchParams) -> bool {
        if !self.found() {
            return false;
        }
        if let Some(max) = params.max_distance
            && self.distance > max
        {
            return false;
        }
        match params.ratio {
            // Compared in f64 so that `d₁ < r·d₂` is exact for 0..=256-bit distances.
            Some(r) if self.second != u32::MAX => {
                (self.distance as f64) < r as f64 * self.second as f64
            }
            _ => true,
        }
    }
}

/// Brute-force matching of every query against every train descriptor; the result is sorted by
/// query index, at most one match per query.
pub fn match_brute_force(
    query: &[Descriptor],
    train: &[Descriptor],
    params: &MatchParams,
) -> Result<Vec<Match>, FeatureError> {
    params.validate()?;
    let mut best = vec![Best2::NONE; query.len()];
    // The reverse direction (train → best query) only when cross-checking.
    let mut reverse = if params.cross_check {
        vec![Best2::NONE; train.len()]
    } else {
        Vec::new()
    };
    for (qi, q) in query.iter().enumerate() {
        for (ti, t) in train.iter().enumerate() {
            let d = q.hamming(t);
            best[qi].offer(ti, d);
            if params.cross_check {
                reverse[ti].offer(qi, d);
            }
        }
    }
    Ok(collect(&best, &reverse, params))
}

fn collect(best: &[Best2], reverse: &[Best2], params: &MatchParams) -> Vec<Match> {
    best.iter()
        .enumerate()
        .filter(|(qi, b)| {
            b.passes(params) && (!params.cross_check || reverse[b.index].index == *qi)
        })
        .map(|(qi, b)| Match {
            query: qi,
            train: b.index,
            distance: b.distance,
        })
        .collect()
}

/// The most cells a [`GridIndex`] allocates (its cell side doubles until the grid fits).
const MAX_GRID_CELLS: usize = 1 << 20;

/// A uniform grid over 2-D positions for radius queries.
#[derive(Clone, Debug)]
pub struct GridIndex {
    cell: f32,
    cols: usize,
    rows: usize,
    origin: [f32; 2],
    /// `starts[c]..starts[c + 1]` indexes `order` for cell c (row-major).
    starts: Vec<usize>,
    /// Point indices grouped by cell, ascending within each cell.
    order: Vec<usize>,
    points: Vec<[f32; 2]>,
}

impl GridIndex {
    /// Indexes `points` with square cells of side `cell` (px).
    pub fn new(points: &[[f32; 2]], cell: f32) -> Result<GridIndex, FeatureError> {
        if !(cell.is_finite() && cell > 0.0) {
            return Err(FeatureError::InvalidParams {
                field: "cell",
                reason: format!("must be finite and > 0, got {cell}"),
            });
        }
        if let Some(index) = points.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
            return Err(FeatureError::NonFinite {
                what: "grid positions",
                index,
            });
        }
        let (mut lo, mut hi) = ([f32::MAX; 2], [f32::MIN; 2]);
        for p in points {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        if points.is_empty() {
            (lo, hi) = ([0.0; 2], [0.0; 2]);
        }
        // Coarsen the cells when the points spread far (the index stays exact, only slower), so
        // that a few outlying points cannot make the grid huge.
        let mut cell = cell;
        let extent = |k: usize, cell: f32| ((hi[k] - lo[k]) / cell).floor() as usize + 1;
        while extent(0, cell).saturating_mul(extent(1, cell)) > MAX_GRID_CELLS {
            cell *= 2.0;
        }
        let (cols, rows) = (extent(0, cell), extent(1, cell));
        let mut grid = GridIndex {
            cell,
            cols,
            rows,
            origin: lo,
            starts: vec![0; cols * rows + 1],
            order: vec![0; points.len()],
            points: points.to_vec(),
        };
        let cells: Vec<usize> = points.iter().map(|p| grid.cell_of(p)).collect();
        for &c in &cells {
            grid.starts[c + 1] += 1;
        }
        for c in 0..cols * rows {
            grid.starts[c + 1] += grid.starts[c];
        }
        let mut fill = grid.starts.clone();
        for (i, &c) in cells.iter().enumerate() {
            grid.order[fill[c]] = i;
            fill[c] += 1;
        }
        Ok(grid)
    }

    fn cell_coord(&self, v: f32, k: usize, n: usize) -> usize {
        (((v - self.origin[k]) / self.cell).floor().max(0.0) as usize).min(n - 1)
    }

    fn cell_of(&self, p: &[f32; 2]) -> usize {
        self.cell_coord(p[1], 1, self.rows) * self.cols + self.cell_coord(p[0], 0, self.cols)
    }

    /// Calls `f` with the index of every point within `radius` of `center` (Euclidean,
    /// inclusive), in ascending index order.
    pub fn for_each_within(&self, center: [f32; 2], radius: f32, mut f: impl FnMut(usize)) {
        if self.points.is_empty() || !(radius >= 0.0) {
            return;
        }
        let span = |k: usize, n: usize| {
            let lo = center[k] - radius - self.origin[k];
            let hi = center[k] + radius - self.origin[k];
            if hi < 0.0 || lo > n as f32 * self.cell {
                return None;
            }
            Some((
                self.cell_coord(center[k] - radius, k, n),
                self.cell_coord(center[k] + radius, k, n),
            ))
        };
        let (Some((x0, x1)), Some((y0, y1))) = (span(0, self.cols), span(1, self.rows)) else {
            return;
        };
        let r2 = radius * radius;
        let mut hits = Vec::new();
        for cy in y0..=y1 {
            for cx in x0..=x1 {
                let c = cy * self.cols + cx;
                for &i in &self.order[self.starts[c]..self.starts[c + 1]] {
                    let p = self.points[i];
                    let (dx, dy) = (p[0] - center[0], p[1] - center[1]);
                    if dx * dx + dy * dy <= r2 {
                        hits.push(i);
                    }
                }
            }
        }
        hits.sort_unstable();
        hits.into_iter().for_each(&mut f);
    }
}

/// Guided matching against a map: query `i`, predicted at `predicted[i]`, is compared only with
/// the train descriptors whose positions lie within `radius` px of it. Same filters and tie rule
/// as [`match_brute_force`]; with cross-check, a train descriptor's best query is taken over the
/// queries that could see it.
pub fn match_guided(
    query: &[Descriptor],
    predicted: &[[f32; 2]],
    train: &[Descriptor],
    train_positions: &GridIndex,
    radius: f32,
    params: &MatchParams,
) -> Result<Vec<Match>, FeatureError> {
    params.validate()?;
    if predicted.len() != query.len() {
        return Err(FeatureError::LengthMismatch {
            what: "predicted positions (one per query descriptor)",
            expected: query.len(),
            got: predicted.len(),
        });
    }
    if train_positions.points.len() != train.len() {
        return Err(FeatureError::LengthMismatch {
            what: "train positions (one per train descriptor)",
            expected: train.len(),
            got: train_positions.points.len(),
        });
    }
    if !(radius.is_finite() && radius >= 0.0) {
        return Err(FeatureError::InvalidParams {
            field: "radius",
            reason: format!("must be finite and ≥ 0, got {radius}"),
        });
    }
    if let Some(index) = predicted
        .iter()
        .position(|p| !p.iter().all(|v| v.is_finite()))
    {
        return Err(FeatureError::NonFinite {
            what: "predicted positions",
            index,
        });
    }
    let mut best = vec![Best2::NONE; query.len()];
    let mut reverse = if params.cross_check {
        vec![Best2::NONE; train.len()]
    } else {
        Vec::new()
    };
    for (qi, (q, &p)) in query.iter().zip(predicted).enumerate() {
        train_positions.for_each_within(p, radius, |ti| {
            let d = q.hamming(&train[ti]);
            best[qi].offer(ti, d);
            if params.cross_check {
                reverse[ti].offer(qi, d);
            }
        });
    }
    Ok(collect(&best, &reverse, params))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_descriptors(n: usize, rng: &mut ChaCha8Rng) -> Vec<Descriptor> {
        (0..n).map(|_| Descriptor(rng.random())).collect()
    }

    /// `d` with `bits` distinct bits flipped.
    fn flipped(d: &Descriptor, bits: usize, rng: &mut ChaCha8Rng) -> Descriptor {
        let mut out = *d;
        let mut done = Vec::new();
        while done.len() < bits {
            let b = rng.random_range(0..256usize);
            if !done.contains(&b) {
                done.push(b);
                out.0[b / 8] ^= 1 << (b % 8);
            }
        }
        out
    }

    #[test]
    fn finds_planted_matches_and_filters_them() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let train = random_descriptors(200, &mut rng);
        // Queries 0..100 are train[2i] with 10 bits flipped; 100..150 are unrelated.
        let mut query: Vec<Descriptor> = (0..100)
            .map(|i| flipped(&train[2 * i], 10, &mut rng))
            .collect();
        query.extend(random_descriptors(50, &mut rng));
        let plain = match_brute_force(&query, &train, &MatchParams::default()).unwrap();
        assert_eq!(plain.len(), 150);
        for m in &plain[..100] {
            assert_eq!((m.train, m.distance), (2 * m.query, 10));
        }
        // Unrelated queries sit near 128 ± 8 bits from everything (the nearest of 200 about
        // 105): best and second best are close, so the ratio test drops them.
        let ratio = MatchParams {
            ratio: Some(0.8),
            ..MatchParams::default()
        };
        let kept = match_brute_force(&query, &train, &ratio).unwrap();
        assert!(kept.iter().all(|m| m.query < 100), "{kept:?}");
        assert_eq!(kept.len(), 100);
        let capped = MatchParams {
            max_distance: Some(9),
            ..MatchParams::default()
        };
        assert!(
            match_brute_force(&query, &train, &capped)
                .unwrap()
                .is_empty()
        );
    }

    #[test]
    fn cross_check_keeps_mutual_best_only() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let a = random_descriptors(1, &mut rng)[0];
        let far = flipped(&a, 100, &mut rng);
        // Two queries both nearest to train 0; only the closer one is its mutual best.
        let query = vec![flipped(&a, 3, &mut rng), flipped(&a, 5, &mut rng)];
        let train = vec![a, far];
        let plain = match_brute_force(&query, &train, &MatchParams::default()).unwrap();
        assert_eq!(plain.iter().map(|m| m.train).collect::<Vec<_>>(), [0, 0]);
        let cc = MatchParams {
            cross_check: true,
            ..MatchParams::default()
        };
        let mutual = match_brute_force(&query, &train, &cc).unwrap();
        assert_eq!(
            mutual,
            [Match {
                query: 0,
                train: 0,
                distance: 3
            }]
        );
    }

    #[test]
    fn ties_go_to_the_lowest_train_index() {
        let d = Descriptor([0x0f; 32]);
        let m = match_brute_force(&[d], &[d, d, d], &MatchParams::default()).unwrap();
        assert_eq!(m[0].train, 0);
        // A perfect tie fails any ratio test (0 < r·0 is false).
        let ratio = MatchParams {
            ratio: Some(0.9),
            ..MatchParams::default()
        };
        assert!(match_brute_force(&[d], &[d, d], &ratio).unwrap().is_empty());
        assert_eq!(match_brute_force(&[d], &[d], &ratio).unwrap().len(), 1);
    }

    #[test]
    fn guided_matching_equals_brute_force_on_the_train_subset_within_radius() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let train = random_descriptors(400, &mut rng);
        let train_pos: Vec<[f32; 2]> = (0..400)
            .map(|_| [rng.random_range(0.0..640.0), rng.random_range(0.0..512.0)])
            .collect();
        let query: Vec<Descriptor> = (0..150)
            .map(|i| flipped(&train[i * 2], rng.random_range(0..40), &mut rng))
            .collect();
        let predicted: Vec<[f32; 2]> = (0..150)
            .map(|i| {
                let p = train_pos[i * 2];
                [
                    p[0] + rng.random_range(-30.0..30.0),
                    p[1] + rng.random_range(-30.0..30.0),
                ]
            })
            .collect();
        let radius = 25.0;
        let grid = GridIndex::new(&train_pos, 16.0).unwrap();
        for cross_check in [false, true] {
            let params = MatchParams {
                ratio: Some(0.8),
                cross_check,
                max_distance: None,
            };
            let guided = match_guided(&query, &predicted, &train, &grid, radius, &params).unwrap();
            // Reference: per query, brute force over the train features inside the radius; for
            // the cross-check, over the queries whose radius covers that train feature.
            let near = |q: usize, t: usize| {
                let (dx, dy) = (
                    train_pos[t][0] - predicted[q][0],
                    train_pos[t][1] - predicted[q][1],
                );
                dx * dx + dy * dy <= radius * radius
            };
            let mut expected = Vec::new();
            for q in 0..query.len() {
                let mut b = Best2::NONE;
                (0..train.len())
                    .filter(|&t| near(q, t))
                    .for_each(|t| b.offer(t, query[q].hamming(&train[t])));
                if !b.passes(&params) {
                    continue;
                }
                if cross_check {
                    let mut r = Best2::NONE;
                    (0..query.len())
                        .filter(|&q2| near(q2, b.index))
                        .for_each(|q2| r.offer(q2, query[q2].hamming(&train[b.index])));
                    if r.index != q {
                        continue;
                    }
                }
                expected.push(Match {
                    query: q,
                    train: b.index,
                    distance: b.distance,
                });
            }
            assert_eq!(guided, expected, "cross_check = {cross_check}");
            assert!(guided.len() > 60, "{} guided matches", guided.len());
        }
    }

    #[test]
    fn bad_input_is_refused() {
        let d = [Descriptor([0; 32])];
        let bad_ratio = MatchParams {
            ratio: Some(1.5),
            ..MatchParams::default()
        };
        assert!(matches!(
            match_brute_force(&d, &d, &bad_ratio),
            Err(FeatureError::InvalidParams { field: "ratio", .. })
        ));
        assert!(GridIndex::new(&[[0.0, 0.0]], 0.0).is_err());
        assert!(matches!(
            GridIndex::new(&[[0.0, f32::NAN]], 8.0),
            Err(FeatureError::NonFinite { index: 0, .. })
        ));
        let grid = GridIndex::new(&[[1.0, 1.0]], 8.0).unwrap();
        let p = MatchParams::default();
        assert!(matches!(
            match_guided(&d, &[], &d, &grid, 5.0, &p),
            Err(FeatureError::LengthMismatch { .. })
        ));
        assert!(matches!(
            match_guided(&d, &[[0.0, 0.0]], &[], &grid, 5.0, &p),
            Err(FeatureError::LengthMismatch { .. })
        ));
        assert!(match_guided(&d, &[[0.0, 0.0]], &d, &grid, f32::NAN, &p).is_err());
        // Empty inputs are fine and give no matches.
        assert!(match_brute_force(&[], &d, &p).unwrap().is_empty());
        assert!(match_brute_force(&d, &[], &p).unwrap().is_empty());
        let empty = GridIndex::new(&[], 8.0).unwrap();
        assert!(
            match_guided(&d, &[[0.0, 0.0]], &[], &empty, 5.0, &p)
                .unwrap()
                .is_empty()
        );
    }
}

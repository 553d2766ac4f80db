//! Differential tests of `vistir::features::matching` against OpenCV 4.6's
//! `cv::BFMatcher(NORM_HAMMING)`: plain and cross-checked `match`, and `knnMatch(k = 2)` followed
//! by Lowe's ratio test, on descriptor sets with planted near-duplicates, exact ties and
//! unrelated descriptors.
//!
//! Parity target: the same (query, train, distance) triples on every case — distances are
//! integers, and both pick the lowest train index among ties.

mod common;

#[cfg(not(feature = "oracle-opencv"))]
#[test]
fn opencv_oracle_is_enabled_in_ci() {
    common::opencv_oracle_missing("matching");
}

#[cfg(feature = "oracle-opencv")]
mod oracle {
    use opencv::core::{DMatch, Mat, NORM_HAMMING, Vector, no_array};
    use opencv::features2d::BFMatcher;
    use opencv::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use vistir::features::Descriptor;
    use vistir::features::matching::{Match, MatchParams, match_brute_force};

    /// A query set with planted matches (a train descriptor with a few bits flipped), exact
    /// duplicates (ties) and unrelated descriptors, against a train set.
    fn case(seed: u64) -> (Vec<Descriptor>, Vec<Descriptor>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n_train = rng.random_range(1..300);
        let mut train: Vec<Descriptor> = (0..n_train).map(|_| Descriptor(rng.random())).collect();
        // Duplicate some train descriptors so ties occur.
        for _ in 0..n_train / 10 {
            let (a, b) = (rng.random_range(0..n_train), rng.random_range(0..n_train));
            train[b] = train[a];
        }
        let n_query = rng.random_range(1..300);
        let query = (0..n_query)
            .map(|_| {
                if rng.random_bool(0.6) {
                    let mut d = train[rng.random_range(0..n_train)];
                    for _ in 0..rng.random_range(0..60) {
                        let b = rng.random_range(0..256usize);
                        d.0[b / 8] ^= 1 << (b % 8);
                    }
                    d
                } else {
                    Descriptor(rng.random())
                }
            })
            .collect();
        (query, train)
    }

    fn to_mat(d: &[Descriptor]) -> Mat {
        let bytes: Vec<u8> = d.iter().flat_map(|d| d.0).collect();
        Mat::new_rows_cols_with_data(d.len() as i32, 32, &bytes)
            .expect("descriptor Mat")
            .try_clone()
            .expect("own the data")
    }

    fn from_dmatch(m: &DMatch) -> Match {
        Match {
            query: m.query_idx as usize,
            train: m.train_idx as usize,
            distance: m.distance as u32,
        }
    }

    fn opencv_match(query: &[Descriptor], train: &[Descriptor], cross_check: bool) -> Vec<Match> {
        let matcher = BFMatcher::create(NORM_HAMMING, cross_check).expect("BFMatcher");
        let mut out = Vector::<DMatch>::new();
        matcher
            .train_match(&to_mat(query), &to_mat(train), &mut out, &no_array())
            .expect("match");
        let mut v: Vec<Match> = out.iter().map(|m| from_dmatch(&m)).collect();
        v.sort_by_key(|m| m.query);
        v
    }

    fn opencv_ratio(query: &[Descriptor], train: &[Descriptor], ratio: f32) -> Vec<Match> {
        let matcher = BFMatcher::create(NORM_HAMMING, false).expect("BFMatcher");
        let mut out = Vector::<Vector<DMatch>>::new();
        matcher
            .knn_train_match(
                &to_mat(query),
                &to_mat(train),
                &mut out,
                2,
                &no_array(),
                false,
            )
            .expect("knnMatch");
        let mut v: Vec<Match> = out
            .iter()
            .filter_map(|pair| {
                let best = pair.get(0).ok()?;
                match pair.get(1) {
                    // OpenCV keeps `best < ratio·second`; its distances are finite, so `>=` rejects.
                    Ok(second) if best.distance >= ratio * second.distance => None,
                    _ => Some(from_dmatch(&best)),
                }
            })
            .collect();
        v.sort_by_key(|m| m.query);
        v
    }

    #[test]
    fn brute_force_matches_opencv_bfmatcher() {
        let (mut cases, mut matches) = (0, 0);
        for seed in 0..40 {
            let (query, train) = case(seed);
            for cross_check in [false, true] {
                let params = MatchParams {
                    cross_check,
                    ..MatchParams::default()
                };
                let ours = match_brute_force(&query, &train, &params).unwrap();
                let theirs = opencv_match(&query, &train, cross_check);
                assert_eq!(ours, theirs, "seed {seed}, cross_check {cross_check}");
                cases += 1;
                matches += ours.len();
            }
            for ratio in [0.7f32, 0.8, 0.9] {
                let params = MatchParams {
                    ratio: Some(ratio),
                    ..MatchParams::default()
                };
                let ours = match_brute_force(&query, &train, &params).unwrap();
                assert_eq!(
                    ours,
                    opencv_ratio(&query, &train, ratio),
                    "seed {seed}, ratio {ratio}"
                );
                cases += 1;
                matches += ours.len();
            }
        }
        eprintln!("matching: {cases} cases, {matches} matches, all identical to OpenCV");
        assert!(matches > 10_000, "the cases exercise too few matches");
    }
}

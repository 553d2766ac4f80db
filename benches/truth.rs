//! Ground-truth generation of one paper scenario: 1,661 frames and 166,001 IMU samples (two
//! RK4-propagated orbits with J2, body-frame kinematics, pointing, shadow), and the relative-IMU
//! error model over the same samples.
//!
//! Run with `cargo bench --bench truth`. Ratios against the scipy reference propagation are in
//! `ci/bench-report` (same run, same machine).

use criterion::{Criterion, criterion_group, criterion_main};
use vistir::imu::ImuSimulator;
use vistir::scenario::{Scenario, generate_truth};

fn truth(c: &mut Criterion) {
    let s = Scenario::builtin("15m-range").unwrap();
    let mut group = c.benchmark_group("truth");
    group.sample_size(10);
    group.bench_function("15m-range/1661-frames", |b| {
        b.iter(|| generate_truth(&s, |_| {}).unwrap())
    });
    let imu = generate_truth(&s, |_| {}).unwrap().imu();
    group.bench_function("15m-range/imu-noise-166001", |b| {
        b.iter(|| ImuSimulator::new(s.imu.clone(), s.timing.imu_rate_hz, 1).measure_all(&imu))
    });
    group.finish();
}

criterion_group!(benches, truth);
criterion_main!(benches);

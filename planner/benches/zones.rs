//! Zone computation benchmarks (criterion, release): every bundled scenario at the default
//! 5 cm step, and a scaling series of synthetic crossing fleets up to 50 robots.
//!
//! Run: `cargo bench -p kinofleet-planner --bench zones`. Medians are in
//! `target/criterion/<group>/<id>/new/estimates.json`.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use kinofleet_planner::synthetic::crossing_fleet;
use kinofleet_planner::zones::{ZoneConfig, compute_zones};
use kinofleet_shared::Fleet;
use std::hint::black_box;
use std::time::Duration;

fn bundled(c: &mut Criterion) {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/scenarios");
    let mut names: Vec<_> = std::fs::read_dir(&dir)
        .expect("tests/scenarios")
        .map(|e| e.expect("entry").path())
        .collect();
    names.sort();
    let mut group = c.benchmark_group("zones");
    group
        .sample_size(30)
        .measurement_time(Duration::from_secs(3));
    for path in names {
        let fleet = Fleet::load(&path).expect("bundled scenario");
        let name = path
            .file_stem()
            .expect("stem")
            .to_string_lossy()
            .into_owned();
        group.bench_function(name, |b| {
            b.iter(|| compute_zones(black_box(&fleet), &ZoneConfig::default()))
        });
    }
    group.finish();
}

fn scaling(c: &mut Criterion) {
    let mut group = c.benchmark_group("zones_scaling");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(5));
    for n in [12, 25, 50] {
        let fleet = Fleet::from_scenario(&crossing_fleet(n, 1)).expect("valid synthetic fleet");
        group.bench_with_input(BenchmarkId::from_parameter(n), &fleet, |b, fleet| {
            b.iter(|| compute_zones(black_box(fleet), &ZoneConfig::default()))
        });
    }
    group.finish();
}

criterion_group!(benches, bundled, scaling);
criterion_main!(benches);

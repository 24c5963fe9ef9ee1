//! Helpers shared by the planner's integration tests.
#![allow(dead_code)]

use kinofleet_shared::Fleet;
use std::path::PathBuf;

/// The bundled scenario directory.
pub fn scenario_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/scenarios")
}

/// Every bundled scenario, by file stem, loaded.
pub fn all_scenarios() -> Vec<(String, Fleet)> {
    let mut out: Vec<(String, Fleet)> = std::fs::read_dir(scenario_dir())
        .expect("tests/scenarios")
        .filter_map(|e| {
            let path = e.expect("entry").path();
            (path.extension()? == "json").then(|| {
                let name = path
                    .file_stem()
                    .expect("stem")
                    .to_string_lossy()
                    .into_owned();
                let fleet = Fleet::load(&path).unwrap_or_else(|e| panic!("{e}"));
                (name, fleet)
            })
        })
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    assert!(out.len() >= 11, "bundled scenarios missing");
    out
}

/// One bundled scenario by file stem.
pub fn scenario(name: &str) -> Fleet {
    Fleet::load(scenario_dir().join(format!("{name}.json"))).unwrap_or_else(|e| panic!("{e}"))
}

/// A small deterministic generator (SplitMix64) so failures print a reproducible seed.
pub struct Rng(pub u64);

impl Rng {
    /// Next raw value.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[lo, hi)`.
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// A release schedule of `problem` in a random priority order that keeps its forced
/// precedences (start/goal rules), `None` if the order drawn breaks one or admits no schedule.
pub fn random_release_once(
    problem: &kinofleet_planner::coordination::CoordinationProblem,
    rng: &mut Rng,
) -> Option<kinofleet_planner::coordination::Assignment> {
    let n = problem.robots.len();
    let mut order: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        order.swap(i, (rng.next_u64() % (i as u64 + 1)) as usize);
    }
    let mut position = vec![0; n];
    for (p, &r) in order.iter().enumerate() {
        position[r] = p;
    }
    let kept = problem
        .forced_precedences()
        .iter()
        .all(|&(u, v)| position[u] < position[v]);
    kept.then(|| kinofleet_planner::coordination::heuristic::release_in_order(problem, &order))
        .flatten()
}

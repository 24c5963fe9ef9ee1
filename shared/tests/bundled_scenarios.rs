//! Every scenario bundled under tests/scenarios is a valid document of `shared/FORMATS.md`.

use kinofleet_shared::Fleet;

fn scenario_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/scenarios")
}

#[test]
fn every_bundled_scenario_validates() {
    let mut count = 0;
    for entry in std::fs::read_dir(scenario_dir()).expect("tests/scenarios exists") {
        let path = entry.expect("readable").path();
        if path.extension().is_some_and(|e| e == "json") {
            let fleet = Fleet::load(&path).unwrap_or_else(|e| panic!("{e}"));
            assert!(!fleet.robots.is_empty());
            for r in &fleet.robots {
                assert!(
                    r.body.path.length() > 1.0,
                    "{}: {}",
                    path.display(),
                    r.body.id
                );
            }
            count += 1;
        }
    }
    assert!(
        count >= 11,
        "expected the 11 bundled scenarios, found {count}"
    );
}

#[test]
fn split_paths_evaluate_exactly_like_the_original_on_both_sides() {
    use kinofleet_shared::path::Path;
    for entry in std::fs::read_dir(scenario_dir()).expect("tests/scenarios exists") {
        let path = entry.expect("readable").path();
        if path.extension().is_none_or(|e| e != "json") {
            continue;
        }
        let fleet = Fleet::load(&path).unwrap_or_else(|e| panic!("{e}"));
        for r in &fleet.robots {
            let full = &r.body.path;
            let length = full.length();
            for k in 1..8 {
                let cut = length * k as f64 / 8.0 + 0.013;
                let (before, after) = full.split_at(cut);
                let head = Path::from_pieces(&before).expect("head rebuilds");
                let tail = Path::from_pieces(&after).expect("tail rebuilds");
                assert!((head.length() + tail.length() - length).abs() < 1e-9);
                assert!((head.length() - cut).abs() < 1e-9);
                for q in 0..=20 {
                    let u = head.length() * q as f64 / 20.0;
                    let (a, b) = (head.pose_at(u), full.pose_at(u));
                    assert!(a.distance_to(&b) < 1e-9 && (a.theta - b.theta).abs() < 1e-9);
                    let u = tail.length() * q as f64 / 20.0;
                    let (a, b) = (tail.pose_at(u), full.pose_at(cut + u));
                    assert!(
                        a.distance_to(&b) < 1e-9 && (a.theta - b.theta).abs() < 1e-9,
                        "{}: robot {} cut at {cut}, {u} m on",
                        path.display(),
                        r.body.id
                    );
                }
            }
        }
    }
}

//! Every scenario bundled under tests/scenarios is a valid document of formats.md.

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

//! Profiling helper (temporary).
use kinofleet_planner::zones::*;
use kinofleet_shared::Fleet;
fn main() {
    let f = Fleet::load(std::env::args().nth(1).expect("arg")).expect("load");
    let t = std::time::Instant::now();
    for _ in 0..100 { std::hint::black_box(compute_zones(&f, &ZoneConfig::default())); }
    println!("{:?}", t.elapsed() / 100);
}

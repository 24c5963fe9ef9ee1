//! Coverage-guided fuzzing of the scenario loader: no input may panic, and an accepted
//! scenario's paths must evaluate to finite poses.
//! Run: `cd shared && cargo +nightly fuzz run scenario` (or `RUSTC_BOOTSTRAP=1 cargo fuzz run
//! scenario` on a stable toolchain).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(fleet) = kinofleet_shared::Fleet::from_json(text) {
        for (_, body) in fleet.bodies() {
            let length = body.path.length();
            assert!(length.is_finite() && length > 0.0);
            for k in 0..=8 {
                let pose = body.path.pose_at(length * k as f64 / 8.0);
                assert!(pose.x.is_finite() && pose.y.is_finite() && pose.theta.is_finite());
            }
        }
    }
});

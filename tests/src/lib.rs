//! kinofleet's test fleet: closed-loop runs with faults in simulated time ([`closed_loop`],
//! judged by [`overlap`]), simulated robot endpoints ([`sim`], binary `kinofleet-sim`), the
//! vehicle model they use ([`vehicle`]), and the orchestration of a whole fleet run as separate
//! processes ([`fleet_run`], binary `kinofleet-demo`), shared by the demo and the end-to-end
//! tests, headless Chromium for the replay page's tests ([`browser`]), and simulated VDA 5050
//! vehicles ([`vda_vehicle`], binary `kinofleet-vda-sim`) with the run through the VDA 5050
//! master control over MQTT ([`vda_run`], `kinofleet-demo --vda5050`).
#![forbid(unsafe_code)]

pub mod browser;
pub mod closed_loop;
pub mod fleet_run;
pub mod overlap;
pub mod sim;
pub mod vda_run;
pub mod vda_vehicle;
pub mod vehicle;

//! kinofleet's test fleet: closed-loop runs with faults in simulated time ([`closed_loop`],
//! judged by [`overlap`]), simulated robot endpoints ([`sim`], binary `kinofleet-sim`), the
//! vehicle model they use ([`vehicle`]), and the orchestration of a whole fleet run as separate
//! processes ([`fleet_run`], binary `kinofleet-demo`), shared by the demo and the end-to-end
//! tests, and headless Chromium for the replay page's tests ([`browser`]).
#![forbid(unsafe_code)]

pub mod browser;
pub mod closed_loop;
pub mod fleet_run;
pub mod overlap;
pub mod sim;
pub mod vehicle;

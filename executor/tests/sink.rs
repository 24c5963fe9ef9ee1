//! The executor's iceoryx2 link: robot ports made off the loop, on another thread, are the
//! ones the loop publishes on, and they reach endpoints of the ordinary `ipc` variant (as
//! `kinofleet-sim` and every robot driver use).

mod support;

use kinofleet_executor::run::RobotLink;
use kinofleet_executor::sink::{IceoryxSink, LoopService, PortPreparer};
use kinofleet_shared::ipc::services::setpoint_service;
use kinofleet_shared::ipc::{MESSAGE_VERSION, ServiceNames, SetpointMsg};
use std::sync::atomic::AtomicU64;

fn setpoint(robot: u32, tick: u64) -> SetpointMsg {
    SetpointMsg {
        version: MESSAGE_VERSION,
        robot,
        flags: 0,
        schedule_id: 1,
        tick,
        stamp_ns: 0,
        sent_ns: 0,
        t: 0.0,
        s: 0.0,
        v: 0.0,
        a: 0.0,
        pose: [0.0; 3],
        curvature: 0.0,
        valid_until_ns: 0,
        v_max: 1.0,
        a_max: 1.0,
        d_max: 1.0,
    }
}

/// Regression: the loop made every robot's ports on the tick the first plan arrived, 3 ms a
/// robot (cross12's demo had one 38 ms tick, an overrun and three skipped deadlines). Now
/// the receiver thread makes them; the loop only moves them in. Each setpoint service admits
/// one publisher, so a sink that made its own ports beside the prepared ones could not send.
#[test]
fn ports_prepared_on_another_thread_are_the_ones_the_loop_publishes_on() {
    let prefix = format!("sink-test-{}", std::process::id());
    let names = ServiceNames::new(&prefix).expect("prefix");
    let fleet = support::scenario("poses4");
    let plan = support::plan(&fleet, &support::fastest_schedule(&fleet), 1, 0, 0);
    let endpoint_node = kinofleet_shared::ipc::open_node().expect("endpoint node");
    let endpoints: Vec<_> = plan
        .robots
        .iter()
        .map(|r| {
            setpoint_service(&endpoint_node, &names, &r.id)
                .expect("setpoint service")
                .subscriber_builder()
                .create()
                .expect("endpoint subscriber")
        })
        .collect();
    let loop_node = kinofleet_shared::ipc::open_node_of::<LoopService>().expect("loop node");
    let (mut preparer, prepared) = PortPreparer::new(&loop_node, names.clone());
    std::thread::scope(|s| {
        s.spawn(|| preparer.prepare(&plan))
            .join()
            .expect("preparing thread")
    });
    let rejected = AtomicU64::new(0);
    let mut sink = IceoryxSink::new(&loop_node, names, &rejected).with_prepared(prepared);
    sink.plan_offered(&plan);
    sink.plan_changed(&plan);
    let setpoints: Vec<_> = (0..plan.robots.len() as u32)
        .map(|i| setpoint(i, 7))
        .collect();
    sink.deliver(&setpoints);
    assert_eq!(sink.send_failures, 0, "every robot had a publisher");
    for (i, endpoint) in endpoints.iter().enumerate() {
        let sample = endpoint
            .receive()
            .expect("receive")
            .unwrap_or_else(|| panic!("robot {} got no setpoint", plan.robots[i].id));
        assert_eq!((sample.robot, sample.tick), (i as u32, 7));
    }
}

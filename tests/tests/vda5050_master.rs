//! The VDA 5050 master control in simulated time, without MQTT: `MasterControl` and
//! simulated VDA 5050 vehicles (`VdaVehicle`) exchange the JSON messages directly, time is
//! stepped, and the vehicles' trace is judged by `check_trace`. Faults (a silent vehicle, a
//! stall, malformed and stale states, a vehicle too slow for the scenario) are injected
//! through the messages, as on the wire.

use kinofleet_executor::vda5050::master::{MasterConfig, MasterControl};
use kinofleet_executor::vda5050::messages::{
    Connection, ConnectionState, Header, InstantActions, Order, PROTOCOL_VERSION,
};
use kinofleet_executor::vda5050::mqtt::{Incoming, Outgoing};
use kinofleet_executor::vda5050::topics::Topic;
use kinofleet_planner::check::trace::{TraceCheckConfig, TraceViolation, check_trace};
use kinofleet_shared::document::{TraceDoc, TraceWriter};
use kinofleet_tests::closed_loop::{Prepared, prepare_bundled};
use kinofleet_tests::vda_vehicle::VdaVehicle;

const STEP_NS: u64 = 10_000_000;
const STATE_EVERY: u64 = 5;
const MANUFACTURER: &str = "kinofleet";

/// What to do to the fleet.
#[derive(Default, Clone)]
struct Faults {
    /// Robot index silent (no state reaches the master) from this schedule time on.
    silent: Option<(usize, f64)>,
    /// Robot index stalled at this schedule time for this long.
    stall: Option<(usize, f64, f64)>,
    /// Every this many state messages, a malformed or stale one is sent too.
    garbage_every: Option<u64>,
    /// Robot index whose limits are halved (its factsheet says so).
    slow: Option<usize>,
}

struct Run {
    trace: TraceDoc,
    master: MasterControl,
    garbage_sent: u64,
}

fn connection(serial: &str) -> Incoming {
    let m = Connection {
        header: Header {
            header_id: 1,
            timestamp: "2026-12-17T00:00:00.000Z".into(),
            version: PROTOCOL_VERSION.into(),
            manufacturer: MANUFACTURER.into(),
            serial_number: serial.into(),
        },
        connection_state: ConnectionState::Online,
    };
    Incoming {
        topic: Topic::Connection.of(MANUFACTURER, serial),
        payload: serde_json::to_vec(&m).expect("serialises"),
    }
}

fn deliver(vehicle: &mut VdaVehicle, message: &Outgoing) {
    match Topic::parse(&message.topic).map(|t| t.2) {
        Some(Topic::Order) => {
            let order: Order = serde_json::from_slice(&message.payload).expect("an order");
            vehicle
                .on_order(&order)
                .expect("the vehicle takes every order");
        }
        Some(Topic::InstantActions) => {
            let actions: InstantActions =
                serde_json::from_slice(&message.payload).expect("instant actions");
            vehicle.on_instant_actions(&actions);
        }
        other => panic!("the master control sent on {other:?}"),
    }
}

/// Runs `prepared` with vehicles on their scenario limits until all arrive or `seconds`.
fn run(prepared: &Prepared, faults: &Faults, seconds: f64) -> Run {
    let plan = prepared.plan.clone();
    let mut master = MasterControl::new(plan.clone(), MasterConfig::new(MANUFACTURER));
    let mut vehicles: Vec<VdaVehicle> = plan
        .robots
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let mut limits = r.limits;
            if faults.slow == Some(i) {
                limits.v_max *= 0.5;
            }
            let p = r.path.pose_at(0.0);
            VdaVehicle::new(MANUFACTURER, &r.id, limits, [p.x, p.y, p.theta])
        })
        .collect();
    let mut buffer = Vec::new();
    let mut writer = TraceWriter::new(&mut buffer, &prepared.fleet.name, 1.0, 0.01).expect("trace");
    for r in &plan.robots {
        let end = r.path.pose_at(r.path.length());
        writer.goal(&r.id, [end.x, end.y, end.theta]).expect("goal");
    }
    let mut now = plan.takes_over_ns - 500_000_000;
    for v in &vehicles {
        master.on_message(&connection(&v.serial), now);
        let sheet = v.factsheet(0.0, 0);
        let message = Incoming {
            topic: Topic::Factsheet.of(MANUFACTURER, &v.serial),
            payload: serde_json::to_vec(&sheet).expect("serialises"),
        };
        master.on_message(&message, now);
    }
    let mut garbage_sent = 0;
    let end = plan.takes_over_ns + (seconds * 1e9) as u64;
    let mut tick = 0u64;
    while now < end && !master.finished(now) {
        let t = plan.schedule_time(now);
        for message in master.poll(now, 0) {
            let (_, serial, _) = Topic::parse(&message.topic).expect("a VDA 5050 topic");
            let v = vehicles
                .iter_mut()
                .find(|v| v.serial == serial)
                .expect("a vehicle");
            deliver(v, &message);
        }
        for (i, v) in vehicles.iter_mut().enumerate() {
            if let Some((k, at, d)) = faults.stall
                && k == i
                && (t - at).abs() < 0.5 * STEP_NS as f64 * 1e-9
            {
                v.stall(d);
            }
            v.step(STEP_NS as f64 * 1e-9);
            let silent = faults.silent.is_some_and(|(k, at)| k == i && t >= at);
            if tick.is_multiple_of(STATE_EVERY) && !silent {
                let state = serde_json::to_vec(&v.state(0)).expect("serialises");
                let topic = Topic::State.of(MANUFACTURER, &v.serial);
                if let Some(every) = faults.garbage_every
                    && tick.is_multiple_of(every * STATE_EVERY)
                {
                    // A torn message, then a repeat of this one (stale after it).
                    let torn = Incoming {
                        topic: topic.clone(),
                        payload: state[..state.len() / 2].to_vec(),
                    };
                    master.on_message(&torn, now);
                    garbage_sent += 1;
                    let state_message = Incoming {
                        topic: topic.clone(),
                        payload: state.clone(),
                    };
                    master.on_message(&state_message, now);
                    master.on_message(&state_message, now);
                    garbage_sent += 1;
                } else {
                    master.on_message(
                        &Incoming {
                            topic,
                            payload: state,
                        },
                        now,
                    );
                }
            }
        }
        if t >= 0.0 {
            for v in &vehicles {
                let sample = v.trace_sample(t);
                writer.sample(&v.serial, sample).expect("sample");
            }
        }
        now += STEP_NS;
        tick += 1;
    }
    writer.end(Default::default()).expect("end");
    let trace = TraceDoc::parse(std::str::from_utf8(&buffer).expect("utf8")).expect("parses");
    Run {
        trace,
        master,
        garbage_sent,
    }
}

fn assert_valid(prepared: &Prepared, run: &Run) {
    let report = check_trace(&prepared.fleet, &run.trace, &TraceCheckConfig::default());
    assert!(
        report.is_valid(),
        "{}: {:?}",
        prepared.fleet.name,
        report.violations
    );
}

#[test]
fn every_bundled_family_drives_through_the_master_control_without_a_collision() {
    for name in [
        "cross8",
        "radial8",
        "lane4",
        "scc12",
        "waypoints6",
        "poses4",
        "obstacles4",
    ] {
        let prepared = prepare_bundled(name).expect("plans");
        let run = run(
            &prepared,
            &Faults::default(),
            prepared.makespan * 2.0 + 20.0,
        );
        assert_valid(&prepared, &run);
        let c = run.master.counters;
        assert_eq!(c.rejected_states, 0, "{name}");
        assert_eq!(c.orders as usize, prepared.plan.robots.len(), "{name}");
    }
}

#[test]
fn malformed_and_stale_states_are_counted_and_never_acted_on() {
    let prepared = prepare_bundled("cross8").expect("plans");
    let faults = Faults {
        garbage_every: Some(3),
        ..Faults::default()
    };
    let run = run(&prepared, &faults, prepared.makespan * 2.0 + 20.0);
    assert_valid(&prepared, &run);
    assert!(run.garbage_sent > 100);
    assert_eq!(run.master.counters.rejected_states, run.garbage_sent);
}

#[test]
fn a_silent_vehicle_holds_the_vehicles_ordered_after_it_at_their_gates() {
    let prepared = prepare_bundled("cross12").expect("plans");
    // r03 goes silent early: it drives on to the end of its base (it does not know), but the
    // master control cannot see it leave its zones, so those after it must wait.
    let faults = Faults {
        silent: Some((3, 2.0)),
        ..Faults::default()
    };
    let run = run(&prepared, &faults, prepared.makespan + 30.0);
    // Not every vehicle arrives (that is the point); nothing else may be wrong.
    let report = check_trace(&prepared.fleet, &run.trace, &TraceCheckConfig::default());
    let other: Vec<_> = report
        .violations
        .iter()
        .filter(|v| !matches!(v, TraceViolation::NotArrived { .. }))
        .collect();
    assert!(other.is_empty(), "{other:?}");
    assert!(
        !report.violations.is_empty(),
        "the vehicles behind r03 cannot arrive"
    );
    let now = prepared.plan.takes_over_ns + ((prepared.makespan + 30.0) * 1e9) as u64;
    let status = run.master.vehicles(now);
    assert!(status[3].lost, "r03 counts as lost");
    assert!(
        !run.master.finished(now),
        "a fleet behind a lost vehicle does not finish"
    );
    assert!(status.iter().any(|v| v.held), "somebody waits for r03");
}

#[test]
fn a_stalled_vehicle_delays_but_never_endangers_the_fleet() {
    let prepared = prepare_bundled("cross12").expect("plans");
    let faults = Faults {
        stall: Some((3, 5.0, 8.0)),
        ..Faults::default()
    };
    let run = run(&prepared, &faults, prepared.makespan * 2.0 + 30.0);
    assert_valid(&prepared, &run);
    let report = check_trace(&prepared.fleet, &run.trace, &TraceCheckConfig::default());
    assert!(report.makespan().is_some(), "every vehicle arrives");
}

#[test]
fn a_vehicle_too_slow_for_the_scenario_gets_no_order() {
    let prepared = prepare_bundled("cross5").expect("plans");
    let faults = Faults {
        slow: Some(1),
        ..Faults::default()
    };
    let run = run(&prepared, &faults, 5.0);
    let rejected = run.master.rejected_vehicles();
    assert_eq!(rejected.len(), 1);
    assert_eq!(rejected[0].0, prepared.plan.robots[1].id);
    assert!(
        rejected[0].1.to_string().contains("speedMax"),
        "{}",
        rejected[0].1
    );
    assert_eq!(
        run.master.counters.orders as usize,
        prepared.plan.robots.len() - 1
    );
}

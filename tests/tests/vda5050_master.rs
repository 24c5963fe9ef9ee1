//! The VDA 5050 master control in simulated time, without MQTT: `MasterControl` and
//! simulated VDA 5050 vehicles (`VdaVehicle`) exchange the JSON messages directly, time is
//! stepped, and the vehicles' trace is judged by `check_trace`. Faults (a silent vehicle, a
//! stall, malformed and stale states, a vehicle too slow for the scenario) are injected
//! through the messages, as on the wire.

use kinofleet_executor::plan::ActivePlan;
use kinofleet_executor::vda5050::master::{MasterConfig, MasterControl, Offered};
use kinofleet_executor::vda5050::messages::{
    Connection, ConnectionState, Header, InstantActions, Order, PROTOCOL_VERSION,
};
use kinofleet_executor::vda5050::mqtt::{Incoming, Outgoing};
use kinofleet_executor::vda5050::topics::Topic;
use kinofleet_planner::check::trace::{TraceCheckConfig, TraceViolation, check_trace};
use kinofleet_shared::document::{TraceDoc, TraceWriter};
use kinofleet_shared::gating::{Gate, Release};
use kinofleet_tests::closed_loop::{Prepared, prepare_bundled};
use kinofleet_tests::vda_vehicle::VdaVehicle;
use std::sync::Arc;

const STEP_NS: u64 = 10_000_000;
const STATE_EVERY: u64 = 5;
const MANUFACTURER: &str = "kinofleet";
/// How long after a restarted vehicle goes away [`Faults::replan_when_away`] takes over, s.
const AWAY_TAKEOVER: f64 = 0.1;

/// What to do to the fleet.
#[derive(Default, Clone)]
struct Faults {
    /// Robot index silent (no state reaches the master) from this schedule time on.
    silent: Option<(usize, f64)>,
    /// Robot index stalled at this schedule time for this long.
    stall: Option<(usize, f64, f64)>,
    /// Robot index emergency-stopped (a fault it reports) at this schedule time for this
    /// long.
    e_stop: Option<(usize, f64, f64)>,
    /// Robot index restarted (it brakes, then forgets its order) at this schedule time.
    restart: Option<(usize, f64)>,
    /// How long a restarted vehicle is away, s: from its last will to its new session, it
    /// neither reports nor receives (what the master sends it then is lost).
    restart_offline: f64,
    /// Every this many state messages, a malformed or stale one is sent too.
    garbage_every: Option<u64>,
    /// Robot index whose limits are halved (its factsheet says so).
    slow: Option<usize>,
    /// A replanned schedule offered at this schedule time.
    replan: Option<(f64, Arc<ActivePlan>)>,
    /// A replanned schedule offered as the restarted vehicle goes away, to take over
    /// [`AWAY_TAKEOVER`] later (while it is away).
    replan_when_away: Option<Arc<ActivePlan>>,
    /// The vehicles' factsheet `minOrderInterval`, s.
    min_order_interval: f64,
    /// Every base to the next stop line whose gate has not released (no lookahead).
    long_bases: bool,
}

struct Run {
    trace: TraceDoc,
    master: MasterControl,
    garbage_sent: u64,
    /// Per robot id: the schedule times its orders were sent.
    order_times: std::collections::HashMap<String, Vec<f64>>,
    /// Every order sent: the robot, the order, and the vehicle's pose when it arrived.
    orders: Vec<(String, Order, [f64; 3])>,
    /// Every instant action message sent, with its robot.
    actions: Vec<(String, InstantActions)>,
    /// Per robot, the farthest its released base reached ahead of it, m.
    base_ahead: Vec<f64>,
    /// What the master control did with each replanned schedule offered.
    offered: Vec<Offered>,
}

fn connection(serial: &str) -> Incoming {
    connection_state(serial, ConnectionState::Online)
}

fn connection_state(serial: &str, state: ConnectionState) -> Incoming {
    let m = Connection {
        header: Header {
            header_id: 1,
            timestamp: "2026-12-17T00:00:00.000Z".into(),
            version: PROTOCOL_VERSION.into(),
            manufacturer: MANUFACTURER.into(),
            serial_number: serial.into(),
        },
        connection_state: state,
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
    let mut config = MasterConfig::new(MANUFACTURER);
    if faults.long_bases {
        config.base_lookahead_s = None;
    }
    let mut master = MasterControl::new(plan.clone(), config);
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
        let sheet = v.factsheet(faults.min_order_interval, 0);
        let message = Incoming {
            topic: Topic::Factsheet.of(MANUFACTURER, &v.serial),
            payload: serde_json::to_vec(&sheet).expect("serialises"),
        };
        master.on_message(&message, now);
    }
    let mut garbage_sent = 0;
    let mut order_times: std::collections::HashMap<String, Vec<f64>> = Default::default();
    let mut orders = Vec::new();
    let mut actions = Vec::new();
    let mut restarting = false;
    let mut offline_until: Option<f64> = None;
    let mut base_ahead = vec![0.0; plan.robots.len()];
    let end = plan.takes_over_ns + (seconds * 1e9) as u64;
    let mut tick = 0u64;
    let mut replan = faults.replan.clone();
    let mut replan_when_away = faults.replan_when_away.clone();
    let mut offered = Vec::new();
    while now < end && !master.finished(now) {
        let t = plan.schedule_time(now);
        if replan.as_ref().is_some_and(|(at, _)| t >= *at)
            && let Some((_, next)) = replan.take()
        {
            offered.push(master.offer(next));
        }
        for (ahead, status) in base_ahead.iter_mut().zip(master.vehicles(now)) {
            *ahead = f64::max(*ahead, status.base_end - status.s);
        }
        for message in master.poll(now, 0) {
            let (_, serial, _) = Topic::parse(&message.topic).expect("a VDA 5050 topic");
            let (i, v) = vehicles
                .iter_mut()
                .enumerate()
                .find(|(_, v)| v.serial == serial)
                .expect("a vehicle");
            if offline_until.is_some() && faults.restart.is_some_and(|(k, _)| k == i) {
                continue;
            }
            if message.topic.ends_with("/order") {
                order_times.entry(serial.to_string()).or_default().push(t);
                let order: Order = serde_json::from_slice(&message.payload).expect("an order");
                orders.push((serial.to_string(), order, v.pose()));
            } else if message.topic.ends_with("/instantActions") {
                let sent = serde_json::from_slice(&message.payload).expect("instant actions");
                actions.push((serial.to_string(), sent));
            }
            deliver(v, &message);
        }
        for (i, v) in vehicles.iter_mut().enumerate() {
            if let Some((k, at, d)) = faults.stall
                && k == i
                && (t - at).abs() < 0.5 * STEP_NS as f64 * 1e-9
            {
                v.stall(d);
            }
            if let Some((k, at, d)) = faults.e_stop
                && k == i
                && (t - at).abs() < 0.5 * STEP_NS as f64 * 1e-9
            {
                v.emergency_stop(d);
            }
            if let Some((k, at)) = faults.restart
                && k == i
                && (t - at).abs() < 0.5 * STEP_NS as f64 * 1e-9
            {
                v.stall(f64::INFINITY);
                restarting = true;
            }
            let restarted = faults.restart.is_some_and(|(k, _)| k == i);
            if restarting && restarted && v.standing() {
                // Its last will, then, once it is back, its new session.
                let broken = connection_state(&v.serial, ConnectionState::Connectionbroken);
                master.on_message(&broken, now);
                v.restart();
                offline_until = Some(t + faults.restart_offline);
                restarting = false;
                if let Some(next) = replan_when_away.take() {
                    let mut next = (*next).clone();
                    next.takes_over_ns = next.clock.instant(t + AWAY_TAKEOVER);
                    offered.push(master.offer(Arc::new(next)));
                }
            }
            if restarted && offline_until.is_some_and(|until| t >= until) {
                master.on_message(&connection(&v.serial), now);
                offline_until = None;
            }
            v.step(STEP_NS as f64 * 1e-9);
            let offline = restarted && offline_until.is_some();
            let silent = offline || faults.silent.is_some_and(|(k, at)| k == i && t >= at);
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
        order_times,
        orders,
        actions,
        base_ahead,
        offered,
    }
}

/// Runs bundled scenario `name` with `faults`: no collision, and every vehicle arrives.
fn run_to_arrival(name: &str, faults: &Faults) -> Run {
    let prepared = prepare_bundled(name).expect("plans");
    let run = run(&prepared, faults, prepared.makespan * 2.0 + 30.0);
    assert_valid(&prepared, &run);
    let report = check_trace(&prepared.fleet, &run.trace, &TraceCheckConfig::default());
    assert!(report.makespan().is_some(), "every vehicle arrives");
    run
}

/// Robot `robot`'s second order id (it had exactly two): its first update and the vehicle's
/// pose when it arrived.
fn renewed_order<'a>(run: &'a Run, robot: &str) -> (&'a Order, [f64; 3]) {
    let mut ids: Vec<&str> = Vec::new();
    for (r, order, _) in &run.orders {
        if r == robot && !ids.contains(&order.order_id.as_str()) {
            ids.push(&order.order_id);
        }
    }
    assert_eq!(ids.len(), 2, "the first order, then a new one: {ids:?}");
    let (_, renewed, pose) = run
        .orders
        .iter()
        .find(|(r, o, _)| r == robot && o.order_id == ids[1])
        .expect("the new order");
    (renewed, *pose)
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
    run_to_arrival(
        "cross12",
        &Faults {
            stall: Some((3, 5.0, 8.0)),
            ..Faults::default()
        },
    );
}

/// VDA 5050 6.6.3: a vehicle reporting a fault (here an emergency stop, `eStop` AUTOACK, for
/// 4 s) has its order cancelled; once the fault has cleared and the cancel is done, it gets a
/// new order (a new `orderId`, sequence ids from 0) whose first node is where it stands, and
/// the fleet arrives with no collision, the vehicles ordered after it held meanwhile.
#[test]
fn an_emergency_stopped_vehicle_is_cancelled_and_reordered_from_where_it_stands() {
    use kinofleet_executor::vda5050::messages::CANCEL_ORDER;
    let run = run_to_arrival(
        "cross12",
        &Faults {
            e_stop: Some((3, 5.0, 4.0)),
            ..Faults::default()
        },
    );
    let cancels = run
        .actions
        .iter()
        .filter(|(robot, a)| {
            robot == "r03" && a.actions.iter().any(|x| x.action_type == CANCEL_ORDER)
        })
        .count();
    assert_eq!(cancels, 1, "one cancelOrder, to r03");
    assert!(
        run.actions
            .iter()
            .all(|(robot, a)| robot == "r03"
                || a.actions.iter().all(|x| x.action_type != CANCEL_ORDER)),
        "nobody else is cancelled"
    );
    let (renewed, pose) = renewed_order(&run, "r03");
    assert_eq!(renewed.order_update_id, 0);
    assert_eq!(renewed.nodes[0].sequence_id, 0);
    let at = renewed.nodes[0].node_position.as_ref().expect("a position");
    let off = (at.x - pose[0]).hypot(at.y - pose[1]);
    assert!(off < 1e-3, "its first node is {off} m from where it stands");
    assert!(renewed.nodes[0].released && renewed.nodes.len() >= 2);
    let counters = run.master.counters;
    assert_eq!((counters.cancels, counters.reorders), (1, 1));
}

/// A vehicle whose software restarts mid-run (it stops, forgets its order and counts its
/// header ids from 1 again) is lost until it reports again; then it gets a new order from
/// where it stands (found from its `agvPosition` on its path), and the fleet arrives.
#[test]
fn a_restarted_vehicle_gets_a_new_order_from_where_it_stands() {
    let run = run_to_arrival(
        "cross12",
        &Faults {
            restart: Some((3, 6.0)),
            ..Faults::default()
        },
    );
    let (renewed, pose) = renewed_order(&run, "r03");
    let at = renewed.nodes[0].node_position.as_ref().expect("a position");
    let off = (at.x - pose[0]).hypot(at.y - pose[1]);
    assert!(off < 0.01, "its first node is {off} m from where it stands");
    let counters = run.master.counters;
    assert_eq!(
        (counters.restarts, counters.reorders, counters.cancels),
        (1, 1, 0)
    );
}

/// Regression (vda5050_e2e's fault run: a lost robot's replan took over while r01 was
/// restarting, so its route changed; back online, and still counted fresh from its last state
/// before the restart, it was sent an update of the order it had forgotten, which it took as
/// a new order beginning where that order's base ended, 2.67 m ahead). A vehicle back in a
/// new session gets no order message until it reports whether it still holds its order; here
/// it does not, so it gets a new order from where it stands, and no vehicle refuses an order
/// (the simulated vehicles refuse a new order that does not start where they stand).
#[test]
fn a_vehicle_rerouted_while_it_restarts_gets_a_new_order_from_where_it_stands() {
    let prepared = prepare_bundled("cross12").expect("plans");
    let restart_at = 6.0;
    let faults = Faults {
        restart: Some((3, restart_at)),
        // Back between two of its states: the master control polls before it reports.
        restart_offline: 0.52,
        // The same schedule again under a new id: every route is rebuilt at the take-over,
        // while r03 is away.
        replan_when_away: Some(replanned(&prepared, restart_at, None)),
        ..Faults::default()
    };
    let run = run(&prepared, &faults, prepared.makespan * 2.0 + 30.0);
    assert_valid(&prepared, &run);
    assert_eq!(
        run.master.counters.takeovers, 1,
        "{:?}",
        run.master.last_refusal
    );
    let (renewed, pose) = renewed_order(&run, "r03");
    assert_eq!(renewed.order_update_id, 0);
    let at = renewed.nodes[0].node_position.as_ref().expect("a position");
    let off = (at.x - pose[0]).hypot(at.y - pose[1]);
    assert!(off < 0.01, "its first node is {off} m from where it stands");
    let counters = run.master.counters;
    assert_eq!((counters.restarts, counters.reorders), (1, 1));
    let report = check_trace(&prepared.fleet, &run.trace, &TraceCheckConfig::default());
    assert!(report.makespan().is_some(), "every vehicle arrives");
}

/// A base reaches no further ahead of its vehicle than its lookahead (braking distance, plus
/// a second at top speed, plus a node spacing, its end snapped to a node within
/// `NODE_MERGE`), so a route can change close ahead of it; with
/// no lookahead the bases of cross12 reach much further (the bound has teeth).
#[test]
fn a_base_reaches_no_further_than_its_lookahead() {
    use kinofleet_executor::vda5050::master::{DEFAULT_BASE_LOOKAHEAD_S, DEFAULT_NODE_SPACING};
    use kinofleet_executor::vda5050::order::NODE_MERGE;
    let prepared = prepare_bundled("cross12").expect("plans");
    let bound: Vec<f64> = prepared
        .plan
        .robots
        .iter()
        .map(|r| {
            let l = r.limits;
            // The factsheet's minOrderInterval is 0 here.
            l.v_max * l.v_max / (2.0 * l.d_max)
                + l.v_max * DEFAULT_BASE_LOOKAHEAD_S
                + DEFAULT_NODE_SPACING
                + NODE_MERGE
        })
        .collect();
    let short = run(
        &prepared,
        &Faults::default(),
        prepared.makespan * 2.0 + 30.0,
    );
    assert_valid(&prepared, &short);
    for (i, (ahead, bound)) in short.base_ahead.iter().zip(&bound).enumerate() {
        assert!(
            ahead <= bound,
            "robot {i}: its base reached {ahead:.3} m ahead, over {bound:.3} m"
        );
    }
    let long = run(
        &prepared,
        &Faults {
            long_bases: true,
            ..Faults::default()
        },
        prepared.makespan * 2.0 + 30.0,
    );
    let over = long
        .base_ahead
        .iter()
        .zip(&bound)
        .filter(|(a, b)| a > b)
        .count();
    assert!(
        over > prepared.plan.robots.len() / 2,
        "{:?}",
        long.base_ahead
    );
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

/// `prepared`'s plan as a replanned schedule switching at schedule time `switch`, with one
/// more gate: robot `j` holds at `stop_s` until robot `k` has passed `past_s`.
fn replanned(
    prepared: &Prepared,
    switch: f64,
    extra: Option<(usize, f64, usize, f64)>,
) -> Arc<ActivePlan> {
    let mut next = (*prepared.plan).clone();
    next.schedule_id = 2;
    next.takes_over_ns = next.clock.instant(switch);
    if let Some((j, stop_s, k, past_s)) = extra {
        next.gates.push(Gate {
            robot: j,
            stop_s,
            clear_s: stop_s + 0.5,
            release: Release::Robot { robot: k, past_s },
        });
        next.gate_slack.push(0.0);
        next.index_gates();
    }
    Arc::new(next)
}

/// A robot that waits at a gate from the start (its first stop line), and one that never
/// waits, of `prepared`.
fn held_and_free(prepared: &Prepared) -> (usize, f64, usize) {
    let plan = &prepared.plan;
    let (j, first) = (0..plan.robots.len())
        .filter_map(|i| {
            let first = plan.robot_gates[i]
                .iter()
                .map(|&g| plan.gates[g].stop_s)
                .filter(|&s| s > 0.5)
                .fold(f64::INFINITY, f64::min);
            first.is_finite().then_some((i, first))
        })
        .next()
        .expect("somebody waits");
    let k = (0..plan.robots.len())
        .find(|&i| i != j && plan.robot_gates[i].is_empty())
        .expect("somebody never waits");
    (j, first, k)
}

#[test]
fn a_replanned_schedule_takes_over_and_its_new_gate_holds_through_order_updates() {
    let prepared = prepare_bundled("cross8").expect("plans");
    let (j, first, k) = held_and_free(&prepared);
    let k_length = prepared.plan.robots[k].path.length();
    let stop_s = first + 0.3;
    let past_s = k_length - 0.05;
    let next = replanned(&prepared, 0.2, Some((j, stop_s, k, past_s)));
    let faults = Faults {
        replan: Some((0.1, next)),
        ..Faults::default()
    };
    let run = run(&prepared, &faults, prepared.makespan * 3.0 + 30.0);
    assert_valid(&prepared, &run);
    // Robot j never passed the new stop line before robot k had passed `past_s`.
    let (rj, rk) = (&run.trace.robots[j], &run.trace.robots[k]);
    let crossed = rj
        .samples
        .iter()
        .position(|s| s.s > stop_s + 1e-6)
        .expect("j goes on");
    let t = rj.samples[crossed].t;
    let k_then = rk.samples.iter().rfind(|s| s.t <= t).expect("k sampled").s;
    assert!(
        k_then >= past_s,
        "{} crossed {stop_s:.3} at t = {t:.3} with {} at {k_then:.3} < {past_s:.3}",
        rj.id,
        rk.id
    );
    assert_eq!(
        run.master.counters.takeovers, 1,
        "{:?}",
        run.master.last_refusal
    );
    assert_eq!(run.offered, [Offered::Pending]);
    assert_eq!(run.master.plan().schedule_id, 2);
}

#[test]
fn a_replanned_schedule_that_would_cut_a_released_base_is_refused_and_the_fleet_goes_on() {
    let prepared = prepare_bundled("cross8").expect("plans");
    let (j, first, k) = held_and_free(&prepared);
    let k_length = prepared.plan.robots[k].path.length();
    // A stop line inside j's base (which, with no lookahead, ends at its first stop line).
    let next = replanned(&prepared, 0.2, Some((j, first * 0.5, k, k_length - 0.05)));
    let faults = Faults {
        replan: Some((0.1, next)),
        long_bases: true,
        ..Faults::default()
    };
    let run = run(&prepared, &faults, prepared.makespan * 2.0 + 30.0);
    assert_valid(&prepared, &run);
    assert_eq!(run.master.counters.refused_takeovers, 1);
    let (id, why) = run.master.last_refusal.clone().expect("refused");
    assert_eq!(id, 2);
    assert!(
        why.to_string().contains(&prepared.plan.robots[j].id),
        "{why}"
    );
    assert_eq!(run.master.plan().schedule_id, 1);
}

#[test]
fn order_updates_respect_the_factsheets_min_order_interval() {
    let prepared = prepare_bundled("cross12").expect("plans");
    let faults = Faults {
        min_order_interval: 1.5,
        ..Faults::default()
    };
    let run = run(&prepared, &faults, prepared.makespan * 2.0 + 30.0);
    assert_valid(&prepared, &run);
    let mut spaced = 0;
    for (robot, times) in &run.order_times {
        for pair in times.windows(2) {
            assert!(
                pair[1] - pair[0] >= 1.5 - 1e-9,
                "{robot}: orders at {pair:?}"
            );
            spaced += 1;
        }
    }
    assert!(spaced > 5, "updates were sent ({spaced})");
}

/// The planner publishes the schedule it falls back to after a refused take-over once more
/// (for late subscribers): the master control already runs it, so receiving it again mid-run
/// is neither a take-over nor a refusal, and the fleet drives on as before.
#[test]
fn the_running_schedule_received_again_changes_nothing() {
    let prepared = prepare_bundled("cross8").expect("plans");
    let faults = Faults {
        replan: Some((5.0, prepared.plan.clone())),
        ..Faults::default()
    };
    let run = run(&prepared, &faults, prepared.makespan * 2.0 + 30.0);
    assert_valid(&prepared, &run);
    assert_eq!(run.offered, [Offered::AlreadyHad]);
    assert_eq!(run.master.counters.takeovers, 0);
    assert_eq!(run.master.counters.refused_takeovers, 0);
    assert_eq!(run.master.plan().schedule_id, prepared.plan.schedule_id);
}

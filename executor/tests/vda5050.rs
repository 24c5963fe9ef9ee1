//! VDA 5050 orders from kinofleet schedules: every message built validates against the
//! official 2.1.0 JSON schema (bundled in `executor/vda5050/`), every edge's NURBS lies on the
//! robot's path (exact for lines and arcs, within the stated tolerance for clothoids, checked
//! both ways on every bundled scenario), sequence ids and the base follow the spec, and an
//! update stitches at the previous decision point.

use kinofleet_executor::vda5050::messages::{Order, iso8601};
use kinofleet_executor::vda5050::nurbs::{CLOTHOID_TOLERANCE, Nurbs, trajectory};
use kinofleet_executor::vda5050::order::{OrderIds, Route};
use kinofleet_planner::schedule::{PlanConfig, plan};
use kinofleet_shared::Fleet;
use kinofleet_shared::path::{Path, PieceSpec};
use kinofleet_shared::profile::Profile;
use std::path::PathBuf;

fn scenarios() -> Vec<(String, Fleet)> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/scenarios");
    let mut out: Vec<(String, Fleet)> = std::fs::read_dir(&dir)
        .expect("bundled scenarios")
        .filter_map(|e| {
            let path = e.expect("entry").path();
            let name = path.file_stem()?.to_string_lossy().into_owned();
            (path.extension()? == "json").then(|| (name, Fleet::load(&path).expect("loads")))
        })
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

/// The bundled official schema of `topic` (`order`, `state`, ...).
fn schema(topic: &str) -> jsonschema::Validator {
    let path = format!(
        "{}/vda5050/2.1.0/{topic}.schema",
        env!("CARGO_MANIFEST_DIR")
    );
    let schema: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).expect("bundled schema"))
            .expect("schema is JSON");
    jsonschema::validator_for(&schema).expect("a valid schema")
}

/// One bundled scenario by file stem.
fn scenario(name: &str) -> Fleet {
    scenarios()
        .into_iter()
        .find(|(n, _)| n == name)
        .unwrap_or_else(|| panic!("{name} is bundled"))
        .1
}

fn order_schema() -> jsonschema::Validator {
    schema("order")
}

fn assert_valid(validator: &jsonschema::Validator, order: &Order) {
    let value = serde_json::to_value(order).expect("serialises");
    let errors: Vec<String> = validator
        .iter_errors(&value)
        .map(|e| format!("{} at {}", e, e.instance_path))
        .collect();
    assert!(errors.is_empty(), "order {}: {errors:?}", order.order_id);
}

/// Largest distance from points along `path` (from `s0` to `s1`) to the NURBS, and from
/// points of the NURBS to the path.
fn two_way_error(path: &Path, s0: f64, s1: f64, nurbs: &Nurbs) -> f64 {
    let n = 400;
    let curve: Vec<[f64; 2]> = (0..=4 * n)
        .map(|k| nurbs.point_at(k as f64 / (4 * n) as f64))
        .collect();
    let along: Vec<[f64; 2]> = (0..=4 * n)
        .map(|k| {
            let p = path.pose_at(s0 + (s1 - s0) * k as f64 / (4 * n) as f64);
            [p.x, p.y]
        })
        .collect();
    let to = |points: &[[f64; 2]], p: [f64; 2]| {
        points
            .windows(2)
            .map(|w| segment_distance(w[0], w[1], p))
            .fold(f64::INFINITY, f64::min)
    };
    let one = (0..=n)
        .map(|k| to(&curve, along[4 * k]))
        .fold(0.0, f64::max);
    let other = (0..=n)
        .map(|k| to(&along, curve[4 * k]))
        .fold(0.0, f64::max);
    one.max(other)
}

fn segment_distance(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> f64 {
    let d = [b[0] - a[0], b[1] - a[1]];
    let len2 = d[0] * d[0] + d[1] * d[1];
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p[0] - a[0] - t * d[0]).hypot(p[1] - a[1] - t * d[1])
}

fn has_clothoid(path: &Path) -> bool {
    path.to_pieces()
        .iter()
        .any(|p| matches!(p, PieceSpec::Clothoid { .. }))
}

fn assert_knots(nurbs: &Nurbs) {
    assert_eq!(
        nurbs.knots.len(),
        nurbs.control_points.len() + nurbs.degree as usize + 1
    );
    assert!(nurbs.knots.windows(2).all(|w| w[0] <= w[1]));
    assert!(nurbs.knots.iter().all(|k| (0.0..=1.0).contains(k)));
    assert!(nurbs.control_points.iter().all(|p| p[2] > 0.0));
}

#[test]
fn every_path_of_every_bundled_scenario_is_its_nurbs_exact_for_lines_and_arcs() {
    for (name, fleet) in scenarios() {
        for robot in &fleet.robots {
            let path = &robot.body.path;
            let length = path.length();
            // The whole path, and a stretch cut inside pieces.
            for (s0, s1) in [(0.0, length), (0.21 * length, 0.77 * length)] {
                let nurbs = trajectory(path, s0, s1, CLOTHOID_TOLERANCE);
                assert_knots(&nurbs);
                let error = two_way_error(path, s0, s1, &nurbs);
                // Exact curves are checked against sampled polylines: their chords (at most
                // a few micrometres here) are the only error left.
                let allowed = if has_clothoid(path) {
                    CLOTHOID_TOLERANCE + 1e-4
                } else {
                    1e-4
                };
                assert!(
                    error <= allowed,
                    "{name} {}: NURBS {error} m off its path from {s0} to {s1}",
                    robot.body.id
                );
            }
        }
    }
}

#[test]
fn an_arc_is_one_conic_per_quarter_turn_with_the_exact_weight() {
    let spec: kinofleet_shared::document::PathSpec = serde_json::from_str(
        r#"{"start": [0, 0, 0], "segments": [{"arc": {"radius": 2.0, "angle": 3.0}}]}"#,
    )
    .expect("path");
    let path = Path::from_spec(&spec).expect("valid");
    let nurbs = trajectory(&path, 0.0, path.length(), CLOTHOID_TOLERANCE);
    // 3 rad: two parts of 1.5 rad, middle weights cos(0.75).
    assert_eq!(nurbs.control_points.len(), 5);
    assert!((nurbs.control_points[1][2] - 0.75_f64.cos()).abs() < 1e-12);
    for k in 0..=100 {
        let p = nurbs.point_at(k as f64 / 100.0);
        // Centre (0, 2), radius 2.
        assert!((p[0].hypot(p[1] - 2.0) - 2.0).abs() < 1e-9, "{p:?}");
    }
}

fn routes_of(fleet: &Fleet) -> (Vec<Profile>, Vec<Vec<f64>>) {
    let config = PlanConfig {
        tracking_margin: 0.05,
        ..PlanConfig::default()
    };
    let planned = plan(fleet, &config, &|_| {}).expect("plans");
    let gates = kinofleet_planner::gates::gates(
        &fleet.with_tracking_margin(0.05).expect("grown"),
        &planned.zones,
        &planned.schedule,
    );
    let profiles = fleet
        .robots
        .iter()
        .map(|r| {
            let e = planned.schedule.entry(&r.body.id).expect("entry");
            Profile::new(e.phases.clone(), r.body.path.length(), None).expect("profile")
        })
        .collect();
    let lines = (0..fleet.robots.len())
        .map(|i| {
            gates
                .iter()
                .filter(|g| g.robot == i)
                .map(|g| g.stop_s)
                .collect()
        })
        .collect();
    (profiles, lines)
}

/// Robot `i`'s route in `fleet`, with the profiles and stop lines of [`routes_of`].
fn route_of<'a>(
    fleet: &'a Fleet,
    profiles: &'a [Profile],
    lines: &'a [Vec<f64>],
    i: usize,
    node_spacing: f64,
) -> Route<'a> {
    let robot = &fleet.robots[i];
    Route {
        id: &robot.body.id,
        path: &robot.body.path,
        profile: &profiles[i],
        start_s: 0.0,
        stop_lines: &lines[i],
        node_spacing,
        allowed_deviation: 0.05,
        map_id: &fleet.name,
    }
}

fn ids(update: u32) -> OrderIds {
    OrderIds {
        header_id: update,
        timestamp: iso8601(1_765_800_000_123),
        manufacturer: "kinofleet".into(),
        serial_number: "sim-1".into(),
        order_id: "cross12-1".into(),
        order_update_id: update,
    }
}

#[test]
fn orders_follow_the_schema_and_the_spec_and_updates_stitch_at_the_decision_point() {
    let validator = order_schema();
    for (name, fleet) in scenarios()
        .into_iter()
        .filter(|(n, _)| ["cross12", "scc12", "obstacles4", "lane4"].contains(&n.as_str()))
    {
        let (profiles, lines) = routes_of(&fleet);
        for (i, robot) in fleet.robots.iter().enumerate() {
            for spacing in [f64::INFINITY, 1.0] {
                let route = route_of(&fleet, &profiles, &lines, i, spacing);
                let nodes = route.node_positions();
                // Nodes at most `spacing` apart, every stop line among them.
                assert!(
                    nodes
                        .windows(2)
                        .all(|w| w[1] - w[0] <= spacing + 1e-9 && w[1] > w[0])
                );
                let length = robot.body.path.length();
                for &line in lines[i].iter().filter(|&&l| l > 0.02 && l < length - 0.02) {
                    assert!(
                        nodes.iter().any(|n| (n - line).abs() <= 0.01),
                        "{name}: line {line}"
                    );
                }
                // Nothing released yet: the base ends at the first stop line.
                let mut released = vec![false; lines[i].len()];
                let mut decision = route.decision_point(&released);
                let elements = route.elements();
                let mut order = elements.order(&ids(0), 0, decision);
                assert_valid(&validator, &order);
                assert_eq!(order.edges.len(), order.nodes.len() - 1);
                for (k, node) in order.nodes.iter().enumerate() {
                    assert_eq!(node.sequence_id, 2 * k as u32);
                    assert_eq!(node.released, k <= decision);
                }
                for (k, edge) in order.edges.iter().enumerate() {
                    assert_eq!(edge.sequence_id, 2 * k as u32 + 1);
                    assert_eq!(edge.released, k < decision, "{name} {}", robot.body.id);
                    assert_eq!(edge.start_node_id, order.nodes[k].node_id);
                    assert_eq!(edge.end_node_id, order.nodes[k + 1].node_id);
                    let top = edge.max_speed.expect("max speed");
                    assert!(
                        top > 0.0 && top <= robot.dynamics.limits.v_max + 1e-9,
                        "{name} {} edge {k}: {top} m/s, v_max {}",
                        robot.body.id,
                        robot.dynamics.limits.v_max
                    );
                }
                if let Some(first) = lines[i].iter().copied().reduce(f64::min)
                    && first > 0.02
                {
                    assert!(
                        (nodes[decision] - first).abs() <= 0.01,
                        "{name}: base ends at the first line"
                    );
                }
                // Release the gates one by one, nearest first: each update stitches.
                let mut order_of_lines: Vec<usize> = (0..lines[i].len()).collect();
                order_of_lines.sort_by(|&a, &b| lines[i][a].total_cmp(&lines[i][b]));
                for (update, g) in order_of_lines.into_iter().enumerate() {
                    released[g] = true;
                    let next = route.decision_point(&released);
                    assert!(next >= decision, "the base never shrinks");
                    if next == decision {
                        continue;
                    }
                    let update = elements.order(&ids(update as u32 + 1), decision, next);
                    assert_valid(&validator, &update);
                    let stitch = &update.nodes[0];
                    let before = &order.nodes[decision - order.nodes[0].sequence_id as usize / 2];
                    assert_eq!(stitch, before, "the stitching node is unchanged");
                    assert!(update.nodes.iter().take_while(|n| n.released).count() >= 2);
                    order = update;
                    decision = next;
                }
                assert_eq!(decision, nodes.len() - 1, "all released: the goal");
            }
        }
    }
}

#[test]
fn timestamps_are_iso_8601_utc() {
    assert_eq!(iso8601(0), "1970-01-01T00:00:00.000Z");
    assert_eq!(iso8601(951_782_400_000), "2000-02-29T00:00:00.000Z");
    assert_eq!(iso8601(1_765_800_000_123), "2025-12-15T12:00:00.123Z");
}

/// The schema check has teeth: an order missing a required field or with a heading out of
/// range is caught.
#[test]
fn the_schema_catches_a_malformed_order() {
    let validator = order_schema();
    let fleet = scenario("cross5");
    let (profiles, lines) = routes_of(&fleet);
    let route = route_of(&fleet, &profiles, &lines, 0, f64::INFINITY);
    let order = route.order(&ids(0), 0, 1);
    let good = serde_json::to_value(&order).expect("serialises");
    assert!(validator.is_valid(&good));
    let mut no_actions = good.clone();
    no_actions["nodes"][0]
        .as_object_mut()
        .expect("node")
        .remove("actions");
    assert!(!validator.is_valid(&no_actions));
    let mut bad_theta = good;
    bad_theta["nodes"][0]["nodePosition"]["theta"] = serde_json::json!(4.0);
    assert!(!validator.is_valid(&bad_theta));
}

fn state_schema() -> jsonschema::Validator {
    schema("state")
}

/// A state message as a VDA 5050 vehicle sends it (valid against `state.schema`).
fn state_json(header: u32, node: &str, sequence: u32, driven: f64) -> serde_json::Value {
    serde_json::json!({
        "headerId": header, "timestamp": iso8601(1_765_800_000_000 + u64::from(header)),
        "version": "2.1.0", "manufacturer": "kinofleet", "serialNumber": "sim-1",
        "orderId": "cross12-1", "orderUpdateId": 0,
        "lastNodeId": node, "lastNodeSequenceId": sequence,
        "distanceSinceLastNode": driven, "driving": true,
        "nodeStates": [], "edgeStates": [], "actionStates": [],
        "batteryState": {"batteryCharge": 80.0, "charging": false},
        "operatingMode": "AUTOMATIC", "errors": [],
        "safetyState": {"eStop": "NONE", "fieldViolation": false},
    })
}

fn cross5_route_nodes() -> (Vec<(String, f64)>, f64) {
    let fleet = scenario("cross5");
    let (profiles, lines) = routes_of(&fleet);
    // The robot with the most gates.
    let i = (0..fleet.robots.len())
        .max_by_key(|&i| lines[i].len())
        .expect("robots");
    let robot = &fleet.robots[i];
    let route = route_of(&fleet, &profiles, &lines, i, f64::INFINITY);
    (route.nodes(), robot.body.path.length())
}

#[test]
fn a_vehicles_state_moves_its_progress_and_bad_or_stale_states_are_rejected_not_acted_on() {
    use kinofleet_executor::vda5050::state::{Progress, StateRejection};
    let validator = state_schema();
    let (nodes, _) = cross5_route_nodes();
    assert!(nodes.len() >= 3, "a cross5 robot with a gate");
    let mut progress = Progress::new("kinofleet", "sim-1", "cross12-1", nodes.clone());
    let good = state_json(5, &nodes[1].0, 2, 0.25);
    assert!(
        validator.is_valid(&good),
        "the fixture is a real state message"
    );
    let (_, s) = progress.accept(&good.to_string()).expect("taken");
    let expected = (nodes[1].1 + 0.25).min(nodes[2].1);
    assert!((s - expected).abs() < 1e-12 && progress.s == s);
    let mut rejected = Vec::new();
    // Older than the newest taken.
    rejected.push(progress.accept(&state_json(5, &nodes[2].0, 4, 0.0).to_string()));
    // Another vehicle on this topic.
    let mut other = state_json(6, &nodes[2].0, 4, 0.0);
    other["serialNumber"] = "sim-2".into();
    rejected.push(progress.accept(&other.to_string()));
    // An edge's sequence id, and a node id that does not match its sequence id.
    rejected.push(progress.accept(&state_json(7, &nodes[2].0, 3, 0.0).to_string()));
    rejected.push(progress.accept(&state_json(8, &nodes[2].0, 2, 0.0).to_string()));
    // A negative distance, and not JSON at all.
    rejected.push(progress.accept(&state_json(9, &nodes[2].0, 4, -1.0).to_string()));
    rejected.push(progress.accept("{\"headerId\": 10, \"manufac"));
    let kinds: Vec<String> = rejected
        .iter()
        .map(|r| match r {
            Err(StateRejection::Stale { .. }) => "stale".into(),
            Err(StateRejection::OtherVehicle { .. }) => "vehicle".into(),
            Err(StateRejection::UnknownNode { .. }) => "node".into(),
            Err(StateRejection::BadDistance(_)) => "distance".into(),
            Err(StateRejection::Malformed(_)) => "malformed".into(),
            other => format!("{other:?}"),
        })
        .collect();
    assert_eq!(
        kinds,
        ["stale", "vehicle", "node", "node", "distance", "malformed"]
    );
    assert_eq!(progress.rejected, 6);
    assert_eq!(progress.s, s, "nothing rejected moved the vehicle");
}

#[test]
fn ten_thousand_corrupted_states_never_panic_and_never_move_a_vehicle_off_its_route() {
    use kinofleet_executor::vda5050::state::Progress;
    let (nodes, length) = cross5_route_nodes();
    let base = state_json(1, &nodes[1].0, 2, 0.5).to_string().into_bytes();
    let mut seed = 0x9E37_79B9_7F4A_7C15_u64;
    let mut next = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed
    };
    let mut taken = 0;
    for run in 0..10_000u32 {
        let mut bytes = base.clone();
        match next() % 3 {
            0 => bytes.truncate((next() % bytes.len() as u64) as usize),
            1 => {
                let k = (next() % bytes.len() as u64) as usize;
                bytes[k] = b" 0123456789-.e\"{}[],:abcxyz"[(next() % 27) as usize];
            }
            _ => {
                let k = (next() % bytes.len() as u64) as usize;
                bytes.insert(k, b"9-.e\""[(next() % 5) as usize]);
            }
        }
        let mut progress = Progress::new("kinofleet", "sim-1", "cross12-1", nodes.clone());
        let text = String::from_utf8_lossy(&bytes);
        if let Ok((_, s)) = progress.accept(&text) {
            taken += 1;
            assert!(
                (0.0..=length).contains(&s),
                "run {run}: {text} put it at {s}"
            );
        }
    }
    assert!(
        taken > 0,
        "some corruptions are still valid states (a changed digit)"
    );
}

#[test]
fn a_vehicle_in_an_emergency_stop_a_fatal_error_or_manual_mode_is_faulted() {
    use kinofleet_executor::vda5050::state::VehicleState;
    let parse =
        |v: serde_json::Value| -> VehicleState { serde_json::from_value(v).expect("state") };
    let good = state_json(1, "r0-n0", 0, 0.0);
    assert!(!parse(good.clone()).is_faulted());
    let mut stop = good.clone();
    stop["safetyState"]["eStop"] = "AUTOACK".into();
    let mut fatal = good.clone();
    fatal["errors"] = serde_json::json!([{"errorType": "drive", "errorLevel": "FATAL"}]);
    let mut manual = good;
    manual["operatingMode"] = "MANUAL".into();
    for faulted in [stop, fatal, manual] {
        assert!(parse(faulted).is_faulted());
    }
}

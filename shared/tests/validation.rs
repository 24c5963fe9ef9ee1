//! Every rule of `shared/FORMATS.md` turns into an error that names the culprit (robot id, field, arc
//! length, index). Each test starts from a valid two-robot scenario and breaks one thing.

use kinofleet_shared::Fleet;
use serde_json::{Value, json};

fn rect() -> Value {
    json!([[-0.2, -0.3], [0.8, -0.3], [0.8, 0.3], [-0.2, 0.3]])
}

fn base() -> Value {
    json!({
        "format": "kinofleet-scenario/1",
        "name": "two",
        "robots": [
            {"id": "alpha", "footprint": rect(), "limits": {"v_max": 1.0, "a_max": 0.5},
             "path": {"start": [0.0, 0.0, 0.0], "segments": [{"line": 5.0}, {"arc": {"radius": 2.0, "angle": 1.0}}]}},
            {"id": "bravo", "footprint": rect(), "limits": {"v_max": 1.0, "a_max": 0.5},
             "path": {"waypoints": [[0.0, 5.0], [6.0, 5.0], [6.0, 10.0]], "kappa_max": 0.8}}
        ],
        "moving_obstacles": [],
        "static_obstacles": []
    })
}

/// Applies `edit` to the base scenario and returns the error message (panics if it loads).
fn error_after(edit: impl FnOnce(&mut Value)) -> String {
    let mut doc = base();
    edit(&mut doc);
    match Fleet::from_json(&doc.to_string()) {
        Ok(_) => panic!("scenario was accepted: {doc}"),
        Err(e) => e.to_string(),
    }
}

fn assert_names(message: &str, parts: &[&str]) {
    for part in parts {
        assert!(
            message.contains(part),
            "message {message:?} does not name {part:?}"
        );
    }
}

/// Sets the value at a JSON pointer, creating the last key if it is missing.
fn set(doc: &mut Value, pointer: &str, value: Value) {
    let (parent, key) = pointer.rsplit_once('/').expect("pointer");
    let parent = doc
        .pointer_mut(parent)
        .unwrap_or_else(|| panic!("no {parent}"));
    match parent {
        Value::Object(map) => {
            map.insert(key.to_string(), value);
        }
        Value::Array(list) => list[key.parse::<usize>().expect("index")] = value,
        _ => panic!("{pointer} is not inside a container"),
    }
}

#[test]
fn base_scenario_is_valid() {
    let fleet = Fleet::from_json(&base().to_string()).expect("valid");
    assert_eq!(fleet.robots.len(), 2);
}

#[test]
fn wrong_format_is_named() {
    let m = error_after(|d| set(d, "/format", json!("kinofleet-scenario/2")));
    assert_names(&m, &["format", "kinofleet-scenario/2"]);
}

#[test]
fn unknown_field_is_named_with_its_position() {
    let m = error_after(|d| {
        set(
            d,
            "/robots/0/limits",
            json!({"v_max": 1.0, "a_max": 0.5, "vmax": 2.0}),
        )
    });
    assert_names(&m, &["unknown field `vmax`", "line"]);
}

#[test]
fn out_of_range_number_is_an_error_not_a_panic() {
    let text = base().to_string().replace("5.0}", "1e999}");
    let err = Fleet::from_json(&text).expect_err("1e999 is not a finite number");
    assert_names(&err.to_string(), &["number out of range"]);
}

#[test]
fn empty_robot_list_is_rejected() {
    let m = error_after(|d| set(d, "/robots", json!([])));
    assert_names(&m, &["robots", "empty"]);
}

#[test]
fn empty_long_and_duplicate_ids_are_named() {
    assert_names(
        &error_after(|d| set(d, "/robots/1/id", json!(""))),
        &["robots[1]", "id"],
    );
    let long = "x".repeat(32);
    assert_names(
        &error_after(|d| set(d, "/robots/0/id", json!(long))),
        &["robots[0]", "31 bytes"],
    );
    assert_names(
        &error_after(|d| set(d, "/robots/1/id", json!("alpha"))),
        &["\"alpha\"", "used twice"],
    );
}

#[test]
fn bad_footprints_are_named() {
    let cw = json!([[-0.2, 0.3], [0.8, 0.3], [0.8, -0.3], [-0.2, -0.3]]);
    assert_names(
        &error_after(|d| set(d, "/robots/1/footprint", cw)),
        &["\"bravo\"", "footprint", "clockwise"],
    );
    let dart = json!([[0.0, 0.0], [1.0, 0.0], [0.5, 0.1], [0.5, 1.0]]);
    assert_names(
        &error_after(|d| set(d, "/robots/0/footprint", dart)),
        &["\"alpha\"", "not convex", "footprint[2]"],
    );
    let two = json!([[0.0, 0.0], [1.0, 0.0]]);
    assert_names(
        &error_after(|d| set(d, "/robots/0/footprint", two)),
        &["\"alpha\"", "at least 3"],
    );
    let repeated = json!([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 1.0]]);
    assert_names(
        &error_after(|d| set(d, "/robots/0/footprint", repeated)),
        &["\"alpha\"", "footprint[2] repeats"],
    );
}

#[test]
fn non_positive_limits_are_named() {
    for (field, value) in [("v_max", 0.0), ("a_max", -1.0), ("d_max", 0.0)] {
        let m = error_after(|d| set(d, &format!("/robots/1/limits/{field}"), json!(value)));
        assert_names(&m, &["\"bravo\"", &format!("limits.{field}")]);
    }
}

#[test]
fn both_or_neither_dynamics_model_is_rejected() {
    let car = json!({"mass": 400.0, "f_max": 200.0, "f_min": -300.0, "mu": 0.5, "v_max": 1.5});
    assert_names(
        &error_after(|d| set(d, "/robots/0/car", car)),
        &["\"alpha\"", "exactly one of `limits` or `car`"],
    );
    let m = error_after(|d| {
        d["robots"][0]
            .as_object_mut()
            .expect("object")
            .remove("limits");
    });
    assert_names(&m, &["\"alpha\"", "exactly one"]);
}

fn car_robot(d: &mut Value, segments: Value) {
    let robot = d["robots"][0].as_object_mut().expect("object");
    robot.remove("limits");
    robot.insert(
        "car".into(),
        json!({"mass": 400.0, "f_max": 200.0, "f_min": -300.0, "mu": 0.5, "v_max": 1.5}),
    );
    robot.insert(
        "path".into(),
        json!({"start": [0.0, -5.0, 0.0], "segments": segments}),
    );
}

#[test]
fn car_path_sharper_than_rho_min_names_the_arc_length() {
    // bound = sqrt(4.905^2 - 0.75^2) / 1.5^2 = 2.154 1/m; the clothoid reaches it at s = 2 + 2.154/3
    let m = error_after(|d| {
        car_robot(
            d,
            json!([{"line": 2.0}, {"clothoid": {"length": 1.0, "k0": 0.0, "k1": 3.0}}, {"clothoid": {"length": 1.0, "k0": 3.0, "k1": 0.0}}]),
        )
    });
    assert_names(&m, &["\"alpha\"", "curvature", "s = 2.71", "rho_min"]);
}

#[test]
fn car_path_with_a_curvature_jump_names_the_arc_length() {
    let m = error_after(|d| {
        car_robot(
            d,
            json!([{"line": 3.0}, {"arc": {"radius": 2.0, "angle": 0.5}}]),
        )
    });
    assert_names(
        &m,
        &["\"alpha\"", "jumps", "s = 3.0000", "curvature-continuous"],
    );
}

#[test]
fn car_with_no_grip_left_is_rejected() {
    let m = error_after(|d| {
        car_robot(d, json!([{"line": 3.0}]));
        set(d, "/robots/0/car/f_max", json!(4000.0));
    });
    assert_names(&m, &["\"alpha\"", "friction"]);
}

#[test]
fn car_with_non_negative_braking_force_is_rejected() {
    let m = error_after(|d| {
        car_robot(d, json!([{"line": 3.0}]));
        set(d, "/robots/0/car/f_min", json!(10.0));
    });
    assert_names(&m, &["\"alpha\"", "car.f_min"]);
}

#[test]
fn zero_length_primitives_are_named() {
    for (prim, expect) in [
        (json!({"line": 0.0}), "segments[1].line"),
        (
            json!({"arc": {"radius": 2.0, "angle": 0.0}}),
            "segments[1] has zero length",
        ),
        (
            json!({"arc": {"radius": 0.0, "angle": 1.0}}),
            "segments[1].arc.radius",
        ),
        (
            json!({"clothoid": {"length": 0.0, "k0": 0.0, "k1": 1.0}}),
            "segments[1].clothoid.length",
        ),
    ] {
        let m = error_after(|d| set(d, "/robots/0/path/segments/1", prim));
        assert_names(&m, &["\"alpha\"", expect]);
    }
}

#[test]
fn ambiguous_and_incomplete_paths_are_named() {
    let m = error_after(|d| {
        set(
            d,
            "/robots/0/path/poses",
            json!([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]),
        )
    });
    assert_names(&m, &["\"alpha\"", "exactly one of"]);
    let m = error_after(|d| {
        d["robots"][0]["path"]
            .as_object_mut()
            .expect("object")
            .remove("start");
    });
    assert_names(&m, &["\"alpha\"", "`start` is required"]);
    let m = error_after(|d| set(d, "/robots/0/path/kappa_max", json!(1.0)));
    assert_names(&m, &["\"alpha\"", "kappa_max", "does not belong"]);
}

#[test]
fn coincident_poses_are_named() {
    let m = error_after(|d| {
        set(
            d,
            "/robots/0/path",
            json!({"poses": [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.5], [2.0, 1.0, 0.5]]}),
        )
    });
    assert_names(&m, &["\"alpha\"", "poses[1] and poses[2] coincide"]);
    let m = error_after(|d| set(d, "/robots/0/path", json!({"poses": [[0.0, 0.0, 0.0]]})));
    assert_names(&m, &["\"alpha\"", "poses", "at least 2"]);
}

#[test]
fn waypoint_reversal_is_named() {
    let m = error_after(|d| {
        set(
            d,
            "/robots/1/path/waypoints",
            json!([[0.0, 5.0], [6.0, 5.0], [2.0, 5.0]]),
        )
    });
    assert_names(&m, &["\"bravo\"", "waypoints[1]", "reversal"]);
}

#[test]
fn waypoint_corner_that_does_not_fit_is_named() {
    // radius 1.25, a right-angle turn needs 1.25 m of each leg; the second leg is 1 m.
    let m = error_after(|d| {
        set(
            d,
            "/robots/1/path/waypoints",
            json!([[0.0, 5.0], [6.0, 5.0], [6.0, 6.0]]),
        )
    });
    assert_names(
        &m,
        &[
            "\"bravo\"",
            "waypoints[1]",
            "corner turn needs",
            "waypoints[1]..waypoints[2]",
        ],
    );
    // SCC turns are longer still: with sigma_max they share a leg with the next corner.
    let m = error_after(|d| {
        set(
            d,
            "/robots/1/path/waypoints",
            json!([[0.0, 5.0], [6.0, 5.0], [6.0, 8.0], [9.0, 8.0]]),
        );
        set(d, "/robots/1/path/sigma_max", json!(0.2));
    });
    assert_names(
        &m,
        &[
            "\"bravo\"",
            "waypoints[2]",
            "shared with the neighbouring corner",
        ],
    );
}

#[test]
fn waypoint_limits_are_named() {
    assert_names(
        &error_after(|d| set(d, "/robots/1/path/kappa_max", json!(0.0))),
        &["\"bravo\"", "kappa_max"],
    );
    assert_names(
        &error_after(|d| set(d, "/robots/1/path/sigma_max", json!(-1.0))),
        &["\"bravo\"", "sigma_max"],
    );
    let m = error_after(|d| {
        set(
            d,
            "/robots/1/path/waypoints",
            json!([[0.0, 5.0], [0.0, 5.0], [6.0, 5.0]]),
        )
    });
    assert_names(&m, &["\"bravo\"", "waypoints[0] and waypoints[1] coincide"]);
}

#[test]
fn path_through_a_static_obstacle_names_robot_obstacle_and_arc_length() {
    // alpha drives along y = 0 from x = 0; its front (x + 0.8) reaches the box at x = 3 at s = 2.2.
    let m = error_after(|d| {
        set(
            d,
            "/static_obstacles",
            json!([
                [[20.0, 20.0], [21.0, 20.0], [21.0, 21.0]],
                [[3.0, -0.1], [3.5, -0.1], [3.5, 0.1], [3.0, 0.1]]
            ]),
        )
    });
    assert_names(&m, &["\"alpha\"", "static_obstacles[1]", "s = 2.2"]);
}

#[test]
fn bad_static_obstacle_polygon_is_named() {
    let m = error_after(|d| {
        set(
            d,
            "/static_obstacles",
            json!([[[20.0, 20.0], [21.0, 21.0], [21.0, 20.0], [20.0, 21.0]]]),
        )
    });
    assert_names(&m, &["static_obstacles[0]", "simple polygon"]);
}

#[test]
fn overlapping_start_poses_are_named() {
    let m = error_after(|d| {
        set(
            d,
            "/robots/1/path",
            json!({"start": [0.5, 0.2, 1.0], "segments": [{"line": 3.0}]}),
        )
    });
    assert_names(&m, &["\"alpha\"", "\"bravo\"", "start poses"]);
}

#[test]
fn overlapping_goal_poses_are_named() {
    // alpha's goal: end of a 5 m line and a 1 rad arc of radius 2 from the origin.
    let end = kinofleet_shared::path::Path::from_primitives(
        kinofleet_shared::path::Pose::new(0.0, 0.0, 0.0),
        &[
            kinofleet_shared::document::PathPrimitive::Line(5.0),
            kinofleet_shared::document::PathPrimitive::Arc {
                radius: 2.0,
                angle: 1.0,
            },
        ],
    )
    .expect("valid");
    let goal = end.pose_at(end.length());
    let m = error_after(|d| {
        set(
            d,
            "/robots/1/path",
            json!({"start": [goal.x - 3.0 * goal.theta.cos(), goal.y - 3.0 * goal.theta.sin(), goal.theta], "segments": [{"line": 3.0}]}),
        )
    });
    assert_names(&m, &["\"alpha\"", "\"bravo\"", "goal poses"]);
}

#[test]
fn moving_obstacle_profile_errors_are_named() {
    let obstacle = |profile: Value| json!({"id": "cart", "footprint": rect(), "path": {"start": [0.0, 20.0, 0.0], "segments": [{"line": 4.0}]}, "profile": profile});
    let m = error_after(|d| {
        set(
            d,
            "/moving_obstacles",
            json!([obstacle(
                json!([{"t": 0.0, "s": 0.0, "v": 0.0, "a": 0.5}, {"t": 2.0, "s": 1.0, "v": 1.0, "a": 0.0}])
            )]),
        )
    });
    assert_names(&m, &["moving obstacle \"cart\"", "profile", "arrival"]);
    let m = error_after(|d| {
        set(
            d,
            "/moving_obstacles",
            json!([obstacle(
                json!([{"t": 0.0, "s": 0.0, "v": 0.0, "a": 0.5}, {"t": 2.0, "s": 1.5, "v": 1.0, "a": 0.0}])
            )]),
        )
    });
    assert_names(&m, &["moving obstacle \"cart\"", "phases[1].s"]);
    let m = error_after(|d| set(d, "/moving_obstacles", json!([obstacle(json!([]))])));
    assert_names(&m, &["moving obstacle \"cart\"", "no phases"]);
    let mut ok = obstacle(
        json!([{"t": 0.0, "s": 0.0, "v": 0.0, "a": 0.5}, {"t": 2.0, "s": 1.0, "v": 1.0, "a": 0.0}, {"t": 3.0, "s": 2.0, "v": 1.0, "a": -0.5}, {"t": 5.0, "s": 3.0, "v": 0.0, "a": 0.0}]),
    );
    ok["path"]["segments"][0]["line"] = json!(3.0);
    ok["id"] = json!("alpha");
    assert_names(
        &error_after(|d| set(d, "/moving_obstacles", json!([ok]))),
        &["\"alpha\"", "used twice"],
    );
}

//! The schedule message: exact round trip, rejection of every kind of malformed message, and
//! a real iceoryx2 publish/receive in one process that leaves nothing behind.

use kinofleet_shared::Fleet;
use kinofleet_shared::document::{Phase, ScheduleDoc};
use kinofleet_shared::ipc::zeroed::{publish_in_place, zeroed_in_place};
use kinofleet_shared::ipc::{
    DecodeError, EncodeError, MAX_PHASES, MAX_ROBOTS, MESSAGE_VERSION, RobotDecodeError,
    ScheduleMsg, ServiceNames, decode_schedule, encode_schedule, iceoryx_resources,
};

fn scenario(name: &str) -> Fleet {
    Fleet::load(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join(format!("../tests/scenarios/{name}.json")),
    )
    .expect("bundled scenario")
}

fn schedule_for(fleet: &Fleet) -> ScheduleDoc {
    ScheduleDoc::uncoordinated(fleet)
}

#[test]
fn schedule_round_trips_exactly_for_every_path_kind() {
    for name in ["scc12", "poses4", "waypoints6", "cross12"] {
        let fleet = scenario(name);
        let doc = schedule_for(&fleet);
        let mut slot = Box::<ScheduleMsg>::new_uninit();
        let msg = zeroed_in_place(&mut slot);
        encode_schedule(msg, &fleet, &doc, 42, 123_456_789, 0).expect("fits");
        let decoded = decode_schedule(msg).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!((decoded.schedule_id, decoded.start_ns), (42, 123_456_789));
        assert_eq!(decoded.robots.len(), fleet.robots.len());
        for (got, robot) in decoded.robots.iter().zip(&fleet.robots) {
            assert_eq!(got.id, robot.body.id);
            assert_eq!(got.limits, robot.dynamics.limits);
            assert_eq!(
                got.profile.phases(),
                doc.robots
                    .iter()
                    .find(|r| r.id == got.id)
                    .expect("entry")
                    .phases
                    .as_slice()
            );
            let path = &robot.body.path;
            for k in 0..=100 {
                let s = path.length() * k as f64 / 100.0;
                let (a, b) = (path.pose_at(s), got.path.pose_at(s));
                assert!(
                    a.distance_to(&b) < 1e-12 && (a.theta - b.theta).abs() < 1e-12,
                    "{name} {} at s = {s}",
                    got.id
                );
            }
        }
    }
}

#[test]
fn malformed_messages_are_rejected_naming_the_entry() {
    let fleet = scenario("cross5");
    let doc = schedule_for(&fleet);
    let mut slot = Box::<ScheduleMsg>::new_uninit();
    type Edit = fn(&mut ScheduleMsg);
    type Expect = fn(&DecodeError) -> bool;
    let cases: Vec<(&str, Edit, Expect)> = vec![
        (
            "version",
            |m| m.version = MESSAGE_VERSION + 1,
            |e| matches!(e, DecodeError::Version { found } if *found == MESSAGE_VERSION + 1),
        ),
        (
            "robot count",
            |m| m.robot_count = MAX_ROBOTS as u32 + 1,
            |e| matches!(e, DecodeError::TooManyRobots { .. }),
        ),
        (
            "makespan",
            |m| m.makespan = f64::NAN,
            |e| matches!(e, DecodeError::BadMakespan(_)),
        ),
        (
            "phase count",
            |m| m.robots[1].phase_count = MAX_PHASES as u32 + 1,
            |e| {
                matches!(
                    e,
                    DecodeError::Robot {
                        index: 1,
                        error: RobotDecodeError::CountOverflow {
                            field: "phase_count",
                            ..
                        }
                    }
                )
            },
        ),
        (
            "non-finite phase",
            |m| m.robots[2].phases[1].v = f64::INFINITY,
            |e| {
                matches!(
                    e,
                    DecodeError::Robot {
                        index: 2,
                        error: RobotDecodeError::Profile(_)
                    }
                )
            },
        ),
        (
            "time not increasing",
            |m| m.robots[0].phases[2].t = m.robots[0].phases[1].t,
            |e| {
                matches!(
                    e,
                    DecodeError::Robot {
                        index: 0,
                        error: RobotDecodeError::Profile(_)
                    }
                )
            },
        ),
        (
            "speed jump",
            |m| m.robots[3].phases[2].v += 0.2,
            |e| {
                matches!(
                    e,
                    DecodeError::Robot {
                        index: 3,
                        error: RobotDecodeError::Profile(_)
                    }
                )
            },
        ),
        (
            "acceleration above limit",
            |m| m.robots[4].phases[0].a *= 2.0,
            |e| {
                matches!(
                    e,
                    DecodeError::Robot {
                        index: 4,
                        error: RobotDecodeError::Profile(_)
                    }
                )
            },
        ),
        (
            "unknown piece kind",
            |m| m.robots[0].pieces[0].kind = 99,
            |e| {
                matches!(
                    e,
                    DecodeError::Robot {
                        index: 0,
                        error: RobotDecodeError::BadPieceKind { index: 0, kind: 99 }
                    }
                )
            },
        ),
        (
            "non-finite piece",
            |m| m.robots[1].pieces[1].k0 = f64::NAN,
            |e| {
                matches!(
                    e,
                    DecodeError::Robot {
                        index: 1,
                        error: RobotDecodeError::Path(_)
                    }
                )
            },
        ),
        (
            "length",
            |m| m.robots[2].length += 1.0,
            |e| {
                matches!(
                    e,
                    DecodeError::Robot {
                        index: 2,
                        error: RobotDecodeError::Length { .. }
                    }
                )
            },
        ),
        (
            "id not utf-8",
            |m| m.robots[3].id[0] = 0xff,
            |e| {
                matches!(
                    e,
                    DecodeError::Robot {
                        index: 3,
                        error: RobotDecodeError::BadId
                    }
                )
            },
        ),
        (
            "empty id",
            |m| m.robots[3].id_len = 0,
            |e| {
                matches!(
                    e,
                    DecodeError::Robot {
                        index: 3,
                        error: RobotDecodeError::BadId
                    }
                )
            },
        ),
        (
            "limits",
            |m| m.robots[0].limits[1] = -0.5,
            |e| {
                matches!(
                    e,
                    DecodeError::Robot {
                        index: 0,
                        error: RobotDecodeError::BadLimits { .. }
                    }
                )
            },
        ),
        (
            "duplicate",
            |m| m.robots[1].id = m.robots[0].id,
            |e| matches!(e, DecodeError::DuplicateRobot(_)),
        ),
    ];
    for (what, edit, expected) in cases {
        let msg = zeroed_in_place(&mut slot);
        encode_schedule(msg, &fleet, &doc, 1, 0, 0).expect("fits");
        decode_schedule(msg).expect("the unedited message is valid");
        edit(msg);
        match decode_schedule(msg) {
            Err(e) => assert!(expected(&e), "{what}: unexpected error {e}"),
            Ok(_) => panic!("{what}: malformed message accepted"),
        }
    }
}

#[test]
fn oversized_schedule_is_refused_naming_the_robot() {
    let fleet = scenario("cross5");
    let mut doc = schedule_for(&fleet);
    let last = doc.robots[2].phases.pop().expect("phases");
    let wait = |t: f64, s: f64| Phase {
        t,
        s,
        v: 0.0,
        a: 0.0,
    };
    let mut t = last.t;
    for _ in 0..MAX_PHASES {
        t += 0.01;
        doc.robots[2].phases.push(wait(t, last.s));
    }
    let mut slot = Box::<ScheduleMsg>::new_uninit();
    let err = encode_schedule(zeroed_in_place(&mut slot), &fleet, &doc, 1, 0, 0)
        .expect_err("too many phases");
    assert!(
        matches!(&err, EncodeError::TooManyPhases { robot, .. } if robot == "r02"),
        "{err}"
    );
}

/// The leftover checks compare snapshots of /dev/shm, so the tests of this binary that open
/// iceoryx2 services run one at a time.
static SHARED_MEMORY: std::sync::Mutex<()> = std::sync::Mutex::new(());

#[test]
fn schedule_crosses_shared_memory_and_leaves_nothing_behind() {
    let _serial = SHARED_MEMORY.lock().unwrap_or_else(|e| e.into_inner());
    let before = iceoryx_resources();
    {
        let names = ServiceNames::new(&format!("test-{}", std::process::id())).expect("prefix");
        let fleet = scenario("scc12");
        let doc = schedule_for(&fleet);
        let node = kinofleet_shared::ipc::open_node().expect("node");
        let service = node
            .service_builder(&names.schedule().as_str().try_into().expect("service name"))
            .publish_subscribe::<ScheduleMsg>()
            .open_or_create()
            .expect("service");
        let publisher = service.publisher_builder().create().expect("publisher");
        let subscriber = service.subscriber_builder().create().expect("subscriber");
        publish_in_place(&publisher, |msg| {
            encode_schedule(msg, &fleet, &doc, 9, 5, 0)
        })
        .expect("published");
        let sample = subscriber.receive().expect("receive").expect("one sample");
        let decoded = decode_schedule(&sample).expect("valid on arrival");
        assert_eq!(decoded.schedule_id, 9);
        assert_eq!(decoded.robots.len(), 12);
        assert_eq!(
            decoded.robots[5].profile.phases(),
            doc.robots[5].phases.as_slice()
        );
    }
    let leftovers: Vec<_> = iceoryx_resources().difference(&before).cloned().collect();
    assert!(leftovers.is_empty(), "left behind: {leftovers:?}");
}

#[test]
fn service_prefixes_are_checked() {
    assert!(ServiceNames::new("fleet_A-1").is_ok());
    for bad in ["", "has space", "a/b", &"x".repeat(65)] {
        assert!(ServiceNames::new(bad).is_err(), "{bad:?}");
    }
    let names = ServiceNames::new("f1").expect("valid");
    assert_eq!(names.setpoints("r00"), "kinofleet/f1/robot/r00/setpoint");
}

/// Regression (fault injection on main): any process could open a second publisher on a
/// robot's setpoint service and move that robot. Every owned service now admits exactly one.
#[test]
fn a_second_publisher_on_an_owned_service_is_refused() {
    use kinofleet_shared::ipc::services::{
        executor_status_service, planner_status_service, replan_service, schedule_service,
        setpoint_service, state_service,
    };
    let _serial = SHARED_MEMORY.lock().unwrap_or_else(|e| e.into_inner());
    let before = iceoryx_resources();
    {
        let names = ServiceNames::new(&format!("owners-{}", std::process::id())).expect("prefix");
        let owner = kinofleet_shared::ipc::open_node().expect("owner node");
        let intruder = kinofleet_shared::ipc::open_node().expect("intruder node");
        macro_rules! one_publisher {
            ($open:expr) => {{
                let open = $open;
                let first = open(&owner).expect("service").publisher_builder().create();
                assert!(first.is_ok(), "the owner publishes");
                let second = open(&intruder)
                    .expect("service")
                    .publisher_builder()
                    .create();
                assert!(second.is_err(), "a second publisher was admitted");
                first
            }};
        }
        let _schedule = one_publisher!(|n| schedule_service(n, &names));
        let _setpoint = one_publisher!(|n| setpoint_service(n, &names, "r00"));
        let _state = one_publisher!(|n| state_service(n, &names, "r00"));
        let _status = one_publisher!(|n| executor_status_service(n, &names));
        let server = planner_status_service(&owner, &names)
            .expect("service")
            .server_builder()
            .create();
        assert!(server.is_ok());
        let second = planner_status_service(&intruder, &names)
            .expect("service")
            .server_builder()
            .create();
        assert!(
            second.is_err(),
            "a second planner status server was admitted"
        );
        let replan = replan_service(&owner, &names)
            .expect("service")
            .server_builder()
            .create();
        assert!(replan.is_ok());
        let second = replan_service(&intruder, &names)
            .expect("service")
            .server_builder()
            .create();
        assert!(second.is_err(), "a second replan server was admitted");
        // Subscribers stay open to everyone.
        let _watcher = setpoint_service(&intruder, &names, "r00")
            .expect("service")
            .subscriber_builder()
            .create()
            .expect("anyone may watch");
    }
    let leftovers: Vec<_> = iceoryx_resources().difference(&before).cloned().collect();
    assert!(leftovers.is_empty(), "left behind: {leftovers:?}");
}

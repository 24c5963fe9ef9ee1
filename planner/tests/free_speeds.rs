//! Free boundary speeds (`plan --free-speeds`, `coordination::free_speeds`): shorter than the
//! setpoint schedule of the same order where the order bound leaves room, never longer, never
//! below the proven lower bound, and every result checked independently.

mod common;

use common::scenario;
use kinofleet_planner::check::{DEFAULT_TIME_STEP, check};
use kinofleet_planner::schedule::{
    FREE_SPEED_MODEL, Plan, PlanConfig, plan, planning_fleet, robot_profiles,
    shorten_with_free_speeds,
};
use kinofleet_planner::synthetic::crossing_fleet;
use kinofleet_shared::Fleet;

/// Plans `fleet`, then shortens it with free speeds; the plan before and after.
fn planned_and_shortened(fleet: &Fleet) -> (Plan, Plan) {
    let config = PlanConfig::default();
    let before = plan(fleet, &config, &|_| {}).expect("plans");
    let mut after = before.clone();
    shorten_with_free_speeds(fleet, &mut after, &config).expect("free speeds");
    (before, after)
}

/// The independent check on `p`'s schedule, and every robot's phases re-integrated as a
/// profile of its path and limits.
fn assert_valid(fleet: &Fleet, p: &Plan) {
    let report = check(fleet, &p.schedule, DEFAULT_TIME_STEP);
    assert!(report.is_valid(), "{}", report.first_violations(3));
    let grown = planning_fleet(fleet, &PlanConfig::default()).expect("fleet");
    robot_profiles(&grown, &p.schedule.robots).expect("valid profiles");
}

/// cross12 is the one bundled scenario whose order bound (37.889 s) lies below its setpoint
/// schedule (37.985 s): free speeds shorten it by more than 0.05 s (measured: to 37.896 s), and
/// the result is checked, keeps the order's lower bound and says which model made it.
#[test]
fn cross12s_free_speed_schedule_is_shorter_valid_and_above_the_lower_bound() {
    let fleet = scenario("cross12");
    let (before, after) = planned_and_shortened(&fleet);
    let outcome = after.free_speeds.as_ref().expect("outcome");
    let makespan = after.schedule.makespan;
    assert_eq!(outcome.makespan, Some(makespan), "{outcome:?}");
    assert_eq!(outcome.setpoint_makespan, before.schedule.makespan);
    assert!(
        makespan < before.schedule.makespan - 0.05,
        "{makespan} vs setpoint {}",
        before.schedule.makespan
    );
    assert!(
        makespan >= before.lower_bound - 1e-6,
        "{makespan} below the proven bound {}",
        before.lower_bound
    );
    assert_eq!(after.schedule.model, FREE_SPEED_MODEL);
    assert!(after.gap < before.gap, "{} vs {}", after.gap, before.gap);
    let stats = after.schedule.stats.as_ref().expect("stats");
    assert_eq!(stats["free_speeds"]["makespan"].as_f64(), Some(makespan));
    assert_valid(&fleet, &after);
}

/// Where the setpoint schedule is already the best motion of its order (cross5: its order
/// bound equals its makespan), free speeds find nothing shorter and the schedule is kept as it
/// was, document and all.
#[test]
fn a_schedule_free_speeds_cannot_shorten_is_kept_as_it_was() {
    let fleet = scenario("cross5");
    let (before, after) = planned_and_shortened(&fleet);
    let outcome = after.free_speeds.as_ref().expect("outcome");
    assert_eq!(outcome.makespan, None, "{outcome:?}");
    assert!(outcome.steps > 0);
    assert_eq!(after.schedule.robots, before.schedule.robots);
    assert_eq!(after.schedule.model, before.schedule.model);
}

/// crossing14 (synthetic, seed 1): the kinodynamic program of its order is reported
/// infeasible by the default solver although the schedule satisfies it (as `--order-bound`
/// reports too). Free speeds must not fail the plan for that: the setpoint schedule stays,
/// and the outcome says why no step gained.
#[test]
fn free_speeds_whose_program_fails_keep_the_setpoint_schedule() {
    let fleet = Fleet::from_scenario(&crossing_fleet(14, 1)).expect("a valid scenario");
    let (before, after) = planned_and_shortened(&fleet);
    let outcome = after.free_speeds.as_ref().expect("outcome");
    assert!(after.schedule.makespan <= before.schedule.makespan);
    if outcome.makespan.is_none() {
        assert_eq!(after.schedule.robots, before.schedule.robots);
    }
    assert_valid(&fleet, &after);
}

/// A robot alone, at the speeds of its fastest motion (`Profile::fastest_alone`, a closed form
/// the timing does not use) sampled every 0.5 m: the exact timing gives back that motion's
/// arrival, to rounding.
#[test]
fn a_robot_alone_timed_at_its_fastest_speeds_arrives_as_fast_as_it_can() {
    use kinofleet_planner::coordination::free_speeds::timed_phases;
    use kinofleet_planner::coordination::kinodynamic::Sample;
    use kinofleet_shared::profile::Profile;
    let mut fleet = scenario("cross5");
    fleet.robots.truncate(1);
    let robot = &fleet.robots[0];
    let length = robot.body.path.length();
    let alone = Profile::fastest_alone(length, &robot.dynamics.limits);
    let n = (length / 0.5).ceil() as usize;
    let samples: Vec<Sample> = (0..=n)
        .map(|k| {
            let s = length * k as f64 / n as f64;
            let t = alone.time_reaching(s);
            Sample {
                s,
                t,
                v: alone.state_at(t).v,
            }
        })
        .collect();
    let phases = timed_phases(&fleet, &[], &[samples], &[]).expect("timed");
    let arrival = phases[0].last().expect("arrival").t;
    assert!(
        (arrival - alone.arrival_time()).abs() < 1e-6,
        "{arrival} vs {}",
        alone.arrival_time()
    );
    Profile::new(phases[0].clone(), length, Some(&robot.dynamics.limits)).expect("a valid profile");
}

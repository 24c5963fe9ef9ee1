//! The kinodynamic bound (`planner/METHOD.md` section 3.1): valid below real schedules, exact
//! for a robot alone, and tight on the motion of a planned crossing order.

mod common;

use common::scenario;
use kinofleet_planner::coordination::kinodynamic::{KinodynamicConfig, Orders, lower_bound};
use kinofleet_planner::coordination::lp::{Backend, SolveSettings};
use kinofleet_planner::schedule::{
    PlanConfig, plan, planning_fleet, prove_order_bound, robot_profiles,
};
use kinofleet_shared::profile::Profile;
use std::time::Duration;

fn settings() -> KinodynamicConfig {
    KinodynamicConfig {
        sample_step: 0.5,
        rounds: 8,
        solve: SolveSettings {
            backend: Backend::Microlp,
            time_limit: Duration::from_secs(60),
            mip_gap: 0.0,
        },
    }
}

/// A robot with no zone: the bound is its fastest motion alone (the closed form of
/// `Profile::fastest_alone`, computed independently of the program), to the cuts' tolerance.
#[test]
fn a_robot_alone_is_bounded_by_its_own_fastest_motion() {
    let mut fleet = scenario("cross5");
    fleet.robots.truncate(1);
    let robot = &fleet.robots[0];
    let alone = Profile::fastest_alone(robot.body.path.length(), &robot.dynamics.limits);
    let b = lower_bound(
        &fleet,
        &[],
        std::slice::from_ref(&alone),
        &Orders::Every,
        &settings(),
    )
    .expect("a bound");
    let fastest = alone.arrival_time();
    assert!(b.bound <= fastest + 1e-6, "{} above {fastest}", b.bound);
    assert!(b.bound >= fastest - 1e-3, "{} far below {fastest}", b.bound);
}

/// On cross5 and cross8, with the planned crossing order fixed, no motion can be more than
/// 0.1 % faster than the planned one (measured: under 0.001 %), and the bound never exceeds a
/// real schedule's makespan. Over every order the bound stays below the makespan too.
#[test]
fn the_planned_motion_is_within_a_tenth_of_a_percent_of_the_best_for_its_order() {
    for name in ["cross5", "cross8"] {
        let fleet = scenario(name);
        let config = PlanConfig::default();
        let mut p = plan(&fleet, &config, &|_| {}).expect("plans");
        prove_order_bound(&fleet, &mut p, &config).expect("an order bound");
        let b = p.order_bound.as_ref().expect("stored");
        let makespan = p.schedule.makespan;
        assert!(
            b.bound <= makespan + 1e-9,
            "{name}: {} above {makespan}",
            b.bound
        );
        assert!(
            b.bound >= makespan * 0.999,
            "{name}: {} vs {makespan}",
            b.bound
        );
        let stats = p.schedule.stats.as_ref().expect("stats");
        assert!(stats["order_bound"]["bound"].as_f64().is_some(), "{stats}");
        let grown = planning_fleet(&fleet, &config).expect("fleet");
        let start = robot_profiles(&grown, &p.schedule.robots).expect("valid profiles");
        let every = lower_bound(&grown, &p.zones.zones, &start, &Orders::Every, &settings())
            .expect("a bound");
        assert!(
            every.bound <= makespan + 1e-9,
            "{name}: {} above {makespan}",
            every.bound
        );
        assert!(every.binaries > 0);
    }
}

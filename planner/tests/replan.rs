//! Hot replanning at library level: path changes joined to a running schedule.
//!
//! Every accepted replan is checked by the planner itself (`check_from`); these tests check
//! independently that the past is untouched, that position and velocity are continuous at the
//! switch, that refusals leave the running plan as it was, and that repeated changes stay
//! consistent (the full joined schedule passes the schedule check from t = 0).

mod common;

use kinofleet_planner::bench::replan_request;
use kinofleet_planner::check::{check, check_from};
use kinofleet_planner::replan::{
    Measured, OrderBudget, PathChange, ReplanError, RunningPlan, measure, replan, replan_measured,
};
use kinofleet_planner::schedule::{PlanConfig, PlanError, plan};
use kinofleet_planner::synthetic::{DetourShape, detour_path};
use kinofleet_planner::zones::{Other, Zone};
use kinofleet_shared::gating::Release;
use kinofleet_shared::profile::Profile;
use std::time::Duration;

/// Generous for a debug build; the local search stops on its own when no step helps.
fn budget() -> OrderBudget {
    OrderBudget {
        search: Duration::from_secs(2),
        improve: Duration::from_millis(500),
    }
}

fn running(name: &str) -> RunningPlan {
    let fleet = common::scenario(name);
    let config = PlanConfig {
        tracking_margin: 0.05,
        ..PlanConfig::default()
    };
    let plan = plan(&fleet, &config, &|_| {}).expect("plans");
    RunningPlan::new(fleet, &plan, config)
}

/// A sideways detour for robot `i` requested at time `t_request`, starting where it is then
/// and rejoining its path (searching forward for a straight stretch to detour along).
fn jog(run: &RunningPlan, i: usize, t_request: f64, angle: f64) -> PathChange {
    let robot = &run.fleet.robots[i];
    let s = run.state_at(i, t_request).s;
    let path = (0..40)
        .find_map(|k| {
            detour_path(
                &robot.body.path,
                s,
                2.5 + 0.5 * k as f64,
                &DetourShape::for_robot(robot, angle),
            )
        })
        .expect("a straight stretch ahead");
    PathChange {
        robot: robot.body.id.clone(),
        path,
    }
}

fn profile(run: &RunningPlan, i: usize) -> Profile {
    let id = &run.fleet.robots[i].body.id;
    let entry = run
        .schedule
        .robots
        .iter()
        .find(|r| &r.id == id)
        .expect("entry");
    Profile::new(
        entry.phases.clone(),
        run.fleet.robots[i].body.path.length(),
        None,
    )
    .expect("valid")
}

/// The past is the old schedule, and pose and speed are continuous across the switch.
fn assert_joined(old: &RunningPlan, new: &RunningPlan, t_s: f64) {
    for i in 0..old.fleet.robots.len() {
        let (p_old, p_new) = (profile(old, i), profile(new, i));
        for k in 0..50 {
            let t = t_s * k as f64 / 50.0;
            let (a, b) = (old.pose_at(i, t), new.pose_at(i, t));
            assert!(
                a.distance_to(&b) < 1e-6,
                "robot {i}: past changed at t = {t}"
            );
        }
        let eps = 1e-6;
        let (before, after) = (p_new.state_at(t_s - eps), p_new.state_at(t_s + eps));
        assert!(
            (before.v - after.v).abs() < 1e-4,
            "robot {i}: speed jumps at the switch"
        );
        assert!((p_old.state_at(t_s).v - after.v).abs() < 1e-4);
        let (pb, pa) = (new.pose_at(i, t_s - eps), new.pose_at(i, t_s + eps));
        assert!(
            pb.distance_to(&pa) < 0.021,
            "robot {i}: position jumps {} m at the switch",
            pb.distance_to(&pa)
        );
    }
    let report = check(&new.fleet, &new.schedule, 1e-3);
    assert!(report.is_valid(), "{:?}", report.violations);
}

#[test]
fn the_same_path_again_is_accepted_and_changes_nothing_but_the_timing_ahead() {
    for name in ["cross12", "radial12", "obstacles4"] {
        let run = running(name);
        let t_s = 7.0;
        for i in 0..run.fleet.robots.len() {
            let robot = &run.fleet.robots[i];
            let s = run.state_at(i, t_s - 0.3).s;
            let Some(path) = detour_path(
                &robot.body.path,
                s,
                0.0,
                &DetourShape::for_robot(robot, 0.0),
            ) else {
                continue;
            };
            let change = PathChange {
                robot: robot.body.id.clone(),
                path,
            };
            let done = replan(&run, &[change], t_s, budget())
                .unwrap_or_else(|e| panic!("{name} robot {i}: {e}"));
            assert_joined(&run, &done.running, t_s);
            let length = done.running.fleet.robots[i].body.path.length();
            assert!((length - robot.body.path.length()).abs() < 1e-6);
        }
    }
}

#[test]
fn one_robot_rerouted_mid_run_in_cross12_and_radial12() {
    for name in ["cross12", "radial12"] {
        let run = running(name);
        let t_s = 8.0;
        let change = jog(&run, 3, t_s - 0.3, 0.5);
        let done = replan(&run, &[change], t_s, budget()).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_joined(&run, &done.running, t_s);
        assert!(
            done.zones_reused > 0,
            "{name}: unchanged pairs reuse their zones"
        );
        assert_ne!(
            run.fleet.robots[3].body.path.length(),
            done.running.fleet.robots[3].body.path.length()
        );
    }
}

#[test]
fn three_robots_rerouted_at_once() {
    for name in ["cross12", "radial12"] {
        let run = running(name);
        let t_s = 6.0;
        let changes: Vec<PathChange> = [1, 5, 9]
            .iter()
            .map(|&i| jog(&run, i, t_s - 0.2, if i % 2 == 0 { 0.3 } else { -0.3 }))
            .collect();
        let done = replan(&run, &changes, t_s, budget()).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_joined(&run, &done.running, t_s);
    }
}

#[test]
fn a_path_away_from_the_robot_is_refused_naming_it() {
    let run = running("cross12");
    let mut change = jog(&run, 4, 5.0, 0.5);
    if let Some(start) = change.path.start.as_mut() {
        start[0] += 1.0;
    }
    match replan(&run, &[change], 5.3, budget()) {
        Err(ReplanError::OffPath {
            robot, distance, ..
        }) => {
            assert_eq!(robot, run.fleet.robots[4].body.id);
            assert!(distance > 0.5);
        }
        other => panic!("expected OffPath, got {other:?}"),
    }
}

#[test]
fn unknown_and_duplicate_robots_are_refused() {
    let run = running("cross5");
    let change = jog(&run, 0, 3.0, 0.3);
    let mut ghost = change.clone();
    ghost.robot = "ghost".into();
    assert!(matches!(
        replan(&run, &[ghost], 3.2, budget()),
        Err(ReplanError::UnknownRobot(id)) if id == "ghost"
    ));
    assert!(matches!(
        replan(&run, &[change.clone(), change], 3.2, budget()),
        Err(ReplanError::DuplicateRobot(_))
    ));
}

#[test]
fn ten_changes_in_a_row_keep_a_consistent_fleet() {
    // Ten requests, one every second on rotating robots. A request the model cannot fit
    // (its detour blocks others for good) is refused and must leave the running plan as it
    // was; the others are joined. The final fleet is checked from t = 0.
    let mut run = running("cross12");
    let mut t_s = 3.0;
    let (mut accepted, mut refused) = (0, 0);
    for k in 0..10 {
        let i = (k * 5) % run.fleet.robots.len();
        let s = run.state_at(i, t_s).s;
        if run.fleet.robots[i].body.path.length() - s < 8.0 {
            t_s += 1.0;
            continue;
        }
        let change = jog(&run, i, t_s - 0.2, if k % 2 == 0 { 0.3 } else { -0.3 });
        match replan(&run, &[change], t_s, budget()) {
            Ok(done) => {
                assert_joined(&run, &done.running, t_s);
                run = done.running;
                accepted += 1;
            }
            Err(ReplanError::Plan(e)) => {
                eprintln!("change {k} at t = {t_s} refused: {e}");
                refused += 1;
            }
            Err(e) => panic!("change {k} at t = {t_s}: {e}"),
        }
        t_s += 1.0;
    }
    assert!(accepted >= 7, "{accepted} accepted, {refused} refused");
    let report = check(&run.fleet, &run.schedule, 1e-3);
    assert!(report.is_valid(), "{:?}", report.violations);
}

#[test]
fn the_local_search_never_lengthens_a_replan_and_its_makespan_is_the_schedules() {
    // The same detours with and without the local search: the search may only shorten the
    // kept-order schedule, and the reported makespans are those of the published schedules.
    let run = running("cross12");
    let mut compared = 0;
    for (i, t_s) in [(3, 4.0), (6, 5.0), (9, 6.0), (0, 7.0)] {
        let change = jog(&run, i, t_s - 0.2, 0.3);
        let kept_only = OrderBudget {
            improve: Duration::ZERO,
            ..budget()
        };
        let (Ok(plain), Ok(searched)) = (
            replan(&run, std::slice::from_ref(&change), t_s, kept_only),
            replan(&run, &[change], t_s, budget()),
        ) else {
            continue;
        };
        let (p, s) = (
            plain
                .order_search
                .expect("a replan reports its order search"),
            searched
                .order_search
                .expect("a replan reports its order search"),
        );
        assert!(
            (p.first_makespan - s.first_makespan).abs() < 1e-9,
            "same first schedule"
        );
        assert!(
            (p.improved_makespan - p.first_makespan).abs() < 1e-9,
            "no search, no change"
        );
        assert!(s.improved_makespan <= s.first_makespan + 1e-9);
        for (done, search) in [(&plain, p), (&searched, s)] {
            assert!(
                (done.running.schedule.makespan - search.improved_makespan).abs() < 1e-6,
                "reported {} vs published {}",
                search.improved_makespan,
                done.running.schedule.makespan
            );
            assert_joined(&run, &done.running, t_s);
        }
        compared += 1;
    }
    assert!(compared >= 3, "only {compared} detours were accepted");
}

/// What the executor would report at `t_s` with robot `stalled` standing at `s_stalled` since
/// before ([`hold_gated`] of that one stall).
fn measured_with_stall(
    run: &RunningPlan,
    stalled: usize,
    s_stalled: f64,
    t_s: f64,
) -> Vec<Option<Measured>> {
    let mut measured = vec![None; run.fleet.robots.len()];
    measured[stalled] = Some(Measured::Standing { s: s_stalled });
    hold_gated(run, measured, t_s)
}

/// What the executor would report at `t_s` when the robots `measured` names stand or run late:
/// every other robot whose gate's releasing robot is one of them (or held in turn) and short of
/// its release is held at that gate's stop line if it could not stop before the line from
/// where its schedule has it (it would have braked to the line by now); the others are on time.
///
/// Regression (`--split-fill 1.0`, a stall test's `NoCrossingOrder`): only robots already past
/// the line were held, so r02, scheduled 0.045 m short of a zone at 0.98 m/s right behind a
/// 1.5 s late r09, was reported on time: no schedule has it stop there, so no crossing order
/// existed, and the executor's gate would have braked it long before.
fn hold_gated(
    run: &RunningPlan,
    mut measured: Vec<Option<Measured>>,
    t_s: f64,
) -> Vec<Option<Measured>> {
    let gates = kinofleet_planner::gates::gates(&run.fleet, &run.zones, &run.schedule);
    let at = |m: &[Option<Measured>], i: usize| measured_state(run, i, m[i].as_ref(), t_s);
    loop {
        let mut changed = false;
        for g in &gates {
            let Release::Robot { robot, past_s } = g.release else {
                continue;
            };
            let off_schedule = matches!(
                measured[robot],
                Some(Measured::Standing { .. } | Measured::Behind { .. })
            );
            let blocked = off_schedule && at(&measured, robot).0 < past_s;
            let (s, v) = at(&measured, g.robot);
            let stops_at = s + v * v / (2.0 * run.fleet.robots[g.robot].dynamics.limits.d_max);
            if blocked && stops_at > g.stop_s + 1e-6 {
                measured[g.robot] = Some(Measured::Standing { s: g.stop_s });
                changed = true;
            }
        }
        if !changed {
            return measured;
        }
    }
}

/// Where `measured` (robot `i`'s report at `t_s`, `None`: on time) has the robot: arc length
/// and speed, those of its schedule for a robot on time or `lag` behind.
fn measured_state(
    run: &RunningPlan,
    i: usize,
    measured: Option<&Measured>,
    t_s: f64,
) -> (f64, f64) {
    let scheduled = |t: f64| {
        let st = run.state_at(i, t);
        (st.s, st.v)
    };
    match measured {
        Some(
            Measured::Standing { s } | Measured::Stopping { s, .. } | Measured::Lost { s, .. },
        ) => (*s, 0.0),
        Some(Measured::Moving { s, v }) => (*s, *v),
        Some(Measured::Behind { lag }) => scheduled(t_s - lag),
        None => scheduled(t_s),
    }
}

/// Who passes pair zone `z` first in `run`'s schedule: `Some(true)` if its robot does
/// (`None`: an obstacle zone).
fn robot_passes_first(run: &RunningPlan, z: &Zone) -> Option<bool> {
    let Other::Robot(j) = z.other else {
        return None;
    };
    let leaves = profile(run, z.robot).time_leaving(z.on_robot.end);
    Some(leaves <= profile(run, j).time_reaching(z.on_other.start) + 1e-6)
}

/// The pair zones of `run` between robot `lost` and others that lie ahead of it at `s` and
/// whose other robot it does not block where it stands (no zone of the pair holds `s`), with
/// the other robot, and whether `lost` is the zone's robot.
fn zones_ahead_of(run: &RunningPlan, lost: usize, s: f64) -> Vec<(Zone, usize, bool)> {
    let parties = |z: &Zone| match z.other {
        Other::Robot(j) if z.robot == lost => Some((j, true, z.on_robot)),
        Other::Robot(j) if j == lost => Some((z.robot, false, z.on_other)),
        _ => None,
    };
    let blocked: Vec<usize> = run
        .zones
        .zones
        .iter()
        .filter_map(|z| {
            parties(z)
                .filter(|(_, _, on)| on.start <= s + 1e-9)
                .map(|(j, ..)| j)
        })
        .collect();
    run.zones
        .zones
        .iter()
        .filter_map(|z| {
            let (j, mine, _) = parties(z)?;
            (!blocked.contains(&j)).then_some((*z, j, mine))
        })
        .collect()
}

/// A robot lost at 9 s (its endpoint stopped reporting) stood since 6 s. The replan from the
/// robots' states plans it standing where it rests until the others are through: every robot
/// it does not block where it stands passes first through every zone ahead of it, so nobody
/// waits for a robot that may never move. Pinned against the same replan with the robot only
/// standing (held), which keeps the running order and has it first somewhere ahead.
#[test]
fn a_lost_robot_is_planned_last_through_the_zones_ahead_of_it() {
    let run = running("cross12");
    let (t_stood, t_s) = (6.0, 9.0);
    let first_ahead = |run: &RunningPlan, lost: usize, s: f64| {
        zones_ahead_of(run, lost, s)
            .iter()
            .filter(|(z, _, mine)| robot_passes_first(run, z) == Some(*mine))
            .count()
    };
    let (lost, s_lost) = (0..run.fleet.robots.len())
        .map(|i| (i, run.state_at(i, t_stood).s))
        .find(|&(i, s)| s > 0.5 && first_ahead(&run, i, s) > 0)
        .expect("a robot that passes first ahead of where it stands");
    let standing = measured_with_stall(&run, lost, s_lost, t_s);
    let mut measured = standing.clone();
    measured[lost] = Some(Measured::Lost {
        s: s_lost,
        until: t_stood,
    });
    let held = replan_measured(&run, &[], t_s, budget(), &standing, &[]).expect("replans");
    let done = replan_measured(&run, &[], t_s, budget(), &measured, &[]).expect("replans");
    let new = &done.running;
    let report = check_from(&new.fleet, &new.schedule, 1e-3, t_s);
    assert!(report.is_valid(), "{}", report.first_violations(3));
    let ahead = zones_ahead_of(new, lost, s_lost);
    assert!(!ahead.is_empty());
    for (z, j, mine) in &ahead {
        assert_eq!(
            robot_passes_first(new, z),
            Some(!*mine),
            "robot {j} waits for lost robot {lost} at {z:?}"
        );
    }
    let first_when_held = first_ahead(&held.running, lost, s_lost);
    assert!(
        first_when_held > 0,
        "held, robot {lost} should keep passing first somewhere ahead"
    );
    let others_done = |run: &RunningPlan| {
        (0..run.fleet.robots.len())
            .filter(|&i| i != lost)
            .map(|i| profile(run, i).arrival_time())
            .fold(0.0, f64::max)
    };
    eprintln!(
        "robot {lost} lost at {s_lost:.2} m: first through {first_when_held} zones ahead when held, 0 when lost; the others done at {:.2} s (held) and {:.2} s (lost)",
        others_done(&held.running),
        others_done(new)
    );
}

/// The delay replan of `serve`: r03 stood still since t = 18 s (held, say, by a person in
/// its way), the robots ordered after it wait at their stop lines, r09 (if not held) runs
/// 1.5 s late; at t = 22 s the remainder is re-timed from where they all are.
#[test]
fn a_stalled_robot_and_the_robots_it_holds_are_replanned_from_their_measured_states() {
    let run = running("cross12");
    let (stalled, late, t_s) = (3, 9, 22.0);
    let s_stalled = run.state_at(stalled, 18.0).s;
    let mut measured = measured_with_stall(&run, stalled, s_stalled, t_s);
    let held = measured.iter().filter(|m| m.is_some()).count() - 1;
    assert!(held > 0, "the stall holds nobody: pick another instant");
    if measured[late].is_none() {
        measured[late] = Some(Measured::Behind { lag: 1.5 });
        measured = hold_gated(&run, measured, t_s);
    }
    let done = replan_measured(&run, &[], t_s, budget(), &measured, &[]).expect("replans");
    let new = &done.running;
    for (i, m) in measured.iter().enumerate() {
        let expected = measured_state(&run, i, m.as_ref(), t_s);
        let at = profile(new, i).state_at(t_s + 1e-9);
        assert!(
            (at.s - expected.0).abs() < 0.021 && (at.v - expected.1).abs() < 1e-3,
            "robot {i}: the remainder starts at s = {} m, v = {} m/s, not at the measured s = {} m, v = {} m/s",
            at.s,
            at.v,
            expected.0,
            expected.1
        );
        let (old_len, new_len) = (
            run.fleet.robots[i].body.path.length(),
            new.fleet.robots[i].body.path.length(),
        );
        assert!((old_len - new_len).abs() < 1e-9, "robot {i}: path changed");
    }
    let report = check_from(&new.fleet, &new.schedule, 1e-3, t_s);
    assert!(report.is_valid(), "{}", report.first_violations(3));
    // The stalled robot cannot be faster than driving its rest alone from a standstill.
    let alone = Profile::fastest_alone(
        run.fleet.robots[stalled].body.path.length() - s_stalled,
        &run.fleet.robots[stalled].dynamics.limits,
    );
    let arrival = profile(new, stalled).arrival_time();
    assert!(arrival >= t_s + alone.arrival_time() - 1e-6);
    assert!(
        new.schedule.makespan > run.schedule.makespan,
        "four seconds lost by r03 and the robots it holds cannot vanish"
    );
    eprintln!(
        "held {held}, makespan {:.3} -> {:.3} s",
        run.schedule.makespan, new.schedule.makespan
    );
}

/// Regression (`kinofleet-demo cross12` with 18 replans, "internal error: the joined schedule
/// fails its check"): a robot held at a gate while still braking at the switch was planned
/// standing where it would stop, which no motion from its start reaches by the switch. Now
/// it is stopping there: the joined schedule has it brake at its limit until it stands, and
/// leave no earlier; position and speed stay continuous and the schedule passes its check.
#[test]
fn a_robot_still_braking_at_the_switch_is_joined_braking_to_its_rest_and_leaves_no_earlier() {
    let run = running("cross12");
    let robot = 3;
    let limits = run.fleet.robots[robot].dynamics.limits;
    let mut joined = 0;
    for t_brake in [5.0, 7.0, 9.0, 11.0, 13.0, 15.0, 17.0] {
        let t_s = t_brake + 0.05;
        let before = run.state_at(robot, t_brake);
        assert!(
            (before.v - limits.v_max).abs() < 1e-9 && before.a == 0.0,
            "r03 cruises at {t_brake} s"
        );
        let (rest, until) = (
            before.s + before.v * before.v / (2.0 * limits.d_max),
            t_brake + before.v / limits.d_max,
        );
        let mut measured = vec![None; run.fleet.robots.len()];
        measured[robot] = Some(Measured::Stopping { s: rest, until });
        let done = match replan_measured(&run, &[], t_s, budget(), &measured, &[]) {
            Ok(done) => done,
            // Standing there, r03 may block another robot's goal that blocks its own way.
            Err(ReplanError::Plan(e)) => {
                eprintln!("braking at {t_brake} s: {e}");
                continue;
            }
            Err(e) => panic!("braking at {t_brake} s: {e}"),
        };
        let new = profile(&done.running, robot);
        let braked = t_s - t_brake;
        let at_switch = new.state_at(t_s);
        let expected_s = before.s + before.v * braked - limits.d_max * braked * braked / 2.0;
        assert!(
            (at_switch.s - expected_s).abs() < 1e-6
                && (at_switch.v - (before.v - limits.d_max * braked)).abs() < 1e-6,
            "braking at {t_brake} s: at the switch r03 is at {at_switch:?}, not braking from {before:?}"
        );
        let stopped = new.state_at(until);
        assert!(
            (stopped.s - rest).abs() < 1e-6 && stopped.v.abs() < 1e-9,
            "braking at {t_brake} s: {stopped:?} at {until} s"
        );
        for k in 0..=100 {
            let t = t_s + (until - t_s) * f64::from(k) / 100.0;
            assert!(new.state_at(t).s <= rest + 1e-9, "past its rest at {t} s");
        }
        let report = check_from(&done.running.fleet, &done.running.schedule, 1e-3, t_s);
        assert!(report.is_valid(), "{}", report.first_violations(3));
        joined += 1;
    }
    assert!(joined >= 3, "only {joined} of 7 replans joined");
}

/// A VDA 5050 vehicle released past a stop line cannot be held there any more: a replan given
/// that commitment lets it go first through the zone, so no gate of the new schedule holds it
/// before the end of its released base (what the master control would refuse the new
/// schedule for). Every gate of cross12 that holds a robot for another is tried at the start.
#[test]
fn a_robot_committed_past_its_stop_line_goes_first_in_the_replan() {
    let run = running("cross12");
    let gates = kinofleet_planner::gates::gates(&run.fleet, &run.zones, &run.schedule);
    let t_s = 0.5;
    let mut tried = 0;
    for g in &gates {
        let Release::Robot { robot: first, .. } = g.release else {
            continue;
        };
        if run.state_at(g.robot, t_s).s > g.stop_s - 1.0 || run.state_at(first, t_s).s > 0.5 {
            continue;
        }
        let mut committed = vec![0.0; run.fleet.robots.len()];
        committed[g.robot] = g.stop_s + 0.1;
        // Measured on time: a re-timing with no path change.
        let on_time = vec![Some(Measured::Behind { lag: 0.0 }); committed.len()];
        let done = replan_measured(&run, &[], t_s, budget(), &on_time, &committed)
            .unwrap_or_else(|e| panic!("robot {} committed past {}: {e}", g.robot, g.stop_s));
        let new = &done.running;
        let new_gates = kinofleet_planner::gates::gates(&new.fleet, &new.zones, &new.schedule);
        for h in new_gates.iter().filter(|h| h.robot == g.robot) {
            assert!(
                h.stop_s >= committed[g.robot] || h.clear_s <= run.state_at(g.robot, t_s).s,
                "robot {} committed to {:.3} m is still held at {:.3} m",
                g.robot,
                committed[g.robot],
                h.stop_s
            );
        }
        let report = check(&new.fleet, &new.schedule, 1e-3);
        assert!(report.is_valid(), "{:?}", report.violations);
        tried += 1;
        if tried == 4 {
            break;
        }
    }
    assert!(
        tried > 0,
        "no gate of cross12 holds a robot far enough ahead"
    );
}

/// Where a rerouted robot's new path leaves its old one, m (checked every centimetre).
fn divergence(old: &kinofleet_shared::path::Path, new: &kinofleet_shared::path::Path) -> f64 {
    let mut s = 0.0;
    while s < old.length().min(new.length()) {
        let (a, b) = (old.pose_at(s), new.pose_at(s));
        if (a.x - b.x).hypot(a.y - b.y) > 1e-9 {
            return s;
        }
        s += 0.01;
    }
    s
}

/// A rerouted robot's zones on the part of its path it keeps are the running plan's, to the
/// last bit: its joined path is sampled on its running path's grid, so its stop lines do not
/// move under it (a VDA 5050 vehicle released up to one would make the master control refuse
/// the replan). Pins the case of r03 in cross12, whose recomputed zone with r10 started 13 mm
/// earlier when the longer joined path was sampled at its own uniform step.
#[test]
fn a_rerouted_robot_keeps_its_zones_on_the_path_it_keeps() {
    for name in ["cross12", "radial12"] {
        let run = running(name);
        let (i, t_s) = (3, 6.0);
        // A detour well ahead, past some of its zones (as after a released VDA 5050 base).
        let robot = &run.fleet.robots[i];
        let s = run.state_at(i, t_s - 0.3).s;
        let path = (0..40)
            .find_map(|k| {
                detour_path(
                    &robot.body.path,
                    s,
                    0.5 * robot.body.path.length() + 0.5 * k as f64,
                    &DetourShape::for_robot(robot, 0.5),
                )
            })
            .expect("a straight stretch ahead");
        let change = PathChange {
            robot: robot.body.id.clone(),
            path,
        };
        let done = replan(&run, &[change], t_s, budget()).unwrap_or_else(|e| panic!("{name}: {e}"));
        let joined = &done.running.fleet.robots[i].body.path;
        let kept = divergence(&run.fleet.robots[i].body.path, joined) - 0.1;
        let on_kept_part = |z: &&kinofleet_planner::zones::Zone| {
            (z.robot == i && z.on_robot.end < kept)
                || (z.other == kinofleet_planner::zones::Other::Robot(i) && z.on_other.end < kept)
        };
        let before: Vec<_> = run.zones.zones.iter().filter(on_kept_part).collect();
        let after: Vec<_> = done
            .running
            .zones
            .zones
            .iter()
            .filter(on_kept_part)
            .collect();
        assert!(
            !before.is_empty(),
            "{name}: r03 has zones before its detour"
        );
        assert_eq!(
            before, after,
            "{name}: zones before the detour at {kept:.2} m"
        );
    }
}

/// The replanning benchmark's thirty requests on radial12, each joined to the last: with the
/// largest boundary speeds alone, four of them had no schedule (a robot moving at the switch
/// with no segment to wait in before the zone it had to yield at). Now every one is accepted,
/// some by planning a moving robot ready to stop, and every joined schedule keeps the past,
/// is continuous at the switch and passes the independent check.
#[test]
fn a_moving_robot_that_cannot_wait_at_full_speed_is_planned_ready_to_stop() {
    let mut run = running("radial12");
    let count = 30;
    let horizon = run.schedule.makespan * 0.6;
    let mut ready = Vec::new();
    for k in 0..count {
        let (t_s, changes) = replan_request(&run, k, count, horizon);
        if changes.is_empty() {
            continue;
        }
        let done = replan(&run, &changes, t_s, budget())
            .unwrap_or_else(|e| panic!("request {k} at t = {t_s:.2}: {e}"));
        assert_joined(&run, &done.running, t_s);
        if !done.ready_to_stop.is_empty() {
            assert_out_of_time_without_a_budget(&run, &changes, t_s, k);
        }
        ready.extend(done.ready_to_stop.iter().map(|id| (k, id.clone())));
        run = done.running;
    }
    assert!(
        !ready.is_empty(),
        "no request needed the fallback: the test lost its case"
    );
    eprintln!("planned ready to stop: {ready:?}");
}

/// Regression (hub12 over every staircase, `bench-replan` request 20: "no crossing order of
/// the collision zones admits a schedule (search exhausted)", accepted with a longer budget):
/// the search at the robots' speeds was exhausted, but the ready-to-stop attempts ran out of
/// time, and the refusal claimed a proof. A replan the fallback solves (request `k`), given no
/// time, must say it ran out of time (which `serve` answers with a longer lead), or succeed.
fn assert_out_of_time_without_a_budget(
    run: &RunningPlan,
    changes: &[PathChange],
    t_s: f64,
    k: usize,
) {
    let no_time = OrderBudget {
        search: Duration::ZERO,
        improve: Duration::ZERO,
    };
    let hurried = replan(run, changes, t_s, no_time);
    assert!(
        matches!(
            hurried,
            Ok(_) | Err(ReplanError::Plan(PlanError::OutOfTime(_)))
        ),
        "request {k} without a budget: {:?}",
        hurried.err().map(|e| e.to_string())
    );
}

/// The first delay replan of `kinofleet-demo tests/scenarios/cross12.json --time-scale 2
/// --stall r03:18:5`, as the executor's status put it at schedule time 21.33 s: r03 stalled
/// with its command standing at 17.927 m (its clock 2.01 s behind), r09 braking for the gate
/// r03 keeps closed (its command at 11.727 m comes to rest at 11.894 m), the others late by
/// their delays and committed to their rests. Taken on their schedules by their delays, r09
/// was too fast to stop before its zone with r03 and no crossing order had a schedule; from
/// their commands the remainder is planned, starts where they are and is valid.
#[test]
fn the_stall_demos_first_delay_replan_starts_robots_off_their_schedules_from_their_commands() {
    let run = running("cross12");
    let t_s = 21.330;
    let lags = [
        1.218, 0.763, 0.510, 2.012, 0.495, 0.541, 0.822, 0.0, 1.036, 1.043, 0.0, 0.554,
    ];
    let committed = [
        14.128, 16.690, 11.970, 17.914, 18.718, 17.188, 9.122, 19.418, 11.074, 11.888, 21.224,
        19.932,
    ];
    let by_delay: Vec<Option<Measured>> = lags
        .iter()
        .map(|&lag| (lag > 0.0).then_some(Measured::Behind { lag }))
        .collect();
    let refused = replan_measured(&run, &[], t_s, budget(), &by_delay, &committed);
    assert!(
        matches!(refused, Err(ReplanError::Plan(_))),
        "moving on their schedules they have an order again: {:?}",
        refused.map(|d| d.running.schedule.makespan)
    );
    let mut measured = by_delay;
    measured[3] = Some(Measured::Standing { s: 17.927 });
    // At 11.727 m coming to rest at 11.894 m: 0.409 m/s, 94 ms before the switch.
    measured[9] = Some(Measured::Moving {
        s: 11.765,
        v: 0.409,
    });
    let done = replan_measured(&run, &[], t_s, budget(), &measured, &committed)
        .expect("planned from the commands");
    for (i, (s, v)) in [(3, (17.927, 0.0)), (9, (11.765, 0.409))] {
        let at = profile(&done.running, i).state_at(t_s + 1e-9);
        assert!(
            (at.s - s).abs() < 1e-6 && (at.v - v).abs() < 1e-6,
            "robot {i}: {at:?}"
        );
    }
    let report = check_from(&done.running.fleet, &done.running.schedule, 1e-3, t_s);
    assert!(report.is_valid(), "{}", report.first_violations(3));
}

/// The second delay replan of `kinofleet-demo tests/scenarios/lane4.json --time-scale 2`, as
/// `serve` measured the robots for a switch at schedule time 24.13 s: the followers late by
/// 0.37 to 2.18 s, f3 braking at its stop line behind f2 (held), c0 behind by 2.39 s. From
/// these states f3 is planned to stand until it has stopped, and the remainder ends at
/// 30.2 s; the running schedule, whose gate lets f3 on as soon as f2 is through, is predicted
/// to end at 28.2 s (the run achieves 27.9 s). One e2e run of lane4 published a delay replan
/// that ended later than the running schedule (29.82 s, from an earlier switch) and achieved
/// 29.95 s against its 28.58 s bound; now neither is taken.
#[test]
fn lane4s_delay_replan_that_ends_later_than_the_running_schedule_is_not_taken() {
    let run = running("lane4");
    let t_s = 24.1325;
    let measured = [
        Some(Measured::Behind { lag: 0.36556 }),
        Some(Measured::Behind { lag: 0.99978 }),
        Some(Measured::Moving {
            s: 21.52029,
            v: 1.0,
        }),
        Some(Measured::Stopping {
            s: 21.825,
            until: 26.00508,
        }),
        Some(Measured::Behind { lag: 2.38882 }),
        None,
    ];
    let committed = [23.683, 23.0478, 22.36327, 21.825, 16.0, 16.0];
    let delays = [0.36556, 0.99947, 1.60677, 2.17737, 2.38882, 0.00023].map(Some);
    let done = replan_measured(&run, &[], t_s, budget(), &measured, &committed)
        .expect("planned from the measured states");
    let report = check_from(&done.running.fleet, &done.running.schedule, 1e-3, t_s);
    assert!(report.is_valid(), "{}", report.first_violations(3));
    let predicted = measure::predicted_makespan(&run, &delays, t_s - 0.1);
    // f3, the last to arrive (at 26.0 s), late by its delay.
    let f3_arrival = profile(&run, 3).arrival_time();
    assert!(
        (predicted - (f3_arrival + 2.17737)).abs() < 1e-9,
        "predicted {predicted}"
    );
    let replanned = done.running.schedule.makespan;
    assert!(
        replanned > predicted + 1.0,
        "replanned {replanned} s, predicted {predicted} s: the case is lost"
    );
    assert!(!measure::replan_finishes_no_later(replanned, predicted));
    // On time, the running schedule is predicted to end when it was planned to.
    let on_time = [Some(0.0); 6];
    assert_eq!(
        measure::predicted_makespan(&run, &on_time, t_s),
        run.schedule.makespan
    );
    assert!(measure::replan_finishes_no_later(
        run.schedule.makespan,
        run.schedule.makespan
    ));
}

//! Where an executor status puts each robot when a new schedule takes over: the measured
//! side of a replan from the robots' real states.
//!
//! A status is a few ticks old and the switch is a lead ahead, so each robot's command is
//! carried forward by what the executor will do with it meanwhile:
//! - the fleet paused: standing where its command comes to rest (it brakes at its limit);
//!   held at a stop line: standing there; still braking at the switch: stopping there, at
//!   rest from when its braking ends ([`coming_to_rest`]);
//! - lost: where its command comes to rest too, but planned to stand there until the others
//!   are through ([`Measured::Lost`]);
//! - held back by something besides its schedule (late robots ahead, its robot lagging
//!   behind it, a pause): from its command ([`held_back`]), since neither its clock nor the
//!   law says where it will be; but standing where its schedule rests, it waits on its
//!   schedule and leaves with it, as a free command would ([`waiting_on`]);
//! - off its schedule but free: rejoining it by the executor's own law, run ahead
//!   ([`rejoining`]);
//! - on its schedule: behind it by its delay as it will be then (a late clock skips the rests
//!   it meets: `Profile::late_clock`), or on time.
//!
//! What the executor accepts at the take-over bounds the error allowed: a command off its
//! schedule may trail its new plan by up to [`TAKEOVER_TRAIL`] but not run ahead of it, so a
//! prediction errs forwards.
//!
//! [`TAKEOVER_TRAIL`]: kinofleet_shared::ipc::TAKEOVER_TRAIL

use super::{Measured, RunningPlan};
use crate::timing::min_time;
use kinofleet_shared::dynamics::Limits;
use kinofleet_shared::gating::envelope::Command;
use kinofleet_shared::gating::rejoin::{RejoinBounds, rejoin_step};
use kinofleet_shared::ipc::{EXECUTOR_PAUSED, ExecutorStatusMsg};
use kinofleet_shared::profile::Profile;

/// A delay below this (schedule s) counts as on time.
const MEASURED_DELAY: f64 = 1e-3;
/// A command off its schedule slower than this stands, m/s.
const STANDING_SPEED: f64 = 1e-3;
/// Step of the rejoining law run ahead, schedule s (the executor ticks at 5-20 ms).
const REJOIN_PREDICTION_STEP: f64 = 0.01;
/// A standing command this close to where its schedule rests waits on it, m.
const WAITING_DISTANCE: f64 = 0.01;
/// A rejoining command this close to its schedule's state (m, and m/s) has caught up: it
/// follows its schedule from then on.
const CAUGHT_UP: f64 = 1e-3;

/// Two finishing times this close (schedule s) are the same: the delays come as `f32`.
const SAME_FINISH: f64 = 1e-3;

/// When `running` will finish, predicted at schedule time `now` from each robot's delay
/// behind it (`None`: arrived): the latest planned arrival of a robot still under way,
/// postponed by its delay. A lower estimate, since a late robot may also hold up those that
/// cross after it.
///
/// When to use: to judge a replan from the robots' states against keeping the running
/// schedule, whose gates absorb the delays anyway ([`replan_finishes_no_later`]).
pub fn predicted_makespan(running: &RunningPlan, delays: &[Option<f64>], now: f64) -> f64 {
    delays
        .iter()
        .enumerate()
        .filter_map(|(i, delay)| {
            let arrival = running.profile(i)?.arrival_time();
            Some(arrival + delay.as_ref()?.max(0.0))
        })
        .fold(now, f64::max)
}

/// Whether a new schedule finishing at `makespan` is worth taking over from one predicted
/// to finish at `predicted` ([`predicted_makespan`]): it must finish no later.
pub fn replan_finishes_no_later(makespan: f64, predicted: f64) -> bool {
    makespan <= predicted + SAME_FINISH
}

/// Where `status` (stamped at schedule time `t_status`) puts each robot of `running` at
/// schedule time `t_switch` (`None`: on time and on its schedule); the module says how.
pub fn measure_robots(
    running: &RunningPlan,
    status: &ExecutorStatusMsg,
    t_status: f64,
    t_switch: f64,
) -> Vec<Option<Measured>> {
    let bit = |mask: u64, i: usize| mask >> i & 1 == 1;
    let paused = status.flags & EXECUTOR_PAUSED != 0;
    running
        .fleet
        .robots
        .iter()
        .enumerate()
        .map(|(i, robot)| {
            let length = robot.body.path.length();
            let limits = &robot.dynamics.limits;
            let at = f64::from(status.progress[i]) * length;
            let rest = f64::from(status.rest_s[i]);
            let delay = f64::from(status.delay[i]);
            let profile = running.profile(i);
            // A robot lost at its goal (its endpoint may stop once arrived) is done.
            if bit(status.lost_mask, i) && at < length {
                let (s, until) = rest_of(at, rest.min(length), limits, t_status);
                Some(Measured::Lost { s, until })
            } else if paused || bit(status.held_mask, i) {
                Some(coming_to_rest(
                    at,
                    rest.min(length),
                    limits,
                    (t_status, t_switch),
                ))
            } else if bit(status.held_back_mask, i)
                && !profile
                    .as_ref()
                    .is_some_and(|p| waiting_on(p, t_status - delay, at))
            {
                let moving = held_back(at, rest, limits, length, t_switch - t_status);
                Some(within_reach(moving, limits, t_switch))
            } else if let (true, Some(p)) = (
                bit(status.off_schedule_mask, i) || bit(status.held_back_mask, i),
                &profile,
            ) {
                let command = Command {
                    s: at,
                    v: speed_to_rest(at, rest, limits),
                    a: 0.0,
                };
                rejoining(
                    command,
                    t_status - delay,
                    p,
                    limits,
                    length,
                    (t_status, t_switch),
                )
                .map(|m| within_reach(m, limits, t_switch))
            } else if delay > MEASURED_DELAY {
                let clock = profile.map_or(t_switch - delay, |p| {
                    p.late_clock(t_status - delay, t_status, t_switch)
                });
                behind(t_switch - clock)
            } else {
                None
            }
        })
        .collect()
}

/// Where a command at `at` (schedule time `span.0`) braking at its limit to rest at `rest`
/// will be at the switch `span.1`: standing at `rest`, or still stopping there until its
/// braking ends.
///
/// Regression (`kinofleet-demo cross12` with 18 replans): a robot held at a gate while still
/// braking was planned standing where its command was at the status, 0.19 m short of where
/// it came to rest; no motion from its start reaches rest there by the switch, and the joined
/// schedule failed its own check ("internal error").
fn coming_to_rest(at: f64, rest: f64, limits: &Limits, span: (f64, f64)) -> Measured {
    let (s, until) = rest_of(at, rest, limits, span.0);
    if until > span.1 {
        Measured::Stopping { s, until }
    } else {
        Measured::Standing { s }
    }
}

/// Where a command at `at` (schedule time `t`) braking at its limit to rest at `rest` stands,
/// and when it gets there.
fn rest_of(at: f64, rest: f64, limits: &Limits, t: f64) -> (f64, f64) {
    (
        rest.max(at),
        t + speed_to_rest(at, rest, limits) / limits.d_max,
    )
}

/// `measured`, moved back where it is moving at its speed if no motion from the start of its
/// path (at rest at schedule time 0) gets there by `t_switch`: the status is rounded to
/// `f32`, and a command on its fastest motion carried forward from it can lie a few
/// hundredths of a millimetre beyond reach. The joined schedule's past must reach the state
/// the remainder starts from.
///
/// Regression (`kinofleet-demo scc12` with 18 replans, "internal error: … phases[3].s =
/// 15.822652 but the previous phase reaches 15.822625526755768"): the past fell 27 um short.
fn within_reach(measured: Measured, limits: &Limits, t_switch: f64) -> Measured {
    let Measured::Moving { s, v } = measured else {
        return measured;
    };
    let reaches = |s: f64| min_time(s, 0.0, v, limits).is_ok_and(|t| t <= t_switch);
    let nearest = v * v / (2.0 * limits.a_max);
    if reaches(s) || !reaches(nearest) {
        return measured;
    }
    let (mut lo, mut hi) = (nearest, s);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if reaches(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Measured::Moving { s: lo, v }
}

/// Whether a command standing at `at` stands where its schedule `profile`, at the command's
/// clock `tau`, rests: it waits on its schedule (late, say, or slowed for late robots ahead
/// meanwhile) and leaves when its schedule does, rather than being held back from a schedule
/// that moves on.
///
/// Regression (`ten_changes_in_a_row_leave_a_consistent_fleet`, 5 of 5 runs): r01 stood at
/// its planned wait, 0.18 s late and flagged held back, and was predicted standing there 1.75
/// s later; its schedule left meanwhile and took the command 4 cm ahead of the new plan,
/// which the executor refused (a change given up).
fn waiting_on(profile: &Profile, tau: f64, at: f64) -> bool {
    let planned = profile.state_at(tau);
    planned.v < STANDING_SPEED && (planned.s - at).abs() <= WAITING_DISTANCE
}

/// Following its schedule `lag` seconds late (`None`: on time).
fn behind(lag: f64) -> Option<Measured> {
    (lag > MEASURED_DELAY).then_some(Measured::Behind { lag })
}

/// The speed of a command at `at` whose stopping point at its braking limit is `rest`: never
/// faster than its top speed, nor than it could be from rest at the start of its path.
fn speed_to_rest(at: f64, rest: f64, limits: &Limits) -> f64 {
    (2.0 * limits.d_max * (rest - at).max(0.0))
        .sqrt()
        .min((2.0 * limits.a_max * at.max(0.0)).sqrt())
        .min(limits.v_max)
}

/// Where a command held back from its schedule, at `at` and coming to rest at `rest` (its
/// stopping point at its braking limit: the speed follows), will be `ahead` seconds later: on
/// at that speed, which never puts it behind its command if it brakes (the executor lets a
/// command off its schedule rejoin a new plan from behind); standing at its rest if it
/// stands. What holds it back (late robots ahead, its own robot lagging) slows it but does
/// not stop it, so its rest is no bound; its path's end does (standing there once it gets
/// there).
///
/// Regression (CI, `ten_changes_in_a_row_leave_a_consistent_fleet` under load): a command
/// reined in by its lagging robot was predicted standing at its stopping point, 0.8 m short
/// of where it drove on to by the switch; the executor refused the take-over.
fn held_back(at: f64, rest: f64, limits: &Limits, length: f64, ahead: f64) -> Measured {
    let v = speed_to_rest(at, rest, limits);
    if v < STANDING_SPEED {
        return Measured::Standing {
            s: rest.max(at).min(length),
        };
    }
    // Its path's end stops it: never past it, and never faster than it can still stop by it.
    let s = (at + v * ahead.max(0.0)).min(length);
    let v = v.min((2.0 * limits.d_max * (length - s)).sqrt());
    if v < STANDING_SPEED {
        Measured::Standing { s: length }
    } else {
        Measured::Moving { s, v }
    }
}

/// Where a command off its schedule and free to rejoin it (`command`, with its clock at
/// `tau`, at schedule time `span.0`) will be at `span.1`: the executor's rejoining law
/// ([`rejoin_step`]) run ahead with nothing but its path's end to stop at. Once it has caught
/// up it follows its schedule, late by what its clock lost. A stop line it meets meanwhile
/// only holds it back, which the executor's take-over allows (it may trail its new plan).
///
/// Regression (CI, `ten_changes_in_a_row_leave_a_consistent_fleet` under load): such a
/// command was predicted coasting at its speed to its stopping point and standing there; it
/// ran on, 0.79 m ahead of its new plan at the take-over, which the executor refused.
fn rejoining(
    mut command: Command,
    mut tau: f64,
    profile: &Profile,
    limits: &Limits,
    length: f64,
    span: (f64, f64),
) -> Option<Measured> {
    let (mut t, t_switch) = span;
    let bounds = RejoinBounds::free(length, limits);
    while t < t_switch {
        let reference = profile.state_at(tau);
        if (reference.s - command.s).abs() <= CAUGHT_UP
            && (reference.v - command.v).abs() <= CAUGHT_UP
        {
            let clock = profile.late_clock(tau, t, t_switch);
            return behind(t_switch - clock);
        }
        let dt = REJOIN_PREDICTION_STEP.min(t_switch - t);
        t += dt;
        let step = rejoin_step(&command, tau, profile, limits, bounds, t, dt);
        (command, tau) = (step.command, step.tau);
    }
    Some(if command.v < STANDING_SPEED {
        Measured::Standing { s: command.s }
    } else {
        Measured::Moving {
            s: command.s,
            v: command.v,
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::schedule::PlanConfig;
    use kinofleet_shared::Fleet;
    use kinofleet_shared::gating::rejoin::WARP_DISTANCE;
    use kinofleet_shared::ipc::zeroed::zeroed_in_place;
    use std::mem::MaybeUninit;

    fn cross5() -> RunningPlan {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/scenarios/cross5.json");
        let fleet = Fleet::load(path).expect("bundled scenario");
        let config = PlanConfig::default();
        let plan = crate::schedule::plan(&fleet, &config, &|_| {}).expect("plans");
        RunningPlan::new(fleet, &plan, config)
    }

    /// The executor's status of the stall demo's first delay replan, in miniature: a robot
    /// whose command is held back (stands still, stalled with its robot, or slows for late
    /// robots ahead) while its clock runs on is planned from its command, not on its schedule by its
    /// delay (in cross12 that had it moving too fast to stop before a zone start, and no
    /// crossing order was found); held and lost robots stand, a locked one is behind.
    #[test]
    fn a_command_held_back_off_its_schedule_is_planned_from_where_it_is() {
        let running = cross5();
        let length = |i: usize| running.fleet.robots[i].body.path.length();
        let limits = running.fleet.robots[0].dynamics.limits;
        let mut slot = MaybeUninit::uninit();
        let mut status: ExecutorStatusMsg = *zeroed_in_place(&mut slot);
        let at = [4.0, 3.0, 5.0, 6.0, 2.0];
        let rest = [4.3, 3.0, 5.0, 6.8, 2.9];
        for i in 0..5 {
            status.progress[i] = (at[i] / length(i)) as f32;
            status.rest_s[i] = rest[i] as f32;
            status.delay[i] = 1.5;
        }
        // 0 braking and 1 standing, held back off their schedules, 2 held, 3 lost, 4 locked.
        status.off_schedule_mask = 0b00011;
        status.held_back_mask = 0b00011;
        status.held_mask = 0b00100;
        status.lost_mask = 0b01000;
        let measured = measure_robots(&running, &status, 10.0, 10.1);
        let braking = (2.0 * limits.d_max * 0.3).sqrt();
        match measured[0] {
            Some(Measured::Moving { s, v }) => {
                assert!((v - braking).abs() < 1e-5, "speed {v}, not {braking}");
                assert!((s - (4.0 + 0.1 * braking)).abs() < 1e-5, "at {s}");
            }
            other => panic!("robot 0: {other:?}, not moving"),
        }
        // Robot 3 brakes 0.8 m to its rest: still stopping 0.1 s later, and lost.
        let standing = |i: usize| match measured[i] {
            Some(
                Measured::Standing { s } | Measured::Stopping { s, .. } | Measured::Lost { s, .. },
            ) => s,
            other => panic!("robot {i}: {other:?}, not standing"),
        };
        match measured[3] {
            Some(Measured::Lost { until, .. }) => {
                let stopping = 10.0 + (2.0 * limits.d_max * 0.8).sqrt() / limits.d_max;
                assert!((until - stopping).abs() < 1e-5, "at rest at {until}");
            }
            other => panic!("robot 3: {other:?}, not lost"),
        }
        for (i, s) in [(1, 3.0), (2, 5.0), (3, 6.8)] {
            assert!(
                (standing(i) - s).abs() < 1e-5,
                "robot {i} at {}",
                standing(i)
            );
        }
        match measured[4] {
            Some(Measured::Behind { lag }) => assert!(lag > 1.0, "lag {lag}"),
            other => panic!("robot 4: {other:?}, not behind"),
        }
        // On time and on its schedule: the running schedule predicts it.
        status.delay[4] = 0.0;
        assert_eq!(measure_robots(&running, &status, 10.0, 10.1)[4], None);
    }

    /// Regression (`kinofleet-demo cross12` with 18 replans): a held command still braking at
    /// the switch was predicted standing where it was at the status; it is stopping at its
    /// rest until its braking ends, and standing there once it has.
    #[test]
    fn a_held_command_still_braking_is_stopping_at_its_rest_until_its_braking_ends() {
        let running = cross5();
        let limits = running.fleet.robots[0].dynamics.limits;
        let length = running.fleet.robots[0].body.path.length();
        let mut slot = MaybeUninit::uninit();
        let mut status: ExecutorStatusMsg = *zeroed_in_place(&mut slot);
        let (at, rest) = (4.0_f32, 4.5_f32);
        status.progress[0] = at / length as f32;
        status.rest_s[0] = rest;
        status.held_mask = 1;
        status.off_schedule_mask = 1;
        let speed = (2.0 * limits.d_max * f64::from(rest - at)).sqrt();
        let braking = speed / limits.d_max;
        match measure_robots(&running, &status, 10.0, 10.1)[0] {
            Some(Measured::Stopping { s, until }) => {
                assert!((s - f64::from(rest)).abs() < 1e-5, "stopping at {s}");
                assert!((until - (10.0 + braking)).abs() < 1e-4, "until {until}");
            }
            other => panic!("{other:?}, not stopping"),
        }
        match measure_robots(&running, &status, 10.0, 10.0 + braking + 0.01)[0] {
            Some(Measured::Standing { s }) => assert!((s - f64::from(rest)).abs() < 1e-5),
            other => panic!("{other:?}, not standing"),
        }
    }

    /// Regression (`kinofleet-demo scc12` with 18 replans): a command predicted a hair beyond
    /// what any motion from its start reaches by the switch is moved back to within reach,
    /// by no more than the excess; a reachable one is left alone.
    #[test]
    fn a_moving_prediction_beyond_reach_by_the_switch_is_moved_back_within_reach() {
        let limits = Limits {
            v_max: 1.0,
            a_max: 0.5,
            d_max: 0.5,
        };
        // Cruising at top speed since t = 2 s: at 1 + (t - 2) m at time t.
        let t = 10.0;
        let on_its_fastest = 1.0 + (t - 2.0);
        let reachable = Measured::Moving {
            s: on_its_fastest - 1e-3,
            v: 1.0,
        };
        assert_eq!(within_reach(reachable, &limits, t), reachable);
        let beyond = Measured::Moving {
            s: on_its_fastest + 3e-5,
            v: 1.0,
        };
        match within_reach(beyond, &limits, t) {
            Measured::Moving { s, v } => {
                assert_eq!(v, 1.0);
                assert!(
                    s <= on_its_fastest + 1e-9 && s >= on_its_fastest - 1e-9,
                    "moved back to {s}, not to {on_its_fastest}"
                );
                assert!(min_time(s, 0.0, v, &limits).expect("feasible") <= t);
            }
            other => panic!("{other:?}"),
        }
    }

    /// Regression (`ten_changes_in_a_row_leave_a_consistent_fleet`): a command flagged held
    /// back while it stands at a wait of its own schedule leaves with its schedule; predicted
    /// standing, it was 4 cm ahead of its new plan at the take-over. One held back while its
    /// schedule moves on (its robot stalled) still stands.
    #[test]
    fn a_held_back_command_waiting_on_its_schedule_leaves_with_it() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../tests/scenarios/cross12.json");
        let fleet = Fleet::load(path).expect("bundled scenario");
        let config = PlanConfig::default();
        let plan = crate::schedule::plan(&fleet, &config, &|_| {}).expect("plans");
        let running = RunningPlan::new(fleet, &plan, config);
        // A wait mid-path: a rest phase followed by a departure.
        let (i, wait, leave, s_wait) = (0..running.fleet.robots.len())
            .find_map(|i| {
                let p = running.profile(i)?;
                p.phases().windows(2).find_map(|w| {
                    (w[0].v == 0.0 && w[0].a == 0.0 && w[0].s > 0.0 && w[1].a > 0.0)
                        .then_some((i, w[0].t, w[1].t, w[0].s))
                })
            })
            .expect("cross12 has a robot waiting mid-path");
        let length = running.fleet.robots[i].body.path.length();
        let delay = 0.2;
        let t_status = wait + delay + 0.01;
        let t_switch = leave + delay + 1.0;
        let mut slot = MaybeUninit::uninit();
        let mut status: ExecutorStatusMsg = *zeroed_in_place(&mut slot);
        status.robot_count = running.fleet.robots.len() as u32;
        status.progress[i] = (s_wait / length) as f32;
        status.rest_s[i] = s_wait as f32;
        status.delay[i] = delay as f32;
        status.off_schedule_mask = 1 << i;
        status.held_back_mask = 1 << i;
        let measured = measure_robots(&running, &status, t_status, t_switch);
        let predicted = Measured::state(measured[i].as_ref(), &running, i, t_switch);
        let late = running.state_at(i, t_switch - delay);
        assert!(
            predicted.s > s_wait + 0.1 && predicted.s >= late.s - 1e-6,
            "robot {i} waits at {s_wait:.3} until {leave:.3} s: predicted at {:.3} ({:?}), its schedule {delay} s late at {:.3}",
            predicted.s,
            measured[i],
            late.s
        );
        // Held back while its schedule has moved on (0.5 m ahead at its clock): it stands.
        status.progress[i] = ((s_wait - 0.5) / length) as f32;
        status.rest_s[i] = (s_wait - 0.5) as f32;
        let measured = measure_robots(&running, &status, t_status, t_switch);
        assert_eq!(
            measured[i],
            Some(Measured::Standing {
                s: f64::from(status.rest_s[i])
            })
        );
    }

    /// Regression (stop-27 review): a command held back near its path's end was carried on at
    /// its speed past the end; it stands at the end once it gets there, and is never faster
    /// than it can still stop by it.
    #[test]
    fn a_held_back_command_near_its_goal_is_predicted_standing_at_its_goal_not_past_it() {
        let running = cross5();
        let limits = running.fleet.robots[0].dynamics.limits;
        let length = running.fleet.robots[0].body.path.length();
        let (at, v) = (length - 0.3, 0.5_f64.min(limits.v_max));
        let rest = at + v * v / (2.0 * limits.d_max);
        for ahead in [0.1, 0.5, 2.0, 10.0] {
            match held_back(at, rest, &limits, length, ahead) {
                Measured::Standing { s } => assert_eq!(s, length, "{ahead} s ahead"),
                Measured::Moving { s, v: speed } => {
                    assert!(
                        s < length,
                        "{ahead} s ahead: at {s}, its path ends at {length}"
                    );
                    let can_stop = (2.0 * limits.d_max * (length - s)).sqrt();
                    assert!(
                        speed <= can_stop + 1e-12,
                        "{ahead} s ahead: {speed} m/s at {s}"
                    );
                }
                other => panic!("{ahead} s ahead: {other:?}"),
            }
        }
        assert_eq!(
            held_back(at, rest, &limits, length, 10.0),
            Measured::Standing { s: length }
        );
    }

    /// Where robot 0 of cross5 is at schedule time `t` with its clock `delay` late, and its
    /// status then (off its schedule, `gap` behind that state, at its speed).
    fn rejoining_status(
        running: &RunningPlan,
        t: f64,
        delay: f64,
        gap: f64,
    ) -> (ExecutorStatusMsg, f64, f64) {
        let length = running.fleet.robots[0].body.path.length();
        let d_max = running.fleet.robots[0].dynamics.limits.d_max;
        let reference = running
            .profile(0)
            .expect("robot 0 runs")
            .state_at(t - delay);
        let (at, v) = (reference.s - gap, reference.v);
        let mut slot = MaybeUninit::uninit();
        let mut status: ExecutorStatusMsg = *zeroed_in_place(&mut slot);
        status.progress[0] = (at / length) as f32;
        status.rest_s[0] = (at + v * v / (2.0 * d_max)) as f32;
        status.delay[0] = delay as f32;
        status.off_schedule_mask = 1;
        (status, at, v)
    }

    /// Regression (CI, `ten_changes_in_a_row_leave_a_consistent_fleet` under load): a command
    /// off its schedule that nothing holds back was predicted coasting to its stopping point
    /// and standing there, while the executor had it rejoin its schedule; 1.7 s later it was
    /// 0.79 m ahead of the new plan, and the take-over was refused. Run ahead by the law, it
    /// is where its schedule is at its clock or a little behind (the executor lets it trail
    /// a new plan, not lead it), and far past its stopping point.
    #[test]
    fn a_command_rejoining_its_schedule_is_predicted_catching_up_not_standing_at_its_stopping_point()
     {
        let running = cross5();
        let profile = running.profile(0).expect("robot 0 runs");
        let (t, delay, ahead) = (6.0, 0.4, 1.7);
        for gap in [0.0, 0.05, 0.2] {
            let (status, at, v) = rejoining_status(&running, t, delay, gap);
            assert!(v > 0.5, "robot 0 cruises at {t} s ({v} m/s)");
            let measured = measure_robots(&running, &status, t, t + ahead);
            let predicted = Measured::state(measured[0].as_ref(), &running, 0, t + ahead);
            let schedule = profile.state_at(t + ahead - delay);
            let stopping_point = f64::from(status.rest_s[0]);
            assert!(
                predicted.s > stopping_point + 0.5,
                "gap {gap}: predicted at {:.3}, its stopping point {stopping_point:.3}",
                predicted.s
            );
            assert!(
                predicted.s <= schedule.s + 1e-6 && predicted.s >= schedule.s - WARP_DISTANCE,
                "gap {gap}: predicted at {:.3}, its schedule at its clock at {:.3}",
                predicted.s,
                schedule.s
            );
            assert!(predicted.s >= at + v * ahead - gap - 1e-6);
        }
    }
}

//! The executor's tick and loop, in simulated time.

mod support;

use kinofleet_executor::clock::{Clock, SimClock};
use kinofleet_executor::executor::Executor;
use kinofleet_executor::gating::Report;
use kinofleet_executor::plan::ActivePlan;
use kinofleet_executor::run::RobotLink;
use kinofleet_shared::ipc::{SETPOINT_HELD, ScheduleMsg, SetpointMsg};
use support::{
    closed_loop, fastest_schedule, open_loop, plan, run_simulated, run_simulated_with, scenario,
    step,
};

const START: u64 = 1_000_000_000_000;

#[test]
fn setpoints_follow_each_robots_profile_and_path() {
    let fleet = scenario("scc12");
    let doc = fastest_schedule(&fleet);
    let mut ex = open_loop();
    ex.offer(plan(&fleet, &doc, 1, START, 0));
    for k in 0..300u64 {
        let now = START + k * 100_000_000; // every 0.1 s
        let setpoints = step(&mut ex, now).1;
        assert_eq!(ex.retired_count(), 0);
        assert_eq!(setpoints.len(), 12);
        let t = k as f64 * 0.1;
        for (sp, (robot, entry)) in setpoints.iter().zip(fleet.robots.iter().zip(&doc.robots)) {
            // independent evaluation from the document's phases
            let i = entry.phases.partition_point(|p| p.t <= t) - 1;
            let p = entry.phases[i];
            let dt = t - p.t;
            let (s, v) = if i + 1 == entry.phases.len() {
                (p.s, 0.0)
            } else {
                (p.s + p.v * dt + 0.5 * p.a * dt * dt, p.v + p.a * dt)
            };
            assert!(
                (sp.s - s).abs() < 1e-9 && (sp.v - v).abs() < 1e-9,
                "{} at t = {t}",
                robot.body.id
            );
            let pose = robot.body.path.pose_at(sp.s);
            assert!(
                (sp.pose[0] - pose.x).abs() < 1e-12
                    && (sp.pose[1] - pose.y).abs() < 1e-12
                    && (sp.pose[2] - pose.theta).abs() < 1e-12
            );
            assert_eq!(sp.curvature, robot.body.path.curvature_at(sp.s));
            assert_eq!(sp.schedule_id, 1);
        }
    }
}

#[test]
fn robots_rest_at_their_start_before_the_schedule_begins() {
    let fleet = scenario("cross5");
    let mut ex = open_loop();
    ex.offer(plan(&fleet, &fastest_schedule(&fleet), 1, START, 0));
    let setpoints = step(&mut ex, START - 3_000_000_000).1;
    for (sp, robot) in setpoints.iter().zip(&fleet.robots) {
        assert_eq!((sp.s, sp.v, sp.a), (0.0, 0.0, 0.0));
        let start = robot.body.path.pose_at(0.0);
        assert_eq!(sp.pose, [start.x, start.y, start.theta]);
        assert!(sp.t < 0.0);
    }
}

/// The ids of the plans the executor hands off now, in order.
fn retired_ids(ex: &mut Executor) -> Vec<u64> {
    let mut ids = Vec::new();
    ex.retire(|p| {
        ids.push(p.schedule_id);
        Ok(())
    });
    ids
}

#[test]
fn a_full_hand_off_queue_keeps_retired_plans_for_the_next_tick() {
    let fleet = scenario("cross5");
    let doc = fastest_schedule(&fleet);
    let mut ex = open_loop();
    ex.offer(plan(&fleet, &doc, 1, START, 0));
    ex.offer(plan(&fleet, &doc, 2, START, START + 10));
    let _ = step(&mut ex, START + 10);
    // The queue refuses: the plan stays with the executor, nothing is dropped.
    ex.retire(Err);
    assert_eq!(ex.retired_count(), 1);
    assert_eq!(retired_ids(&mut ex), vec![1]);
    assert_eq!(ex.retired_count(), 0);
}

#[test]
fn a_new_plan_takes_over_at_exactly_its_switch_tick() {
    let fleet = scenario("cross5");
    let doc = fastest_schedule(&fleet);
    // Both plans still hold every robot at its start at the switch (continuous), on time
    // bases a second apart.
    let switch = START + 5_000_000_000;
    let mut ex = open_loop();
    ex.offer(plan(&fleet, &doc, 1, START + 10_000_000_000, 0));
    ex.offer(plan(&fleet, &doc, 2, START + 11_000_000_000, switch));
    assert_eq!(retired_ids(&mut ex), Vec::<u64>::new());
    let before = step(&mut ex, switch - 1);
    assert!(before.1.iter().all(|sp| sp.schedule_id == 1));
    assert_eq!(before.0, Some(1));
    assert_eq!(retired_ids(&mut ex), Vec::<u64>::new());
    let at = step(&mut ex, switch);
    assert_eq!(at.0, Some(2));
    let at = at.1;
    assert!(at.iter().all(|sp| sp.schedule_id == 2));
    assert_eq!(
        retired_ids(&mut ex),
        vec![1],
        "the old plan is handed back, not dropped"
    );
    assert!(
        step(&mut ex, switch + 1).0.is_none(),
        "one take-over per plan"
    );
    // the new plan's time base: schedule time at the switch is -6 s
    assert!((at[0].t + 6.0).abs() < 1e-9);
}

#[test]
fn replans_in_a_row_take_over_in_turn_and_a_later_plan_supersedes_later_switches() {
    // Hot replanning publishes each schedule before the previous one has taken over: each
    // must run from its own switch tick, none may be skipped.
    let fleet = scenario("cross5");
    let doc = fastest_schedule(&fleet);
    let second = 1_000_000_000;
    let mut ex = open_loop();
    ex.offer(plan(&fleet, &doc, 1, START, 0));
    ex.offer(plan(&fleet, &doc, 2, START, START + 2 * second));
    ex.offer(plan(&fleet, &doc, 3, START, START + 3 * second));
    assert_eq!(retired_ids(&mut ex), Vec::<u64>::new());
    let ids = |ex: &mut Executor, t: u64| {
        let id = step(ex, t).1[0].schedule_id;
        (id, retired_ids(ex).first().copied())
    };
    assert_eq!(ids(&mut ex, START + second), (1, None));
    assert_eq!(ids(&mut ex, START + 2 * second), (2, Some(1)));
    assert_eq!(ids(&mut ex, START + 3 * second - 1), (2, None));
    assert_eq!(ids(&mut ex, START + 3 * second), (3, Some(2)));
    // A plan switching before a pending one replaces it (it was planned from newer state).
    ex.offer(plan(&fleet, &doc, 4, START, START + 6 * second));
    assert_eq!(retired_ids(&mut ex), Vec::<u64>::new());
    ex.offer(plan(&fleet, &doc, 5, START, START + 5 * second));
    assert_eq!(retired_ids(&mut ex), vec![4], "plan 4 is superseded");
    assert_eq!(ids(&mut ex, START + 5 * second), (5, Some(3)));
    assert_eq!(ids(&mut ex, START + 7 * second), (5, None));
}

#[test]
fn malformed_schedules_are_rejected_before_they_reach_the_loop() {
    let fleet = scenario("cross5");
    let doc = fastest_schedule(&fleet);
    let mut slot = Box::<ScheduleMsg>::new_uninit();
    let msg = kinofleet_shared::ipc::zeroed::zeroed_in_place(&mut slot);
    kinofleet_shared::ipc::encode_schedule(msg, &fleet, &doc, 1, START, 0).expect("fits");
    msg.robots[2].phases[1].v = f64::NAN;
    assert!(ActivePlan::from_message(msg, 1.0).is_err());
}

/// Keeps every setpoint's schedule id and tick in preallocated storage.
struct Recorder {
    seen: Vec<(u64, u64)>,
}

impl RobotLink for Recorder {
    fn states(&mut self, _into: &mut [Option<Report>]) {}

    fn deliver(&mut self, setpoints: &[SetpointMsg]) {
        if let Some(sp) = setpoints.first()
            && self.seen.len() < self.seen.capacity()
        {
            self.seen.push((sp.schedule_id, sp.stamp_ns));
        }
    }
}

#[test]
fn loop_keeps_absolute_deadlines_under_wake_up_latency() {
    let fleet = scenario("cross5");
    let clock = SimClock::new(START);
    clock.set_wake_delay(37_000); // 37 us late on every wake-up
    let mut sink = Recorder {
        seen: Vec::with_capacity(5_000),
    };
    let period = 1_000_000; // 1 kHz
    let stats = run_simulated(
        &clock,
        period,
        5_000,
        vec![plan(&fleet, &fastest_schedule(&fleet), 3, START, 0)],
        &mut sink,
    );
    assert_eq!(sink.seen.len(), 5_000);
    // tick k wakes at first + k * period + 37 us: the latency never accumulates
    let first = sink.seen[0].1;
    for (k, (id, stamp)) in sink.seen.iter().enumerate() {
        assert_eq!(*id, 3);
        assert_eq!(*stamp, first + k as u64 * period, "tick {k} drifted");
    }
    let jitter = stats.jitter();
    assert_eq!(jitter.count, 5_000);
    assert!(
        jitter.p50.abs_diff(37_000) <= 37 && jitter.max.abs_diff(37_000) <= 37,
        "{jitter:?}"
    );
    assert_eq!(stats.overruns, 0);
}

#[test]
fn overruns_skip_missed_deadlines_instead_of_bunching_ticks() {
    let fleet = scenario("cross5");
    let clock = SimClock::new(START);
    clock.set_wake_delay(2_500_000); // every wake-up 2.5 periods late
    let mut sink = Recorder {
        seen: Vec::with_capacity(100),
    };
    let stats = run_simulated(
        &clock,
        1_000_000,
        100,
        vec![plan(&fleet, &fastest_schedule(&fleet), 1, START, 0)],
        &mut sink,
    );
    assert_eq!(stats.overruns, 100);
    assert!(stats.skipped >= 200, "{}", stats.skipped);
    // ticks stay at least a period apart
    for w in sink.seen.windows(2) {
        assert!(w[1].1 - w[0].1 >= 1_000_000);
    }
    assert!(clock.now_ns() > START);
}

/// Counts plan arrivals, plan changes and setpoint deliveries.
struct ChangeCounter {
    /// Plans offered, with the tick they arrived on.
    offered: Vec<(u64, usize)>,
    ticks: usize,
    changes: Vec<u64>,
    /// Plans that became current on the tick they arrived (their ports made on that tick).
    changed_on_arrival: Vec<u64>,
    delivered_before_first_change: usize,
}

impl RobotLink for ChangeCounter {
    fn states(&mut self, _into: &mut [Option<Report>]) {}

    fn deliver(&mut self, setpoints: &[SetpointMsg]) {
        self.ticks += 1;
        if self.changes.is_empty() && !setpoints.is_empty() {
            self.delivered_before_first_change += 1;
        }
    }

    fn plan_offered(&mut self, plan: &ActivePlan) {
        self.offered.push((plan.schedule_id, self.ticks));
    }

    fn plan_changed(&mut self, plan: &ActivePlan) {
        self.changes.push(plan.schedule_id);
        let arrived = self.offered.iter().find(|(id, _)| *id == plan.schedule_id);
        match arrived {
            Some((_, tick)) if *tick == self.ticks => {
                self.changed_on_arrival.push(plan.schedule_id)
            }
            Some(_) => {}
            None => panic!(
                "plan {} became current without arriving first",
                plan.schedule_id
            ),
        }
    }
}

/// Regression: the first plan became current inside `offer`, so the loop never saw it change
/// and no per-robot outputs were prepared. And (issue 17, the take-over spike): every plan is
/// offered to the link when it arrives, so its ports exist before its take-over tick.
#[test]
fn plan_changed_fires_for_the_very_first_plan_and_each_take_over() {
    let fleet = scenario("cross5");
    let doc = fastest_schedule(&fleet);
    let clock = SimClock::new(START);
    let mut sink = ChangeCounter {
        offered: Vec::new(),
        ticks: 0,
        changes: Vec::new(),
        changed_on_arrival: Vec::new(),
        delivered_before_first_change: 0,
    };
    let plans = vec![
        plan(&fleet, &doc, 1, START, 0),
        plan(&fleet, &doc, 2, START, START + 50_000_000),
    ];
    run_simulated(&clock, 1_000_000, 100, plans, &mut sink);
    let offered: Vec<u64> = sink.offered.iter().map(|(id, _)| *id).collect();
    assert_eq!(offered, vec![1, 2]);
    assert_eq!(sink.changes, vec![1, 2]);
    // The first plan starts at once (it is due on arrival); the replan 50 ms later must not.
    assert_eq!(sink.changed_on_arrival, vec![1]);
    assert_eq!(sink.delivered_before_first_change, 0);
}

/// Regression (fault injection on main): a restarted planner's plan from the start poses was
/// taken over mid-run and every setpoint jumped back. A plan that is not continuous with what
/// the executor commands at its take-over tick is refused; the running plan goes on.
/// Robots at rest at their starts that report while the loop reads their states: the first
/// report read is from the endpoint's previous step, the others were published after the
/// loop woke up.
struct ReportingWhileRead<'c> {
    clock: &'c SimClock,
    robots: usize,
    /// Per delivery, which robots got a setpoint.
    delivered: Vec<Vec<u32>>,
}

impl RobotLink for ReportingWhileRead<'_> {
    fn states(&mut self, into: &mut [Option<Report>]) {
        let standing = |stamp_ns| Report {
            s: 0.0,
            v: 0.0,
            following: (0.0, 0.0),
            stamp_ns,
            flags: 0,
        };
        let before = self.clock.now_ns() - 500_000;
        for (i, slot) in into.iter_mut().take(self.robots).enumerate() {
            if i == 1 {
                // The endpoint publishes its next states while the loop reads.
                self.clock.advance(200_000);
            }
            let stamp = if i == 0 { before } else { self.clock.now_ns() };
            *slot = Some(standing(stamp));
        }
    }

    fn deliver(&mut self, setpoints: &[SetpointMsg]) {
        self.delivered
            .push(setpoints.iter().map(|sp| sp.robot).collect());
    }
}

/// Regression (closed_loop_e2e's pause run failed coverage in CI, r11 recorded 28 ms before
/// the others): the loop ticked for the instant it woke, so a state published while it read
/// the states was stamped after the tick, and its robot was taken over a tick later than the
/// one whose report was older. Every robot of a plan gets its first setpoint at the same tick.
#[test]
fn robots_reporting_while_the_loop_reads_their_states_start_at_the_same_tick() {
    let fleet = scenario("cross5");
    let clock = SimClock::new(START);
    let mut sink = ReportingWhileRead {
        clock: &clock,
        robots: fleet.robots.len(),
        delivered: Vec::new(),
    };
    let start = START + 1_000_000_000;
    run_simulated_with(
        &mut closed_loop(),
        &clock,
        10_000_000,
        3,
        vec![plan(&fleet, &fastest_schedule(&fleet), 1, start, 0)],
        &mut sink,
    );
    let everybody: Vec<u32> = (0..fleet.robots.len() as u32).collect();
    assert_eq!(sink.delivered[0], everybody, "{:?}", sink.delivered);
}

#[test]
fn a_plan_that_would_jump_the_robots_is_refused_at_its_take_over_tick() {
    let fleet = scenario("cross5");
    let doc = fastest_schedule(&fleet);
    let second = 1_000_000_000;
    let mut ex = open_loop();
    ex.offer(plan(&fleet, &doc, 1, START, 0));
    // Same motion, started 3 s later: at t = 5 s every moving robot would jump back.
    ex.offer(plan(
        &fleet,
        &doc,
        2,
        START + 3 * second,
        START + 5 * second,
    ));
    let before = step(&mut ex, START + 5 * second - 1).1;
    let at = step(&mut ex, START + 5 * second);
    assert!(at.0.is_none(), "the jumping plan did not take over");
    assert!(at.1.iter().all(|sp| sp.schedule_id == 1));
    for (a, b) in before.iter().zip(&at.1) {
        assert!(
            (b.s - a.s).abs() < 0.01 && (b.v - a.v).abs() < 1e-3,
            "{a:?} -> {b:?}"
        );
    }
    assert_eq!(ex.refused_takeovers(), (1, 2));
    assert_eq!(
        retired_ids(&mut ex),
        vec![2],
        "the refused plan is retired off the loop"
    );
    let status = ex.status(
        START + 5 * second,
        &kinofleet_executor::stats::LoopStats::new(),
    );
    assert_eq!(
        (status.refused_takeovers, status.last_refused_schedule),
        (1, 2)
    );
    // A continuous plan (same motion and time base) still takes over.
    ex.offer(plan(&fleet, &doc, 3, START, START + 6 * second));
    assert_eq!(step(&mut ex, START + 6 * second).0, Some(3));
}

/// The planner publishes the schedule it falls back to after a refused take-over once more,
/// so that a late subscriber (a restarted endpoint or executor) receives the schedule that
/// runs. The running executor already has it: receiving it again changes nothing, neither
/// a take-over nor a refusal, and never a jump.
#[test]
fn a_schedule_received_again_is_not_taken_over_again() {
    let fleet = scenario("cross5");
    let doc = fastest_schedule(&fleet);
    let second = 1_000_000_000;
    let (mut ex, mut alone) = (open_loop(), open_loop());
    ex.offer(plan(&fleet, &doc, 1, START, 0));
    alone.offer(plan(&fleet, &doc, 1, START, 0));
    let _ = step(&mut ex, START);
    let _ = step(&mut alone, START);
    let resets = kinofleet_shared::ipc::SCHEDULE_RESETS_CLOCKS;
    ex.offer(support::plan_with_flags(
        &fleet,
        &doc,
        (1, START, START + 2 * second),
        resets,
    ));
    for k in 1..=40 {
        let at = START + k * second / 10;
        let (took_over, setpoints) = step(&mut ex, at);
        assert_eq!(took_over, None, "taken over again at tick {k}");
        assert_eq!(setpoints, step(&mut alone, at).1, "tick {k}");
    }
    assert_eq!(ex.refused_takeovers().0, 0);
    assert_eq!(
        retired_ids(&mut ex),
        vec![1],
        "the copy is retired off the loop"
    );
}

/// Regression (found live with a replan from the robots' delays, refused 19 times in a row
/// "by 0.040 m" at 4x time and 100 Hz): a plan that starts every clock anew compared its
/// state at this tick's instant
/// with the command of the tick before, so every robot moving at `v` looked `v` x one period
/// behind it; at 50 ms ticks and 1 m/s that is beyond the take-over tolerance. The same
/// motion on the same time base must take over at any tick period, without a jump.
#[test]
fn a_plan_that_resets_the_clocks_takes_over_moving_robots_at_a_coarse_tick() {
    let fleet = scenario("cross5");
    let doc = fastest_schedule(&fleet);
    let period = 50_000_000;
    let switch = START + 100 * period;
    let (mut ex, mut alone) = (open_loop(), open_loop());
    ex.offer(plan(&fleet, &doc, 1, START, 0));
    alone.offer(plan(&fleet, &doc, 1, START, 0));
    let resets = kinofleet_shared::ipc::SCHEDULE_RESETS_CLOCKS;
    ex.offer(support::plan_with_flags(
        &fleet,
        &doc,
        (2, START, switch),
        resets,
    ));
    let mut before = Vec::new();
    for k in 0..100 {
        before = step(&mut ex, START + k * period).1;
        let _ = step(&mut alone, START + k * period);
    }
    assert!(
        before.iter().any(|sp| sp.v > 0.9),
        "a robot moves fast at the switch: {before:?}"
    );
    let (took_over, at) = step(&mut ex, switch);
    assert_eq!(took_over, Some(2), "refused: {:?}", ex.refused_takeovers());
    let unchanged = step(&mut alone, switch).1;
    for (b, c) in at.iter().zip(&unchanged) {
        assert!(
            (b.s - c.s).abs() < 1e-9 && (b.v - c.v).abs() < 1e-9,
            "robot {}: {b:?}, not {c:?} as without the new plan",
            b.robot
        );
    }
}

/// Where an endpoint following `sp` on its own comes to rest: the setpoint extrapolated with
/// its acceleration (speed within `[0, v_max]`) until `valid_until_ns`, then braking with
/// `d_max` (the endpoint contract, written here independently of the executor).
fn endpoint_rest(sp: &SetpointMsg) -> f64 {
    let tau = (sp.valid_until_ns - sp.stamp_ns) as f64 * 1e-9;
    let mut s = sp.s;
    let mut v = sp.v;
    let steps = 10_000;
    let dt = tau / steps as f64;
    for _ in 0..steps {
        let next = (v + sp.a * dt).clamp(0.0, sp.v_max.max(sp.v));
        s += (v + next) * dt / 2.0;
        v = next;
    }
    s + v * v / (2.0 * sp.d_max)
}

/// What a replan from the robots' states starts a held robot from: the status names where its
/// command comes to rest (its stop line while it still brakes for it), never behind it. And
/// whatever the executor's timing, a held robot's endpoint cannot pass the stop line: every
/// setpoint is valid only as long as extrapolating it and then braking stops before the line.
#[test]
fn a_held_robots_status_says_where_its_command_comes_to_rest() {
    use kinofleet_executor::executor::DEFAULT_SETPOINT_HORIZON_NS;
    use kinofleet_executor::stats::LoopStats;
    use kinofleet_shared::gating::{Gate, Release};
    let fleet = scenario("cross5");
    let mut gated = (*plan(&fleet, &fastest_schedule(&fleet), 1, START, 0)).clone();
    let stop_s = gated.robots[1].path.length() / 3.0;
    gated.gates.push(Gate {
        robot: 1,
        stop_s,
        clear_s: stop_s + 1.0,
        release: Release::Robot {
            robot: 0,
            past_s: gated.robots[0].path.length() / 2.0,
        },
    });
    gated.gate_slack.push(0.0);
    gated.index_gates();
    let gated = std::sync::Arc::new(gated);
    let mut ex = closed_loop();
    ex.offer(gated.clone());
    let n = gated.robots.len();
    // Robot 0 never moves (it stalled at its start); the others do what they are told.
    let mut reports: Vec<Option<Report>> = vec![None; n];
    let period = 10_000_000;
    let (mut braking_seen, mut standing_seen, mut shortened) = (false, false, false);
    for k in 0..4000u64 {
        let now = START + k * period;
        let _ = ex.take_over(now);
        // Fresh stamps: every robot reports where it is now.
        for r in reports.iter_mut() {
            let (s, v) = r.map_or((0.0, 0.0), |r| (r.s, r.v));
            *r = Some(Report::on_track(s, v, now));
        }
        let setpoints = ex.tick(now, &reports).to_vec();
        for sp in setpoints.iter().filter(|sp| sp.robot != 0) {
            reports[sp.robot as usize] = Some(Report::on_track(sp.s, sp.v, now));
        }
        if let Some(sp) = setpoints.iter().find(|sp| sp.robot == 1) {
            let rest = endpoint_rest(sp);
            assert!(
                rest <= stop_s + 1e-6,
                "tick {k}: an endpoint left alone with {sp:?} would stop at {rest} m, past {stop_s} m"
            );
            shortened |= sp.valid_until_ns < sp.stamp_ns + DEFAULT_SETPOINT_HORIZON_NS;
        }
        let status = ex.status(now, &LoopStats::default());
        let g = ex.governors()[1];
        let rest = f64::from(status.rest_s[1]);
        assert!(
            rest >= g.command.s - 1e-4,
            "tick {k}: rest {rest} m behind the command at {} m",
            g.command.s
        );
        assert!(g.command.s <= stop_s + 1e-9, "tick {k}: past the stop line");
        // The endpoint is told of the hold too: its setpoint carries the flag exactly then.
        for sp in &setpoints {
            assert_eq!(
                sp.flags & SETPOINT_HELD != 0,
                status.held_mask & (1 << sp.robot) != 0,
                "tick {k}: robot {}'s setpoint flags {:#x}",
                sp.robot,
                sp.flags
            );
        }
        if status.held_mask & 0b10 != 0 {
            assert!(
                (rest - stop_s).abs() < 1e-4,
                "tick {k}: held, rest {rest} m"
            );
            braking_seen |= g.command.v > 0.1;
            standing_seen |= g.command.v == 0.0;
        }
    }
    assert!(braking_seen && standing_seen, "the gate never held robot 1");
    assert!(
        shortened,
        "no setpoint's validity was cut short before the stop line"
    );
}

/// Regression (`kinofleet-demo tests/scenarios/hub12.json` with 18 replans, `check-trace`: a
/// setpoint speed change of 0.0050 m/s in a 10 ms tick against 0.0050 allowed): a command
/// stays locked across a take-over when the new plan's speed at its clock is within the lock
/// tolerance (1e-4 m/s), and the next locked tick took the plan's speed whatever the command
/// had, so the command's speed changed by up to a_max dt + 1e-4. A locked command now leaves
/// its schedule (and rejoins it within its limits) when following it would break them.
#[test]
fn a_locked_command_never_changes_speed_faster_than_its_limits_allow() {
    use kinofleet_executor::gating::{Cap, Governor};
    let fleet = scenario("cross5");
    let plan = plan(&fleet, &fastest_schedule(&fleet), 1, START, 0);
    let track = &plan.robots[0];
    let (tau, dt) = (0.5, 0.01);
    let planned = track.profile.state_at(tau);
    assert!(
        (planned.a - track.limits.a_max).abs() < 1e-9,
        "robot 0 accelerates at its limit at {tau} s: {planned:?}"
    );
    for offset in [-5e-5, 0.0, 5e-5] {
        let mut state = planned;
        state.v += offset;
        let mut g = Governor::at_schedule(state, tau);
        let cap = Cap {
            limit: track.path.length(),
            speed: track.limits.v_max,
            behind: 0.0,
        };
        let _ = g.advance(&plan, 0, tau + dt, dt, cap);
        let change = g.command.v - state.v;
        assert!(
            change <= track.limits.a_max * dt + 1e-9 && -change <= track.limits.d_max * dt + 1e-9,
            "speed offset {offset}: the command's speed changed by {change} in {dt} s"
        );
        assert!(g.command.s > state.s, "it moves on");
    }
}

/// Regression (`closed_loop_e2e.rs::a_restarted_executor_resumes_from_the_robots_states_without_a_jump`,
/// 1 run in 11; `check-trace`: a setpoint speed change of 0.212560 m/s against 0.212559
/// allowed across the restart): a restarted executor took the motion a robot reported it
/// followed, which holds at the report's stamp, as the command at the tick before, and its
/// first step added up to `a_max dt` on top. With the robot on an `a_max` ramp and its report
/// measured late in the tick, the first setpoint ran ahead of the ramp. The first step now
/// runs from the report's stamp, wherever in the tick (or before it) that lies; a report
/// stamped after the tick's instant waits for the next tick.
#[test]
fn a_restarted_executor_continues_the_followed_ramp_within_its_limits() {
    let fleet = scenario("cross5");
    let plan = plan(&fleet, &fastest_schedule(&fleet), 1, START, 0);
    let limits = plan.robots[0].limits;
    // The killed executor's last setpoint: robot 0 on its a_max ramp.
    let t0 = 0.5;
    let last = plan.robots[0].profile.state_at(t0);
    assert!(
        (last.a - limits.a_max).abs() < 1e-9,
        "ramp at {t0} s: {last:?}"
    );
    let period = 10_000_000u64;
    let at_ns = |t: f64| START + (t * 1e9).round() as u64;
    for stamp in [0.5, 0.55, 0.6, 0.605, 0.609, 0.6099, 0.6101] {
        let mut ex = closed_loop();
        ex.offer(plan.clone());
        let first_tick = at_ns(0.6);
        let _ = ex.take_over(first_tick);
        assert!(ex.tick(first_tick, &[]).is_empty(), "no report, no command");
        // The endpoint follows the last setpoint extrapolated with its acceleration.
        let dt = stamp - t0;
        let (s, v) = (
            last.s + last.v * dt + 0.5 * last.a * dt * dt,
            last.v + last.a * dt,
        );
        let mut reports = vec![None; plan.robots.len()];
        reports[0] = Some(Report::on_track(s, v, at_ns(stamp)));
        let (mut before_t, mut before_v) = (t0, last.v);
        for k in 1..=30u64 {
            let now = first_tick + k * period;
            let t = plan.schedule_time(now);
            let setpoints = ex.tick(now, &reports).to_vec();
            let sp = setpoints.iter().find(|sp| sp.robot == 0);
            // A report measured after the tick's instant is taken over from at the next.
            assert_eq!(
                sp.is_none(),
                at_ns(stamp) > now,
                "report at {stamp} s, tick at {t} s"
            );
            let Some(sp) = sp else { continue };
            let change = sp.v - before_v;
            let span = t - before_t;
            assert!(
                change <= limits.a_max * span + 1e-9 && -change <= limits.d_max * span + 1e-9,
                "report at {stamp} s, tick at {t} s: speed {before_v} -> {} in {span} s",
                sp.v
            );
            reports[0] = Some(Report::on_track(sp.s, sp.v, now));
            (before_t, before_v) = (t, sp.v);
        }
    }
}

/// A restarted executor that finds only a stale state of a robot (older than the state
/// timeout: the robot is lost) brakes its command from that motion tick by tick, and does not
/// step it from the state's stamp: one step over the whole age would put the command at rest
/// far ahead of where the robot last was (a leap of its setpoint).
#[test]
fn a_restarted_executor_brakes_a_lost_robot_from_its_last_motion_without_a_leap() {
    use kinofleet_executor::gating::DEFAULT_STATE_TIMEOUT_NS;
    let fleet = scenario("cross5");
    let plan = plan(&fleet, &fastest_schedule(&fleet), 1, START, 0);
    let limits = plan.robots[0].limits;
    let last = plan.robots[0].profile.state_at(2.0);
    assert!(last.v > 0.1, "robot 0 moves at 2 s: {last:?}");
    let mut ex = closed_loop();
    ex.offer(plan.clone());
    let period = 10_000_000u64;
    let stamp = START + 2_000_000_000;
    let first_tick = stamp + 5 * DEFAULT_STATE_TIMEOUT_NS;
    let _ = ex.take_over(first_tick);
    let mut reports = vec![None; plan.robots.len()];
    reports[0] = Some(Report::on_track(last.s, last.v, stamp));
    let mut before = (last.s, last.v);
    for k in 0..400u64 {
        let now = first_tick + k * period;
        let setpoints = ex.tick(now, &reports).to_vec();
        let sp = setpoints.iter().find(|sp| sp.robot == 0).expect("robot 0");
        let dt = if k == 0 { 0.0 } else { period as f64 * 1e-9 };
        assert!(
            sp.s <= before.0 + before.1 * dt + 1e-9 && sp.v <= before.1 + 1e-12,
            "tick {k}: {before:?} -> ({}, {}): the lost robot's command must only brake",
            sp.s,
            sp.v
        );
        assert!(
            sp.v >= before.1 - limits.d_max * dt - 1e-9,
            "tick {k}: braked harder than d_max"
        );
        before = (sp.s, sp.v);
    }
    assert_eq!(before.1, 0.0, "the lost robot's command comes to rest");
}

/// A restarted executor takes over a robot whose clock runs ahead of its own (every state
/// stamped 50 ms after the tick that reads it): before, each such state was put off to the
/// next tick as if read late, so the robot was never taken over and showed as lost. The
/// first is still put off; the second is taken as measured at its tick, and the command
/// continues from it without a leap.
#[test]
fn a_restarted_executor_takes_over_a_robot_whose_clock_runs_ahead() {
    let fleet = scenario("cross5");
    let plan = plan(&fleet, &fastest_schedule(&fleet), 1, START, 0);
    let limits = plan.robots[0].limits;
    let period = 10_000_000u64;
    let ahead = 50_000_000u64;
    let first_tick = START + 2_000_000_000;
    let last = plan.robots[0].profile.state_at(2.0);
    assert!(last.v > 0.1, "robot 0 moves at 2 s: {last:?}");
    let mut ex = closed_loop();
    ex.offer(plan.clone());
    let _ = ex.take_over(first_tick);
    let mut reports = vec![None; plan.robots.len()];
    let mut before = (last.s, last.v);
    for k in 0..20u64 {
        let now = first_tick + k * period;
        reports[0] = Some(Report::on_track(before.0, before.1, now + ahead));
        let setpoints = ex.tick(now, &reports).to_vec();
        let sp = setpoints.iter().find(|sp| sp.robot == 0);
        if k == 0 {
            assert!(sp.is_none(), "a state stamped ahead is first put off");
            continue;
        }
        let sp = sp.unwrap_or_else(|| panic!("tick {k}: robot 0 not taken over"));
        let dt = if k == 1 { 0.0 } else { period as f64 * 1e-9 };
        assert!(
            (sp.s - before.0).abs() <= before.1 * dt + 1e-9,
            "tick {k}: {before:?} -> {}: a leap",
            sp.s
        );
        assert!(
            sp.v - before.1 <= limits.a_max * dt + 1e-9
                && before.1 - sp.v <= limits.d_max * dt + 1e-9,
            "tick {k}: speed {} -> {} in {dt} s",
            before.1,
            sp.v
        );
        before = (sp.s, sp.v);
    }
}

/// `fastest_alone` to `stop_s`, standing there until `until`, then `fastest_alone` to the end:
/// the profile a replan from the robots' states gives a robot held at `stop_s`.
fn standing_between(
    length: f64,
    stop_s: f64,
    until: f64,
    limits: &kinofleet_shared::dynamics::Limits,
) -> Vec<kinofleet_shared::document::Phase> {
    use kinofleet_shared::profile::Profile;
    let mut phases = Profile::fastest_alone(stop_s, limits).phases().to_vec();
    let on = Profile::fastest_alone(length - stop_s, limits);
    phases.extend(
        on.phases()
            .iter()
            .map(|p| kinofleet_shared::document::Phase {
                t: p.t + until,
                s: p.s + stop_s,
                ..*p
            }),
    );
    phases
}

/// Regression (`replan_e2e.rs::ten_changes_in_a_row_leave_a_consistent_fleet`: r05's detour,
/// planned while r05 was held, was refused at its take-over in every run: the gate released
/// r05 in the plan's lead and its command stood 1.15 m ahead of the new plan). A robot the
/// next pending plan has standing at its switch stays where it stands until the take-over,
/// even when its gate opens meanwhile; then it follows the new plan.
#[test]
fn a_robot_the_pending_plan_has_standing_is_held_until_the_take_over() {
    use kinofleet_shared::gating::{Gate, Release};
    let fleet = scenario("cross5");
    let doc = fastest_schedule(&fleet);
    let mut gated = (*plan(&fleet, &doc, 1, START, 0)).clone();
    let (length, limits) = (gated.robots[1].path.length(), gated.robots[1].limits);
    let stop_s = length / 3.0;
    let past_s = gated.robots[0].path.length() / 2.0;
    gated.gates.push(Gate {
        robot: 1,
        stop_s,
        clear_s: stop_s + 1.0,
        release: Release::Robot { robot: 0, past_s },
    });
    gated.gate_slack.push(0.0);
    gated.index_gates();
    let mut ex = closed_loop();
    ex.offer(std::sync::Arc::new(gated));
    let n = fleet.robots.len();
    let period = 10_000_000u64;
    // Robot 0 stalls at its start for the first 5 s, then follows its commands (so it opens
    // robot 1's gate well before the switch); the others always follow theirs.
    let stall_until = START + 5_000_000_000;
    let switch_s = 60.0;
    let switch = START + (switch_s * 1e9) as u64;
    let mut reports: Vec<Option<Report>> = vec![None; n];
    let mut offered = false;
    let mut released_before_switch = false;
    for k in 0..10_000u64 {
        let now = START + k * period;
        let took = ex.take_over(now).map(|p| p.schedule_id);
        for r in reports.iter_mut() {
            let (s, v) = r.map_or((0.0, 0.0), |r| (r.s, r.v));
            *r = Some(Report::on_track(s, v, now));
        }
        let setpoints = ex.tick(now, &reports).to_vec();
        for sp in &setpoints {
            if sp.robot != 0 || now >= stall_until {
                reports[sp.robot as usize] = Some(Report::on_track(sp.s, sp.v, now));
            }
        }
        let g1 = ex.governors()[1];
        if !offered && g1.command.v == 0.0 && (g1.command.s - stop_s).abs() < 1e-6 {
            // Robot 1 stands held at its stop line: a replan from the robots' states keeps
            // it there until after the switch (robot 0 then long arrived).
            let mut replanned = doc.clone();
            replanned.robots[1].phases = standing_between(length, stop_s, switch_s + 2.0, &limits);
            let resets = kinofleet_shared::ipc::SCHEDULE_RESETS_CLOCKS;
            ex.offer(support::plan_with_flags(
                &fleet,
                &replanned,
                (2, START, switch),
                resets,
            ));
            offered = true;
        }
        if offered && now < switch {
            released_before_switch |= ex.governors()[0].command.s > past_s;
            assert!(
                (g1.command.s - stop_s).abs() <= 1e-6,
                "tick {k}: robot 1 left its stand at {stop_s} m for {} m before the switch",
                g1.command.s
            );
        }
        if now == switch {
            assert_eq!(took, Some(2), "refused: {:?}", ex.refused_takeovers());
        }
    }
    assert!(offered, "robot 1 was never held at its stop line");
    assert!(
        released_before_switch,
        "robot 0 never opened robot 1's gate before the switch"
    );
    assert_eq!(ex.refused_takeovers(), (0, 0));
    assert!(
        ex.governors()[1].command.s > length - 1e-3,
        "robot 1 never went on after the take-over: {:?}",
        ex.governors()[1]
    );
}

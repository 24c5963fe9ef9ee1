//! Human- and machine-readable reports of the planner's stages, shared by the command line and
//! the tests that drive it.

use crate::segments::Segmentation;
use crate::zones::{Other, ZoneConfig, ZoneSet, compute_zones};
use kinofleet_shared::{Fleet, ScenarioLoadError};
use std::fmt::Write as _;
use std::path::Path;

/// Why a `zones` report could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ZonesReportError {
    /// The scenario could not be loaded.
    #[error(transparent)]
    Scenario(#[from] ScenarioLoadError),
    /// The sampling step is not a positive finite number.
    #[error("--step must be a finite number > 0, got {0}")]
    BadStep(f64),
}

/// The zones of a scenario with their segmentation.
#[derive(Debug)]
pub struct ZonesReport {
    /// The scenario.
    pub fleet: Fleet,
    /// Its zones.
    pub zones: ZoneSet,
    /// Its segments.
    pub segments: Segmentation,
    /// The requested step.
    pub step: f64,
}

/// Loads `scenario` and computes its zones at `step`.
pub fn zones_report(scenario: &Path, step: f64) -> Result<ZonesReport, ZonesReportError> {
    if !(step.is_finite() && step > 0.0) {
        return Err(ZonesReportError::BadStep(step));
    }
    let fleet = Fleet::load(scenario)?;
    let zones = compute_zones(
        &fleet,
        &ZoneConfig {
            step,
            ..ZoneConfig::default()
        },
    );
    let segments = Segmentation::new(&fleet, &zones);
    Ok(ZonesReport {
        fleet,
        zones,
        segments,
        step,
    })
}

impl ZonesReport {
    fn other_id(&self, other: Other) -> &str {
        match other {
            Other::Robot(j) => &self.fleet.robots[j].body.id,
            Other::Obstacle(k) => &self.fleet.moving_obstacles[k].body.id,
        }
    }

    /// Text report: per pair the zones, per robot the segment count, and the time taken.
    pub fn to_text(&self) -> String {
        let f = &self.fleet;
        let mut out = String::new();
        let _ = writeln!(
            out,
            "scenario {}: {} robots, {} moving obstacles, sampling step {:.3} m",
            f.name,
            f.robots.len(),
            f.moving_obstacles.len(),
            self.step
        );
        let mut zones_of_pair = std::collections::BTreeMap::new();
        for z in &self.zones.zones {
            *zones_of_pair.entry((z.robot, z.other)).or_insert(0usize) += 1;
        }
        let mut last_pair = None;
        for span in &self.segments.spans {
            let z = &span.zone;
            let pair = (z.robot, z.other);
            if last_pair != Some(pair) {
                let count = zones_of_pair.get(&pair).copied().unwrap_or(0);
                let _ = writeln!(
                    out,
                    "{} - {}: {} zone{}",
                    f.robots[z.robot].body.id,
                    self.other_id(z.other),
                    count,
                    if count == 1 { "" } else { "s" }
                );
                last_pair = Some(pair);
            }
            let _ = writeln!(
                out,
                "  [{:8.3}, {:8.3}] m x [{:8.3}, {:8.3}] m  segments {}..{} x {}{}",
                z.on_robot.start,
                z.on_robot.end,
                z.on_other.start,
                z.on_other.end,
                span.on_robot.first,
                span.on_robot.last,
                span.on_other.map_or("(obstacle)".to_string(), |r| format!(
                    "{}..{}",
                    r.first, r.last
                )),
                match span.order {
                    crate::segments::ForcedOrder::Free => String::new(),
                    order => format!("  ({order:?})"),
                }
            );
        }
        let _ = writeln!(out, "segments per robot:");
        for (robot, segs) in f.robots.iter().zip(&self.segments.robots) {
            let _ = writeln!(
                out,
                "  {:<12} {:4} segments over {:8.3} m",
                robot.body.id,
                segs.count(),
                robot.body.path.length()
            );
        }
        let _ = writeln!(
            out,
            "{} zones, {} segments, {} narrow-phase tests, {:.2} ms",
            self.zones.zones.len(),
            self.segments.segment_count(),
            self.zones.narrow_tests,
            self.zones.elapsed.as_secs_f64() * 1e3
        );
        out
    }

    /// JSON report with the same content.
    pub fn to_json(&self) -> String {
        let f = &self.fleet;
        let zones: Vec<_> = self
            .segments
            .spans
            .iter()
            .map(|span| {
                let z = &span.zone;
                serde_json::json!({
                    "robot": f.robots[z.robot].body.id,
                    "other": self.other_id(z.other),
                    "other_is_obstacle": matches!(z.other, Other::Obstacle(_)),
                    "on_robot": [z.on_robot.start, z.on_robot.end],
                    "on_other": [z.on_other.start, z.on_other.end],
                    "robot_segments": [span.on_robot.first, span.on_robot.last],
                    "other_segments": span.on_other.map(|r| [r.first, r.last]),
                    "order": format!("{:?}", span.order),
                })
            })
            .collect();
        let segments: serde_json::Map<_, _> = f
            .robots
            .iter()
            .zip(&self.segments.robots)
            .map(|(r, s)| (r.body.id.clone(), serde_json::json!(s.count())))
            .collect();
        serde_json::json!({
            "scenario": f.name,
            "step": self.step,
            "zones": zones,
            "segments": segments,
            "narrow_tests": self.zones.narrow_tests,
            "elapsed_ms": self.zones.elapsed.as_secs_f64() * 1e3,
        })
        .to_string()
    }
}

/// The summary `plan` prints: robots, zones, makespan, lower bound, gap, stage times.
pub fn plan_summary(fleet: &Fleet, plan: &crate::schedule::Plan) -> String {
    let mut out = String::new();
    let t = &plan.times;
    let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3;
    let shortened = plan
        .free_speeds
        .as_ref()
        .is_some_and(|f| f.makespan.is_some());
    let proven = match plan.order.status {
        crate::coordination::lp::SolveStatus::Optimal if shortened => {
            "free speeds on the order proven optimal in the setpoint model".to_string()
        }
        crate::coordination::lp::SolveStatus::Optimal => "proven optimal".to_string(),
        other => format!(
            "NOT proven optimal ({}), best bound {}",
            other.name(),
            plan.order
                .best_bound
                .map_or("unknown".to_string(), |b| format!("{b:.3} s"))
        ),
    };
    let _ = writeln!(
        out,
        "scenario {}: {} robots, {} moving obstacles, {} zones, {} segments, {} binaries",
        fleet.name,
        fleet.robots.len(),
        fleet.moving_obstacles.len(),
        plan.zones.zones.len(),
        plan.segments.segment_count(),
        plan.order.binaries
    );
    let _ = writeln!(
        out,
        "makespan     {:9.3} s   ({proven}{})",
        plan.schedule.makespan,
        plan.heuristic_makespan
            .map_or(String::new(), |h| format!("; heuristic {h:.3} s"))
    );
    let _ = writeln!(
        out,
        "lower bound  {:9.3} s   ({})",
        plan.lower_bound,
        match &plan.bound {
            Some(b) if b.best_bound.is_some() => format!("lower-bound model: {}", b.status.name()),
            _ => "structural: slowest robot alone, shared-core machine bounds".to_string(),
        }
    );
    let _ = writeln!(out, "gap          {:9.2} %", 100.0 * plan.gap);
    if let Some(r) = &plan.refinement {
        let first = r.coarse;
        let result = match (&r.failed, r.taken) {
            (Some(why), _) => format!("failed ({why}), the first zones' schedule stays"),
            (None, true) => "taken: the zones above cut every climbing region".to_string(),
            (None, false) => format!(
                "not shorter ({}), the first zones' schedule stays",
                r.refined.map_or("-".to_string(), |p| format!(
                    "{} zones, {:.3} s",
                    p.zones, p.makespan
                ))
            ),
        };
        let _ = writeln!(
            out,
            "finer zones  {result}; first {} zones: {:.3} s, bound {:.3} s, gap {:.2} % ({:.2} s)",
            first.zones,
            first.makespan,
            first.lower_bound,
            100.0 * first.gap(),
            r.elapsed.as_secs_f64()
        );
    }
    if let Some(f) = &plan.free_speeds {
        let result = match (f.makespan, &f.rejected) {
            (Some(m), _) => format!(
                "{m:9.3} s   (kept its order; setpoint schedule {:.3} s, {:.3} % shorter",
                f.setpoint_makespan,
                100.0 * (1.0 - m / f.setpoint_makespan)
            ),
            (None, Some(why)) => format!("   not taken (failed the check: {why}"),
            (None, None) => format!(
                "   no shorter schedule (setpoint schedule {:.3} s",
                f.setpoint_makespan
            ),
        };
        let _ = writeln!(
            out,
            "free speeds  {result}; {} of {} steps taken, {:.1} s)",
            f.taken,
            f.steps,
            f.elapsed.as_secs_f64()
        );
    }
    if let Some(b) = &plan.order_bound {
        let _ = writeln!(
            out,
            "order bound  {:9.3} s   (any motion keeping this crossing order; the schedule is {:.3} % above it{})",
            b.bound,
            // A bound a hair above the makespan is the solver's tolerance (1e-9 relative).
            (100.0 * (plan.schedule.makespan / b.bound.max(1e-9) - 1.0)).max(0.0),
            if b.converged {
                ""
            } else {
                "; cuts not converged, the bound is still valid"
            }
        );
    }
    let _ = writeln!(
        out,
        "time         zones {:.1} ms, heuristic {:.1} ms, order {:.1} ms, lower bound {:.1} ms, profiles {:.1} ms, check {:.1} ms",
        ms(t.zones),
        ms(t.heuristic),
        ms(t.order),
        ms(t.bound),
        ms(t.synthesis),
        ms(t.check)
    );
    out
}

//! Waits and who holds them: one rule for schedules and traces alike, read off the motion
//! itself (the replay knows the whole future of every body).
//!
//! A robot waits while it stands still short of its goal. A schedule waits only for others
//! ([`WaitKind::Planned`]). A trace says more: a gate held it ([`WaitKind::Held`]) when its
//! setpoints carried the hold flag; its schedule waited there ([`WaitKind::Planned`]) when its
//! own clock ran on; otherwise it stopped on its own ([`WaitKind::Stopped`]: a stall, a fault)
//! and nobody holds it. What holds a robot is the zone ahead of it whose
//! other party leaves the zone's far side during the wait (or after it, before this robot
//! enters): of those, the one this robot enters soonest after the other left, since a binding
//! precedence is tight (a time-optimal schedule has the held robot arrive as the other
//! leaves; the executor's gates release it as the other is measured out, at its stop line
//! just before the zone). A party that never leaves a zone this robot never enters, while it
//! waits to the end, holds it for good.

use super::sampling::Commanded;
use super::sampling::Track;
use super::{WaitKind, WaitView, ZoneView, round};

/// Slack on arc lengths, m.
const SLACK: f64 = 1e-3;

/// The waits of one robot: `stopped(k, track)` says whether it stands still short of its goal
/// at sample `k`; a robot tracking within `tracking_margin` may stand that far into a zone
/// it waits for; `commanded` is what its setpoints said (traces: `Some`, itself `None` for a
/// version-2 trace, which cannot tell); `track_of` finds another party's track by id.
pub(super) fn waits<'a>(
    times: &[f64],
    track: &Track,
    zones: &[ZoneView],
    track_of: &dyn Fn(&str) -> Option<&'a Track>,
    stopped: &dyn Fn(usize, &Track) -> bool,
    commanded: Option<Option<&Commanded>>,
    tracking_margin: f64,
) -> Vec<WaitView> {
    let mut out = Vec::new();
    let mut k = 0;
    while k < times.len() {
        if !stopped(k, track) {
            k += 1;
            continue;
        }
        let first = k;
        while k + 1 < times.len() && stopped(k + 1, track) {
            k += 1;
        }
        // A single sample at rest is a speed dip touching zero, not a wait.
        if k > first {
            let s = track.s[first];
            let span = Wait { from: first, to: k };
            let kind = match commanded {
                None => WaitKind::Planned,
                Some(c) => classify(&span, times, c),
            };
            let holder = (kind != WaitKind::Stopped)
                .then(|| holder(&span, s, tracking_margin, track, zones, track_of))
                .flatten();
            out.push(WaitView {
                kind,
                from: round(times[first]),
                to: round(times[k]),
                s: round(s),
                zone: holder,
                by: holder.map(|z| zones[z].other.clone()),
            });
        }
        k += 1;
    }
    out
}

/// Why a traced robot stood still over `wait`; a version-2 trace (no record) cannot tell a
/// planned wait from a stop, and counts it as planned.
fn classify(wait: &Wait, times: &[f64], commanded: Option<&Commanded>) -> WaitKind {
    let Some(c) = commanded else {
        return WaitKind::Planned;
    };
    if c.held[wait.from..=wait.to].iter().any(|&h| h) {
        return WaitKind::Held;
    }
    // Its clock ran on for most of the wait: the schedule itself waited.
    let ran = c.clock[wait.to] - c.clock[wait.from];
    if ran >= 0.5 * (times[wait.to] - times[wait.from]) {
        WaitKind::Planned
    } else {
        WaitKind::Stopped
    }
}

/// A wait in samples: first and last sample at rest.
struct Wait {
    from: usize,
    to: usize,
}

/// The zone holding a robot during `wait`, standing at `s`: a zone it has entered by at most
/// `margin` (zones are planned on footprints grown by the margin) is still ahead of it.
fn holder<'a>(
    wait: &Wait,
    s: f64,
    margin: f64,
    track: &Track,
    zones: &[ZoneView],
    track_of: &dyn Fn(&str) -> Option<&'a Track>,
) -> Option<usize> {
    let last = track.s.len() - 1;
    // Samples from the other's leaving to this robot's entering; least is the holder.
    let mut best: Option<(usize, usize)> = None;
    for (z, zone) in zones.iter().enumerate() {
        if zone.s[0] + margin < s - SLACK {
            continue;
        }
        let Some(other) = track_of(&zone.other) else {
            continue;
        };
        let enters = first_at_or_after(wait.from, track, zone.s[0] + margin + SLACK);
        let leaves = first_at_or_after(wait.from, other, zone.other_s[1] - SLACK);
        let off = match (leaves, enters) {
            // Gone before the wait, or after this robot went in: not what it waits for.
            (Some(l), _) if l == wait.from => continue,
            (Some(l), Some(e)) if l > e + 1 => continue,
            (Some(l), Some(e)) => e.saturating_sub(l),
            // Never leaves, and this robot never gets in, waiting to the end: held for good.
            (None, None) if wait.to == last => 0,
            _ => continue,
        };
        if best.is_none_or(|(_, o)| off < o) {
            best = Some((z, off));
        }
    }
    best.map(|(z, _)| z)
}

/// The first sample at or after `from` where the track's arc length reaches `s`.
fn first_at_or_after(from: usize, track: &Track, s: f64) -> Option<usize> {
    (from..track.s.len()).find(|&k| track.s[k] >= s)
}

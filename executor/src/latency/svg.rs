//! The latency figures as one SVG: the loop's jitter histogram (log-log) and its jitter over
//! time (the largest per pixel column, so no spike is averaged away).

use super::report::LatencyReport;
use crate::stats::LoopStats;
use std::fmt::Write as _;

const WIDTH: f64 = 900.0;
const PANEL: f64 = 260.0;
const MARGIN: f64 = 60.0;

/// The SVG document for `stats` and its `report`.
pub fn render(stats: &LoopStats, report: &LatencyReport) -> String {
    let mut out = String::new();
    let height = 2.0 * PANEL + 3.0 * MARGIN;
    let _ = write!(
        out,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{WIDTH}" height="{height}" font-family="sans-serif" font-size="12"><rect width="100%" height="100%" fill="white"/>"#
    );
    let c = &report.conditions;
    let _ = write!(
        out,
        r#"<text x="{MARGIN}" y="20">{} robots at {} Hz, {}; load: {}</text>"#,
        c.robots,
        c.rate_hz,
        escape(&c.scheduler),
        escape(&c.load)
    );
    histogram(&mut out, stats, MARGIN);
    timeline(&mut out, stats, 2.0 * MARGIN + PANEL);
    out.push_str("</svg>\n");
    out
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// Log-spaced bins from 1 us to the largest jitter, counts on a log axis.
fn histogram(out: &mut String, stats: &LoopStats, top: f64) {
    let h = stats.jitter_histogram();
    let plot = WIDTH - 2.0 * MARGIN;
    let max_us = (h.max() as f64 / 1e3).max(10.0);
    let bins = 60usize;
    let decades = max_us.log10();
    let mut counts = vec![0u64; bins];
    for v in h.iter_recorded() {
        let us = (v.value_iterated_to() as f64 / 1e3).max(1.0);
        let k = ((us.log10() / decades) * bins as f64) as usize;
        counts[k.min(bins - 1)] += v.count_since_last_iteration();
    }
    let most = counts.iter().copied().max().unwrap_or(1).max(1) as f64;
    let _ = write!(
        out,
        r#"<text x="{MARGIN}" y="{}">loop jitter histogram (x: us, log; y: ticks, log)</text>"#,
        top - 8.0
    );
    let bottom = top + PANEL;
    for (k, &n) in counts.iter().enumerate().filter(|(_, n)| **n > 0) {
        let bar = ((n as f64).ln_1p() / most.ln_1p()) * PANEL;
        let x = MARGIN + k as f64 * plot / bins as f64;
        let _ = write!(
            out,
            r##"<rect x="{x:.1}" y="{:.1}" width="{:.1}" height="{bar:.1}" fill="#0072b2"/>"##,
            bottom - bar,
            plot / bins as f64 - 1.0
        );
    }
    axis(out, bottom);
    let mut decade = 1.0;
    while decade <= max_us {
        let x = MARGIN + decade.log10() / decades * plot;
        let _ = write!(
            out,
            r#"<text x="{x:.1}" y="{:.1}" text-anchor="middle">{decade}</text>"#,
            bottom + 15.0
        );
        decade *= 10.0;
    }
}

/// Jitter over the run, the largest per column, linear axes.
fn timeline(out: &mut String, stats: &LoopStats, top: f64) {
    let ticks = stats.timeline();
    let plot = WIDTH - 2.0 * MARGIN;
    let columns = plot as usize;
    let bottom = top + PANEL;
    let _ = write!(
        out,
        r#"<text x="{MARGIN}" y="{}">loop jitter over time (largest per column)</text>"#,
        top - 8.0
    );
    axis(out, bottom);
    let (Some(first), Some(last)) = (ticks.first(), ticks.last()) else {
        return;
    };
    let span = (last.woke_ns - first.woke_ns).max(1) as f64;
    let mut worst = vec![0u64; columns];
    for t in ticks {
        let k = ((t.woke_ns - first.woke_ns) as f64 / span * (columns - 1) as f64) as usize;
        worst[k] = worst[k].max(t.jitter_ns);
    }
    let most = worst.iter().copied().max().unwrap_or(1).max(1) as f64;
    let mut points = String::new();
    for (k, &w) in worst.iter().enumerate() {
        let _ = write!(
            points,
            "{:.1},{:.1} ",
            MARGIN + k as f64,
            bottom - w as f64 / most * PANEL
        );
    }
    let _ = write!(
        out,
        r##"<polyline points="{points}" fill="none" stroke="#d55e00"/><text x="{}" y="{}">{:.1} us</text><text x="{}" y="{}" text-anchor="end">{:.1} s</text>"##,
        MARGIN - 55.0,
        top + 12.0,
        most / 1e3,
        WIDTH - MARGIN,
        bottom + 15.0,
        span / 1e9
    );
}

fn axis(out: &mut String, bottom: f64) {
    let _ = write!(
        out,
        r#"<line x1="{MARGIN}" y1="{bottom}" x2="{}" y2="{bottom}" stroke="black"/>"#,
        WIDTH - MARGIN
    );
}

//! A picture of a plan a person can read (`plan --svg`): the floor with every path, its
//! collision zones highlighted and footprints at start (outline) and goal (filled); every
//! robot's velocity over time; and the coordination diagram (s_i against s_j, zones as boxes, a
//! lane's staircase as its pieces, the schedule's curve) of the pair with the most zone area.

use crate::schedule::Plan;
use crate::zones::Other;
use kinofleet_shared::Fleet;
use kinofleet_shared::fleet::Body;
use kinofleet_shared::profile::Profile;
use std::fmt::Write as _;

const WIDTH: f64 = 1400.0;
const HEIGHT: f64 = 760.0;
const PALETTE: [&str; 12] = [
    "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
    "#bcbd22", "#17becf", "#393b79", "#637939",
];

fn colour(i: usize) -> &'static str {
    PALETTE[i % PALETTE.len()]
}

/// Maps a data box onto a screen box, y up.
struct Frame {
    x0: f64,
    y0: f64,
    scale_x: f64,
    scale_y: f64,
    left: f64,
    bottom: f64,
}

impl Frame {
    fn new(data: [f64; 4], screen: [f64; 4], square: bool) -> Frame {
        let (dw, dh) = ((data[2] - data[0]).max(1e-9), (data[3] - data[1]).max(1e-9));
        let (sw, sh) = (screen[2] - screen[0], screen[3] - screen[1]);
        let (mut sx, mut sy) = (sw / dw, sh / dh);
        if square {
            sx = sx.min(sy);
            sy = sx;
        }
        Frame {
            x0: data[0],
            y0: data[1],
            scale_x: sx,
            scale_y: sy,
            left: screen[0],
            bottom: screen[3],
        }
    }

    fn map(&self, x: f64, y: f64) -> (f64, f64) {
        (
            self.left + (x - self.x0) * self.scale_x,
            self.bottom - (y - self.y0) * self.scale_y,
        )
    }

    fn polyline(&self, points: impl IntoIterator<Item = (f64, f64)>) -> String {
        let mut s = String::new();
        for (x, y) in points {
            let (px, py) = self.map(x, y);
            let _ = write!(s, "{px:.1},{py:.1} ");
        }
        s
    }
}

fn path_points(body: &Body, from: f64, to: f64) -> Vec<(f64, f64)> {
    let n = (((to - from) / 0.1).ceil() as usize).max(1);
    (0..=n)
        .map(|k| {
            let p = body.pose_at(from + (to - from) * k as f64 / n as f64);
            (p.x, p.y)
        })
        .collect()
}

fn footprint(out: &mut String, frame: &Frame, body: &Body, s: f64, style: &str) {
    let pose = body.pose_at(s);
    let pts = frame.polyline(
        body.footprint
            .world_vertices(&pose)
            .into_iter()
            .map(|v| (v[0], v[1])),
    );
    let _ = writeln!(out, r#"<polygon points="{pts}" {style}/>"#);
}

fn axes(
    out: &mut String,
    screen: [f64; 4],
    title: &str,
    x_label: &str,
    y_label: &str,
    x_max: f64,
    y_max: f64,
) {
    let [l, t, r, b] = screen;
    let _ = writeln!(
        out,
        r##"<rect x="{l}" y="{t}" width="{}" height="{}" fill="none" stroke="#444"/>"##,
        r - l,
        b - t
    );
    let _ = writeln!(
        out,
        r#"<text x="{l}" y="{}" font-size="14" font-weight="bold">{title}</text>"#,
        t - 8.0
    );
    let _ = writeln!(
        out,
        r#"<text x="{}" y="{}" font-size="12" text-anchor="middle">{x_label} (0 to {x_max:.1})</text>"#,
        (l + r) / 2.0,
        b + 18.0
    );
    let _ = writeln!(
        out,
        r#"<text x="{}" y="{}" font-size="12" text-anchor="middle" transform="rotate(-90 {} {})">{y_label} (0 to {y_max:.2})</text>"#,
        l - 10.0,
        (t + b) / 2.0,
        l - 10.0,
        (t + b) / 2.0
    );
}

/// Renders `plan` of `fleet` as a standalone SVG document.
pub fn render(fleet: &Fleet, plan: &Plan) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{WIDTH}" height="{HEIGHT}" viewBox="0 0 {WIDTH} {HEIGHT}" font-family="sans-serif">"#
    );
    let _ = writeln!(out, r#"<rect width="100%" height="100%" fill="white"/>"#);
    let _ = writeln!(
        out,
        r#"<text x="20" y="28" font-size="18" font-weight="bold">{}: makespan {:.2} s, lower bound {:.2} s, {} zones</text>"#,
        fleet.name,
        plan.schedule.makespan,
        plan.lower_bound,
        plan.zones.zones.len()
    );

    // Panel 1: the floor.
    let bodies: Vec<&Body> = fleet.bodies().map(|(_, b)| b).collect();
    let mut bbox = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    for b in &bodies {
        for (x, y) in path_points(b, 0.0, b.path.length()) {
            bbox = [
                bbox[0].min(x - 1.0),
                bbox[1].min(y - 1.0),
                bbox[2].max(x + 1.0),
                bbox[3].max(y + 1.0),
            ];
        }
    }
    let floor = [20.0, 60.0, 680.0, 740.0];
    let f = Frame::new(bbox, floor, true);
    let _ = writeln!(
        out,
        r##"<rect x="20" y="60" width="660" height="680" fill="#fafafa" stroke="#444"/>"##
    );
    for poly in &fleet.static_obstacles {
        let pts = f.polyline(poly.vertices().iter().map(|v| (v[0], v[1])));
        let _ = writeln!(
            out,
            r##"<polygon points="{pts}" fill="#999" stroke="#333"/>"##
        );
    }
    for (k, o) in fleet.moving_obstacles.iter().enumerate() {
        let pts = f.polyline(path_points(&o.body, 0.0, o.body.path.length()));
        let _ = writeln!(
            out,
            r##"<polyline points="{pts}" fill="none" stroke="#555" stroke-width="1.5" stroke-dasharray="6 4"/>"##
        );
        footprint(
            &mut out,
            &f,
            &o.body,
            0.0,
            r##"fill="none" stroke="#555" stroke-dasharray="3 2""##,
        );
        let _ = k;
    }
    for (i, r) in fleet.robots.iter().enumerate() {
        let pts = f.polyline(path_points(&r.body, 0.0, r.body.path.length()));
        let _ = writeln!(
            out,
            r#"<polyline points="{pts}" fill="none" stroke="{}" stroke-width="1.5"/>"#,
            colour(i)
        );
    }
    for z in &plan.zones.zones {
        let mut mark = |body: &Body, from: f64, to: f64| {
            let pts = f.polyline(path_points(body, from, to));
            let _ = writeln!(
                out,
                r##"<polyline points="{pts}" fill="none" stroke="#d62728" stroke-opacity="0.35" stroke-width="7"/>"##
            );
        };
        mark(
            &fleet.robots[z.robot].body,
            z.on_robot.start,
            z.on_robot.end,
        );
        if let Other::Robot(j) = z.other {
            mark(&fleet.robots[j].body, z.on_other.start, z.on_other.end);
        }
    }
    for (i, r) in fleet.robots.iter().enumerate() {
        footprint(
            &mut out,
            &f,
            &r.body,
            0.0,
            &format!(r#"fill="none" stroke="{}" stroke-width="1.5""#, colour(i)),
        );
        footprint(
            &mut out,
            &f,
            &r.body,
            r.body.path.length(),
            &format!(
                r#"fill="{}" fill-opacity="0.5" stroke="{}""#,
                colour(i),
                colour(i)
            ),
        );
        let start = r.body.pose_at(0.0);
        let (x, y) = f.map(start.x, start.y);
        let _ = writeln!(
            out,
            r#"<text x="{x:.1}" y="{:.1}" font-size="11" fill="{}">{}</text>"#,
            y - 6.0,
            colour(i),
            r.body.id
        );
    }
    let _ = writeln!(
        out,
        r##"<text x="26" y="734" font-size="11" fill="#555">outline: start, filled: goal, red: collision zones, dashed: moving obstacles</text>"##
    );

    // Panel 2: velocity over time.
    let makespan = plan.schedule.makespan.max(1e-9);
    let v_top = fleet
        .robots
        .iter()
        .map(|r| r.dynamics.limits.v_max)
        .fold(0.0, f64::max)
        * 1.05;
    let speed_screen = [760.0, 70.0, 1380.0, 360.0];
    axes(
        &mut out,
        speed_screen,
        "velocity over time",
        "t [s]",
        "v [m/s]",
        makespan,
        v_top,
    );
    let fv = Frame::new([0.0, 0.0, makespan, v_top], speed_screen, false);
    let profiles: Vec<Option<Profile>> = plan
        .schedule
        .robots
        .iter()
        .zip(&fleet.robots)
        .map(|(doc, r)| Profile::new(doc.phases.clone(), doc.length, Some(&r.dynamics.limits)).ok())
        .collect();
    for (i, p) in profiles.iter().enumerate() {
        let Some(p) = p else { continue };
        let n = 400;
        let pts = fv.polyline((0..=n).map(|k| {
            let t = makespan * k as f64 / n as f64;
            (t, p.state_at(t).v)
        }));
        let _ = writeln!(
            out,
            r#"<polyline points="{pts}" fill="none" stroke="{}" stroke-width="1.2"/>"#,
            colour(i)
        );
    }

    // Panel 3: coordination diagram of the pair with the most zone area.
    let mut best: Option<(usize, usize, f64)> = None;
    for z in &plan.zones.zones {
        if let Other::Robot(j) = z.other {
            let area: f64 = plan
                .zones
                .zones
                .iter()
                .filter(|o| o.robot == z.robot && o.other == z.other)
                .map(|o| (o.on_robot.end - o.on_robot.start) * (o.on_other.end - o.on_other.start))
                .sum();
            if best.is_none_or(|b| area > b.2) {
                best = Some((z.robot, j, area));
            }
        }
    }
    if let Some((i, j, _)) = best {
        let (li, lj) = (
            fleet.robots[i].body.path.length(),
            fleet.robots[j].body.path.length(),
        );
        let screen = [760.0, 420.0, 1380.0, 720.0];
        let title = format!(
            "coordination diagram: {} (x) against {} (y)",
            fleet.robots[i].body.id, fleet.robots[j].body.id
        );
        axes(
            &mut out,
            screen,
            &title,
            &format!("s of {} [m]", fleet.robots[i].body.id),
            &format!("s of {} [m]", fleet.robots[j].body.id),
            li,
            lj,
        );
        let fc = Frame::new([0.0, 0.0, li, lj], screen, false);
        for z in plan
            .zones
            .zones
            .iter()
            .filter(|o| o.robot == i && o.other == Other::Robot(j))
        {
            let (x0, y0) = fc.map(z.on_robot.start, z.on_other.end);
            let (x1, y1) = fc.map(z.on_robot.end, z.on_other.start);
            let _ = writeln!(
                out,
                r##"<rect x="{x0:.1}" y="{y0:.1}" width="{:.1}" height="{:.1}" fill="#d62728" fill-opacity="0.3" stroke="#d62728"/>"##,
                x1 - x0,
                y1 - y0
            );
        }
        if let (Some(pi), Some(pj)) = (&profiles[i], &profiles[j]) {
            let n = 800;
            let pts = fc.polyline((0..=n).map(|k| {
                let t = makespan * k as f64 / n as f64;
                (pi.state_at(t).s, pj.state_at(t).s)
            }));
            let _ = writeln!(
                out,
                r##"<polyline points="{pts}" fill="none" stroke="#222" stroke-width="1.8"/>"##
            );
        }
    }
    out.push_str("</svg>\n");
    out
}

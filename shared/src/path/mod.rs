//! Arc-length parameterised robot paths: lines, arcs, clothoids, pose polylines and rounded
//! waypoint polylines, all reduced to one [`Path`] with exact pose, tangent and curvature lookup.
//!
//! When to use: anything that needs "where is robot i at arc length s" (zone sampling, the
//! schedule validator, the executor's setpoint poses) goes through [`Path::pose_at`].

pub mod clothoid;
mod pose;
mod waypoints;

pub use clothoid::Clothoid;
pub use pose::{Pose, sinc, wrap_angle};

use crate::document::{PathPrimitive, PathSpec};

/// Two consecutive poses or waypoints closer than this (metres) coincide.
pub const COINCIDENT_TOLERANCE: f64 = 1e-9;
/// Longest supported path, metres (a limit of this implementation, not of `shared/FORMATS.md`).
pub const MAX_PATH_LENGTH: f64 = 1e5;
/// Largest supported world coordinate magnitude, metres.
pub const MAX_COORDINATE: f64 = 1e6;
/// Largest supported heading magnitude, radians.
pub const MAX_HEADING: f64 = 1e3;

/// Why a path description does not describe a usable path. Field names follow `shared/FORMATS.md`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PathError {
    /// None or more than one of `segments`, `poses`, `waypoints` is given.
    #[error("path must have exactly one of `segments` (with `start`), `poses` or `waypoints`")]
    AmbiguousKind,
    /// A field that does not belong to the chosen path kind.
    #[error("path field `{field}` does not belong to a `{kind}` path")]
    FieldNotAllowed {
        /// The stray field.
        field: &'static str,
        /// The path kind in use.
        kind: &'static str,
    },
    /// A required field is missing.
    #[error("path field `{field}` is required for a `{kind}` path")]
    MissingField {
        /// The missing field.
        field: &'static str,
        /// The path kind in use.
        kind: &'static str,
    },
    /// A number is NaN or infinite.
    #[error("path field `{field}` is not a finite number")]
    NonFinite {
        /// Field path, for example `segments[2].arc.radius`.
        field: String,
    },
    /// A coordinate or heading beyond the supported range.
    #[error(
        "path field `{field}` = {value} is out of the supported range (|x|, |y| <= {MAX_COORDINATE} m, |theta| <= {MAX_HEADING} rad)"
    )]
    OutOfRange {
        /// Field path.
        field: String,
        /// The offending value.
        value: f64,
    },
    /// A number that must be positive is not.
    #[error("path field `{field}` must be > 0, got {value}")]
    NonPositive {
        /// Field path.
        field: String,
        /// The offending value.
        value: f64,
    },
    /// A list is shorter than allowed.
    #[error("path field `{field}` needs at least {min} entries, got {got}")]
    TooFew {
        /// Field name.
        field: &'static str,
        /// Minimum count.
        min: usize,
        /// Count given.
        got: usize,
    },
    /// A primitive of zero length (below 1 nm).
    #[error("path primitive segments[{index}] has zero length")]
    ZeroLength {
        /// Index into `segments`.
        index: usize,
    },
    /// Two consecutive points coincide.
    #[error("path {field}[{index}] and {field}[{next}] coincide", next = index + 1)]
    Coincident {
        /// `poses` or `waypoints`.
        field: &'static str,
        /// Index of the first of the two points.
        index: usize,
    },
    /// A waypoint where the polyline turns back on itself.
    #[error("path waypoints[{index}] is a reversal (the path turns back by 180 degrees)")]
    Reversal {
        /// Index of the corner waypoint.
        index: usize,
    },
    /// The path is longer than [`MAX_PATH_LENGTH`].
    #[error("path is {length} m long; kinofleet supports paths up to {MAX_PATH_LENGTH} m")]
    TooLong {
        /// Its length.
        length: f64,
    },
    /// A clothoid turns too often to evaluate (more than [`clothoid::MAX_KNOTS`] knots).
    #[error(
        "path primitive segments[{index}] is a clothoid too long and tight to evaluate (heading changes by more than {max_turn:.0} rad)"
    )]
    ClothoidTooComplex {
        /// Index into `segments`.
        index: usize,
        /// Largest supported total heading change, radians.
        max_turn: f64,
    },
    /// A rounded corner does not fit within its legs.
    #[error(
        "path waypoints[{index}]: the corner turn needs {needed:.4} m of leg waypoints[{leg_from}]..waypoints[{leg_to}], which is {available:.4} m long (shared with the neighbouring corner)"
    )]
    CornerDoesNotFit {
        /// Index of the corner waypoint.
        index: usize,
        /// Start waypoint of the leg that is too short.
        leg_from: usize,
        /// End waypoint of that leg.
        leg_to: usize,
        /// Leg length the turns need.
        needed: f64,
        /// Leg length available.
        available: f64,
    },
}

/// One piece of a path in world coordinates, as plain numbers: what a message carries so the
/// receiver can rebuild the exact path ([`Path::to_pieces`], [`Path::from_pieces`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PieceSpec {
    /// Straight line.
    Line {
        /// Pose at the piece's start.
        start: Pose,
        /// Length, m.
        length: f64,
    },
    /// Circular arc of signed curvature `kappa`.
    Arc {
        /// Pose at the piece's start.
        start: Pose,
        /// Signed curvature, 1/m.
        kappa: f64,
        /// Length, m.
        length: f64,
    },
    /// Clothoid, curvature linear from `k0` to `k1`.
    Clothoid {
        /// Pose at the piece's start.
        start: Pose,
        /// Start curvature, 1/m.
        k0: f64,
        /// End curvature, 1/m.
        k1: f64,
        /// Length, m.
        length: f64,
    },
    /// Pose polyline piece: position linear, heading turning by `dtheta`.
    PoseLerp {
        /// Pose at the piece's start.
        from: Pose,
        /// Pose at its end (heading as given; `dtheta` is the turn taken).
        to: Pose,
        /// Heading change along the piece (the shorter turn), rad.
        dtheta: f64,
    },
}

/// One piece of a path, in world coordinates.
#[derive(Debug, Clone, PartialEq)]
enum Piece {
    Line {
        start: Pose,
        length: f64,
        /// `(cos, sin)` of the heading, so a pose costs no trigonometry.
        direction: [f64; 2],
    },
    Arc {
        start: Pose,
        kappa: f64,
        length: f64,
    },
    Clothoid(Clothoid),
    /// Linear position interpolation with heading interpolated linearly (shorter turn).
    PoseLerp {
        from: Pose,
        to: Pose,
        length: f64,
        dtheta: f64,
    },
}

impl Piece {
    fn line(start: Pose, length: f64) -> Piece {
        Piece::Line {
            start,
            length,
            direction: [start.theta.cos(), start.theta.sin()],
        }
    }

    fn length(&self) -> f64 {
        match self {
            Piece::Line { length, .. }
            | Piece::Arc { length, .. }
            | Piece::PoseLerp { length, .. } => *length,
            Piece::Clothoid(c) => c.length(),
        }
    }

    fn pose(&self, u: f64) -> Pose {
        match self {
            // What `start.advance_straight(u)` gives, with the heading's cosine and sine kept.
            Piece::Line {
                start, direction, ..
            } => Pose::new(
                start.x + u * direction[0],
                start.y + u * direction[1],
                start.theta,
            ),
            Piece::Arc { start, kappa, .. } => start.advance_arc(*kappa, u),
            Piece::Clothoid(c) => c.pose(u),
            Piece::PoseLerp {
                from,
                to,
                length,
                dtheta,
            } => {
                let f = u / length;
                Pose::new(
                    from.x + f * (to.x - from.x),
                    from.y + f * (to.y - from.y),
                    from.theta + f * dtheta,
                )
            }
        }
    }

    fn curvature(&self, u: f64) -> f64 {
        match self {
            Piece::Line { .. } => 0.0,
            Piece::Arc { kappa, .. } => *kappa,
            Piece::Clothoid(c) => c.curvature(u),
            Piece::PoseLerp { length, dtheta, .. } => dtheta / length,
        }
    }
}

/// An arc-length parameterised path `gamma: [0, L] -> SE(2)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Path {
    /// Pieces with their start arc length.
    pieces: Vec<(f64, Piece)>,
    length: f64,
}

impl Path {
    /// Builds the path a scenario's `path` object describes.
    pub fn from_spec(spec: &PathSpec) -> Result<Path, PathError> {
        let kinds = [
            spec.segments.is_some(),
            spec.poses.is_some(),
            spec.waypoints.is_some(),
        ];
        if kinds.iter().filter(|k| **k).count() != 1 {
            return Err(PathError::AmbiguousKind);
        }
        let stray = |present: bool, field, kind| {
            if present {
                Err(PathError::FieldNotAllowed { field, kind })
            } else {
                Ok(())
            }
        };
        if let Some(segments) = &spec.segments {
            stray(spec.kappa_max.is_some(), "kappa_max", "segments")?;
            stray(spec.sigma_max.is_some(), "sigma_max", "segments")?;
            let start = spec.start.ok_or(PathError::MissingField {
                field: "start",
                kind: "segments",
            })?;
            check_pose(&start, "start")?;
            return Path::from_primitives(Pose::new(start[0], start[1], start[2]), segments);
        }
        stray(spec.start.is_some(), "start", "poses/waypoints")?;
        if let Some(poses) = &spec.poses {
            stray(spec.kappa_max.is_some(), "kappa_max", "poses")?;
            stray(spec.sigma_max.is_some(), "sigma_max", "poses")?;
            return Path::from_poses(poses);
        }
        let waypoints = spec.waypoints.as_deref().unwrap_or_default();
        let kappa_max = spec.kappa_max.ok_or(PathError::MissingField {
            field: "kappa_max",
            kind: "waypoints",
        })?;
        waypoints::build(waypoints, kappa_max, spec.sigma_max)
    }

    /// A path of primitives (lines, arcs, clothoids) from `start`.
    pub fn from_primitives(start: Pose, primitives: &[PathPrimitive]) -> Result<Path, PathError> {
        if primitives.is_empty() {
            return Err(PathError::TooFew {
                field: "segments",
                min: 1,
                got: 0,
            });
        }
        let mut pieces = Vec::with_capacity(primitives.len());
        let mut pose = start;
        let mut s = 0.0;
        for (index, prim) in primitives.iter().enumerate() {
            let field = |name: &str| format!("segments[{index}].{name}");
            let piece = match *prim {
                PathPrimitive::Line(length) => {
                    positive(length, || field("line"))?;
                    Piece::line(pose, length)
                }
                PathPrimitive::Arc { radius, angle } => {
                    positive(radius, || field("arc.radius"))?;
                    finite(angle, || field("arc.angle"))?;
                    if angle == 0.0 {
                        return Err(PathError::ZeroLength { index });
                    }
                    Piece::Arc {
                        start: pose,
                        kappa: angle.signum() / radius,
                        length: radius * angle.abs(),
                    }
                }
                PathPrimitive::Clothoid { length, k0, k1 } => {
                    positive(length, || field("clothoid.length"))?;
                    if length <= COINCIDENT_TOLERANCE {
                        return Err(PathError::ZeroLength { index });
                    }
                    finite(k0, || field("clothoid.k0"))?;
                    finite(k1, || field("clothoid.k1"))?;
                    Piece::Clothoid(Clothoid::new(pose, k0, k1, length).ok_or(
                        PathError::ClothoidTooComplex {
                            index,
                            max_turn: clothoid::MAX_KNOTS as f64 * 0.2,
                        },
                    )?)
                }
            };
            let length = piece.length();
            if !(length > COINCIDENT_TOLERANCE) || !length.is_finite() {
                return Err(PathError::ZeroLength { index });
            }
            pose = piece.pose(length);
            pieces.push((s, piece));
            s += length;
            if !(s <= MAX_PATH_LENGTH) {
                return Err(PathError::TooLong { length: s });
            }
        }
        Ok(Path { pieces, length: s })
    }

    /// A pose polyline: position linear between poses, heading along the shorter turn.
    pub fn from_poses(poses: &[[f64; 3]]) -> Result<Path, PathError> {
        if poses.len() < 2 {
            return Err(PathError::TooFew {
                field: "poses",
                min: 2,
                got: poses.len(),
            });
        }
        for (i, p) in poses.iter().enumerate() {
            check_pose(p, &format!("poses[{i}]"))?;
        }
        let mut pieces = Vec::with_capacity(poses.len() - 1);
        let mut s = 0.0;
        for (index, w) in poses.windows(2).enumerate() {
            let from = Pose::new(w[0][0], w[0][1], w[0][2]);
            let to = Pose::new(w[1][0], w[1][1], w[1][2]);
            let length = from.distance_to(&to);
            if length <= COINCIDENT_TOLERANCE {
                return Err(PathError::Coincident {
                    field: "poses",
                    index,
                });
            }
            let dtheta = wrap_angle(to.theta - from.theta);
            pieces.push((
                s,
                Piece::PoseLerp {
                    from,
                    to,
                    length,
                    dtheta,
                },
            ));
            s += length;
            if !(s <= MAX_PATH_LENGTH) {
                return Err(PathError::TooLong { length: s });
            }
        }
        Ok(Path { pieces, length: s })
    }

    /// The pieces as plain numbers.
    pub fn to_pieces(&self) -> Vec<PieceSpec> {
        self.pieces
            .iter()
            .map(|(_, piece)| match piece {
                Piece::Line { start, length, .. } => PieceSpec::Line {
                    start: *start,
                    length: *length,
                },
                Piece::Arc {
                    start,
                    kappa,
                    length,
                } => PieceSpec::Arc {
                    start: *start,
                    kappa: *kappa,
                    length: *length,
                },
                Piece::Clothoid(c) => PieceSpec::Clothoid {
                    start: c.pose(0.0),
                    k0: c.curvature(0.0),
                    k1: c.curvature(c.length()),
                    length: c.length(),
                },
                Piece::PoseLerp {
                    from, to, dtheta, ..
                } => PieceSpec::PoseLerp {
                    from: *from,
                    to: *to,
                    dtheta: *dtheta,
                },
            })
            .collect()
    }

    /// Rebuilds a path from its pieces (for example received in a message). Each piece keeps
    /// its own start pose, so a rebuilt path evaluates exactly like the original.
    pub fn from_pieces(specs: &[PieceSpec]) -> Result<Path, PathError> {
        if specs.is_empty() {
            return Err(PathError::TooFew {
                field: "pieces",
                min: 1,
                got: 0,
            });
        }
        let mut pieces = Vec::with_capacity(specs.len());
        let mut s = 0.0;
        for (index, spec) in specs.iter().enumerate() {
            let field = |name: &str| format!("pieces[{index}].{name}");
            let piece = match *spec {
                PieceSpec::Line { start, length } => {
                    check_pose(&[start.x, start.y, start.theta], &field("start"))?;
                    positive(length, || field("length"))?;
                    Piece::line(start, length)
                }
                PieceSpec::Arc {
                    start,
                    kappa,
                    length,
                } => {
                    check_pose(&[start.x, start.y, start.theta], &field("start"))?;
                    positive(length, || field("length"))?;
                    finite(kappa, || field("kappa"))?;
                    Piece::Arc {
                        start,
                        kappa,
                        length,
                    }
                }
                PieceSpec::Clothoid {
                    start,
                    k0,
                    k1,
                    length,
                } => {
                    check_pose(&[start.x, start.y, start.theta], &field("start"))?;
                    positive(length, || field("length"))?;
                    finite(k0, || field("k0"))?;
                    finite(k1, || field("k1"))?;
                    Piece::Clothoid(Clothoid::new(start, k0, k1, length).ok_or(
                        PathError::ClothoidTooComplex {
                            index,
                            max_turn: clothoid::MAX_KNOTS as f64 * 0.2,
                        },
                    )?)
                }
                PieceSpec::PoseLerp { from, to, dtheta } => {
                    check_pose(&[from.x, from.y, from.theta], &field("from"))?;
                    check_pose(&[to.x, to.y, to.theta], &field("to"))?;
                    finite(dtheta, || field("dtheta"))?;
                    let length = from.distance_to(&to);
                    if length <= COINCIDENT_TOLERANCE {
                        return Err(PathError::ZeroLength { index });
                    }
                    Piece::PoseLerp {
                        from,
                        to,
                        length,
                        dtheta,
                    }
                }
            };
            let length = piece.length();
            pieces.push((s, piece));
            s += length;
            if !(s <= MAX_PATH_LENGTH) {
                return Err(PathError::TooLong { length: s });
            }
        }
        Ok(Path { pieces, length: s })
    }

    /// Total arc length in metres.
    pub fn length(&self) -> f64 {
        self.length
    }

    /// The pieces before and after arc length `s` (clamped): a piece holding `s` is split
    /// there, both halves evaluating exactly like the original. Halves shorter than
    /// [`COINCIDENT_TOLERANCE`] are dropped.
    ///
    /// When to use: replanning, which keeps a robot's path behind it and replaces or re-times
    /// the part ahead (`Path::from_pieces` rebuilds either side).
    pub fn split_at(&self, s: f64) -> (Vec<PieceSpec>, Vec<PieceSpec>) {
        let s = s.clamp(0.0, self.length);
        let specs = self.to_pieces();
        let (mut before, mut after) = (Vec::new(), Vec::new());
        for ((start, piece), spec) in self.pieces.iter().zip(specs) {
            let length = piece.length();
            let u = s - start;
            if u >= length - COINCIDENT_TOLERANCE {
                before.push(spec);
                continue;
            }
            if u <= COINCIDENT_TOLERANCE {
                after.push(spec);
                continue;
            }
            let cut = piece.pose(u);
            let rest = length - u;
            let (head, tail) = match spec {
                PieceSpec::Line { start, .. } => (
                    PieceSpec::Line { start, length: u },
                    PieceSpec::Line {
                        start: cut,
                        length: rest,
                    },
                ),
                PieceSpec::Arc { start, kappa, .. } => (
                    PieceSpec::Arc {
                        start,
                        kappa,
                        length: u,
                    },
                    PieceSpec::Arc {
                        start: cut,
                        kappa,
                        length: rest,
                    },
                ),
                PieceSpec::Clothoid { start, k0, k1, .. } => {
                    let k = piece.curvature(u);
                    (
                        PieceSpec::Clothoid {
                            start,
                            k0,
                            k1: k,
                            length: u,
                        },
                        PieceSpec::Clothoid {
                            start: cut,
                            k0: k,
                            k1,
                            length: rest,
                        },
                    )
                }
                PieceSpec::PoseLerp { from, to, dtheta } => {
                    let w = u / length;
                    (
                        PieceSpec::PoseLerp {
                            from,
                            to: cut,
                            dtheta: dtheta * w,
                        },
                        PieceSpec::PoseLerp {
                            from: cut,
                            to,
                            dtheta: dtheta * (1.0 - w),
                        },
                    )
                }
            };
            before.push(head);
            after.push(tail);
        }
        (before, after)
    }

    /// Index of the piece holding arc length `s` (already clamped) and the local offset.
    fn locate(&self, s: f64) -> (&Piece, f64) {
        let i = self
            .pieces
            .partition_point(|(start, _)| *start <= s)
            .saturating_sub(1);
        let (start, piece) = &self.pieces[i];
        (piece, (s - start).min(piece.length()))
    }

    /// Pose at arc length `s`, clamped to `[0, L]`.
    pub fn pose_at(&self, s: f64) -> Pose {
        let (piece, u) = self.locate(s.clamp(0.0, self.length));
        piece.pose(u)
    }

    /// Signed curvature at arc length `s` (of the piece starting there at a junction).
    pub fn curvature_at(&self, s: f64) -> f64 {
        let (piece, u) = self.locate(s.clamp(0.0, self.length));
        piece.curvature(u)
    }

    /// Unit tangent at arc length `s`. For pose polylines this is the direction of travel,
    /// which may differ from the interpolated heading.
    pub fn tangent_at(&self, s: f64) -> [f64; 2] {
        let (piece, u) = self.locate(s.clamp(0.0, self.length));
        if let Piece::PoseLerp {
            from, to, length, ..
        } = piece
        {
            return [(to.x - from.x) / length, (to.y - from.y) / length];
        }
        let th = piece.pose(u).theta;
        [th.cos(), th.sin()]
    }

    /// Largest `|curvature|` on `[s0, s1]` (curvature is piecewise linear in s, so the
    /// maximum is at an interval end or a piece junction).
    pub fn max_abs_curvature(&self, s0: f64, s1: f64) -> f64 {
        let (s0, s1) = (s0.max(0.0), s1.min(self.length));
        let mut best: f64 = 0.0;
        for (start, piece) in &self.pieces {
            let end = start + piece.length();
            if end < s0 || *start > s1 {
                continue;
            }
            let a = (s0 - start).max(0.0);
            let b = (s1 - start).min(piece.length());
            best = best
                .max(piece.curvature(a).abs())
                .max(piece.curvature(b).abs());
        }
        best
    }

    /// Arc lengths of piece junctions strictly inside `(s0, s1)`.
    pub fn junctions_between(&self, s0: f64, s1: f64) -> impl Iterator<Item = f64> + '_ {
        self.pieces
            .iter()
            .skip(1)
            .map(|(start, _)| *start)
            .filter(move |s| *s > s0 && *s < s1)
    }

    /// An upper bound on `|d^2 p / ds^2|` over `[s0, s1]` for any body-frame point `p` within
    /// `radius` of the reference point, away from piece junctions. A point's trajectory over a
    /// junction-free stretch of length `h` then stays within `h^2/8` times this bound of its
    /// chord. With heading `theta` and `p = c + R(theta) q`:
    /// `p'' = c'' + theta'' R' q - theta'^2 R q`, where `|c''| = |kappa|` for tangent-following
    /// pieces and 0 for pose polylines, and `theta'' = dkappa/ds`.
    pub fn second_derivative_bound(&self, s0: f64, s1: f64, radius: f64) -> f64 {
        let (s0, s1) = (s0.max(0.0), s1.min(self.length));
        let mut best: f64 = 0.0;
        for (start, piece) in &self.pieces {
            let len = piece.length();
            if start + len < s0 || *start > s1 {
                continue;
            }
            let k = piece
                .curvature((s0 - start).clamp(0.0, len))
                .abs()
                .max(piece.curvature((s1 - start).clamp(0.0, len)).abs());
            let bound = match piece {
                Piece::Line { .. } => 0.0,
                Piece::Arc { .. } => k + k * k * radius,
                Piece::Clothoid(c) => k + c.sharpness().abs() * radius + k * k * radius,
                Piece::PoseLerp { .. } => k * k * radius,
            };
            best = best.max(bound);
        }
        best
    }

    /// The index of the piece holding all of `[s0, s1]` when that piece moves the body in a
    /// straight line at a constant heading (a line, or a pose-polyline piece that does not
    /// turn); `None` when the interval reaches another piece (its end junction included,
    /// where [`Path::pose_at`] already takes the next piece's heading) or the piece turns.
    ///
    /// When to use: exact geometry on straight stretches, where the pose at `s` is the pose
    /// at `s0` moved by `(s - s0)` along [`Path::tangent_at`].
    pub fn straight_piece_holding(&self, s0: f64, s1: f64) -> Option<usize> {
        let i = self
            .pieces
            .partition_point(|(start, _)| *start <= s0)
            .checked_sub(1)?;
        let (start, piece) = &self.pieces[i];
        let end = start + piece.length();
        let last = i + 1 == self.pieces.len();
        let within = s0 >= *start && (s1 < end || (last && s1 <= end));
        let straight = match piece {
            Piece::Line { .. } => true,
            Piece::PoseLerp { dtheta, .. } => *dtheta == 0.0,
            Piece::Arc { .. } | Piece::Clothoid(_) => false,
        };
        (within && straight).then_some(i)
    }

    /// Junctions between pieces as `(s, curvature before, curvature after)`.
    pub fn junctions(&self) -> impl Iterator<Item = (f64, f64, f64)> + '_ {
        self.pieces.windows(2).map(|w| {
            let (_, prev) = &w[0];
            let (s, next) = &w[1];
            (*s, prev.curvature(prev.length()), next.curvature(0.0))
        })
    }

    /// The first arc length where `|curvature|` exceeds `bound`, with the curvature there.
    pub fn first_curvature_above(&self, bound: f64) -> Option<(f64, f64)> {
        for (start, piece) in &self.pieces {
            let len = piece.length();
            let (k_a, k_b) = (piece.curvature(0.0), piece.curvature(len));
            if k_a.abs() > bound {
                return Some((*start, k_a));
            }
            if k_b.abs() > bound {
                // Curvature is linear on the piece: solve |k_a + (k_b - k_a) u / len| = bound.
                let target = bound.copysign(k_b);
                let u = len * (target - k_a) / (k_b - k_a);
                let u = u.clamp(0.0, len);
                return Some((start + u, piece.curvature(u)));
            }
        }
        None
    }
}

fn finite(v: f64, field: impl FnOnce() -> String) -> Result<(), PathError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(PathError::NonFinite { field: field() })
    }
}

fn positive(v: f64, field: impl Fn() -> String) -> Result<(), PathError> {
    finite(v, &field)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(PathError::NonPositive {
            field: field(),
            value: v,
        })
    }
}

fn check_finite(values: &[f64], field: &str) -> Result<(), PathError> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(PathError::NonFinite {
            field: field.to_string(),
        })
    }
}

/// A point `[x, y]` or pose `[x, y, theta]` within the supported range.
fn check_pose(values: &[f64], field: &str) -> Result<(), PathError> {
    check_finite(values, field)?;
    for (i, &v) in values.iter().enumerate() {
        let limit = if i < 2 { MAX_COORDINATE } else { MAX_HEADING };
        if v.abs() > limit {
            return Err(PathError::OutOfRange {
                field: field.to_string(),
                value: v,
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    /// 2 m straight, a left quarter circle of radius 1, 3 m straight.
    fn line_arc_line() -> Path {
        Path::from_primitives(
            Pose::new(0.0, 0.0, 0.0),
            &[
                PathPrimitive::Line(2.0),
                PathPrimitive::Arc {
                    radius: 1.0,
                    angle: FRAC_PI_2,
                },
                PathPrimitive::Line(3.0),
            ],
        )
        .expect("valid path")
    }

    #[test]
    fn line_arc_line_has_expected_length_and_end() {
        let path = line_arc_line();
        assert!((path.length() - (5.0 + FRAC_PI_2)).abs() < 1e-12);
        let end = path.pose_at(path.length());
        assert!((end.x - 3.0).abs() < 1e-12 && (end.y - 4.0).abs() < 1e-12);
        assert!((end.theta - FRAC_PI_2).abs() < 1e-12);
        assert_eq!(path.curvature_at(2.5), 1.0);
        assert_eq!(path.max_abs_curvature(0.0, 1.0), 0.0);
        assert_eq!(path.max_abs_curvature(1.0, 2.1), 1.0);
    }

    #[test]
    fn a_straight_piece_holds_an_interval_short_of_its_end_junction() {
        let path = line_arc_line();
        let end = path.length();
        assert_eq!(path.straight_piece_holding(0.0, 1.99), Some(0));
        // The pose at the junction already has the arc's heading.
        assert_eq!(path.straight_piece_holding(1.5, 2.0), None);
        assert_eq!(path.straight_piece_holding(2.1, 2.2), None);
        assert_eq!(path.straight_piece_holding(end - 1.0, end), Some(2));
        assert_eq!(path.straight_piece_holding(1.0, end), None);
    }

    #[test]
    fn paths_rebuilt_from_their_pieces_evaluate_identically() {
        let built = [
            Path::from_primitives(
                Pose::new(1.0, 2.0, 0.3),
                &[
                    PathPrimitive::Line(2.0),
                    PathPrimitive::Clothoid {
                        length: 1.5,
                        k0: 0.0,
                        k1: 0.8,
                    },
                    PathPrimitive::Arc {
                        radius: 1.25,
                        angle: 0.7,
                    },
                    PathPrimitive::Clothoid {
                        length: 1.5,
                        k0: 0.8,
                        k1: 0.0,
                    },
                ],
            )
            .expect("valid"),
            Path::from_poses(&[[0.0, 0.0, 0.0], [1.0, 0.5, 0.4], [2.0, 0.0, -2.9]]).expect("valid"),
        ];
        for path in built {
            let rebuilt = Path::from_pieces(&path.to_pieces()).expect("round trip");
            assert_eq!(rebuilt.length(), path.length());
            for k in 0..=200 {
                let s = path.length() * k as f64 / 200.0;
                let (a, b) = (path.pose_at(s), rebuilt.pose_at(s));
                assert!(
                    a.distance_to(&b) < 1e-12 && (a.theta - b.theta).abs() < 1e-12,
                    "s = {s}"
                );
                assert_eq!(path.curvature_at(s), rebuilt.curvature_at(s));
            }
        }
    }

    #[test]
    fn poses_heading_takes_the_shorter_turn() {
        let path = Path::from_poses(&[[0.0, 0.0, 3.0], [1.0, 0.0, -3.0]]).expect("valid");
        // from 3.0 to -3.0 the shorter way is +0.283 through pi.
        let mid = path.pose_at(0.5);
        assert!((wrap_angle(mid.theta) - std::f64::consts::PI).abs() < 1e-9);
    }

    #[test]
    fn first_curvature_above_finds_clothoid_crossing() {
        let path = Path::from_primitives(
            Pose::new(0.0, 0.0, 0.0),
            &[
                PathPrimitive::Line(1.0),
                PathPrimitive::Clothoid {
                    length: 2.0,
                    k0: 0.0,
                    k1: 1.0,
                },
            ],
        )
        .expect("valid");
        let (s, k) = path.first_curvature_above(0.25).expect("exceeds");
        assert!((s - 1.5).abs() < 1e-12, "s = {s}");
        assert!((k - 0.25).abs() < 1e-12);
        assert!(path.first_curvature_above(1.0).is_none());
    }
}

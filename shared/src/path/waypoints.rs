//! Rounding a waypoint polyline into a unique path (`shared/FORMATS.md`, `waypoints`).
//!
//! Without `sigma_max` each corner becomes the circular arc of radius `1/kappa_max` tangent to
//! both legs; with it, the symmetric simple continuous-curvature (SCC) turn: clothoid, arc,
//! mirror clothoid. The result is a primitive list handed to [`Path::from_primitives`].

use super::{COINCIDENT_TOLERANCE, Path, PathError, Pose, check_pose, positive, wrap_angle};
use crate::document::PathPrimitive;
use std::f64::consts::PI;

/// Deflections closer than this to pi (radians) are reversals.
const REVERSAL_TOLERANCE: f64 = 1e-9;
/// Deflections below this (radians) are collinear waypoints: no turn.
const COLLINEAR_TOLERANCE: f64 = 1e-12;
/// Leg length (metres) a corner fit may exceed by rounding.
const FIT_TOLERANCE: f64 = 1e-9;

/// The turn replacing one corner: its primitives and the leg length it takes on either side.
struct Turn {
    primitives: Vec<PathPrimitive>,
    tangent_length: f64,
}

/// The turn of signed deflection `d` (radians) for the given limits.
fn corner_turn(d: f64, kappa_max: f64, sigma_max: Option<f64>) -> Result<Turn, PathError> {
    let Some(sigma) = sigma_max else {
        let radius = 1.0 / kappa_max;
        return Ok(Turn {
            primitives: vec![PathPrimitive::Arc { radius, angle: d }],
            tangent_length: radius * (0.5 * d.abs()).tan(),
        });
    };
    let (k, arc_angle) = if kappa_max * kappa_max / sigma <= d.abs() {
        (kappa_max, d.abs() - kappa_max * kappa_max / sigma)
    } else {
        ((d.abs() * sigma).sqrt(), 0.0)
    };
    let sign = d.signum();
    let clothoid_length = k / sigma;
    // A clothoid shorter than a nanometre (huge sigma_max) is a curvature step: leave it out.
    let clothoids = clothoid_length > COINCIDENT_TOLERANCE;
    let mut primitives = Vec::with_capacity(3);
    if clothoids {
        primitives.push(PathPrimitive::Clothoid {
            length: clothoid_length,
            k0: 0.0,
            k1: sign * k,
        });
    }
    if arc_angle > COLLINEAR_TOLERANCE {
        primitives.push(PathPrimitive::Arc {
            radius: 1.0 / k,
            angle: sign * arc_angle,
        });
    }
    if clothoids {
        primitives.push(PathPrimitive::Clothoid {
            length: clothoid_length,
            k0: sign * k,
            k1: 0.0,
        });
    }
    if primitives.is_empty() {
        return Ok(Turn {
            primitives,
            tangent_length: 0.0,
        });
    }
    // The turn is symmetric about the corner's bisector: its tangent length is where the
    // outgoing tangent line meets the incoming one (the x axis of the turn's own frame).
    let local = Path::from_primitives(Pose::new(0.0, 0.0, 0.0), &primitives)?;
    let end = local.pose_at(local.length());
    let tangent_length = end.x - end.y * d.cos() / d.sin();
    Ok(Turn {
        primitives,
        tangent_length,
    })
}

/// Builds the rounded path through `points`.
pub(super) fn build(
    points: &[[f64; 2]],
    kappa_max: f64,
    sigma_max: Option<f64>,
) -> Result<Path, PathError> {
    if points.len() < 2 {
        return Err(PathError::TooFew {
            field: "waypoints",
            min: 2,
            got: points.len(),
        });
    }
    for (i, p) in points.iter().enumerate() {
        check_pose(p, &format!("waypoints[{i}]"))?;
    }
    positive(kappa_max, || "kappa_max".to_string())?;
    if let Some(sigma) = sigma_max {
        positive(sigma, || "sigma_max".to_string())?;
    }
    let mut legs = Vec::with_capacity(points.len() - 1);
    for (index, w) in points.windows(2).enumerate() {
        let (dx, dy) = (w[1][0] - w[0][0], w[1][1] - w[0][1]);
        let length = dx.hypot(dy);
        if length <= COINCIDENT_TOLERANCE {
            return Err(PathError::Coincident {
                field: "waypoints",
                index,
            });
        }
        legs.push((length, dy.atan2(dx)));
    }
    // turns[i] is the turn at waypoint i (None at the ends and at collinear waypoints).
    let mut turns: Vec<Option<Turn>> = Vec::with_capacity(points.len());
    turns.push(None);
    for index in 1..points.len() - 1 {
        let d = wrap_angle(legs[index].1 - legs[index - 1].1);
        if d.abs() >= PI - REVERSAL_TOLERANCE {
            return Err(PathError::Reversal { index });
        }
        turns.push(if d.abs() < COLLINEAR_TOLERANCE {
            None
        } else {
            Some(corner_turn(d, kappa_max, sigma_max)?)
        });
    }
    turns.push(None);
    let tangent = |i: usize| turns[i].as_ref().map_or(0.0, |t| t.tangent_length);
    for (leg, &(available, _)) in legs.iter().enumerate() {
        let needed = tangent(leg) + tangent(leg + 1);
        if needed > available + FIT_TOLERANCE {
            let index = if tangent(leg + 1) > 0.0 { leg + 1 } else { leg };
            return Err(PathError::CornerDoesNotFit {
                index,
                leg_from: leg,
                leg_to: leg + 1,
                needed,
                available,
            });
        }
    }
    let mut primitives = Vec::new();
    for (leg, &(length, _)) in legs.iter().enumerate() {
        let straight = length - tangent(leg) - tangent(leg + 1);
        if straight > FIT_TOLERANCE {
            primitives.push(PathPrimitive::Line(straight));
        }
        if let Some(turn) = &turns[leg + 1] {
            primitives.extend(turn.primitives.iter().cloned());
        }
    }
    let start = Pose::new(points[0][0], points[0][1], legs[0].1);
    Path::from_primitives(start, &primitives)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn end_of(path: &Path) -> Pose {
        path.pose_at(path.length())
    }

    #[test]
    fn arc_corner_ends_on_last_waypoint() {
        let path = build(&[[0.0, 0.0], [5.0, 0.0], [5.0, 5.0]], 1.0, None).expect("fits");
        let end = end_of(&path);
        assert!(
            (end.x - 5.0).abs() < 1e-9 && (end.y - 5.0).abs() < 1e-9,
            "{end:?}"
        );
        // two legs of 4 m plus a quarter circle of radius 1
        assert!((path.length() - (8.0 + std::f64::consts::FRAC_PI_2)).abs() < 1e-9);
        assert_eq!(path.curvature_at(4.5), 1.0);
    }

    #[test]
    fn scc_corner_is_curvature_continuous_and_ends_on_last_waypoint() {
        for (kappa, sigma) in [(0.8, 0.4), (0.8, 5.0), (2.0, 0.5)] {
            let path =
                build(&[[0.0, 0.0], [8.0, 0.0], [3.0, 7.0]], kappa, Some(sigma)).expect("fits");
            let end = end_of(&path);
            assert!(
                (end.x - 3.0).abs() < 1e-9 && (end.y - 7.0).abs() < 1e-9,
                "kappa {kappa} sigma {sigma}: {end:?}"
            );
            for (s, before, after) in path.junctions() {
                assert!((before - after).abs() < 1e-12, "jump at s = {s}");
            }
            assert!(path.max_abs_curvature(0.0, path.length()) <= kappa + 1e-12);
        }
    }

    #[test]
    fn collinear_waypoints_make_a_straight_line() {
        let path = build(&[[0.0, 0.0], [1.0, 1.0], [3.0, 3.0]], 1.0, Some(1.0)).expect("ok");
        assert!((path.length() - 18f64.sqrt()).abs() < 1e-12);
        assert_eq!(path.max_abs_curvature(0.0, path.length()), 0.0);
    }

    #[test]
    fn reversal_is_rejected_naming_the_corner() {
        let err = build(&[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [0.0, 0.0]], 1.0, None);
        assert_eq!(err, Err(PathError::Reversal { index: 2 }));
    }

    #[test]
    fn corner_that_does_not_fit_is_rejected_naming_the_corner() {
        // radius 2, 90 degree corner needs 2 m on each leg; the first leg is 1 m.
        let err = build(&[[0.0, 0.0], [1.0, 0.0], [1.0, 5.0]], 0.5, None).expect_err("no fit");
        assert!(
            matches!(
                err,
                PathError::CornerDoesNotFit {
                    index: 1,
                    leg_from: 0,
                    ..
                }
            ),
            "{err:?}"
        );
    }
}

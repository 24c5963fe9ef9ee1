//! Writing a planned schedule into a [`ScheduleMsg`] and reading one back, validated.

use super::messages::{
    GATE_OBSTACLE, GATE_ROBOT, GateMsg, MAX_PHASES, MAX_PIECES, MAX_ROBOTS, MESSAGE_VERSION,
    PhaseMsg, PieceKind, PieceMsg, SCHEDULE_RESETS_CLOCKS, ScheduleMsg,
};
use crate::Fleet;
use crate::document::{Phase, ScheduleDoc};
use crate::dynamics::Limits;
use crate::fleet::MAX_ID_BYTES;
use crate::gating::{Gate, GateError, MAX_GATES, Release};
use crate::path::{Path, PathError, PieceSpec, Pose};
use crate::profile::{Profile, ProfileError};

/// Why a schedule does not fit a [`ScheduleMsg`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EncodeError {
    /// More robots than [`MAX_ROBOTS`].
    #[error("{count} robots exceed the message capacity of {MAX_ROBOTS}")]
    TooManyRobots {
        /// Robots in the schedule.
        count: usize,
    },
    /// A robot has more phases than [`MAX_PHASES`].
    #[error("robot {robot:?} has {count} phases; a message holds at most {MAX_PHASES}")]
    TooManyPhases {
        /// Robot id.
        robot: String,
        /// Its phases.
        count: usize,
    },
    /// A robot's path has more pieces than [`MAX_PIECES`].
    #[error("robot {robot:?}'s path has {count} pieces; a message holds at most {MAX_PIECES}")]
    TooManyPieces {
        /// Robot id.
        robot: String,
        /// Its pieces.
        count: usize,
    },
    /// More gates than [`MAX_GATES`].
    #[error("{count} gates exceed the message capacity of {MAX_GATES}")]
    TooManyGates {
        /// Gates of the schedule.
        count: usize,
    },
    /// The schedule names a robot the fleet does not have.
    #[error("the schedule's robot {robot:?} is not in the scenario")]
    UnknownRobot {
        /// Robot id.
        robot: String,
    },
}

/// Writes `schedule` (for `fleet`) into a zero-initialised message.
pub fn encode_schedule(
    out: &mut ScheduleMsg,
    fleet: &Fleet,
    schedule: &ScheduleDoc,
    schedule_id: u64,
    start_ns: u64,
    switch_ns: u64,
) -> Result<(), EncodeError> {
    if schedule.robots.len() > MAX_ROBOTS {
        return Err(EncodeError::TooManyRobots {
            count: schedule.robots.len(),
        });
    }
    out.version = MESSAGE_VERSION;
    out.robot_count = schedule.robots.len() as u32;
    out.schedule_id = schedule_id;
    out.start_ns = start_ns;
    out.switch_ns = switch_ns;
    out.makespan = schedule.makespan;
    for (slot, entry) in out.robots.iter_mut().zip(&schedule.robots) {
        let robot = fleet
            .robots
            .iter()
            .find(|r| r.body.id == entry.id)
            .ok_or_else(|| EncodeError::UnknownRobot {
                robot: entry.id.clone(),
            })?;
        if entry.phases.len() > MAX_PHASES {
            return Err(EncodeError::TooManyPhases {
                robot: entry.id.clone(),
                count: entry.phases.len(),
            });
        }
        let pieces = robot.body.path.to_pieces();
        if pieces.len() > MAX_PIECES {
            return Err(EncodeError::TooManyPieces {
                robot: entry.id.clone(),
                count: pieces.len(),
            });
        }
        let id = entry.id.as_bytes();
        slot.id[..id.len()].copy_from_slice(id);
        slot.id_len = id.len() as u32;
        slot.phase_count = entry.phases.len() as u32;
        slot.piece_count = pieces.len() as u32;
        slot.length = entry.length;
        let l = robot.dynamics.limits;
        slot.limits = [l.v_max, l.a_max, l.d_max];
        for (p, phase) in slot.phases.iter_mut().zip(&entry.phases) {
            *p = PhaseMsg {
                t: phase.t,
                s: phase.s,
                v: phase.v,
                a: phase.a,
            };
        }
        for (p, piece) in slot.pieces.iter_mut().zip(&pieces) {
            *p = piece_msg(piece);
        }
    }
    Ok(())
}

/// Writes `gates` into a message [`encode_schedule`] has filled.
pub fn encode_gates(out: &mut ScheduleMsg, gates: &[Gate]) -> Result<(), EncodeError> {
    if gates.len() > MAX_GATES {
        return Err(EncodeError::TooManyGates { count: gates.len() });
    }
    out.gate_count = gates.len() as u32;
    for (slot, gate) in out.gates.iter_mut().zip(gates) {
        let (kind, other, past_s, enters, leaves) = match gate.release {
            Release::Robot { robot, past_s } => (GATE_ROBOT, robot as u32, past_s, 0.0, 0.0),
            Release::Obstacle { enters, leaves } => (GATE_OBSTACLE, 0, 0.0, enters, leaves),
        };
        *slot = GateMsg {
            kind,
            robot: gate.robot as u32,
            other,
            reserved: 0,
            stop_s: gate.stop_s,
            clear_s: gate.clear_s,
            past_s,
            enters,
            leaves,
        };
    }
    Ok(())
}

fn pose3(p: &Pose) -> [f64; 3] {
    [p.x, p.y, p.theta]
}

fn piece_msg(piece: &PieceSpec) -> PieceMsg {
    let blank = PieceMsg {
        kind: 0,
        reserved: 0,
        start: [0.0; 3],
        length: 0.0,
        k0: 0.0,
        k1: 0.0,
        end: [0.0; 3],
        dtheta: 0.0,
    };
    match *piece {
        PieceSpec::Line { start, length } => PieceMsg {
            kind: PieceKind::Line as u32,
            start: pose3(&start),
            length,
            ..blank
        },
        PieceSpec::Arc {
            start,
            kappa,
            length,
        } => PieceMsg {
            kind: PieceKind::Arc as u32,
            start: pose3(&start),
            length,
            k0: kappa,
            ..blank
        },
        PieceSpec::Clothoid {
            start,
            k0,
            k1,
            length,
        } => PieceMsg {
            kind: PieceKind::Clothoid as u32,
            start: pose3(&start),
            length,
            k0,
            k1,
            ..blank
        },
        PieceSpec::PoseLerp { from, to, dtheta } => PieceMsg {
            kind: PieceKind::PoseLerp as u32,
            start: pose3(&from),
            end: pose3(&to),
            dtheta,
            ..blank
        },
    }
}

/// What is wrong with one robot's part of a received schedule.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RobotDecodeError {
    /// The id is empty, too long or not UTF-8.
    #[error("id is not 1 to {MAX_ID_BYTES} bytes of UTF-8")]
    BadId,
    /// A count exceeds its array.
    #[error("{field} = {count} exceeds the capacity {capacity}")]
    CountOverflow {
        /// `phase_count` or `piece_count`.
        field: &'static str,
        /// The count.
        count: u32,
        /// The array's capacity.
        capacity: usize,
    },
    /// A limit is not a finite positive number.
    #[error("limits must be finite and > 0, got {limits:?}")]
    BadLimits {
        /// The limits.
        limits: [f64; 3],
    },
    /// An unknown piece kind.
    #[error("pieces[{index}] has unknown kind {kind}")]
    BadPieceKind {
        /// Piece index.
        index: usize,
        /// The kind code.
        kind: u32,
    },
    /// The path does not rebuild.
    #[error("path: {0}")]
    Path(#[from] PathError),
    /// The stated length differs from the path's.
    #[error("length {stated} m differs from the path's {path} m")]
    Length {
        /// Stated.
        stated: f64,
        /// From the pieces.
        path: f64,
    },
    /// The phases break `shared/FORMATS.md` (continuity, limits, monotone time, arrival).
    #[error("phases: {0}")]
    Profile(#[from] ProfileError),
}

/// Why a received schedule is rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecodeError {
    /// Another message version.
    #[error("message version {found}, expected {MESSAGE_VERSION}")]
    Version {
        /// Version found.
        found: u32,
    },
    /// `robot_count` exceeds the array.
    #[error("robot_count {count} exceeds the capacity {MAX_ROBOTS}")]
    TooManyRobots {
        /// The count.
        count: u32,
    },
    /// `makespan` is not a finite non-negative number.
    #[error("makespan {0} is not a finite number >= 0")]
    BadMakespan(f64),
    /// More gates than the message holds.
    #[error("gate_count {count} exceeds the capacity of {MAX_GATES}")]
    TooManyGates {
        /// The stated count.
        count: u32,
    },
    /// A gate of unknown kind.
    #[error("gates[{index}].kind = {kind} is not a gate kind")]
    BadGateKind {
        /// Gate index.
        index: usize,
        /// The kind code.
        kind: u32,
    },
    /// A gate does not fit its schedule.
    #[error(transparent)]
    Gate(#[from] GateError),
    /// Two robots share an id.
    #[error("robot id {0:?} appears twice")]
    DuplicateRobot(String),
    /// One robot's entry is invalid.
    #[error("robots[{index}]: {error}")]
    Robot {
        /// Entry index.
        index: usize,
        /// What is wrong.
        error: RobotDecodeError,
    },
}

/// One robot of a validated schedule.
#[derive(Debug, Clone)]
pub struct DecodedRobot {
    /// Id.
    pub id: String,
    /// Limits.
    pub limits: Limits,
    /// Validated motion.
    pub profile: Profile,
    /// Rebuilt path.
    pub path: Path,
}

/// A validated schedule.
#[derive(Debug, Clone)]
pub struct DecodedSchedule {
    /// Schedule id.
    pub schedule_id: u64,
    /// Monotonic time (ns) of schedule time 0.
    pub start_ns: u64,
    /// Monotonic time (ns) from which it replaces the running schedule (0: from the start).
    pub switch_ns: u64,
    /// Makespan, s.
    pub makespan: f64,
    /// The robots, in message order.
    pub robots: Vec<DecodedRobot>,
    /// Its gates (robot indices into `robots`).
    pub gates: Vec<Gate>,
    /// Whether every robot's clock restarts at the fleet's at its take-over
    /// ([`SCHEDULE_RESETS_CLOCKS`]).
    pub resets_clocks: bool,
}

/// Validates a received message completely: version, counts, ids, limits, path pieces,
/// lengths and every phase rule of `shared/FORMATS.md`.
pub fn decode_schedule(msg: &ScheduleMsg) -> Result<DecodedSchedule, DecodeError> {
    if msg.version != MESSAGE_VERSION {
        return Err(DecodeError::Version { found: msg.version });
    }
    if msg.robot_count as usize > MAX_ROBOTS {
        return Err(DecodeError::TooManyRobots {
            count: msg.robot_count,
        });
    }
    if !(msg.makespan.is_finite() && msg.makespan >= 0.0) {
        return Err(DecodeError::BadMakespan(msg.makespan));
    }
    let mut robots: Vec<DecodedRobot> = Vec::with_capacity(msg.robot_count as usize);
    for (index, r) in msg.robots[..msg.robot_count as usize].iter().enumerate() {
        let robot = decode_robot(r).map_err(|error| DecodeError::Robot { index, error })?;
        if robots.iter().any(|o| o.id == robot.id) {
            return Err(DecodeError::DuplicateRobot(robot.id));
        }
        robots.push(robot);
    }
    let gates = decode_gates(msg, &robots)?;
    Ok(DecodedSchedule {
        schedule_id: msg.schedule_id,
        start_ns: msg.start_ns,
        switch_ns: msg.switch_ns,
        makespan: msg.makespan,
        robots,
        gates,
        resets_clocks: msg.flags & SCHEDULE_RESETS_CLOCKS != 0,
    })
}

fn decode_gates(msg: &ScheduleMsg, robots: &[DecodedRobot]) -> Result<Vec<Gate>, DecodeError> {
    if msg.gate_count as usize > MAX_GATES {
        return Err(DecodeError::TooManyGates {
            count: msg.gate_count,
        });
    }
    let lengths: Vec<f64> = robots.iter().map(|r| r.path.length()).collect();
    msg.gates[..msg.gate_count as usize]
        .iter()
        .enumerate()
        .map(|(index, g)| {
            let release = match g.kind {
                GATE_ROBOT => Release::Robot {
                    robot: g.other as usize,
                    past_s: g.past_s,
                },
                GATE_OBSTACLE => Release::Obstacle {
                    enters: g.enters,
                    leaves: g.leaves,
                },
                kind => return Err(DecodeError::BadGateKind { index, kind }),
            };
            let gate = Gate {
                robot: g.robot as usize,
                stop_s: g.stop_s,
                clear_s: g.clear_s,
                release,
            };
            gate.validate(index, &lengths)?;
            Ok(gate)
        })
        .collect()
}

fn decode_robot(r: &super::messages::RobotPlanMsg) -> Result<DecodedRobot, RobotDecodeError> {
    let id_len = r.id_len as usize;
    if id_len == 0 || id_len > MAX_ID_BYTES {
        return Err(RobotDecodeError::BadId);
    }
    let id = std::str::from_utf8(&r.id[..id_len])
        .map_err(|_| RobotDecodeError::BadId)?
        .to_string();
    for (field, count, capacity) in [
        ("phase_count", r.phase_count, MAX_PHASES),
        ("piece_count", r.piece_count, MAX_PIECES),
    ] {
        if count as usize > capacity {
            return Err(RobotDecodeError::CountOverflow {
                field,
                count,
                capacity,
            });
        }
    }
    let [v_max, a_max, d_max] = r.limits;
    if !r.limits.iter().all(|x| x.is_finite() && *x > 0.0) {
        return Err(RobotDecodeError::BadLimits { limits: r.limits });
    }
    let limits = Limits {
        v_max,
        a_max,
        d_max,
    };
    let specs = r.pieces[..r.piece_count as usize]
        .iter()
        .enumerate()
        .map(|(index, p)| {
            let start = Pose::new(p.start[0], p.start[1], p.start[2]);
            Ok(match p.kind {
                k if k == PieceKind::Line as u32 => PieceSpec::Line {
                    start,
                    length: p.length,
                },
                k if k == PieceKind::Arc as u32 => PieceSpec::Arc {
                    start,
                    kappa: p.k0,
                    length: p.length,
                },
                k if k == PieceKind::Clothoid as u32 => PieceSpec::Clothoid {
                    start,
                    k0: p.k0,
                    k1: p.k1,
                    length: p.length,
                },
                k if k == PieceKind::PoseLerp as u32 => PieceSpec::PoseLerp {
                    from: start,
                    to: Pose::new(p.end[0], p.end[1], p.end[2]),
                    dtheta: p.dtheta,
                },
                kind => return Err(RobotDecodeError::BadPieceKind { index, kind }),
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let path = Path::from_pieces(&specs)?;
    if !((r.length - path.length()).abs() <= 1e-6 * (1.0 + path.length())) {
        return Err(RobotDecodeError::Length {
            stated: r.length,
            path: path.length(),
        });
    }
    let phases = r.phases[..r.phase_count as usize]
        .iter()
        .map(|p| Phase {
            t: p.t,
            s: p.s,
            v: p.v,
            a: p.a,
        })
        .collect();
    let profile = Profile::new(phases, path.length(), Some(&limits))?;
    Ok(DecodedRobot {
        id,
        limits,
        profile,
        path,
    })
}

//! The requesting side of hot replanning: what `kinofleet-planner replan` and tests use.

use iceoryx2::prelude::*;
use kinofleet_shared::ipc::replan::{
    DecodedChange, REPLAN_ACCEPTED, ReplanEncodeError, ReplanResponseMsg, ReplanStage,
    encode_replan,
};
use kinofleet_shared::ipc::services::replan_service;
use kinofleet_shared::ipc::services::{executor_status_service, planner_status_service};
use kinofleet_shared::ipc::zeroed::{PublishError, request_in_place};
use kinofleet_shared::ipc::{
    ExecutorStatusMsg, IpcSetupError, PlannerStatusMsg, REFUSAL_GIVEN_UP, REFUSAL_NOTHING_TO_REDO,
    REFUSAL_REPLANNED, ServiceNames, refusal_reason,
};
use std::time::{Duration, Instant};

/// Why a replan request got no answer.
#[derive(Debug, thiserror::Error)]
pub enum RequestError {
    /// The changes do not fit a request.
    #[error("{0}")]
    Encode(#[from] ReplanEncodeError),
    /// iceoryx2 could not set up the client.
    #[error("iceoryx2: {0}")]
    Ipc(#[from] IpcSetupError),
    /// iceoryx2 could not send the request.
    #[error("iceoryx2: {0}")]
    Send(PublishError<ReplanEncodeError>),
    /// iceoryx2 could not receive the answer.
    #[error("iceoryx2: cannot receive the answer: {0}")]
    Receive(#[from] iceoryx2::port::ReceiveError),
    /// A termination signal arrived while waiting.
    #[error("interrupted while waiting for the answer")]
    Interrupted,
    /// No planner serves the prefix.
    #[error("no planner answers on {0} (is `kinofleet-planner serve` running with this --prefix?)")]
    NoPlanner(String),
    /// No answer in time.
    #[error("no answer within {0:?}")]
    Timeout(Duration),
}

/// Sends `changes` to the planner serving `names` and waits up to `timeout` for its answer.
pub fn request_replan(
    names: &ServiceNames,
    changes: &[DecodedChange],
    timeout: Duration,
) -> Result<ReplanResponseMsg, RequestError> {
    set_log_level_from_env_or(LogLevel::Error);
    let node = kinofleet_shared::ipc::open_node()?;
    let service = replan_service(&node, names).map_err(IpcSetupError::from)?;
    let client = service
        .client_builder()
        .create()
        .map_err(IpcSetupError::from)?;
    let began = Instant::now();
    // The planner's server may still be connecting: wait for it before sending.
    while service.dynamic_config().number_of_servers() == 0 {
        if began.elapsed() >= timeout {
            return Err(RequestError::NoPlanner(names.replan()));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let request_id = began.elapsed().as_nanos() as u64 ^ u64::from(std::process::id());
    let pending = request_in_place(&client, |msg| encode_replan(msg, request_id, changes))
        .map_err(|e| match e {
            PublishError::Fill(e) => RequestError::Encode(e),
            other => RequestError::Send(other),
        })?;
    loop {
        if let Some(answer) = pending.receive()? {
            return Ok(*answer);
        }
        if began.elapsed() >= timeout {
            return Err(RequestError::Timeout(timeout));
        }
        if node.wait(Duration::from_millis(1)).is_err() {
            return Err(RequestError::Interrupted);
        }
    }
}

/// What became of an accepted replan at the executor.
#[derive(Debug, Clone, PartialEq)]
pub enum Takeover {
    /// The schedule `schedule_id` carrying the change took over, after `refusals` earlier
    /// schedules carrying it were refused at their take-overs and planned again.
    TookOver {
        /// The schedule that runs the change.
        schedule_id: u64,
        /// Take-overs refused before it.
        refusals: u32,
    },
    /// Every schedule carrying the change was refused at its take-over (`refusals` of them,
    /// the last `schedule_id`) and the planner gave the change up: the fleet runs on without
    /// it. `reason` is the executor's, for the last refusal it reported.
    GivenUp {
        /// The last schedule refused.
        schedule_id: u64,
        /// Take-overs refused.
        refusals: u32,
        /// The executor's reason, when its status still names that schedule.
        reason: String,
    },
}

/// Why following a replan to its take-over failed.
#[derive(Debug, thiserror::Error)]
pub enum FollowError {
    /// iceoryx2 could not set up a port.
    #[error("iceoryx2: {0}")]
    Ipc(#[from] IpcSetupError),
    /// iceoryx2 could not receive a status.
    #[error("iceoryx2: cannot receive a status: {0}")]
    Receive(#[from] iceoryx2::port::ReceiveError),
    /// iceoryx2 could not ask the planner for its status.
    #[error("iceoryx2: cannot ask the planner for its status: {0}")]
    Send(String),
    /// No executor publishes its status under the prefix.
    #[error("no executor reports on {0}: nothing runs the schedule")]
    NoExecutor(String),
    /// A termination signal arrived while waiting.
    #[error("interrupted while waiting for the take-over")]
    Interrupted,
    /// Neither a take-over nor a refusal in time.
    #[error("schedule {schedule_id} neither took over nor was refused within {waited:?}")]
    Timeout {
        /// The schedule waited for.
        schedule_id: u64,
        /// How long.
        waited: Duration,
    },
}

/// How long a planner status request waits for its answer.
const PLANNER_ANSWER: Duration = Duration::from_millis(200);

/// Follows the accepted schedule `schedule_id` to its take-over: done when the executor's
/// status runs it (or a later schedule) without having refused it; when the executor refused
/// it, the planner's status says what became of its changes, and a schedule that carries them
/// again is followed in turn, until one takes over or the planner gives the change up.
///
/// When to use: after [`request_replan`] answered "accepted", to tell the operator whether the
/// change really happened (the answer comes before the take-over, which can still be refused).
pub fn follow_takeover(
    names: &ServiceNames,
    schedule_id: u64,
    timeout: Duration,
) -> Result<Takeover, FollowError> {
    set_log_level_from_env_or(LogLevel::Error);
    let node = kinofleet_shared::ipc::open_node()?;
    let executor_service = executor_status_service(&node, names).map_err(IpcSetupError::from)?;
    if executor_service.dynamic_config().number_of_publishers() == 0 {
        return Err(FollowError::NoExecutor(names.status()));
    }
    let executor = executor_service
        .subscriber_builder()
        .create()
        .map_err(IpcSetupError::from)?;
    let planner = planner_status_service(&node, names)
        .map_err(IpcSetupError::from)?
        .client_builder()
        .create()
        .map_err(IpcSetupError::from)?;
    let began = Instant::now();
    let (mut current, mut refusals) = (schedule_id, 0);
    let mut latest: Option<ExecutorStatusMsg> = None;
    loop {
        while let Some(status) = executor.receive()? {
            latest = Some(*status);
        }
        let planner_status = ask_planner(&planner)?;
        match planner_status.and_then(|p| p.refusal_of(current)) {
            Some(r) if r.outcome == REFUSAL_REPLANNED => {
                (current, refusals) = (r.replanned_as, refusals + 1);
                continue;
            }
            Some(r) if matches!(r.outcome, REFUSAL_GIVEN_UP | REFUSAL_NOTHING_TO_REDO) => {
                let reason = latest
                    .filter(|s| s.last_refused_schedule == current)
                    .map_or_else(String::new, |s| {
                        format!(
                            "{} (by {:.3})",
                            refusal_reason(s.last_refusal),
                            s.last_refusal_by
                        )
                    });
                return Ok(Takeover::GivenUp {
                    schedule_id: current,
                    refusals: refusals + 1,
                    reason,
                });
            }
            // Being planned again: wait for the planner.
            Some(_) => {}
            None => {
                if let Some(s) = latest
                    && s.schedule_id >= current
                    && s.last_refused_schedule != current
                {
                    return Ok(Takeover::TookOver {
                        schedule_id: current,
                        refusals,
                    });
                }
            }
        }
        if began.elapsed() >= timeout {
            return Err(FollowError::Timeout {
                schedule_id: current,
                waited: timeout,
            });
        }
        if node.wait(Duration::from_millis(10)).is_err() {
            return Err(FollowError::Interrupted);
        }
    }
}

/// The planner's status, or `None` when no planner answers in time.
fn ask_planner(
    client: &iceoryx2::port::client::Client<ipc::Service, u64, (), PlannerStatusMsg, ()>,
) -> Result<Option<PlannerStatusMsg>, FollowError> {
    let pending = client
        .send_copy(0)
        .map_err(|e| FollowError::Send(e.to_string()))?;
    let asked = Instant::now();
    while asked.elapsed() < PLANNER_ANSWER {
        if let Some(answer) = pending.receive()? {
            return Ok(Some(*answer));
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    Ok(None)
}

/// One line describing what became of an accepted replan at the executor.
pub fn describe_takeover(takeover: &Takeover) -> String {
    match takeover {
        Takeover::TookOver {
            schedule_id,
            refusals: 0,
        } => format!("took over: schedule {schedule_id} runs"),
        Takeover::TookOver {
            schedule_id,
            refusals,
        } => format!(
            "took over: schedule {schedule_id} runs the change, after the executor refused {refusals} earlier take-over(s) of it and the planner planned it again"
        ),
        Takeover::GivenUp {
            schedule_id,
            refusals,
            reason,
        } => format!(
            "not executed: the executor refused the change at {refusals} take-over(s) (last schedule {schedule_id}{}) and the planner gave it up; the fleet runs on without it",
            if reason.is_empty() {
                String::new()
            } else {
                format!(": {reason}")
            }
        ),
    }
}

/// One line describing an answer: outcome, switch, makespan, stage times.
pub fn describe_answer(answer: &ReplanResponseMsg) -> String {
    let ms = |stage: ReplanStage| answer.stage_ns[stage as usize] as f64 / 1e6;
    if answer.outcome == REPLAN_ACCEPTED {
        format!(
            "replan accepted: schedule {} takes over at t = {:.3} s (monotonic {} ns), makespan {:.3} s; {} request(s) merged; zones {} reused, {} recomputed; prepare {:.1} ms, zones {:.1} ms, order {:.1} ms, profiles {:.1} ms, check {:.1} ms, publish {:.1} ms, total {:.1} ms{}",
            answer.schedule_id,
            answer.switch_time,
            answer.switch_ns,
            answer.makespan,
            answer.merged,
            answer.zones_reused,
            answer.zones_recomputed,
            ms(ReplanStage::Prepare),
            ms(ReplanStage::Zones),
            ms(ReplanStage::Order),
            ms(ReplanStage::Synthesis),
            ms(ReplanStage::Check),
            ms(ReplanStage::Publish),
            ms(ReplanStage::Total),
            match answer.reason() {
                "" => String::new(),
                note => format!("; {note}"),
            }
        )
    } else {
        format!(
            "replan refused: {} (the running schedule continues, makespan {:.3} s)",
            answer.reason(),
            answer.makespan
        )
    }
}

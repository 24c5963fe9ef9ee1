//! The requesting side of hot replanning: what `kinofleet-planner replan` and tests use.

use iceoryx2::prelude::*;
use kinofleet_shared::ipc::IpcSetupError;
use kinofleet_shared::ipc::ServiceNames;
use kinofleet_shared::ipc::replan::{
    DecodedChange, REPLAN_ACCEPTED, ReplanEncodeError, ReplanResponseMsg, ReplanStage,
    encode_replan,
};
use kinofleet_shared::ipc::services::replan_service;
use kinofleet_shared::ipc::zeroed::{PublishError, request_in_place};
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

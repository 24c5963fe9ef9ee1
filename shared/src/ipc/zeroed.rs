//! In-place initialisation of shared-memory messages. The only `unsafe` code of the shared
//! crate lives here, fenced by the [`Zeroable`] marker trait.

#![allow(unsafe_code)]

use super::messages::{
    ExecutorStatusMsg, GateMsg, PhaseMsg, PieceMsg, RobotPlanMsg, ScheduleMsg, SetpointMsg,
    StateMsg,
};
use super::replan::{PathChangeMsg, ReplanRequestMsg, ReplanResponseMsg};
use core::mem::MaybeUninit;

/// Types whose all-zero bit pattern is a valid value.
///
/// # Safety
/// Implement only for `#[repr(C)]` types built solely from integers, floats, and arrays or
/// structs of such (no references, no `bool`, no enums, no padding-sensitive invariants).
pub unsafe trait Zeroable: Sized {}

/// Initialises `slot` to all zeros in place, without building the value on the stack, and
/// returns it.
pub fn zeroed_in_place<T: Zeroable>(slot: &mut MaybeUninit<T>) -> &mut T {
    // SAFETY: `write_bytes` initialises all `size_of::<T>()` bytes of the slot, and `T:
    // Zeroable` guarantees that all-zero bytes are a valid `T`.
    unsafe {
        slot.as_mut_ptr().write_bytes(0, 1);
        slot.assume_init_mut()
    }
}

/// Loans a sample from `publisher`, zero-initialises it in place, lets `fill` write the
/// message, and sends it. Nothing of the (possibly megabyte-sized) message touches the stack.
pub fn publish_in_place<T, E>(
    publisher: &iceoryx2::port::publisher::Publisher<iceoryx2::service::ipc::Service, T, ()>,
    fill: impl FnOnce(&mut T) -> Result<(), E>,
) -> Result<(), PublishError<E>>
where
    T: Zeroable + iceoryx2::prelude::ZeroCopySend + core::fmt::Debug + 'static,
{
    let mut sample = publisher.loan_uninit().map_err(PublishError::Loan)?;
    fill(zeroed_in_place(sample.payload_mut())).map_err(PublishError::Fill)?;
    // SAFETY: `zeroed_in_place` initialised every byte of the payload above, and `fill` only
    // wrote valid values through a `&mut T`.
    let sample = unsafe { sample.assume_init() };
    sample.send().map_err(PublishError::Send)?;
    Ok(())
}

/// Loans a request from `client`, zero-initialises it in place, lets `fill` write it, and
/// sends it; returns the pending response.
pub fn request_in_place<T, R, E>(
    client: &iceoryx2::port::client::Client<iceoryx2::service::ipc::Service, T, (), R, ()>,
    fill: impl FnOnce(&mut T) -> Result<(), E>,
) -> Result<
    iceoryx2::pending_response::PendingResponse<iceoryx2::service::ipc::Service, T, (), R, ()>,
    PublishError<E>,
>
where
    T: Zeroable + iceoryx2::prelude::ZeroCopySend + core::fmt::Debug + 'static,
    R: iceoryx2::prelude::ZeroCopySend + core::fmt::Debug + 'static,
{
    let mut request = client.loan_uninit().map_err(PublishError::Loan)?;
    fill(zeroed_in_place(request.payload_mut())).map_err(PublishError::Fill)?;
    // SAFETY: `zeroed_in_place` initialised every byte of the payload above, and `fill` only
    // wrote valid values through a `&mut T`.
    let request = unsafe { request.assume_init() };
    request.send().map_err(PublishError::Request)
}

/// Why [`publish_in_place`] or [`request_in_place`] failed.
#[derive(Debug, thiserror::Error)]
pub enum PublishError<E> {
    /// No sample could be loaned (all in flight, or the service is gone): worth a retry.
    #[error("cannot loan a sample: {0}")]
    Loan(#[source] iceoryx2::port::LoanError),
    /// The message could not be filled (it does not fit the message): not worth a retry.
    #[error("cannot fill the message: {0}")]
    Fill(E),
    /// The sample could not be sent.
    #[error("cannot send the sample: {0}")]
    Send(#[source] iceoryx2::port::SendError),
    /// The request could not be sent.
    #[error("cannot send the request: {0}")]
    Request(#[source] iceoryx2::port::client::RequestSendError),
}

// SAFETY: all of these are #[repr(C)] and made only of integers, floats and arrays or structs
// of them, so all-zero bytes are a valid value.
unsafe impl Zeroable for PhaseMsg {}
// SAFETY: as above.
unsafe impl Zeroable for PieceMsg {}
// SAFETY: as above.
unsafe impl Zeroable for GateMsg {}
// SAFETY: as above.
unsafe impl Zeroable for RobotPlanMsg {}
// SAFETY: as above.
unsafe impl Zeroable for ScheduleMsg {}
// SAFETY: as above.
unsafe impl Zeroable for SetpointMsg {}
// SAFETY: as above.
unsafe impl Zeroable for StateMsg {}
// SAFETY: as above.
unsafe impl Zeroable for ExecutorStatusMsg {}
// SAFETY: as above.
unsafe impl Zeroable for PathChangeMsg {}
// SAFETY: as above.
unsafe impl Zeroable for ReplanRequestMsg {}
// SAFETY: as above.
unsafe impl Zeroable for ReplanResponseMsg {}

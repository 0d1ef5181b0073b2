//! Waiting takes on subscriptions: the next sample of one within a
//! timeout, or of whichever of two comes first. A sample already waiting
//! is taken at once, without an executor round trip.

use ros2_client::Subscription;
use std::time::Duration;

/// Waits up to `timeout` for the next sample of `sub`: `None` on timeout,
/// `Some(Err)` for a sample that could not be decoded (the caller counts
/// and drops it).
pub fn take_timeout<M: 'static + serde::de::DeserializeOwned>(
    sub: &Subscription<M>,
    timeout: Duration,
) -> Option<ros2_client::ReadResult<(M, ros2_client::MessageInfo)>> {
    // A sample already waiting costs no executor round trip.
    match sub.take() {
        Ok(Some(x)) => return Some(Ok(x)),
        Err(e) => return Some(Err(e)),
        Ok(None) => {}
    }
    smol::block_on(smol::future::or(
        async { Some(sub.async_take().await) },
        async {
            smol::Timer::after(timeout).await;
            None
        },
    ))
}

/// A sample from one of two subscriptions.
pub enum Either<A, B> {
    First(A),
    Second(B),
}

/// Waits up to `timeout` for the next sample of either subscription, so a
/// node that must react to both (the aimer: goals and states) wakes for
/// whichever comes first.
pub fn take_either<A, B>(
    a: &Subscription<A>,
    b: &Subscription<B>,
    timeout: Duration,
) -> Option<Either<ros2_client::ReadResult<A>, ros2_client::ReadResult<B>>>
where
    A: 'static + serde::de::DeserializeOwned,
    B: 'static + serde::de::DeserializeOwned,
{
    match a.take() {
        Ok(Some((x, _))) => return Some(Either::First(Ok(x))),
        Err(e) => return Some(Either::First(Err(e))),
        Ok(None) => {}
    }
    match b.take() {
        Ok(Some((x, _))) => return Some(Either::Second(Ok(x))),
        Err(e) => return Some(Either::Second(Err(e))),
        Ok(None) => {}
    }
    smol::block_on(smol::future::or(
        smol::future::or(
            async { Some(Either::First(a.async_take().await.map(|(x, _)| x))) },
            async { Some(Either::Second(b.async_take().await.map(|(x, _)| x))) },
        ),
        async {
            smol::Timer::after(timeout).await;
            None
        },
    ))
}

//! A value handed from a wgpu callback to a future: `map_async` answers through a callback,
//! which native wgpu calls inside `device.poll` and the browser calls from its event loop, so
//! the async readback awaits the answer instead of blocking on a channel.

use std::future::Future;
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll, Waker};

struct Slot<T> {
    value: Option<T>,
    waker: Option<Waker>,
    /// The sender was dropped without sending (the callback will never come).
    dropped: bool,
}

/// The callback's half: [`Sender::send`] once.
pub(crate) struct Sender<T>(Arc<Mutex<Slot<T>>>);

/// The future's half: ready with `Some(value)` once sent, `None` if the sender was dropped
/// unsent.
pub(crate) struct Receiver<T>(Arc<Mutex<Slot<T>>>);

/// A sender and the receiver it hands its one value to.
pub(crate) fn handoff<T>() -> (Sender<T>, Receiver<T>) {
    let slot = Arc::new(Mutex::new(Slot {
        value: None,
        waker: None,
        dropped: false,
    }));
    (Sender(slot.clone()), Receiver(slot))
}

impl<T> Sender<T> {
    pub(crate) fn send(self, value: T) {
        if let Ok(mut slot) = self.0.lock() {
            slot.value = Some(value);
        }
        // Drop wakes the receiver.
    }
}

impl<T> Drop for Sender<T> {
    fn drop(&mut self) {
        if let Ok(mut slot) = self.0.lock() {
            slot.dropped = true;
            if let Some(w) = slot.waker.take() {
                w.wake();
            }
        }
    }
}

impl<T> Receiver<T> {
    /// Whether the value was sent, or the sender dropped (a poll would be ready). Native
    /// only: the web never waits but in the browser.
    #[cfg(not(target_arch = "wasm32"))]
    pub(crate) fn is_answered(&self) -> bool {
        self.0
            .lock()
            .map_or(true, |slot| slot.value.is_some() || slot.dropped)
    }
}

impl<T> Future for Receiver<T> {
    type Output = Option<T>;

    fn poll(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Option<T>> {
        let Ok(mut slot) = self.0.lock() else {
            return Poll::Ready(None);
        };
        if let Some(v) = slot.value.take() {
            return Poll::Ready(Some(v));
        }
        if slot.dropped {
            return Poll::Ready(None);
        }
        slot.waker = Some(cx.waker().clone());
        Poll::Pending
    }
}

#[cfg(all(test, not(target_arch = "wasm32")))]
mod tests {
    use super::*;

    #[test]
    fn a_sent_value_arrives_and_a_dropped_sender_ends_the_wait() {
        let (tx, rx) = handoff();
        let waiter = std::thread::spawn(move || pollster::block_on(rx));
        std::thread::sleep(std::time::Duration::from_millis(20));
        tx.send(7u32);
        assert_eq!(waiter.join().unwrap(), Some(7));
        let (tx, rx) = handoff::<u32>();
        drop(tx);
        assert_eq!(pollster::block_on(rx), None);
    }
}

//! A flag that asks running work to stop: set by whoever waits for the work, read by the
//! stepper between groups of cells (one relaxed load, nothing on the normal path).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Set once to ask the work that holds it to stop; never cleared.
#[derive(Debug, Default)]
pub struct Cancel(AtomicBool);

/// A token nobody can set: for work that always runs to its end.
pub static NEVER: Cancel = Cancel(AtomicBool::new(false));

impl Cancel {
    /// Asks the work to stop.
    pub fn cancel(&self) {
        self.0.store(true, Ordering::Relaxed);
    }

    /// True once [`Cancel::cancel`] was called.
    pub fn is_cancelled(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }
}

/// Cancels its token when dropped: held by the future that waits for the work, so that a
/// caller that goes away (request reset, deadline passed) stops the work it started.
#[derive(Debug)]
pub struct CancelOnDrop(pub Arc<Cancel>);

impl Drop for CancelOnDrop {
    fn drop(&mut self) {
        self.0.cancel();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_dropped_guard_cancels_its_token_and_never_is_never_set() {
        let token = Arc::new(Cancel::default());
        let guard = CancelOnDrop(token.clone());
        assert!(!token.is_cancelled());
        drop(guard);
        assert!(token.is_cancelled());
        assert!(!NEVER.is_cancelled());
    }
}

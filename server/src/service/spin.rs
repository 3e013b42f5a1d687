//! An opt-in latency mode (`battery-sim serve --spin-us N`): for a while after each step
//! request the network runtime keeps polling its sockets instead of sleeping in
//! `epoll_wait`, so that a control loop's next request finds a thread awake. On this VM
//! waking a sleeping core costs tens of microseconds, which is most of an idle round trip
//! (see docs/performance.md, "One-cell round trip").
//!
//! The cost is CPU: one runtime thread stays busy for the window after every request, so a
//! client stepping faster than the window keeps a core busy for as long as it runs. It is
//! bounded: with no request for the window the thread sleeps again until the next one.

use std::sync::Mutex;
use std::time::{Duration, Instant};
use tokio::sync::Notify;

/// Longest window `--spin-us` accepts.
pub const MAX_WINDOW: Duration = Duration::from_secs(1);

/// When the last step request came, and a wake-up for the spinning task.
#[derive(Debug)]
pub struct Spin {
    window: Duration,
    last_request: Mutex<Instant>,
    requested: Notify,
}

impl Spin {
    /// A spin mode that keeps polling for `window` after each request (at most
    /// [`MAX_WINDOW`]).
    pub fn new(window: Duration) -> Result<Self, String> {
        if window.is_zero() || window > MAX_WINDOW {
            return Err(format!(
                "the spin window must lie in (0, {} us], got {} us",
                MAX_WINDOW.as_micros(),
                window.as_micros()
            ));
        }
        Ok(Self {
            window,
            last_request: Mutex::new(Instant::now()),
            requested: Notify::new(),
        })
    }

    /// Records a request and wakes the spinning task if it sleeps.
    pub fn kick(&self) {
        *self.last_request.lock().unwrap_or_else(|e| e.into_inner()) = Instant::now();
        self.requested.notify_one();
    }

    fn since_last_request(&self) -> Duration {
        self.last_request
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .elapsed()
    }

    /// The spinning task, run on the network runtime until it is dropped: sleeps until a
    /// request, then yields in a loop until the window has passed without one. Each yield
    /// lets the runtime poll its sockets without a timeout (tokio polls the I/O driver
    /// before it runs a yielded task again), so the thread never parks while it spins.
    pub async fn run(&self) {
        loop {
            self.requested.notified().await;
            while self.since_last_request() < self.window {
                tokio::task::yield_now().await;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_window_must_be_positive_and_bounded() {
        assert!(Spin::new(Duration::ZERO).is_err());
        assert!(Spin::new(MAX_WINDOW + Duration::from_micros(1)).is_err());
        assert!(Spin::new(Duration::from_micros(500)).is_ok());
    }

    /// The task spins while requests come within the window and goes back to sleep after
    /// it: measured as the CPU time of the runtime's thread over a quiet stretch.
    #[test]
    fn it_spins_for_the_window_after_a_request_and_then_sleeps() {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let spin = std::sync::Arc::new(Spin::new(Duration::from_millis(100)).unwrap());
        let cpu = || {
            // The thread's own CPU time: this test's runtime runs on this thread.
            let mut t = libc::timespec {
                tv_sec: 0,
                tv_nsec: 0,
            };
            // SAFETY: a valid pointer to a timespec the call fills in.
            unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut t) };
            Duration::new(t.tv_sec as u64, t.tv_nsec as u32)
        };
        runtime.block_on(async {
            let task = {
                let spin = spin.clone();
                tokio::spawn(async move { spin.run().await })
            };
            // Asleep: no request yet.
            let before = cpu();
            tokio::time::sleep(Duration::from_millis(150)).await;
            let asleep = cpu() - before;
            // One request: about 100 ms of spinning, then asleep again.
            spin.kick();
            let before = cpu();
            tokio::time::sleep(Duration::from_millis(300)).await;
            let after_kick = cpu() - before;
            task.abort();
            // Tolerances: the sleeping stretch should cost next to nothing (timer wake-ups
            // only, well under 20 ms); the spinning one close to the window, less whatever
            // the scheduler took from this thread on a loaded 2-core machine (so at least
            // 40 of the 100 ms), and never the whole 300 ms stretch.
            assert!(asleep < Duration::from_millis(20), "asleep: {asleep:?}");
            assert!(
                after_kick > Duration::from_millis(40) && after_kick < Duration::from_millis(250),
                "after one request: {after_kick:?}"
            );
        });
    }
}

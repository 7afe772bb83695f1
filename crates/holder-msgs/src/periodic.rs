//! A named thread that does one piece of work every period until it is dropped: the sharing
//! passes of a group instance and the peer watch.

use core::time::Duration;
use std::sync::mpsc;

/// Runs its work every period on a thread of its own; dropping it stops the thread at once,
/// in the middle of its wait, and joins it.
pub(crate) struct Periodic {
    stop: Option<mpsc::Sender<()>>,
    handle: Option<std::thread::JoinHandle<()>>,
}

impl Periodic {
    /// Starts thread `name`, which runs `work` after `first` and then every `period`. A failure
    /// is printed (`holder-msgs: ` and the error) once, and again only after a success.
    pub(crate) fn start(
        name: &str,
        first: Duration,
        period: Duration,
        mut work: impl FnMut() -> Result<(), String> + Send + 'static,
    ) -> std::io::Result<Self> {
        let (stop, stopped) = mpsc::channel::<()>();
        let handle = std::thread::Builder::new()
            .name(name.into())
            .spawn(move || {
                let mut reported = false;
                let mut wait = first;
                while let Err(mpsc::RecvTimeoutError::Timeout) = stopped.recv_timeout(wait) {
                    match work() {
                        Ok(()) => reported = false,
                        Err(e) if !reported => {
                            eprintln!("holder-msgs: {e}");
                            reported = true;
                        }
                        Err(_) => {}
                    }
                    wait = period;
                }
            })?;
        Ok(Self {
            stop: Some(stop),
            handle: Some(handle),
        })
    }
}

impl Drop for Periodic {
    fn drop(&mut self) {
        // Dropping the sender wakes the thread at once.
        drop(self.stop.take());
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

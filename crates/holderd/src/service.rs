//! systemd integration (`Type=notify`): readiness once the loop can run, the service watchdog
//! fed only while the control loop makes progress, and the stop.
//!
//! Without systemd (no `NOTIFY_SOCKET`) every notification is a no-op. With `WatchdogSec=` in
//! the unit, a thread of its own (never the control thread) wakes every half watchdog interval
//! and pets the watchdog only if the loop has gone round since its last look: the loop counts
//! its iterations in an atomic (one relaxed increment a cycle; a silent robot still lets it go
//! round every 20 ms on its wait's timeout), so a loop that hangs (a deadlock, a stuck system
//! call) stops the pets and systemd kills and restarts the service, while the robot's own
//! command timeout holds and then brakes the arm meanwhile.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use sd_notify::NotifyState;

/// The loop's progress, as the watchdog reads it.
#[derive(Clone, Debug, Default)]
pub struct Progress(Arc<AtomicU64>);

impl Progress {
    /// One more iteration of the loop (called by the control thread: one relaxed increment).
    pub fn beat(&self) {
        self.0.fetch_add(1, Ordering::Relaxed);
    }

    fn read(&self) -> u64 {
        self.0.load(Ordering::Relaxed)
    }
}

/// The service's side of systemd while the daemon runs; dropping it stops the watchdog thread.
#[derive(Debug)]
pub struct Service {
    stop: Arc<AtomicBool>,
    watchdog: Option<JoinHandle<()>>,
}

impl Service {
    /// Tells systemd the service is ready and, when the unit has a watchdog, starts feeding it
    /// from `progress`.
    pub fn ready(progress: &Progress) -> Service {
        notify(&[NotifyState::Ready, NotifyState::Status("holding the loop")]);
        let stop = Arc::new(AtomicBool::new(false));
        let watchdog = sd_notify::watchdog_enabled().and_then(|interval| {
            let (stop, progress) = (stop.clone(), progress.clone());
            std::thread::Builder::new()
                .name("sd-watchdog".into())
                .spawn(move || {
                    feed(interval / 2, &progress, &stop, || {
                        notify(&[NotifyState::Watchdog])
                    })
                })
                .map_err(|e| eprintln!("holderd: warning: no systemd watchdog thread: {e}"))
                .ok()
        });
        Service { stop, watchdog }
    }

    /// Tells systemd the service is stopping.
    pub fn stopping(&self) {
        notify(&[NotifyState::Stopping]);
    }
}

impl Drop for Service {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.watchdog.take() {
            let _ = t.join();
        }
    }
}

/// Pets the watchdog (`pet`) every `period` while `progress` moves, until `stop`.
fn feed(period: Duration, progress: &Progress, stop: &AtomicBool, mut pet: impl FnMut()) {
    let mut seen = progress.read();
    let mut stalled = false;
    // Short sleeps, so that a stop is not kept waiting for a whole period.
    let step = period.min(Duration::from_millis(50));
    let mut slept = Duration::ZERO;
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(step);
        slept += step;
        if slept < period {
            continue;
        }
        slept = Duration::ZERO;
        let now = progress.read();
        if now != seen {
            pet();
            stalled = false;
        } else if !stalled {
            eprintln!("holderd: the control loop has stalled: the systemd watchdog is not fed");
            stalled = true;
        }
        seen = now;
    }
}

fn notify(state: &[NotifyState]) {
    if let Err(e) = sd_notify::notify(state) {
        eprintln!("holderd: warning: systemd notification failed: {e}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Pets counted over `run` with the loop beating every `beat` (or never).
    fn pets(beat: Option<Duration>, run: Duration) -> u32 {
        let progress = Progress::default();
        let stop = Arc::new(AtomicBool::new(false));
        let beating = beat.map(|every| {
            let (progress, stop) = (progress.clone(), stop.clone());
            std::thread::spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    progress.beat();
                    std::thread::sleep(every);
                }
            })
        });
        let count = Arc::new(AtomicU64::new(0));
        let feeder = {
            let (progress, stop, count) = (progress.clone(), stop.clone(), count.clone());
            std::thread::spawn(move || {
                feed(Duration::from_millis(40), &progress, &stop, || {
                    count.fetch_add(1, Ordering::Relaxed);
                })
            })
        };
        std::thread::sleep(run);
        stop.store(true, Ordering::Relaxed);
        feeder.join().unwrap();
        if let Some(b) = beating {
            b.join().unwrap();
        }
        count.load(Ordering::Relaxed) as u32
    }

    #[test]
    fn the_watchdog_is_fed_while_the_loop_goes_round_and_starves_when_it_stalls() {
        let fed = pets(Some(Duration::from_millis(1)), Duration::from_millis(400));
        assert!(fed >= 5, "fed {fed} times in 0.4 s at a 40 ms period");
        assert_eq!(pets(None, Duration::from_millis(400)), 0, "a stalled loop");
    }
}

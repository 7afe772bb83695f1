//! Real-time settings of the control thread: SCHED_FIFO priority, CPU affinity and locked
//! memory. Each is applied only when configured; when the system refuses (no CAP_SYS_NICE, no
//! RLIMIT_MEMLOCK), the daemon says so in a warning and runs on with normal scheduling.

use crate::config::RealtimeConfig;

/// What was applied, for the start-up log.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Applied {
    /// SCHED_FIFO priority in force (0 = normal scheduling).
    pub priority: i32,
    /// The CPU the thread is pinned to.
    pub cpu: Option<usize>,
    /// Whether all memory is locked.
    pub mlockall: bool,
}

/// Apply the configured settings to the calling thread (and the process, for mlockall).
pub fn apply(cfg: &RealtimeConfig) -> Applied {
    let mut applied = Applied::default();
    if let Some(cpu) = cfg.cpu {
        // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET writes inside it; the call
        // reads `size_of::<cpu_set_t>()` bytes of it.
        let ok = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
        };
        if ok {
            applied.cpu = Some(cpu);
        } else {
            eprintln!(
                "holderd: warning: cannot pin the control thread to CPU {cpu}: {}",
                std::io::Error::last_os_error()
            );
        }
    }
    if cfg.priority > 0 {
        let param = libc::sched_param {
            sched_priority: cfg.priority,
        };
        // SAFETY: `param` is a valid sched_param for the duration of the call.
        let ok = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0 };
        if ok {
            applied.priority = cfg.priority;
        } else {
            eprintln!(
                "holderd: warning: SCHED_FIFO priority {} refused ({}); grant CAP_SYS_NICE or set LimitRTPRIO in the systemd unit",
                cfg.priority,
                std::io::Error::last_os_error()
            );
        }
    }
    if cfg.mlockall {
        // SAFETY: mlockall takes flags only.
        let ok = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) == 0 };
        if ok {
            applied.mlockall = true;
        } else {
            eprintln!(
                "holderd: warning: mlockall refused ({}); raise RLIMIT_MEMLOCK (LimitMEMLOCK=infinity in the unit)",
                std::io::Error::last_os_error()
            );
        }
    }
    applied
}

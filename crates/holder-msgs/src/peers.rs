//! Whether the peer processes live, from iceoryx2's node list, watched from a thread of its own.
//!
//! Listing an instance's nodes reads a file per node and parses its description: on a small
//! machine a few hundred microseconds per listing. A control loop that lists them itself, even
//! between two cycles, is late for the sample that arrives meanwhile; so [`PeerWatch`] lists
//! them on its own thread and the loop only reads what the last listing found.

use core::time::Duration;
use std::sync::Arc;
use std::sync::atomic::{AtomicU8, AtomicU64, Ordering};

use iceoryx2::config::Config;
use iceoryx2::node::{NodeState, NodeView};
use iceoryx2::prelude::*;

use crate::ipc::{IpcError, PeerState, cleanup_dead_nodes_in};
use crate::periodic::Periodic;

/// The state of each name in `names`, from one listing of the instance's nodes.
pub(crate) fn peer_states_in(
    config: &Config,
    names: &[impl AsRef<str>],
) -> Result<Vec<PeerState>, IpcError> {
    // Per name: [a live node of that name seen, a dead one seen].
    let mut seen = vec![[false; 2]; names.len()];
    let mut mark = |view: &dyn Named, dead: bool| {
        if let Some(name) = view.name() {
            for (n, s) in names.iter().zip(seen.iter_mut()) {
                if n.as_ref() == name {
                    s[usize::from(dead)] = true;
                }
            }
        }
    };
    Node::<ipc::Service>::list(config, |state| {
        match &state {
            NodeState::Alive(view) => mark(view, false),
            NodeState::Dead(view) => mark(view, true),
            _ => {}
        }
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::NodeList {
        reason: format!("{e:?}"),
    })?;
    Ok(seen
        .into_iter()
        .map(|s| match s {
            [true, _] => PeerState::Alive,
            [false, true] => PeerState::Dead,
            [false, false] => PeerState::Absent,
        })
        .collect())
}

/// The process ids of the live nodes named `name` other than the node `own`, from one listing.
pub(crate) fn other_live_pids_in(
    config: &Config,
    name: &str,
    own: &iceoryx2::identifiers::UniqueNodeId,
) -> Result<Vec<u32>, IpcError> {
    let mut pids = Vec::new();
    Node::<ipc::Service>::list(config, |state| {
        if let NodeState::Alive(view) = &state
            && view.name() == Some(name)
            && view.id() != own
        {
            // A node whose creator cannot be read back still counts, as process 0.
            let pid = view
                .id()
                .pid::<ipc::Service>()
                .map_or(0, |p| p.value() as u32);
            pids.push(pid);
        }
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::NodeList {
        reason: format!("{e:?}"),
    })?;
    Ok(pids)
}

/// A node view's name, whatever the view's kind (alive or dead).
trait Named {
    fn name(&self) -> Option<&str>;
}

impl<V: NodeView> Named for V {
    fn name(&self) -> Option<&str> {
        self.details().as_ref().map(|d| d.name().as_str())
    }
}

/// The peers named at its start, watched by a thread that lists the instance's nodes every
/// period; dropping it stops the thread.
///
/// For each name it keeps the state the last listing found and how many listings found a dead
/// node of that name. The watch removes the stale resources of the dead nodes it finds (all of
/// them, as [`crate::Ipc::cleanup_dead_nodes`] does), so a peer that died is counted by one
/// listing, or by more only while its resources cannot be removed.
pub struct PeerWatch {
    shared: Arc<Watched>,
    // Stops the watching thread when the watch is dropped.
    _thread: Periodic,
}

struct Watched {
    /// [`PeerState`] codes (`STATE_*`), one per name.
    states: Vec<AtomicU8>,
    deaths: Vec<AtomicU64>,
    listings: AtomicU64,
}

const STATE_UNKNOWN: u8 = 0;
const STATE_ALIVE: u8 = 1;
const STATE_DEAD: u8 = 2;
const STATE_ABSENT: u8 = 3;

impl PeerWatch {
    /// Starts the watch of `names` in the instance of `config`, the first listing at once.
    pub(crate) fn start(
        config: Config,
        names: &[&str],
        period: Duration,
    ) -> Result<Self, IpcError> {
        let names: Vec<String> = names.iter().map(|n| n.to_string()).collect();
        let shared = Arc::new(Watched {
            states: names.iter().map(|_| AtomicU8::new(STATE_UNKNOWN)).collect(),
            deaths: names.iter().map(|_| AtomicU64::new(0)).collect(),
            listings: AtomicU64::new(0),
        });
        let watched = shared.clone();
        let thread = Periodic::start("iox-peers", Duration::ZERO, period, move || {
            watched
                .list(&config, &names)
                .map_err(|e| format!("the peers' liveness is unknown: {e}"))
        })
        .map_err(|e| IpcError::NodeList {
            reason: format!("the watching thread could not start: {e}"),
        })?;
        Ok(PeerWatch {
            shared,
            _thread: thread,
        })
    }

    /// What the last listing found of the `i`-th name; `None` before the first listing, or for
    /// an index past the names.
    pub fn state(&self, i: usize) -> Option<PeerState> {
        match self.shared.states.get(i)?.load(Ordering::Acquire) {
            STATE_ALIVE => Some(PeerState::Alive),
            STATE_DEAD => Some(PeerState::Dead),
            STATE_ABSENT => Some(PeerState::Absent),
            _ => None,
        }
    }

    /// How many listings found only dead nodes of the `i`-th name (0 past the names).
    pub fn deaths(&self, i: usize) -> u64 {
        self.shared
            .deaths
            .get(i)
            .map_or(0, |d| d.load(Ordering::Acquire))
    }

    /// How many listings the watch has made.
    pub fn listings(&self) -> u64 {
        self.shared.listings.load(Ordering::Acquire)
    }
}

impl Watched {
    fn list(&self, config: &Config, names: &[String]) -> Result<(), IpcError> {
        let states = peer_states_in(config, names)?;
        let mut dead = false;
        for (i, s) in states.iter().enumerate() {
            let code = match s {
                PeerState::Alive => STATE_ALIVE,
                PeerState::Dead => STATE_DEAD,
                PeerState::Absent => STATE_ABSENT,
            };
            if *s == PeerState::Dead {
                self.deaths[i].fetch_add(1, Ordering::AcqRel);
                dead = true;
            }
            self.states[i].store(code, Ordering::Release);
        }
        self.listings.fetch_add(1, Ordering::AcqRel);
        if dead {
            cleanup_dead_nodes_in(config)?;
        }
        Ok(())
    }
}

impl core::fmt::Debug for PeerWatch {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("PeerWatch")
            .field("listings", &self.listings())
            .finish_non_exhaustive()
    }
}

//! Who may reach the daemon's shared memory: checked at start, before any process is touched.
//!
//! The daemon's user and the members of `[ipc] group` may command the arm; nobody else.
//! iceoryx2 0.10 creates every resource readable and writable by its owner only; with a group
//! configured, every holder process of the instance hands the resources it owns to the group
//! (`holder_msgs::ipc`, "Sharing an instance with a group"), and other users get nothing. The
//! instance's root folder (`[ipc] root`) holds the node and service descriptions, the
//! monitoring locks and the event sockets, so holderd refuses to start on a root that other
//! users can reach: the folder must belong to the daemon's user, its group must be
//! `[ipc] group` when one is configured (and the daemon's user a member of it), and it must
//! grant other users nothing unless a folder above it already keeps them out (a private
//! temporary folder, for example). A missing root is created that way (mode 0750, the
//! configured group). With a group the root becomes writable by the group (its members'
//! processes create their event sockets in it) and gets its set-group-ID bit, which tells the
//! other holder processes given the root (`holder ctl`, the sensor driver, the simulator) which
//! group to share with: mode 2770. Without a group the set-group-ID bit is cleared.

use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

/// Why the root folder is refused.
#[derive(Debug, thiserror::Error)]
pub enum AccessError {
    /// The folder could not be created or inspected.
    #[error("ipc.root {path}: {reason}")]
    Io {
        /// The folder.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// No such group.
    #[error("ipc.group: no group named {0:?}")]
    NoGroup(String),
    /// The daemon's user cannot hand files to the group.
    #[error(
        "ipc.group: holderd runs as uid {uid}, which is not a member of group {group:?}, so it cannot share the iceoryx2 resources with it: add the user to the group (usermod -aG {group} USER) and start again"
    )]
    NotMember {
        /// The configured group's name.
        group: String,
        /// The daemon's user.
        uid: u32,
    },
    /// Owned by someone else.
    #[error("ipc.root {path} belongs to uid {owner}; holderd runs as uid {uid}")]
    Owner {
        /// The folder.
        path: PathBuf,
        /// Its owner.
        owner: u32,
        /// The daemon's user.
        uid: u32,
    },
    /// The wrong group.
    #[error("ipc.root {path} has group id {found}; [ipc] group {group:?} is {expected}")]
    Group {
        /// The folder.
        path: PathBuf,
        /// Its group.
        found: u32,
        /// The configured group's name.
        group: String,
        /// The configured group's id.
        expected: u32,
    },
    /// Other users can reach it.
    #[error(
        "ipc.root {path} is open to other users (mode {mode:04o}): chmod o-rwx it, or put it in a folder they cannot enter"
    )]
    Open {
        /// The folder.
        path: PathBuf,
        /// Its permission bits.
        mode: u32,
    },
}

/// The numeric id of group `name`.
pub fn group_id(name: &str) -> Option<u32> {
    let c = std::ffi::CString::new(name).ok()?;
    // SAFETY: getgrnam reads the group database and returns a pointer to static storage (or
    // null); the pointer is read at once, before any other call could overwrite it.
    let g = unsafe { libc::getgrnam(c.as_ptr()) };
    // SAFETY: g is non-null and points to a valid group entry.
    (!g.is_null()).then(|| unsafe { (*g).gr_gid })
}

/// Whether every folder from `/` down to `path`'s parent lets other users pass (o+x).
fn reachable_by_others(path: &Path) -> bool {
    path.ancestors()
        .skip(1)
        .all(|dir| std::fs::metadata(dir).is_ok_and(|m| m.permissions().mode() & 0o001 != 0))
}

/// Create (if missing) and check the iceoryx2 root folder as the module doc says. Returns the
/// configured group's id, to share the instance with.
pub fn check_root(root: &Path, group: Option<&str>) -> Result<Option<u32>, AccessError> {
    let io = |e: std::io::Error| AccessError::Io {
        path: root.to_path_buf(),
        reason: e.to_string(),
    };
    let gid = match group {
        Some(name) => Some(group_id(name).ok_or_else(|| AccessError::NoGroup(name.into()))?),
        None => None,
    };
    if let (Some(name), Some(gid)) = (group, gid)
        && !holder_msgs::is_group_member(gid)
    {
        return Err(AccessError::NotMember {
            group: name.to_string(),
            // SAFETY: geteuid has no preconditions and cannot fail.
            uid: unsafe { libc::geteuid() },
        });
    }
    if !root.exists() {
        std::fs::DirBuilder::new()
            .recursive(true)
            .mode(0o750)
            .create(root)
            .map_err(io)?;
        if let Some(gid) = gid {
            std::os::unix::fs::chown(root, None, Some(gid)).map_err(io)?;
        }
    }
    let root = std::fs::canonicalize(root).map_err(io)?;
    let meta = std::fs::metadata(&root).map_err(io)?;
    // SAFETY: geteuid has no preconditions and cannot fail.
    let uid = unsafe { libc::geteuid() };
    if meta.uid() != uid {
        return Err(AccessError::Owner {
            path: root,
            owner: meta.uid(),
            uid,
        });
    }
    if let (Some(name), Some(expected)) = (group, gid)
        && meta.gid() != expected
    {
        return Err(AccessError::Group {
            path: root,
            found: meta.gid(),
            group: name.to_string(),
            expected,
        });
    }
    let mode = meta.permissions().mode() & 0o7777;
    if mode & 0o007 != 0 && reachable_by_others(&root) {
        return Err(AccessError::Open { path: root, mode });
    }
    // The set-group-ID bit says whether the instance is shared with the folder's group; the
    // group's processes create their event sockets in the folder itself.
    let sgid = libc::S_ISGID;
    let want = if gid.is_some() {
        mode | sgid | 0o070
    } else {
        mode & !sgid
    };
    if want != mode {
        std::fs::set_permissions(&root, std::fs::Permissions::from_mode(want)).map_err(io)?;
    }
    Ok(gid)
}

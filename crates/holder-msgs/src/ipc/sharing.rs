//! Handing an isolated instance's resources to its group (see the `ipc` module's documentation,
//! "Sharing an instance with a group"): the pass over `/dev/shm` and the root folder that gives
//! the group what this process owns once iceoryx2 has set it up, and the thread that runs a pass
//! every [`SHARE_INTERVAL`].

use core::time::Duration;
use std::os::unix::ffi::OsStrExt;
use std::path::PathBuf;
use std::sync::Arc;

use iceoryx2::config::Config;
use iceoryx2::prelude::SemanticString;

use super::instance::SHM_DIR;
use super::{Ipc, IpcError};
use crate::periodic::Periodic;

/// How often the sharing thread hands new resources to the group: well inside iceoryx2's
/// creation timeout (1 s), for which a peer waits on a shared-memory object it may not open yet.
pub const SHARE_INTERVAL: Duration = Duration::from_millis(100);

/// What one sharing pass did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ShareReport {
    /// Resources of this process looked at (initialised or not).
    pub seen: u32,
    /// Resources whose group or mode was changed.
    pub changed: u32,
    /// Resources left for a later pass because iceoryx2 is still setting them up.
    pub pending: u32,
}

/// The suffix iceoryx2-bb-posix's process guard adds to a node monitor's owner lock file.
const OWNER_LOCK_SUFFIX: &[u8] = b"_owner_lock";
/// How deep the root's folders go (root/nodes/<node id>/<file>), with room to spare.
const MAX_DEPTH: u32 = 6;

/// One process's view of what it hands to the group.
#[derive(Debug)]
pub(super) struct Share {
    root: PathBuf,
    shm_prefix: String,
    uid: u32,
    gid: u32,
    monitor_suffix: Vec<u8>,
}

impl Share {
    /// What this process hands to group `gid` of the isolated instance with canonical root
    /// `root`, whose `/dev/shm` objects carry `shm_prefix`, as iceoryx2 configuration `iox`
    /// names its files.
    pub(super) fn new(root: PathBuf, shm_prefix: String, gid: u32, iox: &Config) -> Self {
        Share {
            root,
            shm_prefix,
            // SAFETY: geteuid has no preconditions and cannot fail.
            uid: unsafe { libc::geteuid() },
            gid,
            monitor_suffix: iox.global.node.monitor_suffix.as_bytes().to_vec(),
        }
    }
}

/// The kinds of resource a pass meets, and whether iceoryx2 has finished one.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Kind {
    /// A shared-memory object: initialised once the owner may read it.
    Shm,
    /// A folder under the root.
    Folder,
    /// A file under the root: a node monitor's lock or state file (final at owner read-write,
    /// being set up at owner write only), or a service or node description (final at owner
    /// read only, being written at owner read-write).
    File { monitor: bool },
    /// A unix datagram socket under the root.
    Socket,
}

/// The mode `mode` should have for the group, or `None` while iceoryx2 is still setting the
/// resource up. The group gets the owner's read and write (and search on folders); other users
/// get nothing; the owner's bits and the special bits stay.
fn shared_mode(kind: Kind, mode: u32) -> Option<u32> {
    let owner = (mode >> 6) & 0o7;
    let ready = match kind {
        Kind::Shm | Kind::Socket => owner & 0o4 != 0,
        Kind::Folder => true,
        Kind::File { monitor: true } => owner & 0o4 != 0,
        Kind::File { monitor: false } => owner & 0o4 != 0 && mode & 0o777 != 0o600,
    };
    if !ready {
        return None;
    }
    let group = if kind == Kind::Folder {
        owner
    } else {
        owner & 0o6
    };
    Some((mode & 0o7700) | (group << 3))
}

/// Whether this process's user may hand files to group `gid` (`chown(-1, gid)`): root, or a
/// member of the group.
pub fn is_group_member(gid: u32) -> bool {
    // SAFETY: geteuid and getegid have no preconditions.
    if unsafe { libc::geteuid() } == 0 || unsafe { libc::getegid() } == gid {
        return true;
    }
    // SAFETY: with a zero size getgroups only returns the number of groups.
    let n = unsafe { libc::getgroups(0, core::ptr::null_mut()) };
    if n <= 0 {
        return false;
    }
    let mut groups = vec![0 as libc::gid_t; n as usize];
    // SAFETY: `groups` has room for `n` entries.
    let n = unsafe { libc::getgroups(n, groups.as_mut_ptr()) };
    n > 0 && groups[..n as usize].contains(&gid)
}

/// The root's group when its set-group-ID bit says the instance is shared with it.
fn root_group(root: &std::path::Path) -> Option<u32> {
    use std::os::unix::fs::MetadataExt;
    let meta = std::fs::metadata(root).ok()?;
    (meta.mode() & libc::S_ISGID != 0).then(|| meta.gid())
}

/// The group an isolated instance with canonical root `root` is shared with: `configured`
/// (refused unless this process's user is a member), else the root's group when its
/// set-group-ID bit is set and this process's user is a member, else none.
pub(super) fn instance_group(
    configured: Option<u32>,
    root: &std::path::Path,
) -> Result<Option<u32>, IpcError> {
    match configured {
        Some(gid) if !is_group_member(gid) => Err(IpcError::Share {
            gid,
            reason: "this process's user is not a member of the group".into(),
        }),
        Some(gid) => Ok(Some(gid)),
        // A process outside the root's group has nothing to share: what it may reach is up to
        // the permissions (nothing).
        None => Ok(root_group(root).filter(|&gid| is_group_member(gid))),
    }
}

/// An open folder, closed on drop.
struct Dir(libc::c_int);

impl Drop for Dir {
    fn drop(&mut self) {
        // SAFETY: the descriptor was opened by `Dir::open_at` and is closed once.
        unsafe { libc::close(self.0) };
    }
}

impl Dir {
    /// Opens folder `name` in `at` (a folder descriptor or `AT_FDCWD`) without following a
    /// symbolic link.
    fn open_at(at: libc::c_int, name: &std::ffi::CStr) -> std::io::Result<Dir> {
        // SAFETY: `name` is a valid C string; the flags open a folder for reading only.
        let fd = unsafe {
            libc::openat(
                at,
                name.as_ptr(),
                libc::O_RDONLY | libc::O_DIRECTORY | libc::O_NOFOLLOW | libc::O_CLOEXEC,
            )
        };
        if fd < 0 {
            Err(std::io::Error::last_os_error())
        } else {
            Ok(Dir(fd))
        }
    }

    /// The names in this folder, without `.` and `..`.
    fn names(&self) -> std::io::Result<Vec<std::ffi::CString>> {
        // SAFETY: dup of an open descriptor; fdopendir takes the copy over and closedir closes
        // it; readdir's entries are read before the next call.
        unsafe {
            let fd = libc::dup(self.0);
            if fd < 0 {
                return Err(std::io::Error::last_os_error());
            }
            let dir = libc::fdopendir(fd);
            if dir.is_null() {
                let e = std::io::Error::last_os_error();
                libc::close(fd);
                return Err(e);
            }
            libc::rewinddir(dir);
            let mut names = Vec::new();
            loop {
                let entry = libc::readdir(dir);
                if entry.is_null() {
                    break;
                }
                let name = std::ffi::CStr::from_ptr((*entry).d_name.as_ptr());
                if name.to_bytes() != b"." && name.to_bytes() != b".." {
                    names.push(name.to_owned());
                }
            }
            libc::closedir(dir);
            Ok(names)
        }
    }

    /// The status of `name` in this folder, without following a symbolic link.
    fn stat(&self, name: &std::ffi::CStr) -> std::io::Result<libc::stat> {
        // SAFETY: a zeroed stat is valid storage for fstatat to fill.
        let mut st: libc::stat = unsafe { core::mem::zeroed() };
        // SAFETY: `name` is a valid C string and `st` valid storage.
        let r = unsafe { libc::fstatat(self.0, name.as_ptr(), &mut st, libc::AT_SYMLINK_NOFOLLOW) };
        if r < 0 {
            Err(std::io::Error::last_os_error())
        } else {
            Ok(st)
        }
    }
}

impl Share {
    /// One pass over /dev/shm and the root. Resources that vanish meanwhile are skipped.
    fn pass(&self) -> std::io::Result<ShareReport> {
        let mut report = ShareReport::default();
        let shm = std::ffi::CString::new(SHM_DIR).expect("no NUL");
        let shm = Dir::open_at(libc::AT_FDCWD, &shm)?;
        for name in shm.names()? {
            if name.to_bytes().starts_with(self.shm_prefix.as_bytes()) {
                self.entry(&shm, &name, Some(Kind::Shm), &mut report, 0)?;
            }
        }
        let root = std::ffi::CString::new(self.root.as_os_str().as_bytes())
            .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e))?;
        let root = Dir::open_at(libc::AT_FDCWD, &root)?;
        self.folder(&root, &mut report, 0)?;
        Ok(report)
    }

    /// Everything in `dir` (a folder under the root), recursively.
    fn folder(&self, dir: &Dir, report: &mut ShareReport, depth: u32) -> std::io::Result<()> {
        if depth > MAX_DEPTH {
            return Ok(());
        }
        for name in dir.names()? {
            self.entry(dir, &name, None, report, depth)?;
        }
        Ok(())
    }

    /// Hands `name` in `dir` to the group if this process owns it and iceoryx2 has set it up.
    /// `kind` is known for /dev/shm; under the root it follows from the file type.
    fn entry(
        &self,
        dir: &Dir,
        name: &std::ffi::CStr,
        kind: Option<Kind>,
        report: &mut ShareReport,
        depth: u32,
    ) -> std::io::Result<()> {
        let st = match dir.stat(name) {
            Ok(st) => st,
            Err(e) if gone(&e) => return Ok(()),
            Err(e) => return Err(e),
        };
        let format = st.st_mode & libc::S_IFMT;
        if st.st_uid != self.uid {
            // Another process's folder may hold this process's files (a node's folder in the
            // daemon's `nodes`): look inside, change nothing.
            if kind.is_none() && format == libc::S_IFDIR {
                match Dir::open_at(dir.0, name) {
                    Ok(sub) => self.folder(&sub, report, depth + 1)?,
                    Err(e) if gone(&e) || e.raw_os_error() == Some(libc::EACCES) => {}
                    Err(e) => return Err(e),
                }
            }
            return Ok(());
        }
        let Some(kind) = self.kind_of(kind, format, name) else {
            return Ok(());
        };
        report.seen += 1;
        let mode = st.st_mode & 0o7777;
        let Some(want) = shared_mode(kind, mode) else {
            report.pending += 1;
            return Ok(());
        };
        if kind == Kind::Folder {
            self.hand_over_folder(dir, name, &st, want, report, depth)
        } else {
            self.hand_over_by_name(dir, name, &st, want, report)
        }
    }

    /// The kind of resource `name` of file type `format` (`st_mode & S_IFMT`) is, when this
    /// process owns it: `known` is `Some(Kind::Shm)` in /dev/shm, where only regular files
    /// count, and `None` under the root. `None` for what is never handed over.
    fn kind_of(
        &self,
        known: Option<Kind>,
        format: libc::mode_t,
        name: &std::ffi::CStr,
    ) -> Option<Kind> {
        match (known, format) {
            (Some(Kind::Shm), libc::S_IFREG) => Some(Kind::Shm),
            (Some(_), _) => None,
            (None, libc::S_IFDIR) => Some(Kind::Folder),
            (None, libc::S_IFSOCK) => Some(Kind::Socket),
            (None, libc::S_IFREG) => {
                let n = name.to_bytes();
                Some(Kind::File {
                    monitor: n.ends_with(&self.monitor_suffix) || n.ends_with(OWNER_LOCK_SUFFIX),
                })
            }
            // Symbolic links and anything else iceoryx2 does not make.
            (None, _) => None,
        }
    }

    /// Gives folder `name` in `dir` (status `st`) to the group with mode `want`, then goes
    /// through what it holds.
    fn hand_over_folder(
        &self,
        dir: &Dir,
        name: &std::ffi::CStr,
        st: &libc::stat,
        want: u32,
        report: &mut ShareReport,
        depth: u32,
    ) -> std::io::Result<()> {
        // Through a descriptor of the folder itself: nothing can be swapped in between.
        let sub = match Dir::open_at(dir.0, name) {
            Ok(d) => d,
            Err(e) if gone(&e) => return Ok(()),
            Err(e) => return Err(e),
        };
        let mut changed = false;
        // The group first, then its bits: the old group never gets them.
        if st.st_gid != self.gid {
            // SAFETY: `sub` is an open folder descriptor.
            if unsafe { libc::fchown(sub.0, u32::MAX, self.gid) } < 0 {
                return Err(std::io::Error::last_os_error());
            }
            changed = true;
        }
        if st.st_mode & 0o7777 != want {
            // SAFETY: `sub` is an open folder descriptor.
            if unsafe { libc::fchmod(sub.0, want) } < 0 {
                return Err(std::io::Error::last_os_error());
            }
            changed = true;
        }
        report.changed += u32::from(changed);
        self.folder(&sub, report, depth + 1)
    }

    /// Gives file, socket or shared-memory object `name` in `dir` (status `st`) to the group
    /// with mode `want`.
    fn hand_over_by_name(
        &self,
        dir: &Dir,
        name: &std::ffi::CStr,
        st: &libc::stat,
        want: u32,
        report: &mut ShareReport,
    ) -> std::io::Result<()> {
        // By name, never opened: closing a descriptor of a node's monitor file would drop the
        // lock that tells peers this process is alive.
        let mut changed = false;
        if st.st_gid != self.gid {
            // SAFETY: `name` is a valid C string; the call does not follow a symbolic link.
            let r = unsafe {
                libc::fchownat(
                    dir.0,
                    name.as_ptr(),
                    u32::MAX,
                    self.gid,
                    libc::AT_SYMLINK_NOFOLLOW,
                )
            };
            if r < 0 {
                let e = std::io::Error::last_os_error();
                return if gone(&e) { Ok(()) } else { Err(e) };
            }
            changed = true;
        }
        if st.st_mode & 0o7777 != want {
            // SAFETY: as above (glibc does this through an O_PATH descriptor, which holds no
            // lock and so cannot drop one).
            let r =
                unsafe { libc::fchmodat(dir.0, name.as_ptr(), want, libc::AT_SYMLINK_NOFOLLOW) };
            if r < 0 {
                let e = std::io::Error::last_os_error();
                return if gone(&e) { Ok(()) } else { Err(e) };
            }
            changed = true;
        }
        report.changed += u32::from(changed);
        Ok(())
    }
}

/// Whether `e` says the resource vanished meanwhile (a peer removed it).
fn gone(e: &std::io::Error) -> bool {
    e.raw_os_error() == Some(libc::ENOENT)
}

/// The sharing of an open instance with its group: what this process hands over, and the
/// thread that hands it over every [`SHARE_INTERVAL`].
pub(super) struct Sharing {
    share: Arc<Share>,
    // Stops the sharing thread when dropped; `None` if the thread could not start.
    _thread: Option<Periodic>,
}

impl Sharing {
    /// Starts sharing once this process's node exists: one pass at once, which proves that the
    /// group can be given what this process owns, then one every [`SHARE_INTERVAL`] on a thread
    /// of its own (none if the thread cannot start).
    pub(super) fn start(share: Share) -> Result<Self, IpcError> {
        let share = Arc::new(share);
        share.pass().map_err(|e| share_error(share.gid, &e))?;
        let passes = share.clone();
        let thread = Periodic::start("iox-share", SHARE_INTERVAL, SHARE_INTERVAL, move || {
            passes.pass().map(|_| ()).map_err(|e| {
                format!(
                    "iceoryx2 resources not handed to group id {}: {e}",
                    passes.gid
                )
            })
        })
        .ok();
        Ok(Sharing {
            share,
            _thread: thread,
        })
    }
}

/// A failed pass for group `gid`, as the IPC layer reports it.
fn share_error(gid: u32, e: &std::io::Error) -> IpcError {
    IpcError::Share {
        gid,
        reason: e.to_string(),
    }
}

/// The sharing of an open instance with its group.
impl Ipc {
    /// The group this instance is shared with, if any (see the `ipc` module's
    /// documentation).
    pub fn group(&self) -> Option<u32> {
        self.sharing.as_ref().map(|s| s.share.gid)
    }

    /// Hands every resource of this instance that this process owns and that is initialised to
    /// the group now (a no-op without a group). The sharing thread does this every
    /// [`SHARE_INTERVAL`]; ports do it when they are created.
    pub fn share(&self) -> Result<ShareReport, IpcError> {
        match &self.sharing {
            Some(sharing) => sharing
                .share
                .pass()
                .map_err(|e| share_error(sharing.share.gid, &e)),
            None => Ok(ShareReport::default()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_group_gets_what_the_owner_has_once_iceoryx2_is_done() {
        // Shared memory: 0200 while being set up, 0600 after; the node counter 0666.
        assert_eq!(shared_mode(Kind::Shm, 0o200), None);
        assert_eq!(shared_mode(Kind::Shm, 0o600), Some(0o660));
        assert_eq!(shared_mode(Kind::Shm, 0o666), Some(0o660));
        // Descriptions: 0600 while being written, 0400 after.
        let desc = Kind::File { monitor: false };
        assert_eq!(shared_mode(desc, 0o600), None);
        assert_eq!(shared_mode(desc, 0o400), Some(0o440));
        // Monitor files: 0200 while being set up, 0600 after.
        let mon = Kind::File { monitor: true };
        assert_eq!(shared_mode(mon, 0o200), None);
        assert_eq!(shared_mode(mon, 0o600), Some(0o660));
        // Sockets and folders; special bits stay, others lose everything.
        assert_eq!(shared_mode(Kind::Socket, 0o600), Some(0o660));
        assert_eq!(shared_mode(Kind::Folder, 0o750), Some(0o770));
        assert_eq!(shared_mode(Kind::Folder, 0o2755), Some(0o2770));
        assert_eq!(shared_mode(Kind::Folder, 0o777), Some(0o770));
    }
}

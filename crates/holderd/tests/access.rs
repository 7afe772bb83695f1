//! The iceoryx2 root folder check as the current user: a folder other users can reach and
//! enter is refused with its path and mode, the same folder inside a private one is accepted,
//! a missing one is created closed to others, an unknown group is named.

use std::os::unix::fs::PermissionsExt;

use holderd::access::{AccessError, check_root};

#[test]
fn an_open_root_is_refused_unless_a_private_folder_keeps_others_out() {
    // A folder every user can reach: /tmp itself lets everyone pass.
    let open = std::env::temp_dir().join(format!("holder-access-open-{}", std::process::id()));
    std::fs::create_dir_all(&open).unwrap();
    std::fs::set_permissions(&open, std::fs::Permissions::from_mode(0o755)).unwrap();
    let err = check_root(&open, None).expect_err("open to others");
    assert!(
        matches!(err, AccessError::Open { mode: 0o755, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("o-rwx"), "{err}");
    std::fs::set_permissions(&open, std::fs::Permissions::from_mode(0o750)).unwrap();
    check_root(&open, None).expect("closed to others");
    std::fs::remove_dir_all(&open).unwrap();

    // Inside a private folder the same mode is fine.
    let private = tempfile::tempdir().unwrap();
    std::fs::set_permissions(private.path(), std::fs::Permissions::from_mode(0o700)).unwrap();
    let inner = private.path().join("iox");
    std::fs::create_dir(&inner).unwrap();
    std::fs::set_permissions(&inner, std::fs::Permissions::from_mode(0o777)).unwrap();
    check_root(&inner, None).expect("unreachable by others");

    // A missing root is created 0750.
    let created = private.path().join("a/b/iox");
    check_root(&created, None).unwrap();
    let mode = std::fs::metadata(&created).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o750);

    // An unknown group is named.
    let err = check_root(&created, Some("no-such-group-holder")).expect_err("no group");
    assert!(err.to_string().contains("no-such-group-holder"), "{err}");
}

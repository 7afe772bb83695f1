//! Golden digests of 10,000 steps of each law (see `support/golden.rs`). The workspace's
//! `tests/golden_workspace.rs` checks the same constants with every feature of the workspace on.

mod common;
#[path = "support/golden.rs"]
mod golden;

#[test]
fn golden_digests_are_unchanged() {
    let got = golden::digests();
    assert_eq!(
        got.each_ref().map(|s| s.as_str()),
        golden::EXPECTED,
        "a law's output bits changed"
    );
}

#[test]
fn the_same_run_twice_gives_the_same_bits() {
    assert_eq!(golden::digests(), golden::digests());
}

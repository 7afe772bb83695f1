//! rcm-core's golden digests checked from the workspace root, where every crate's features are
//! unified: the control laws must give the same bits here as in rcm-core's own tests.

#[path = "../crates/rcm-core/tests/common/mod.rs"]
mod common;
#[path = "../crates/rcm-core/tests/support/golden.rs"]
mod golden;

#[test]
fn golden_digests_hold_with_workspace_features() {
    let got = golden::digests();
    assert_eq!(got.each_ref().map(|s| s.as_str()), golden::EXPECTED);
}

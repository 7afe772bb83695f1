//! Fuzz target: an MCAP log for replay (`holder_harness::fuzz::mcap`).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| holder_harness::fuzz::mcap(data));

//! Fuzz target: a daemon configuration file (`holder_harness::fuzz::config`).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| holder_harness::fuzz::config(data));

//! Fuzz target: a URDF robot model (`holder_harness::fuzz::urdf`).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| holder_harness::fuzz::urdf(data));

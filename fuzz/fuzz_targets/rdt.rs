//! Fuzz target: an RDT datagram (a record or a request) (`holder_harness::fuzz::rdt`).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| holder_harness::fuzz::rdt(data));

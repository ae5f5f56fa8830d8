#![no_main]
//! fuzz-entry's `j1939_frame`: a panic is a finding (scripts/fuzz.sh keeps it in fuzz/regressions/).
libfuzzer_sys::fuzz_target!(|data: &[u8]| fuzz_entry::j1939_frame(data));

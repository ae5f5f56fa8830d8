#![no_main]
//! fuzz-entry's `candump_line`: a panic is a finding (scripts/fuzz.sh keeps it in fuzz/regressions/).
libfuzzer_sys::fuzz_target!(|data: &[u8]| fuzz_entry::candump_line(data));

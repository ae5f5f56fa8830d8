#![no_main]
//! fuzz-entry's `pcd`: a panic is a finding (scripts/fuzz.sh keeps it in fuzz/regressions/).
libfuzzer_sys::fuzz_target!(|data: &[u8]| fuzz_entry::pcd(data));

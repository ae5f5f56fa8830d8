#![no_main]
//! fuzz-entry's `vlp16_packet`: a panic is a finding (scripts/fuzz.sh keeps it in fuzz/regressions/).
libfuzzer_sys::fuzz_target!(|data: &[u8]| fuzz_entry::vlp16_packet(data));

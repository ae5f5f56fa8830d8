//! The Velodyne VLP-16's data, as a crate of its own: the sensor's packet format ([`packet`]:
//! constants, laser table, the decoder) and its sources ([`source`]: PCAP replay, the packet's
//! points with their firing times, the sensor clock across the hour, revolutions assembled on
//! azimuth wrap). The live detector (perception), the simulator that sends real packets (hil)
//! and the registration tests on the shipped capture (mapping) all need the format, and none
//! of them may depend on another for it (as copper-rs keeps `cu-vlp16` apart from its tasks).
//!
//! What it must never do: trust a packet or a record (every refusal names what was wrong, and
//! for a file its byte offset; processing goes on with the next one), allocate per packet in
//! the decoder, or know about detection, mapping or the simulator.
//!
//! Dependencies: `pcap-file` (classic PCAP, both byte orders, µs and ns) and `etherparse`
//! (Ethernet/VLAN/IPv4/UDP slicing), both maintained and fuzzed, instead of hand-rolled offsets.

pub mod packet;
pub mod source;

//! The NAME of a node from the machine file's `[can.j1939.name]` (industry group 3,
//! construction), as `sae-j1939-rs` builds it field by field: an implementation independent of
//! machine-model's own packing ([`machine_model::bus::J1939Name::raw`]), which a test compares.

use machine_model::bus::J1939Name;
use sae_j1939_rs::Name;

/// The NAME of `n`.
pub fn of(n: &J1939Name) -> Name {
    Name::new()
        .with_identity_number(n.identity_number)
        .with_manufacturer_code(n.manufacturer_code)
        .with_ecu_instance(n.ecu_instance)
        .with_function_instance(n.function_instance)
        .with_function(n.function)
        .with_vehicle_system(n.vehicle_system)
        .with_vehicle_system_instance(n.vehicle_system_instance)
        .with_industry_group(J1939Name::INDUSTRY_GROUP)
        .with_arbitrary_address_capable(n.arbitrary_address_capable)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_packings_of_the_name_agree() {
        let c = machine_model::config::MachineConfig::thesis_default().expect("shipped");
        let n = c.can.j1939.name;
        assert_eq!(of(&n).as_u64(), n.raw());
        let other = J1939Name {
            identity_number: 0x1F_FFFF,
            manufacturer_code: 0x7FF,
            function: 0xFE,
            function_instance: 31,
            ecu_instance: 7,
            vehicle_system: 127,
            vehicle_system_instance: 15,
            arbitrary_address_capable: false,
        };
        assert_eq!(of(&other).as_u64(), other.raw());
        assert_eq!(of(&other).industry_group(), 3);
    }
}

//! The machine file's `[can]` section: which profile the machine bus speaks, and for the J1939
//! profile the stack's node (its NAME and preferred address), the machine ECU's address, and
//! every parameter group with its rate and timeout (ISO/TS 21815-2 leaves them to the CxD
//! maker and the OEM, so they are the machine's, not the code's). Validated at load, each
//! refusal naming the key, the value and the allowed range.
//!
//! ```toml
//! [can]
//! profile = "j1939"          # or "native": the project's own 11-bit frames (excavator.dbc)
//!
//! [can.j1939]
//! preferred_address = 0xA0   # the stack's (the CxD's) address, claimed at start
//! ecu_address = 0x27         # the machine ECU's
//! # … the groups and their periods and timeouts; see config/machine.toml
//!
//! [can.j1939.name]
//! identity_number = 1        # 21 bits, unique per manufacturer and function
//! manufacturer_code = 2047   # 11 bits (SAE assigns them)
//! function = 0x81            # 8 bits
//! # industry group 3 (construction) is fixed; arbitrary address capable: true
//! ```

use crate::config::{range, ConfigError};

/// Which frames the machine bus carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(rename_all = "lowercase")
)]
pub enum CanProfile {
    /// The project's own six 11-bit frames (`ipc-schema/can/excavator.dbc`): brake command,
    /// heartbeat, LVDTs, pressures, swing encoder. The default when `[can]` is absent.
    #[default]
    Native,
    /// SAE J1939 with ISO/TS 21815-2's three groups (`ipc-schema/can/excavator-j1939.dbc`).
    J1939,
}

/// The J1939 NAME's configurable fields (J1939-81). The industry group is 3 (construction):
/// [`J1939Name::INDUSTRY_GROUP`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(deny_unknown_fields)
)]
pub struct J1939Name {
    /// Identity number, 21 bits: unique among the manufacturer's units of this function.
    pub identity_number: u32,
    /// Manufacturer code, 11 bits.
    pub manufacturer_code: u16,
    /// Function, 8 bits (128-253: industry-group specific).
    pub function: u8,
    /// Function instance, 5 bits.
    #[cfg_attr(feature = "serde", serde(default))]
    pub function_instance: u8,
    /// ECU instance, 3 bits.
    #[cfg_attr(feature = "serde", serde(default))]
    pub ecu_instance: u8,
    /// Vehicle system, 7 bits.
    #[cfg_attr(feature = "serde", serde(default))]
    pub vehicle_system: u8,
    /// Vehicle system instance, 4 bits.
    #[cfg_attr(feature = "serde", serde(default))]
    pub vehicle_system_instance: u8,
    /// Whether the node may move to another address (128-247) when it loses its preferred
    /// one to a lower NAME; if not, it sends Cannot Claim Address and stays off the bus.
    #[cfg_attr(feature = "serde", serde(default = "yes"))]
    pub arbitrary_address_capable: bool,
}

#[cfg(feature = "serde")]
fn yes() -> bool {
    true
}

impl J1939Name {
    /// J1939-81's industry group of construction equipment.
    pub const INDUSTRY_GROUP: u8 = 3;

    /// The 64-bit NAME as it goes on the bus (little-endian in the Address Claimed frame) and
    /// as it is compared in contention (the lower wins): J1939-81's field order from bit 0,
    /// identity (21), manufacturer (11), ECU instance (3), function instance (5), function (8),
    /// reserved (1), vehicle system (7), vehicle system instance (4), industry group (3),
    /// arbitrary address capable (1).
    pub fn raw(&self) -> u64 {
        u64::from(self.identity_number & 0x1F_FFFF)
            | (u64::from(self.manufacturer_code & 0x7FF) << 21)
            | (u64::from(self.ecu_instance & 0x7) << 32)
            | (u64::from(self.function_instance & 0x1F) << 35)
            | (u64::from(self.function) << 40)
            | (u64::from(self.vehicle_system & 0x7F) << 49)
            | (u64::from(self.vehicle_system_instance & 0xF) << 56)
            | (u64::from(Self::INDUSTRY_GROUP) << 60)
            | (u64::from(self.arbitrary_address_capable) << 63)
    }
}

/// The J1939 profile's node, addresses, groups, rates and timeouts.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(deny_unknown_fields)
)]
pub struct J1939Config {
    /// The stack's NAME.
    pub name: J1939Name,
    /// The address the stack claims at start (0-253).
    pub preferred_address: u8,
    /// The machine ECU's address (0-253): commands go to it, machine state and replies are
    /// taken only from it.
    pub ecu_address: u8,
    /// ISO/TS 21815-2's CxD command (a PDU1 group; default Proprietary A, 0xEF00), sent every
    /// safety cycle.
    pub command_pgn: u32,
    /// The ECU's watchdog on the command: no valid command this long and the machine goes to
    /// its safe state, s.
    pub command_timeout_s: f32,
    /// ISO/TS 21815-2's machine reply (a PDU1 group; default Proprietary A, 0xEF00).
    pub reply_pgn: u32,
    /// The reply's period, s (every ECU cycle).
    pub reply_period_s: f32,
    /// No valid reply this long is a fault (the stack brakes), s.
    pub reply_timeout_s: f32,
    /// ISO/TS 21815-2's CxD status (a PDU2 group; default Proprietary B, 0xFF10).
    pub status_pgn: u32,
    /// The status's period, s.
    pub status_period_s: f32,
    /// The machine state's four groups (PDU2; default Proprietary B 0xFF20-0xFF23): strokes,
    /// head pressures, rod pressures, swing.
    pub machine_state_pgns: [u32; 4],
    /// Their period, s (the machine state's freshness limit is `[safety.freshness]`'s).
    pub machine_state_period_s: f32,
    /// The operator's lever (default BJM1, 64982).
    pub lever_pgn: u32,
    /// The lever's period, s.
    pub lever_period_s: f32,
    /// No valid lever message this long is a fault, s.
    pub lever_timeout_s: f32,
    /// J1939-81's contention window after an Address Claimed: the claim holds if no lower NAME
    /// contests it this long, s (J1939-81: 0.25).
    pub address_claim_window_s: f32,
}

impl Default for J1939Config {
    fn default() -> Self {
        Self {
            name: J1939Name {
                identity_number: 1,
                manufacturer_code: 2047,
                function: 0x81,
                function_instance: 0,
                ecu_instance: 0,
                vehicle_system: 0,
                vehicle_system_instance: 0,
                arbitrary_address_capable: true,
            },
            preferred_address: 0xA0,
            ecu_address: 0x27,
            command_pgn: 0xEF00,
            command_timeout_s: 0.05,
            reply_pgn: 0xEF00,
            reply_period_s: 0.01,
            reply_timeout_s: 0.05,
            status_pgn: 0xFF10,
            status_period_s: 0.1,
            machine_state_pgns: [0xFF20, 0xFF21, 0xFF22, 0xFF23],
            machine_state_period_s: 0.01,
            lever_pgn: 64982,
            lever_period_s: 0.02,
            lever_timeout_s: 0.1,
            address_claim_window_s: 0.25,
        }
    }
}

/// The `[can]` section.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(deny_unknown_fields)
)]
pub struct CanConfig {
    /// The profile.
    #[cfg_attr(feature = "serde", serde(default))]
    pub profile: CanProfile,
    /// The J1939 profile's parameters (read also when the profile is native: a machine file
    /// is valid as a whole).
    #[cfg_attr(feature = "serde", serde(default))]
    pub j1939: J1939Config,
}

/// A PDU1 (destination-specific) PGN: PDU format below 240, low byte 0, data page bits within
/// 18 bits.
fn pdu1(pgn: u32) -> bool {
    pgn <= 0x3_FFFF && (pgn >> 8) & 0xFF < 0xF0 && pgn & 0xFF == 0
}

/// A PDU2 (broadcast) PGN.
fn pdu2(pgn: u32) -> bool {
    pgn <= 0x3_FFFF && (pgn >> 8) & 0xFF >= 0xF0
}

fn pgn_error(field: &'static str, pgn: u32, why: &'static str) -> ConfigError {
    ConfigError::Invalid {
        field,
        value: f64::from(pgn),
        why,
    }
}

const PDU1_WHY: &str = "must be a destination-specific (PDU1) PGN: PDU format below 240 and low byte 0, e.g. Proprietary A 0xEF00";
const PDU2_WHY: &str =
    "must be a broadcast (PDU2) PGN: PDU format 240 or above, e.g. Proprietary B 0xFF00-0xFFFF";

impl J1939Config {
    /// Checks every value (`cycle_s`: the safety cycle's period, which the command follows).
    pub fn check(&self, cycle_s: f64) -> Result<(), ConfigError> {
        let n = &self.name;
        for (r, v) in [
            (range("can.j1939.name.identity_number", 0.0, 2_097_151.0, "", "21 bits"), f64::from(n.identity_number)),
            (range("can.j1939.name.manufacturer_code", 0.0, 2047.0, "", "11 bits"), f64::from(n.manufacturer_code)),
            (range("can.j1939.name.function_instance", 0.0, 31.0, "", "5 bits"), f64::from(n.function_instance)),
            (range("can.j1939.name.ecu_instance", 0.0, 7.0, "", "3 bits"), f64::from(n.ecu_instance)),
            (range("can.j1939.name.vehicle_system", 0.0, 127.0, "", "7 bits"), f64::from(n.vehicle_system)),
            (range("can.j1939.name.vehicle_system_instance", 0.0, 15.0, "", "4 bits"), f64::from(n.vehicle_system_instance)),
            (range("can.j1939.preferred_address", 0.0, 253.0, "", "a node address: 254 is the null address, 255 the global one"), f64::from(self.preferred_address)),
            (range("can.j1939.ecu_address", 0.0, 253.0, "", "a node address: 254 is the null address, 255 the global one"), f64::from(self.ecu_address)),
            (range("can.j1939.command_timeout_s", 3.0 * cycle_s, 0.2, "s",
                "the ECU's watchdog must allow at least three safety cycles' commands to be late, and act within 0.2 s"),
                f64::from(self.command_timeout_s)),
            (range("can.j1939.reply_period_s", 0.005, 0.05, "s", "the machine's reply comes every ECU cycle (5-50 ms)"), f64::from(self.reply_period_s)),
            (range("can.j1939.reply_timeout_s", 2.0 * f64::from(self.reply_period_s), 0.2, "s",
                "at least two reply periods, at most 0.2 s, or a silent machine goes unnoticed"),
                f64::from(self.reply_timeout_s)),
            (range("can.j1939.status_period_s", 0.02, 1.0, "s", "ISO/TS 21815-2's status is periodic; 0.1 s is usual"), f64::from(self.status_period_s)),
            (range("can.j1939.machine_state_period_s", 0.005, 0.05, "s", "the machine state comes every ECU cycle (5-50 ms)"), f64::from(self.machine_state_period_s)),
            (range("can.j1939.lever_period_s", 0.005, 0.1, "s", "J1939-71 sends BJM1 every 20 ms; 5-100 ms"), f64::from(self.lever_period_s)),
            (range("can.j1939.lever_timeout_s", 2.0 * f64::from(self.lever_period_s), 0.5, "s",
                "at least two lever periods, at most 0.5 s"),
                f64::from(self.lever_timeout_s)),
            (range("can.j1939.address_claim_window_s", 0.25, 1.0, "s",
                "J1939-81's contention window is 250 ms; longer only delays the start"),
                f64::from(self.address_claim_window_s)),
        ] {
            r.check(v)?;
        }
        if n.function == 0xFF {
            return Err(ConfigError::Invalid {
                field: "can.j1939.name.function",
                value: 255.0,
                why: "255 is J1939-81's 'not available' function; use 128-253 (industry-group specific) or a standard code",
            });
        }
        if self.preferred_address == self.ecu_address {
            return Err(ConfigError::Invalid {
                field: "can.j1939.preferred_address",
                value: f64::from(self.preferred_address),
                why: "must differ from can.j1939.ecu_address: two nodes cannot share an address",
            });
        }
        if !pdu1(self.command_pgn) {
            return Err(pgn_error(
                "can.j1939.command_pgn",
                self.command_pgn,
                PDU1_WHY,
            ));
        }
        if !pdu1(self.reply_pgn) {
            return Err(pgn_error("can.j1939.reply_pgn", self.reply_pgn, PDU1_WHY));
        }
        if !pdu2(self.status_pgn) {
            return Err(pgn_error("can.j1939.status_pgn", self.status_pgn, PDU2_WHY));
        }
        if !pdu2(self.lever_pgn) {
            return Err(pgn_error("can.j1939.lever_pgn", self.lever_pgn, PDU2_WHY));
        }
        self.check_machine_state_pgns()
    }

    fn check_machine_state_pgns(&self) -> Result<(), ConfigError> {
        let field = "can.j1939.machine_state_pgns";
        let p = self.machine_state_pgns;
        for (k, &a) in p.iter().enumerate() {
            if !pdu2(a) {
                return Err(pgn_error(field, a, PDU2_WHY));
            }
            let others = [self.status_pgn, self.lever_pgn];
            let later = p.get(k.saturating_add(1)..).unwrap_or(&[]);
            if others.contains(&a) || later.contains(&a) {
                return Err(pgn_error(field, a, "the four machine-state PGNs must differ from each other, the status's and the lever's"));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_name_packs_as_j1939_81_orders_its_fields() {
        let n = J1939Name {
            identity_number: 0x1_2345,
            manufacturer_code: 0x3AB,
            function: 0x81,
            function_instance: 2,
            ecu_instance: 1,
            vehicle_system: 5,
            vehicle_system_instance: 3,
            arbitrary_address_capable: true,
        };
        // by hand: 0x12345 | 0x3AB << 21 | 1 << 32 | 2 << 35 | 0x81 << 40 | 5 << 49
        //          | 3 << 56 | 3 << 60 | 1 << 63
        let want: u64 = 0x1_2345
            | (0x3AB << 21)
            | (1 << 32)
            | (2 << 35)
            | (0x81 << 40)
            | (5 << 49)
            | (3 << 56)
            | (3 << 60)
            | (1 << 63);
        assert_eq!(n.raw(), want);
        assert_eq!(want, 0xB30A_8111_7561_2345);
    }

    #[test]
    fn defaults_are_valid_and_each_bad_value_is_named() {
        let ok = J1939Config::default();
        assert_eq!(ok.check(0.01).map_err(|e| e.field()), Ok(()));
        let bad = |f: fn(&mut J1939Config)| {
            let mut c = J1939Config::default();
            f(&mut c);
            c.check(0.01).err().and_then(|e| e.field())
        };
        assert_eq!(
            bad(|c| c.command_pgn = 0xFF10),
            Some("can.j1939.command_pgn")
        );
        assert_eq!(bad(|c| c.reply_pgn = 0xEF01), Some("can.j1939.reply_pgn"));
        assert_eq!(bad(|c| c.status_pgn = 0xEF00), Some("can.j1939.status_pgn"));
        assert_eq!(
            bad(|c| c.machine_state_pgns[2] = 0xFF20),
            Some("can.j1939.machine_state_pgns")
        );
        assert_eq!(
            bad(|c| c.machine_state_pgns[0] = 0xFF10),
            Some("can.j1939.machine_state_pgns")
        );
        assert_eq!(
            bad(|c| c.ecu_address = 0xA0),
            Some("can.j1939.preferred_address")
        );
        assert_eq!(
            bad(|c| c.preferred_address = 0xFE),
            Some("can.j1939.preferred_address")
        );
        assert_eq!(
            bad(|c| c.name.identity_number = 1 << 21),
            Some("can.j1939.name.identity_number")
        );
        assert_eq!(
            bad(|c| c.command_timeout_s = 0.02),
            Some("can.j1939.command_timeout_s")
        );
        assert_eq!(
            bad(|c| c.reply_timeout_s = f32::NAN),
            Some("can.j1939.reply_timeout_s")
        );
        assert_eq!(
            bad(|c| c.address_claim_window_s = 0.1),
            Some("can.j1939.address_claim_window_s")
        );
    }
}

//! Velodyne VLP-16 data packets, decoded per the sensor's published packet format (VLP-16
//! User Manual, ch. 9): a 1206-byte UDP payload of 12 data blocks × (flag 0xFFEE, azimuth in
//! 0.01°, 2 firing sequences × 16 lasers × (distance in 2 mm, reflectivity)), then a 4-byte
//! timestamp (µs past the hour) and the two factory bytes (return mode, product id).
//!
//! Per point: azimuth interpolated between blocks by the laser's firing time (2.304 µs per
//! laser, 55.296 µs per sequence); time offset from the packet's first firing; vertical angle
//! and vertical offset from the laser id. Coordinates in the sensor frame as the ROS velodyne
//! driver: azimuth 0 along +x, x forward, y left, z up (`x = R cos ω cos α`,
//! `y = −R cos ω sin α`, `z = R sin ω + offset`: each laser's beam leaves the head at its own
//! height, the manual's "vertical correction"). A distance of 0 is "no return" and gives no point. In dual-return mode the
//! two blocks of a pair share azimuth and firing time.

/// UDP payload length of a data packet.
pub const DATA_PACKET_LEN: usize = 1206;
/// UDP payload length of a position (GPS/IMU) packet, port 8308.
pub const POSITION_PACKET_LEN: usize = 512;
/// Product id byte of a VLP-16.
pub const PRODUCT_VLP16: u8 = 0x22;
/// Return-mode byte: strongest.
pub const RETURN_STRONGEST: u8 = 0x37;
/// Return-mode byte: last.
pub const RETURN_LAST: u8 = 0x38;
/// Return-mode byte: dual.
pub const RETURN_DUAL: u8 = 0x39;
/// Vertical angle of each laser id, degrees.
pub const VERTICAL_DEG: [f32; 16] = [
    -15.0, 1.0, -13.0, 3.0, -11.0, 5.0, -9.0, 7.0, -7.0, 9.0, -5.0, 11.0, -3.0, 13.0, -1.0, 15.0,
];
/// Vertical offset of each laser id's optical origin from the sensor's origin, m: the
/// "vertical correction" column of the VLP-16 User Manual's laser table (Velodyne 63-9243,
/// ch. 9 "Sensor Data", the table of laser ids with vertical angle and vertical correction in
/// mm: +11.2 mm for the −15° laser down to −11.2 mm for the +15° one), added to z as in the
/// manual's XYZ formula. Without it a ring's points are off by up to 11.2 mm vertically.
pub const VERTICAL_OFFSET_M: [f32; 16] = [
    0.0112, -0.0007, 0.0097, -0.0022, 0.0081, -0.0037, 0.0066, -0.0051, 0.0051, -0.0066, 0.0037,
    -0.0081, 0.0022, -0.0097, 0.0007, -0.0112,
];
/// Time between two lasers' firings, µs.
pub const FIRING_US: f32 = 2.304;
/// One firing sequence (16 lasers + recharge), µs.
pub const SEQUENCE_US: f32 = 55.296;
/// Distance resolution, m.
pub const DISTANCE_UNIT_M: f32 = 0.002;

const BLOCKS: usize = 12;
const BLOCK_LEN: usize = 100;

/// One return.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    /// Sensor frame, m.
    pub x_m: f32,
    /// m.
    pub y_m: f32,
    /// m.
    pub z_m: f32,
    /// Range, m.
    pub range_m: f32,
    /// Calibrated reflectivity.
    pub intensity: u8,
    /// Ring 0..15 ordered by elevation (0 = −15°), as the ROS driver.
    pub ring: u8,
    /// Laser id 0..15 in firing order.
    pub laser: u8,
    /// Interpolated azimuth, 0.01° (0..35999).
    pub azimuth_cdeg: u16,
    /// Firing time after the packet's first firing, ns.
    pub time_offset_ns: u32,
}

/// The packet's trailer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PacketInfo {
    /// µs past the top of the hour of the first firing.
    pub timestamp_us: u32,
    /// Return-mode byte.
    pub return_mode: u8,
    /// Product id byte.
    pub product_id: u8,
    /// The first data block's azimuth, 0.01° (0..35999 once decoded).
    pub first_azimuth_cdeg: u16,
}

/// Why a packet was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PacketError {
    /// Not 1206 bytes.
    #[error("VLP-16 data packet must be 1206 bytes, got {len}")]
    Length {
        /// Bytes received.
        len: usize,
    },
    /// A block does not start with 0xFFEE.
    #[error("data block {block} has flag {flag:#06x}, expected 0xffee (corrupt packet)")]
    BlockFlag {
        /// Block index.
        block: usize,
        /// Flag found.
        flag: u16,
    },
    /// An azimuth ≥ 360°.
    #[error("data block {block} has azimuth {cdeg} (0.01°), above 359.99°")]
    Azimuth {
        /// Block index.
        block: usize,
        /// Value.
        cdeg: u16,
    },
    /// Another sensor model.
    #[error("product id {id:#04x} ({model}) is not a VLP-16 (0x22); this decoder has the VLP-16's laser angles and timing only")]
    Model {
        /// Product id byte.
        id: u8,
        /// Its model name.
        model: &'static str,
    },
    /// An unknown return mode.
    #[error("return mode byte {mode:#04x} is none of strongest 0x37, last 0x38, dual 0x39")]
    ReturnMode {
        /// The byte.
        mode: u8,
    },
}

/// Model name of a Velodyne product id byte.
pub fn model_name(id: u8) -> &'static str {
    match id {
        0x21 => "HDL-32E",
        0x22 => "VLP-16",
        0x24 => "Puck Hi-Res",
        0x28 => "VLP-32C",
        0x31 => "Velarray",
        0xA1 => "VLS-128",
        _ => "unknown model",
    }
}

/// Ring (elevation order) of a laser id.
pub fn ring_of(laser: u8) -> u8 {
    if laser.is_multiple_of(2) {
        laser / 2
    } else {
        8 + laser / 2
    }
}

fn u16le(b: &[u8], i: usize) -> u16 {
    match (b.get(i), b.get(i + 1)) {
        (Some(a), Some(c)) => u16::from_le_bytes([*a, *c]),
        _ => 0,
    }
}

/// Sines and cosines the decoder needs, computed once (by the same expressions a per-point
/// computation would use, so the points are bit for bit the same): the 16 lasers' elevation and
/// every azimuth the packet format can carry (0.01° steps), as the ROS velodyne driver's
/// rotation table. A sine/cosine pair per return was a third of the decode time.
struct Trig {
    cos_w: [f32; 16],
    sin_w: [f32; 16],
    /// `(sin, cos)` of `i` × 0.01°.
    azimuth: Vec<(f32, f32)>,
}

///
/// The sines and cosines are `libm`'s (plain IEEE arithmetic in Rust), not the platform's: a
/// release build and a test build decoded the shipped capture to points that differed in the
/// last bit (the optimiser evaluates some of the platform's sines differently), so a replay
/// of a release run by a test build differed; `libm` gives the same bits in every build.
static TRIG: std::sync::LazyLock<Trig> = std::sync::LazyLock::new(|| Trig {
    cos_w: VERTICAL_DEG.map(|w| libm::cosf(w.to_radians())),
    sin_w: VERTICAL_DEG.map(|w| libm::sinf(w.to_radians())),
    azimuth: (0..36_000u32)
        .map(|azc| {
            let a = (azc as f32 * 0.01).to_radians();
            (libm::sinf(a), libm::cosf(a))
        })
        .collect(),
});

/// Decodes one data packet, calling `out` for every return (no allocation after the first
/// packet's one-time tables).
pub fn decode_packet(
    payload: &[u8],
    mut out: impl FnMut(Point),
) -> Result<PacketInfo, PacketError> {
    if payload.len() != DATA_PACKET_LEN {
        return Err(PacketError::Length { len: payload.len() });
    }
    let tail = BLOCKS * BLOCK_LEN;
    let info = PacketInfo {
        timestamp_us: u32::from_le_bytes([
            payload[tail],
            payload[tail + 1],
            payload[tail + 2],
            payload[tail + 3],
        ]),
        return_mode: payload[tail + 4],
        product_id: payload[tail + 5],
        first_azimuth_cdeg: u16le(payload, 2),
    };
    if info.product_id != PRODUCT_VLP16 {
        return Err(PacketError::Model {
            id: info.product_id,
            model: model_name(info.product_id),
        });
    }
    if !matches!(
        info.return_mode,
        RETURN_STRONGEST | RETURN_LAST | RETURN_DUAL
    ) {
        return Err(PacketError::ReturnMode {
            mode: info.return_mode,
        });
    }
    let dual = info.return_mode == RETURN_DUAL;
    let mut az = [0u16; BLOCKS];
    for (b, a) in az.iter_mut().enumerate() {
        let base = b * BLOCK_LEN;
        let flag = u16::from_be_bytes([payload[base], payload[base + 1]]);
        if flag != 0xFFEE {
            return Err(PacketError::BlockFlag { block: b, flag });
        }
        *a = u16le(payload, base + 2);
        if *a >= 36_000 {
            return Err(PacketError::Azimuth { block: b, cdeg: *a });
        }
    }
    let step = if dual { 2 } else { 1 };
    let block_us = 2.0 * SEQUENCE_US;
    let trig = &*TRIG;
    for b in 0..BLOCKS {
        // azimuth advance over one block: to the next block (pair), or the previous gap
        let (a0, a1) = if b + step < BLOCKS {
            (az[b], az[b + step])
        } else {
            (az[b - step], az[b])
        };
        let gap = (i32::from(a1) - i32::from(a0)).rem_euclid(36_000) as f32;
        let t_block = (b / step) as f32 * block_us;
        let base = b * BLOCK_LEN + 4;
        for seq in 0..2 {
            for (laser, &offset_m) in VERTICAL_OFFSET_M.iter().enumerate() {
                let ch = base + (seq * 16 + laser) * 3;
                let raw = u16le(payload, ch);
                if raw == 0 {
                    continue;
                }
                let refl = payload[ch + 2];
                let t_in_block = seq as f32 * SEQUENCE_US + laser as f32 * FIRING_US;
                let azc = round_u32(f32::from(az[b]) + gap * t_in_block / block_us) % 36_000;
                let (sin_a, cos_a) = trig.azimuth[azc as usize];
                let r = f32::from(raw) * DISTANCE_UNIT_M;
                let xy = r * trig.cos_w[laser];
                out(Point {
                    x_m: xy * cos_a,
                    y_m: -xy * sin_a,
                    z_m: r * trig.sin_w[laser] + offset_m,
                    range_m: r,
                    intensity: refl,
                    ring: ring_of(laser as u8),
                    laser: laser as u8,
                    azimuth_cdeg: azc as u16,
                    time_offset_ns: round_u32((t_block + t_in_block) * 1000.0),
                });
            }
        }
    }
    Ok(info)
}

/// `x.round() as u32` without the libm `roundf` call (baseline x86-64 has no rounding
/// instruction; two per point here): truncation, then up when the fraction, which is exact,
/// is at least a half. The same value for every x, negative and NaN included (0).
fn round_u32(x: f32) -> u32 {
    let t = x as u32;
    if x - t as f32 >= 0.5 {
        t.saturating_add(1)
    } else {
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_u32_is_round() {
        for x in [
            0.0f32,
            -0.0,
            0.5,
            0.499_999_97,
            1.5,
            2.5,
            -0.4,
            -0.6,
            -3.0,
            35_999.5,
            8_388_607.5,
            16_777_216.0,
            5e9,
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
        ] {
            assert_eq!(round_u32(x), x.round() as u32, "{x}");
        }
        for i in 0..200_000u32 {
            let x = i as f32 * 0.183 + 0.001 * (i % 7) as f32;
            assert_eq!(round_u32(x), x.round() as u32, "{x}");
        }
    }

    /// A synthetic packet: every block at azimuth `az0 + 20·b`, laser 0 of sequence 0 at 10 m.
    fn packet(az0: u16, mode: u8, product: u8) -> Vec<u8> {
        let mut p = vec![0u8; DATA_PACKET_LEN];
        for b in 0..12 {
            let base = b * 100;
            p[base] = 0xFF;
            p[base + 1] = 0xEE;
            let a = (az0 + 20 * b as u16) % 36_000;
            p[base + 2..base + 4].copy_from_slice(&a.to_le_bytes());
            p[base + 4..base + 6].copy_from_slice(&5000u16.to_le_bytes()); // 10 m
            p[base + 6] = 77;
        }
        p[1200..1204].copy_from_slice(&123_456u32.to_le_bytes());
        p[1204] = mode;
        p[1205] = product;
        p
    }

    #[test]
    fn hand_worked_point() {
        // block 0, laser 0 (−15°), azimuth 90.00°: x = 10·cos15°·cos90° ≈ 0, y = −10·cos15° = −9.6593,
        // z = 10·sin(−15°) + 0.0112 (the laser's vertical offset) = −2.5770
        let p = packet(9_000, RETURN_STRONGEST, PRODUCT_VLP16);
        let mut pts = Vec::new();
        let info = decode_packet(&p, |pt| pts.push(pt)).expect("decode");
        assert_eq!(info.timestamp_us, 123_456);
        assert_eq!(pts.len(), 12);
        let a = pts[0];
        assert!(
            a.x_m.abs() < 1e-4
                && (a.y_m + 9.659_26).abs() < 1e-4
                && (a.z_m + 2.576_99).abs() < 1e-4,
            "{a:?}"
        );
        assert_eq!(
            (
                a.ring,
                a.laser,
                a.intensity,
                a.azimuth_cdeg,
                a.time_offset_ns
            ),
            (0, 0, 77, 9_000, 0)
        );
        // block 1 fires 110.592 µs later
        assert_eq!(pts[1].time_offset_ns, 110_592);
        assert_eq!(pts[1].azimuth_cdeg, 9_020);
    }

    #[test]
    fn refusals_are_named() {
        assert_eq!(
            decode_packet(&[0u8; 100], |_| {}),
            Err(PacketError::Length { len: 100 })
        );
        let mut p = packet(0, RETURN_STRONGEST, PRODUCT_VLP16);
        p[300] = 0x00;
        assert_eq!(
            decode_packet(&p, |_| {}),
            Err(PacketError::BlockFlag {
                block: 3,
                flag: 0x00EE
            })
        );
        let p = packet(0, RETURN_STRONGEST, 0x28);
        let e = decode_packet(&p, |_| {}).unwrap_err();
        assert!(e.to_string().contains("0x28 (VLP-32C)"), "{e}");
        let p = packet(0, 0x40, PRODUCT_VLP16);
        assert_eq!(
            decode_packet(&p, |_| {}),
            Err(PacketError::ReturnMode { mode: 0x40 })
        );
        let mut p = packet(0, RETURN_STRONGEST, PRODUCT_VLP16);
        p[2..4].copy_from_slice(&36_500u16.to_le_bytes());
        assert_eq!(
            decode_packet(&p, |_| {}),
            Err(PacketError::Azimuth {
                block: 0,
                cdeg: 36_500
            })
        );
    }

    #[test]
    fn dual_return_blocks_share_time() {
        let p = packet(1_000, RETURN_DUAL, PRODUCT_VLP16);
        let mut pts = Vec::new();
        decode_packet(&p, |pt| pts.push(pt)).expect("decode");
        assert_eq!(pts[0].time_offset_ns, pts[1].time_offset_ns);
        assert_eq!(pts[2].time_offset_ns, 110_592);
    }

    /// The manual's table: the offsets mirror each other about the horizontal (laser 0 at −15°
    /// is +11.2 mm, laser 15 at +15° is −11.2 mm) and shrink towards the middle; every laser's
    /// point of one packet carries its own (laser 1 at +1°, 10 m: z = 10·sin 1° − 0.7 mm).
    #[test]
    fn vertical_offsets_per_laser() {
        let mut by_angle: Vec<(f32, f32)> = VERTICAL_DEG
            .iter()
            .copied()
            .zip(VERTICAL_OFFSET_M)
            .collect();
        by_angle.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (lo, hi) in by_angle.iter().zip(by_angle.iter().rev()) {
            assert_eq!(lo.1, -hi.1, "{lo:?} {hi:?}");
        }
        assert!(by_angle.windows(2).all(|w| w[0].1 > w[1].1));
        let mut p = packet(0, RETURN_STRONGEST, PRODUCT_VLP16);
        p[4 + 3..4 + 5].copy_from_slice(&5000u16.to_le_bytes()); // laser 1 at 10 m
        let mut pts = Vec::new();
        decode_packet(&p, |pt| pts.push(pt)).expect("decode");
        let l1 = pts.iter().find(|q| q.laser == 1).expect("laser 1");
        assert!(
            (l1.z_m - (10.0 * 1f32.to_radians().sin() - 0.0007)).abs() < 1e-5,
            "{l1:?}"
        );
    }

    #[test]
    fn rings_cover_0_to_15_in_elevation_order() {
        let mut rings: Vec<(f32, u8)> = (0..16u8)
            .map(|l| (VERTICAL_DEG[l as usize], ring_of(l)))
            .collect();
        rings.sort_by(|a, b| a.0.total_cmp(&b.0));
        assert_eq!(
            rings.iter().map(|r| r.1).collect::<Vec<_>>(),
            (0..16).collect::<Vec<_>>()
        );
    }
}

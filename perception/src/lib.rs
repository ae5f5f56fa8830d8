//! # perception — from VLP-16 packets to detections
//!
//! Decodes VLP-16 data (live UDP or PCAP replay), removes the ground, clusters the remaining
//! points (0.4 m Euclidean, thesis 4.2.2) and publishes boxes `[x y z l w h]` to safety-core
//! and the cloud with intensity to mapping, both through iceoryx2.
//!
//! This crate must never: block on a slow subscriber, allocate per revolution in its hot path
//! after warm-up, or drop malformed input silently (it is counted and reported with its byte
//! offset).
//!
//! Modules: the batch detector on whole clouds ([`detect`]: [`ground`], [`cluster`]), the streaming
//! detector of the live process ([`stream`]), the machine's own points removed with machine-model's `envelope`, the
//! process's work per packet ([`process`]) and its inputs and loop ([`input`]: UDP, PCAP replay,
//! machine state, heartbeat). The VLP-16's packet format, PCAP replay and revolution
//! assembly are the `vlp16` crate's, cloud files `cloud-io`'s.
//!

pub mod app;
pub mod cluster;
pub mod detect;
pub mod ground;
pub mod input;
pub mod process;
pub mod stream;

/// Writes the `perception decode` CSV of a PCAP image: `revolution,x,y,z,intensity,ring,
/// azimuth_deg,time_offset_us`, sensor frame. Returns the replay statistics (malformed
/// records are counted there, never fatal).
pub fn decode_pcap_csv(
    data: &[u8],
    out: &mut impl std::io::Write,
) -> Result<(vlp16::source::ReplayStats, u32), DecodeError> {
    use std::io::Write as _;
    let mut w = std::io::BufWriter::new(out);
    writeln!(
        w,
        "revolution,x,y,z,intensity,ring,azimuth_deg,time_offset_us"
    )?;
    let mut asm = vlp16::source::Assembler::new();
    let mut io_err: Option<std::io::Error> = None;
    let mut revs = 0u32;
    let mut write_rev = |r: &vlp16::source::Revolution<'_>, w: &mut std::io::BufWriter<&mut _>| {
        revs += 1;
        for p in r.points {
            if let Err(e) = writeln!(
                w,
                "{},{:.3},{:.3},{:.3},{},{},{:.2},{:.3}",
                r.index,
                p.p.x_m,
                p.p.y_m,
                p.p.z_m,
                p.p.intensity,
                p.p.ring,
                f32::from(p.p.azimuth_cdeg) * 0.01,
                p.time_offset_ns as f64 * 1e-3
            ) {
                io_err.get_or_insert(e);
            }
        }
    };
    let mut refused = Vec::new();
    let mut stats = vlp16::source::replay(data, vlp16::source::DATA_PORT, |pkt| {
        if let Err(e) = asm.push(pkt.payload, pkt.capture_ns, |r| write_rev(r, &mut w)) {
            refused.push(vlp16::source::Malformed {
                offset: pkt.offset,
                reason: e.to_string(),
            });
        }
    })?;
    asm.finish(|r| write_rev(r, &mut w));
    for m in refused {
        stats.malformed_count += 1;
        if stats.malformed.len() < 100 {
            stats.malformed.push(m);
        }
    }
    if let Some(e) = io_err {
        return Err(e.into());
    }
    w.flush()?;
    Ok((stats, revs))
}

/// `decode_pcap_csv` failed.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    /// The input is not a PCAP.
    #[error(transparent)]
    Pcap(#[from] vlp16::source::PcapHeaderError),
    /// Writing failed.
    #[error("writing the output: {0}")]
    Io(#[from] std::io::Error),
}

/// Collects the points (x, y, z, intensity) of every revolution of a PCAP image, the last,
/// possibly partial, one included.
pub fn pcap_points(
    data: &[u8],
) -> Result<(vlp16::source::ReplayStats, Vec<cloud_io::FilePoint>), DecodeError> {
    let (st, revs) = revolutions(data, true)?;
    Ok((st, revs.concat()))
}

/// The points (x, y, z, intensity) of each complete revolution of a PCAP image, sensor frame,
/// with the replay statistics (malformed records and refused packets counted, never fatal).
pub fn pcap_revolutions(
    data: &[u8],
) -> Result<(vlp16::source::ReplayStats, Vec<Vec<cloud_io::FilePoint>>), DecodeError> {
    revolutions(data, false)
}

/// Each revolution's points; `with_last` adds the revolution still open at the end.
fn revolutions(
    data: &[u8],
    with_last: bool,
) -> Result<(vlp16::source::ReplayStats, Vec<Vec<cloud_io::FilePoint>>), DecodeError> {
    let mut revs: Vec<Vec<cloud_io::FilePoint>> = Vec::new();
    let mut asm = vlp16::source::Assembler::new();
    let mut push = |r: &vlp16::source::Revolution<'_>| {
        revs.push(
            r.points
                .iter()
                .map(|q| [q.p.x_m, q.p.y_m, q.p.z_m, f32::from(q.p.intensity)])
                .collect(),
        )
    };
    let mut refused = 0u64;
    let mut st = vlp16::source::replay(data, vlp16::source::DATA_PORT, |pkt| {
        if asm.push(pkt.payload, pkt.capture_ns, &mut push).is_err() {
            refused += 1;
        }
    })?;
    if with_last {
        asm.finish(&mut push);
    }
    st.malformed_count += refused;
    Ok((st, revs))
}

/// Writes `perception detect` rows (`revolution,id,x,y,z,l,w,h,points`, machine frame) for each
/// cloud; returns the number of boxes.
pub fn detect_csv<'a>(
    clouds: impl Iterator<Item = (u32, &'a [cloud_io::FilePoint])>,
    cfg: detect::DetectConfig,
    out: &mut impl std::io::Write,
) -> std::io::Result<usize> {
    writeln!(out, "revolution,id,x,y,z,l,w,h,points")?;
    let mut det = detect::Detector::new(cfg);
    let mut boxes = [ipc_schema::msg::Detection::default(); ipc_schema::msg::DETECTION_CAPACITY];
    let mut total = 0;
    for (rev, pts) in clouds {
        let (n, _) = det.detect(pts.iter().map(|p| [p[0], p[1], p[2]]), &mut boxes);
        for (id, b) in boxes.iter().take(n).enumerate() {
            writeln!(
                out,
                "{rev},{id},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{}",
                b.x_m, b.y_m, b.z_m, b.l_m, b.w_m, b.h_m, b.point_count
            )?;
        }
        total += n;
    }
    Ok(total)
}

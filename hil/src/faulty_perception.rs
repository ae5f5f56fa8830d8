//! A faulty perception for the fault matrix: the real perception pipeline
//! (`perception::app::run`) with an output stage that, from a given time on, puts a defective
//! detection list on the `detections` topic instead of the one the pipeline made — what a
//! perception with a bug, or one built from another schema, would send. The defect is
//! written after the list is stamped and sealed, so the receiver's own checks (E2E, validation)
//! are what must refuse it: the publisher's validation, which would stop a NaN before it leaves
//! a correct perception, is the one thing a faulty producer does not have.
//!
//! Packets and clouds go out unchanged, through perception's own `IpcOutputs`. The launcher
//! runs it in perception's place (`hil-faulty-perception`), with the same heartbeat and the
//! same source id.

use ipc_schema::e2e::{Message, SourceId};
use ipc_schema::msg::{Detection, DetectionList, LidarFrame, DETECTION_CAPACITY};
use ipc_schema::transport::{Ipc, OpenError, PublishError};
use perception::process::{IpcOutputs, MaskInput, Outputs};
use std::path::PathBuf;

/// The defects a faulty perception can put in its detection lists.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Defect {
    /// The first box's centre is NaN (an empty list is given one box to carry it).
    NotFinite,
    /// The header says another schema version (a perception built from another `ipc-schema`).
    WrongSchema,
    /// `count` is one over the list's capacity.
    OverCapacity,
    /// The time of validity is 1 s ahead of the clock (a producer's wrong clock: [`FUTURE_S`]).
    FutureValidity,
    /// The time of validity is 10 s behind the clock (a producer stuck on old data: [`PAST_S`]).
    PastValidity,
}

/// How far ahead `future-validity` stamps its lists, s.
pub const FUTURE_S: f64 = 1.0;
/// How far back `past-validity` stamps its lists, s.
pub const PAST_S: f64 = 10.0;

impl Defect {
    /// Applies the defect to a list that was filled and stamped (and is sealed afterwards).
    fn apply_before_seal(self, m: &mut DetectionList, now_ns: u64) {
        match self {
            Self::NotFinite => {
                let tov_ns = m.header.time_of_validity_ns;
                if m.count == 0 {
                    // a box that is right in every other field: the NaN is its only defect
                    m.count = 1;
                    if let Some(b) = m.boxes.first_mut() {
                        *b = Detection {
                            x_m: 30.0,
                            y_m: 0.0,
                            z_m: 0.5,
                            l_m: 0.5,
                            w_m: 0.5,
                            h_m: 1.0,
                            point_count: 10,
                            yaw_rad: 0.0,
                            time_of_validity_ns: tov_ns,
                        };
                    }
                }
                if let Some(b) = m.boxes.first_mut() {
                    b.x_m = f32::NAN;
                }
            }
            Self::OverCapacity => m.count = DETECTION_CAPACITY as u32 + 1,
            Self::FutureValidity => {
                m.header.time_of_validity_ns = now_ns.saturating_add((FUTURE_S * 1e9) as u64);
            }
            Self::PastValidity => {
                m.header.time_of_validity_ns = now_ns.saturating_sub((PAST_S * 1e9) as u64);
            }
            Self::WrongSchema => {}
        }
    }

    /// The defect that must come after sealing (the seal writes the schema version).
    fn apply_after_seal(self, m: &mut DetectionList) {
        if self == Self::WrongSchema {
            m.header.schema_version = ipc_schema::SCHEMA_VERSION.wrapping_add(1);
            m.header.payload_crc32 = m.compute_crc();
        }
    }
}

/// A detection list as the faulty perception sends it: filled by `fill`, stamped as a
/// publisher stamps it, then `defect` applied, sealed with a CRC that matches (E2E-correct
/// otherwise, so only the check aimed at the defect can refuse it).
pub fn defective_list(
    defect: Defect,
    sequence: u64,
    tov_ns: u64,
    now_ns: u64,
    fill: impl FnOnce(&mut DetectionList),
) -> DetectionList {
    let mut m: DetectionList = bytemuck::Zeroable::zeroed();
    fill(&mut m);
    m.stamp(SourceId::Perception, sequence, tov_ns, now_ns);
    defect.apply_before_seal(&mut m, now_ns);
    m.seal();
    defect.apply_after_seal(&mut m);
    m
}

/// Perception's outputs (`IpcOutputs`), the detection lists defective from `inject_at_ns` on.
pub struct FaultyOutputs {
    inner: IpcOutputs,
    defect: Defect,
    inject_at_ns: u64,
    /// Where the first defective list's publish time is written (CLOCK_MONOTONIC, ns, one
    /// line): the injection the fault verdicts time the reaction from.
    record: PathBuf,
    /// The next defective list's sequence number (None before the injection).
    sequence: Option<u64>,
}

impl core::fmt::Debug for FaultyOutputs {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "FaultyOutputs({:?} from {} ns)",
            self.defect, self.inject_at_ns
        )
    }
}

impl FaultyOutputs {
    /// Perception's outputs on `ipc`, stamped with `clock`.
    pub fn open(
        ipc: &Ipc,
        clock: fn() -> u64,
        defect: Defect,
        inject_at_ns: u64,
        record: PathBuf,
    ) -> Result<Self, OpenError> {
        Ok(Self {
            inner: IpcOutputs::open(ipc, clock)?,
            defect,
            inject_at_ns,
            record,
            sequence: None,
        })
    }
}

impl Outputs for FaultyOutputs {
    fn packet(
        &mut self,
        datagram: &[u8],
        rx_ns: u64,
        mask: Option<MaskInput>,
    ) -> Result<(), PublishError> {
        self.inner.packet(datagram, rx_ns, mask)
    }

    fn detections(
        &mut self,
        tov_ns: u64,
        fill: impl FnOnce(&mut DetectionList),
    ) -> Result<(), PublishError> {
        let now_ns = (self.inner.clock())();
        if self.sequence.is_none() && now_ns < self.inject_at_ns {
            return self.inner.detections(tov_ns, fill);
        }
        let publisher = self.inner.detections_publisher();
        let first = self.sequence.is_none();
        let sequence = *self.sequence.get_or_insert(publisher.next_sequence());
        let m = defective_list(self.defect, sequence, tov_ns, now_ns, fill);
        publisher.send_raw_for_tests(&m)?;
        self.sequence = Some(sequence.wrapping_add(1));
        if first {
            log::warn!(
                "fault injected: detection lists {:?} from sequence {sequence} on",
                self.defect
            );
            if let Err(e) = std::fs::write(&self.record, format!("{now_ns}\n")) {
                log::error!(
                    "cannot write the injection time to {}: {e}",
                    self.record.display()
                );
            }
        }
        Ok(())
    }

    fn cloud(
        &mut self,
        tov_ns: u64,
        fill: impl FnOnce(&mut LidarFrame),
    ) -> Result<(), PublishError> {
        self.inner.cloud(tov_ns, fill)
    }
}

/// The injection time a faulty perception wrote to `record`, if it did.
pub fn read_injection(record: &std::path::Path) -> Option<u64> {
    std::fs::read_to_string(record).ok()?.trim().parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_schema::e2e::{E2eChecker, E2eStatus, Rejection, SourceCheckers};
    use ipc_schema::ValidationError;

    const NOW_NS: u64 = 50_000_000_000;

    fn checked(m: &DetectionList) -> Result<(), Rejection> {
        // the receiver's checks, as safety-core makes them (its E2E limits: 250 ms max age)
        let mut c = SourceCheckers::new(E2eChecker::new(3, 250_000_000));
        c.classify(m, NOW_NS + 1_000_000).usable()
    }

    fn one_box(m: &mut DetectionList) {
        m.count = 1;
        m.boxes[0] = ipc_schema::msg::Detection {
            x_m: 20.0,
            y_m: 3.0,
            z_m: 0.9,
            l_m: 0.5,
            w_m: 0.5,
            h_m: 1.8,
            point_count: 40,
            yaw_rad: 0.0,
            time_of_validity_ns: NOW_NS - 20_000_000,
        };
    }

    #[test]
    fn each_defect_is_refused_by_the_receivers_checks_and_nothing_else_is() {
        // the same list without a defect passes (so each refusal below is the defect's)
        let mut good: DetectionList = bytemuck::Zeroable::zeroed();
        one_box(&mut good);
        good.stamp(SourceId::Perception, 0, NOW_NS - 10_000_000, NOW_NS);
        good.seal();
        assert_eq!(checked(&good), Ok(()));
        let l = |d| defective_list(d, 0, NOW_NS - 10_000_000, NOW_NS, one_box);
        assert!(matches!(
            checked(&l(Defect::NotFinite)),
            Err(Rejection::Invalid(ValidationError::NonFinite {
                index: 0,
                ..
            }))
        ));
        assert!(matches!(
            checked(&l(Defect::OverCapacity)),
            Err(Rejection::Invalid(
                ValidationError::CountExceedsCapacity { .. }
            ))
        ));
        assert!(matches!(
            checked(&l(Defect::WrongSchema)),
            Err(Rejection::E2e(E2eStatus::VersionError { expected, received }))
                if expected == ipc_schema::SCHEMA_VERSION && received == expected + 1
        ));
        match checked(&l(Defect::FutureValidity)) {
            // 1 s ahead, read 1 ms later: age -999 ms
            Err(Rejection::E2e(E2eStatus::Stale { age_ns, .. })) => {
                assert_eq!(age_ns, -999_000_000)
            }
            other => panic!("{other:?}"),
        }
        match checked(&l(Defect::PastValidity)) {
            Err(Rejection::E2e(E2eStatus::Stale { age_ns, .. })) => {
                assert_eq!(age_ns, 10_001_000_000)
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn an_empty_list_gets_a_box_to_carry_the_nan() {
        let m = defective_list(Defect::NotFinite, 0, NOW_NS - 10_000_000, NOW_NS, |_| {});
        assert_eq!(m.count, 1);
        // refused for the NaN, not for anything else of the added box
        assert!(matches!(
            checked(&m),
            Err(Rejection::Invalid(ValidationError::NonFinite {
                index: 0,
                ..
            }))
        ));
        let mut healed = m;
        healed.boxes[0].x_m = 30.0;
        healed.seal();
        assert_eq!(checked(&healed), Ok(()));
    }
}

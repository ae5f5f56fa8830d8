//! Every payload's iceoryx2 type name (the `#[type_name]` literal that iceoryx2 compares when
//! two processes open a service) equals `Message::TYPE_NAME` and carries the schema version.
use ipc_schema::msg::*;
use ipc_schema::transport::Topic;
use ipc_schema::Message;

fn check<T: Topic>() {
    // SAFETY: `type_name` is `unsafe` only because implementing it wrongly would break
    // iceoryx2's type check; calling it has no precondition.
    let iox = unsafe { <T as iceoryx2::prelude::ZeroCopySend>::type_name() };
    assert_eq!(iox, T::TYPE_NAME);
    assert!(
        iox.starts_with(&format!("exc::v{}::", ipc_schema::SCHEMA_VERSION)),
        "{iox}"
    );
}

#[test]
fn type_names_match_and_are_versioned() {
    check::<LidarFrame>();
    check::<DetectionList>();
    check::<MachineState>();
    check::<SafetyStatus>();
    check::<StereoCloud>();
    check::<MapReport>();
    check::<Heartbeat>();
    let mut names = [
        LidarFrame::TYPE_NAME,
        DetectionList::TYPE_NAME,
        MachineState::TYPE_NAME,
        SafetyStatus::TYPE_NAME,
        StereoCloud::TYPE_NAME,
        MapReport::TYPE_NAME,
        Heartbeat::TYPE_NAME,
    ];
    names.sort_unstable();
    let n = names.len();
    let mut d = names.to_vec();
    d.dedup();
    assert_eq!(d.len(), n, "type names must be unique");
}

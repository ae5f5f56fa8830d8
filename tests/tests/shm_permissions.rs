//! The shared memory a topic lives in is the stack's user's alone (issue 22, exposure): every
//! file iceoryx2 creates for a new service and its ports under `/dev/shm`, and its service
//! records under `/tmp/iceoryx2`, has no permission for the group or others, so another user on
//! the controller can neither read the stack's messages nor write into them. (The one
//! file iceoryx2 shares between all users, its 16-byte `global_mgmt` counter, exists before any
//! service and is left out.) One test in its own binary: nothing else creates files meanwhile.
use ipc_schema::clock::monotonic_ns;
use ipc_schema::e2e::SourceId;
use ipc_schema::transport::{self, Ipc};
use std::collections::BTreeSet;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};

fn files(dirs: &[&str]) -> BTreeSet<PathBuf> {
    let mut out = BTreeSet::new();
    let mut todo: Vec<PathBuf> = dirs.iter().map(PathBuf::from).collect();
    while let Some(d) = todo.pop() {
        let Ok(rd) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() {
                todo.push(p.clone());
            }
            if p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("iox2_"))
            {
                out.insert(p);
            }
        }
    }
    out
}

fn mode(p: &Path) -> Option<u32> {
    std::fs::metadata(p)
        .ok()
        .map(|m| m.permissions().mode() & 0o777)
}

#[test]
fn a_topics_shared_memory_is_the_owners_alone() {
    let dirs = ["/dev/shm", "/tmp/iceoryx2"];
    let before = files(&dirs);
    let ns = tests::unique_namespace("perm");
    let ipc = Ipc::open("perm-test", &ns).expect("node");
    let status = transport::safety_status(&ipc).expect("service");
    let mut publisher = status.publisher(SourceId::SafetyCore).expect("publisher");
    let subscriber = status.subscriber().expect("subscriber");
    let now = monotonic_ns();
    publisher
        .publish(now, now, |m| tests::fill_status(m, 0))
        .expect("publish");
    assert!(subscriber
        .receive(monotonic_ns())
        .expect("receive")
        .is_some());
    let created: Vec<(PathBuf, u32)> = files(&dirs)
        .difference(&before)
        .filter_map(|p| Some((p.clone(), mode(p)?)))
        .collect();
    // a data segment, the service's dynamic config, its record, the connection at least
    assert!(created.len() >= 4, "{created:?}");
    let open: Vec<_> = created.iter().filter(|(_, m)| m & 0o077 != 0).collect();
    assert!(
        open.is_empty(),
        "files open to the group or others: {open:?}"
    );
}

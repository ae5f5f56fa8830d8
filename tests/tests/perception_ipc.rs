//! The perception process replays the shipped VLP-16 capture and publishes validated detections
//! and clouds that another process receives.
use ipc_schema::clock::monotonic_ns;
use ipc_schema::transport::{self, Ipc};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[test]
fn perception_publishes_validated_detections_and_clouds_from_the_capture() {
    let ns = tests::unique_namespace("perc");
    let ipc = Ipc::open("test", &ns).expect("node");
    let dets = transport::detections(&ipc).unwrap().subscriber().unwrap();
    let cloud = transport::lidar_cloud(&ipc).unwrap().subscriber().unwrap();
    let pcap = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../perception/tests/data/VLP_16_Single.pcap"
    );
    let child = Command::new(tests::workspace_bin("perception"))
        .args([
            "run",
            "--namespace",
            &ns,
            "--pcap",
            pcap,
            "--duration-s",
            "20",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start perception");
    let (mut lists, mut clouds, mut boxes) = (0, 0, 0u32);
    let mut last_tov = 0u64;
    let t = Instant::now();
    while (lists < 8 || clouds < 8) && t.elapsed() < Duration::from_secs(20) {
        while let Some(d) = dets.receive(monotonic_ns()).expect("receive") {
            let m = d
                .accepted()
                .unwrap_or_else(|e| panic!("detections rejected: {e}"));
            assert!(
                m.header.time_of_validity_ns > last_tov,
                "time of validity goes forward"
            );
            last_tov = m.header.time_of_validity_ns;
            boxes += m.count;
            lists += 1;
        }
        while let Some(c) = cloud.receive(monotonic_ns()).expect("receive") {
            let m = c
                .accepted()
                .unwrap_or_else(|e| panic!("cloud rejected: {e}"));
            assert!(m.point_count > 10_000, "{} points", m.point_count);
            clouds += 1;
        }
        dets.wait(Duration::from_millis(20));
    }
    let out = child.wait_with_output().expect("wait");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        lists >= 8 && clouds >= 8,
        "{lists} detection lists, {clouds} clouds"
    );
    assert!(boxes > 0, "no box in any revolution");
}
